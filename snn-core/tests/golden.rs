//! Golden vectors: checked-in model files with the exact fixed-point outputs they must produce.
//!
//! The four `NAME.snn` files are version-1 fixtures: the writer no longer produces them, but
//! every reader must still read them and give `NAME.json`; the writer's version-2 files are
//! pinned against them byte for byte. `lif_i16_v2.snn` is lif_i16 written with a provenance
//! record. The version-3 files (`mdc_i16`, `ilc_i16`, `mem_i8`) are the baselines'
//! architectures, written by the writer and pinned with their vectors; `hist_i16` (version 4)
//! pins the loop record of a model with a command history. The same files and
//! expectations check the firmware bit for bit. Regenerate (only after an intended change of the
//! format or the arithmetic) with `SNN_BLESS=1 cargo test -p snn-core --test golden`: that
//! rewrites the `.json` vectors from the version-1 fixtures (which stay as they are), and
//! `lif_i16_v2.snn` and the version-3 and -4 files and vectors from the writer.

mod common;

use common::{random_obs, random_spec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use snn_core::model::{ARCH_FORMAT_VERSION, BLOB_ALIGN, FORMAT_VERSION, PREAMBLE_LEN};
use snn_core::neuron::DnThetaUSign;
use snn_core::{
    AlignedBuf, Architecture, Counters, Decoder, Encoder, FixedActor, FixedPath, LoopRecord,
    NeuronKind, Provenance, Q16, WeightFormat, Workspace, crc32, with_architecture,
};
use std::path::PathBuf;

const CASES: [(&str, NeuronKind, WeightFormat); 4] = [
    ("lif_i16", NeuronKind::Lif, WeightFormat::I16),
    ("clif_i16", NeuronKind::Clif, WeightFormat::I16),
    ("dn_i16", NeuronKind::Dn, WeightFormat::I16),
    ("lif_i8", NeuronKind::Lif, WeightFormat::I8),
];

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

/// Runs the fixed actor of `bytes` on fixed observations and records everything observable.
fn run(bytes: &[u8], seed: u64) -> Value {
    let buf = AlignedBuf::new(bytes);
    let model = buf.model().unwrap();
    let actor = FixedActor::new(&model).unwrap();
    let mut ws = Workspace::<FixedPath, 600, 128>::new();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (obs_dim, act_dim) = (model.header.obs_dim as usize, model.header.act_dim as usize);
    let mut cases = Vec::new();
    for _ in 0..8 {
        let obs: Vec<Q16> = random_obs(&mut rng, obs_dim)
            .iter()
            .map(|&x| Q16::from_num(x))
            .collect();
        let mut action = vec![Q16::ZERO; act_dim];
        let mut c = Counters::default();
        actor.infer(&mut ws, &obs, &mut action, &mut c).unwrap();
        let mut case = json!({
            "obs_bits": obs.iter().map(|q| q.to_bits()).collect::<Vec<_>>(),
            "action_bits": action.iter().map(|q| q.to_bits()).collect::<Vec<_>>(),
            "output_counts": ws.output_counts()[..model.header.output_neurons()].to_vec(),
            "spikes": c.spikes[..c.populations].to_vec(),
            "sops": c.sops,
        });
        // Only the current encoder's models do dense MACs; the older vectors have no field.
        if c.macs > 0 {
            case["macs"] = json!(c.macs);
        }
        cases.push(case);
    }
    Value::Array(cases)
}

/// The provenance `lif_i16_v2.snn` records: multi-byte varints and a non-ASCII string.
const PROVENANCE: Provenance<'static> = Provenance {
    env: "Golden-v0",
    method: "random",
    run: "lif_i16 µ",
    trainer_version: "snn-core tests/golden.rs",
    steps: 123_456_789,
    seed: u64::MAX,
    eval_return: -1.5,
};

fn bless() -> bool {
    std::env::var_os("SNN_BLESS").is_some()
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn u32_at(b: &[u8], at: usize) -> usize {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap()) as usize
}

fn align(n: usize) -> usize {
    n.div_ceil(BLOB_ALIGN) * BLOB_ALIGN
}

