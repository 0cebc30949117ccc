//! Golden vectors: checked-in model files with the exact fixed-point outputs they must produce.
//!
//! The same files and expectations check the firmware bit for bit. Regenerate (only after an
//! intended change of the format or the arithmetic) with `SNN_BLESS=1 cargo test -p snn-core --test golden`.

mod common;

use common::{random_obs, random_spec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use snn_core::{
    AlignedBuf, Counters, FixedActor, FixedPath, NeuronKind, Q16, WeightFormat, Workspace,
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
    let mut ws = Workspace::<FixedPath, 512, 64>::new();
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
        cases.push(json!({
            "obs_bits": obs.iter().map(|q| q.to_bits()).collect::<Vec<_>>(),
            "action_bits": action.iter().map(|q| q.to_bits()).collect::<Vec<_>>(),
            "output_counts": ws.output_counts()[..model.header.output_neurons()].to_vec(),
            "spikes": c.spikes[..c.populations].to_vec(),
            "sops": c.sops,
        }));
    }
    Value::Array(cases)
}

#[test]
fn fixed_point_outputs_match_golden_vectors() {
    let bless = std::env::var_os("SNN_BLESS").is_some();
    for (i, (name, kind, format)) in CASES.into_iter().enumerate() {
        let bytes = random_spec(100 + i as u64, kind, 4, 2, &[32, 24], 2.0)
            .to_bytes(format)
            .unwrap();
        let model_path = dir().join(format!("{name}.snn"));
        let json_path = dir().join(format!("{name}.json"));
        let got = run(&bytes, 42);
        if bless {
            std::fs::write(&model_path, &bytes).unwrap();
            std::fs::write(
                &json_path,
                serde_json::to_string_pretty(&got).unwrap() + "\n",
            )
            .unwrap();
            continue;
        }
        let stored = std::fs::read(&model_path).unwrap();
        assert_eq!(
            stored, bytes,
            "{name}: the writer no longer produces the golden file"
        );
        let want: Value =
            serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
        assert_eq!(
            run(&stored, 42),
            want,
            "{name}: fixed-point outputs changed"
        );
        let spikes: u64 = want
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["sops"].as_u64().unwrap())
            .sum();
        assert!(spikes > 0, "{name}: golden case has no activity");
    }
}