/// Rewrites a version-1 file as docs/model-format.md specifies version 2: the same header with
/// `extra` (the postcard provenance option) appended, the same blobs, a new CRC.
fn v1_to_v2(v1: &[u8], extra: &[u8]) -> Vec<u8> {
    assert_eq!(u16_at(v1, 4), 1, "not a version-1 file");
    let h1 = u32_at(v1, 8);
    let blobs = &v1[align(PREAMBLE_LEN + h1)..];
    let h2 = h1 + extra.len();
    let mut out = v1[..4].to_vec();
    out.extend_from_slice(&2u16.to_le_bytes());
    out.extend_from_slice(&v1[6..8]);
    out.extend_from_slice(&(h2 as u32).to_le_bytes());
    out.extend_from_slice(&[0; 4]);
    out.extend_from_slice(&v1[PREAMBLE_LEN..PREAMBLE_LEN + h1]);
    out.extend_from_slice(extra);
    out.resize(align(PREAMBLE_LEN + h2), 0);
    out.extend_from_slice(blobs);
    let crc = crc32(&out[PREAMBLE_LEN..]);
    out[12..16].copy_from_slice(&crc.to_le_bytes());
    out
}

/// LEB128, as postcard writes unsigned integers.
fn varint(mut x: u64, out: &mut Vec<u8>) {
    while x >= 0x80 {
        out.push(x as u8 | 0x80);
        x >>= 7;
    }
    out.push(x as u8);
}

/// The provenance record as the format document lays it out, written by hand.
fn provenance_bytes(p: &Provenance<'_>) -> Vec<u8> {
    let mut out = vec![1];
    for s in [p.env, p.method, p.run, p.trainer_version] {
        varint(s.len() as u64, &mut out);
        out.extend_from_slice(s.as_bytes());
    }
    varint(p.steps, &mut out);
    varint(p.seed, &mut out);
    out.extend_from_slice(&p.eval_return.to_le_bytes());
    out
}

fn spec(i: usize, kind: NeuronKind) -> snn_core::ModelSpec {
    random_spec(100 + i as u64, kind, 4, 2, &[32, 24], 2.0)
}

fn read_json(name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir().join(format!("{name}.json"))).unwrap())
        .unwrap()
}

#[test]
fn version_1_fixtures_still_give_their_golden_vectors() {
    for (name, _, _) in CASES {
        let stored = std::fs::read(dir().join(format!("{name}.snn"))).unwrap();
        assert_eq!(u16_at(&stored, 4), 1, "{name}.snn is a version-1 fixture");
        let buf = AlignedBuf::new(&stored);
        assert_eq!(buf.model().unwrap().provenance(), None, "{name}");
        let got = run(&stored, 42);
        if bless() {
            std::fs::write(
                dir().join(format!("{name}.json")),
                serde_json::to_string_pretty(&got).unwrap() + "\n",
            )
            .unwrap();
            continue;
        }
        let want = read_json(name);
        assert_eq!(got, want, "{name}: fixed-point outputs changed");
        let sops: u64 = want
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["sops"].as_u64().unwrap())
            .sum();
        assert!(sops > 0, "{name}: golden case has no activity");
    }
}

#[test]
fn the_writer_gives_the_version_1_fixtures_with_an_empty_provenance_record() {
    for (i, (name, kind, format)) in CASES.into_iter().enumerate() {
        let stored = std::fs::read(dir().join(format!("{name}.snn"))).unwrap();
        let bytes = spec(i, kind).to_bytes(format).unwrap();
        // Option::None is the single byte 0.
        assert!(
            bytes == v1_to_v2(&stored, &[0]),
            "{name}: the writer's version-2 file is not the fixture with an empty provenance"
        );
        assert_eq!(
            run(&bytes, 42),
            read_json(name),
            "{name}: version 2 runs alike"
        );
    }
}

#[test]
fn version_2_golden_records_its_provenance() {
    let (i, (name, kind, format)) = (0, CASES[0]);
    let bytes = spec(i, kind)
        .to_bytes_with_provenance(format, &PROVENANCE)
        .unwrap();
    let path = dir().join(format!("{name}_v2.snn"));
    if bless() {
        std::fs::write(&path, &bytes).unwrap();
        return;
    }
    let stored = std::fs::read(&path).unwrap();
    assert!(
        stored == bytes,
        "{name}_v2: the writer no longer produces the golden file"
    );
    let v1 = std::fs::read(dir().join(format!("{name}.snn"))).unwrap();
    assert!(
        stored == v1_to_v2(&v1, &provenance_bytes(&PROVENANCE)),
        "{name}_v2: not the version-1 fixture with the provenance record appended to the header"
    );
    let buf = AlignedBuf::new(&stored);
    let model = buf.model().unwrap();
    assert_eq!(model.provenance(), Some(PROVENANCE));
    assert_eq!(run(&stored, 42), read_json(name), "{name}_v2: outputs");
}

/// The version-3 goldens: MDC-SAN (DN with the paper's θu sign, current encoder), ILC-SAN
/// (CLIF, intra-layer connections, last-membrane decoder) and every new part at once in i8
/// (LIF, current encoder, intra-layer connections, max-membrane decoder with a leak).
fn v3_cases() -> [(&'static str, snn_core::ModelSpec, WeightFormat); 3] {
    let p = Architecture::POPSAN;
    let mut mdc = spec(4, NeuronKind::Dn);
    mdc.neuron.dn_theta_u_sign = DnThetaUSign::Minus;
    let mdc = with_architecture(
        mdc,
        Architecture {
            encoder: Encoder::Current,
            ..p
        },
        1,
    );
    let ilc = Architecture {
        decoder: Decoder::LastMem,
        intra: true,
        ..p
    };
    let mem = Architecture {
        encoder: Encoder::Current,
        decoder: Decoder::MaxMem,
        mem_decay: 0.875,
        intra: true,
        ..p
    };
    [
        ("mdc_i16", mdc, WeightFormat::I16),
        (
            "ilc_i16",
            with_architecture(spec(5, NeuronKind::Clif), ilc, 2),
            WeightFormat::I16,
        ),
        (
            "mem_i8",
            with_architecture(spec(6, NeuronKind::Lif), mem, 3),
            WeightFormat::I8,
        ),
    ]
}

/// The version-4 golden: a LIF actor keeping two commands of history (4 sensor values + 2 × 2
/// commands at its input), with the conditions it was trained for recorded.
fn v4_cases() -> [(&'static str, snn_core::ModelSpec, WeightFormat); 1] {
    let mut hist = random_spec(107, NeuronKind::Lif, 4 + 2 * 2, 2, &[32, 24], 2.0);
    hist.control = LoopRecord {
        history: 2,
        latency: 2,
        latency_min: 1,
        obs_bits: 12,
        act_bits: 12,
        noise: 0.01,
        drop_rate: 0.05,
        corrupt_rate: 0.05,
    };
    [("hist_i16", hist, WeightFormat::I16)]
}

#[test]
fn version_3_and_4_goldens_are_what_the_writer_gives_and_run_as_recorded() {
    let v3 = v3_cases().map(|c| (c, ARCH_FORMAT_VERSION));
    let v4 = v4_cases().map(|c| (c, FORMAT_VERSION));
    for ((name, spec, format), version) in v3.into_iter().chain(v4) {
        let bytes = spec.to_bytes(format).unwrap();
        assert_eq!(u16_at(&bytes, 4), version, "{name}");
        let got = run(&bytes, 42);
        if bless() {
            std::fs::write(dir().join(format!("{name}.snn")), &bytes).unwrap();
            std::fs::write(
                dir().join(format!("{name}.json")),
                serde_json::to_string_pretty(&got).unwrap() + "\n",
            )
            .unwrap();
            continue;
        }
        let stored = std::fs::read(dir().join(format!("{name}.snn"))).unwrap();
        assert!(
            stored == bytes,
            "{name}: the writer no longer produces the golden file"
        );
        let want = read_json(name);
        assert_eq!(got, want, "{name}: fixed-point outputs changed");
        let cases = want.as_array().unwrap();
        let counts: u64 = cases
            .iter()
            .flat_map(|c| c["output_counts"].as_array().unwrap().iter())
            .map(|x| x.as_u64().unwrap())
            .sum();
        assert!(counts > 0, "{name}: the output population never fires");
        let distinct: std::collections::HashSet<String> =
            cases.iter().map(|c| c["action_bits"].to_string()).collect();
        assert!(
            distinct.len() > 4,
            "{name}: actions hardly vary: {distinct:?}"
        );
    }
}
