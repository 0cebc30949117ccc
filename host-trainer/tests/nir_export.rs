//! NIR export (docs/nir.md) checked by the Python `nir` package, outside this project's code.
//!
//! Each exported graph is loaded with `nir.read`, validated against the mapping, and run from
//! its NIR parameters alone (scripts/nir/nircheck.py); its output-population spike counts must
//! equal the f32 path's exactly, for LIF and CLIF, f32 and dequantised weights, random actors
//! and the shipped trained IDP actor on the observations of one of its episodes. These tests need
//! the pinned venv `third_party/nir/venv` (scripts/setup.d/nir.sh makes it). The snnTorch check
//! (`--ignored`) needs `third_party/nir/snntorch-venv`: `scripts/nir/make-venv.sh snntorch`.

use host_trainer::config::{ActorKind, TargetKind, TrainConfig};
use host_trainer::evaluate::{EvalLoop, evaluate};
use host_trainer::export::nir::{self, NirError};
use host_trainer::train::{Progress, RunControl, train};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use snn_core::encoder::{squash_f32, stimulation_f32};
use snn_core::neuron::encoder_step;
use snn_core::{
    AlignedBuf, Architecture, Counters, Decoder, Encoder, F32Actor, F32Path, Model, ModelSpec,
    NeuronKind, WeightFormat, Workspace, random_spec, with_architecture,
};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::AtomicBool;

const IDP: &str = "InvertedDoublePendulum-v4";

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The interpreter of a venv under third_party/nir; a clear failure if it was never made.
fn venv_python(venv: &str, make: &str) -> PathBuf {
    let p = root().join("third_party/nir").join(venv).join("bin/python");
    assert!(
        p.exists(),
        "{} is missing: run `{make}` (CI gets it from scripts/setup.sh)",
        p.display()
    );
    p
}

fn nir_python() -> PathBuf {
    venv_python("venv", "scripts/setup.sh` or `scripts/nir/make-venv.sh nir")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("snn-nir-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run_python(python: &Path, script: &str, args: &[&Path]) -> (Output, serde_json::Value) {
    let out = Command::new(python)
        .arg(root().join("scripts/nir").join(script))
        .args(args)
        .output()
        .unwrap();
    let summary = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{script} printed no JSON ({e}); stdout:\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out, summary)
}

/// Runs `script` and requires it to pass; returns its summary.
fn check(python: &Path, script: &str, args: &[&Path]) -> serde_json::Value {
    let (out, summary) = run_python(python, script, args);
    assert!(
        out.status.success(),
        "{script} failed: {summary:#}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    summary
}

/// Model-sized workspace for the f32 path (larger than a controller's, for any test shape).
type Ws = Workspace<F32Path, 8192, 1024>;

/// The f32 path's side: for each observation the encoder spikes per timestep (from snn-core's
/// encoder functions), the output-population spike counts and the action.
fn reference(model: &Model<'_>, observations: &[Vec<f32>]) -> serde_json::Value {
    let actor = F32Actor::new(model).unwrap();
    let mut ws = Box::new(Ws::new());
    let h = &model.header;
    let pop = h.enc_pop as usize;
    let (mut spikes, mut counts, mut actions) = (vec![], vec![], vec![]);
    for obs in observations {
        let stim: Vec<f32> = (0..h.encoder_neurons())
            .map(|k| {
                stimulation_f32(
                    squash_f32(obs[k / pop]),
                    model.enc_mu[k],
                    model.enc_sigma[k],
                )
            })
            .collect();
        let mut v = vec![0f32; stim.len()];
        let per_t: Vec<Vec<usize>> = (0..h.timesteps)
            .map(|_| {
                (0..stim.len())
                    .filter(|&j| encoder_step(&mut v[j], stim[j], h.enc_threshold))
                    .collect()
            })
            .collect();
        spikes.push(per_t);
        let mut a = vec![0f32; h.act_dim as usize];
        actor
            .infer(&mut ws, obs, &mut a, &mut Counters::default())
            .unwrap();
        counts.push(ws.output_counts()[..h.output_neurons()].to_vec());
        actions.push(a);
    }
    json!({
        "observations": observations,
        "encoder_spikes": spikes,
        "counts": counts,
        "actions": actions,
    })
}

fn random_observations(n: usize, dim: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| (0..dim).map(|_| rng.random_range(-2.5..2.5)).collect())
        .collect()
}

/// The observations the actor of `bytes` meets on one IDP episode (seed 100, as evaluations).
fn idp_episode(bytes: &[u8]) -> Vec<Vec<f32>> {
    let buf = AlignedBuf::new(bytes);
    let model = Model::from_bytes(buf.bytes()).unwrap();
    let actor = F32Actor::new(&model).unwrap();
    let mut ws = Box::new(Ws::new());
    let mut seen = vec![];
    evaluate(EvalLoop::ideal(IDP), 100, 1, &mut |o, a| {
        seen.push(o.to_vec());
        actor
            .infer(&mut ws, o, a, &mut Counters::default())
            .unwrap();
    })
    .unwrap();
    seen
}

/// One exported actor and the observations it is compared on.
struct Case {
    name: &'static str,
    bytes: Vec<u8>,
    observations: Vec<Vec<f32>>,
}

fn random_case(name: &'static str, kind: NeuronKind, format: WeightFormat, seed: u64) -> Case {
    // Hopper's shape; the gain puts the layers' firing rates where trained actors have them.
    let spec = random_spec(seed, kind, 11, 3, &[64, 64], 2.5);
    Case {
        name,
        bytes: spec.to_bytes(format).unwrap(),
        observations: random_observations(256, 11, seed),
    }
}

fn shipped_idp_case() -> Case {
    let bytes = std::fs::read(root().join("models/pt-lif-idp.snn")).unwrap();
    Case {
        name: "shipped pt-lif-idp (i16)",
        observations: idp_episode(&bytes),
        bytes,
    }
}

/// Writes the case's graph and the f32 path's reference into `dir`.
fn write_case(case: &Case, dir: &Path) -> (PathBuf, PathBuf) {
    let buf = AlignedBuf::new(&case.bytes);
    let model = Model::from_bytes(buf.bytes()).unwrap();
    let stem = case.name.replace(|c: char| !c.is_ascii_alphanumeric(), "-");
    let (file, refp) = (
        dir.join(format!("{stem}.nir")),
        dir.join(format!("{stem}.json")),
    );
    nir::write(&model, &file).unwrap();
    let r = reference(&model, &case.observations);
    std::fs::write(&refp, serde_json::to_vec(&r).unwrap()).unwrap();
    (file, refp)
}

#[test]
fn exported_graphs_load_in_nir_and_reproduce_the_f32_spike_counts() {
    let python = nir_python();
    let dir = scratch("agree");
    let cases = [
        random_case("lif f32", NeuronKind::Lif, WeightFormat::F32, 1),
        random_case("clif f32", NeuronKind::Clif, WeightFormat::F32, 2),
        random_case("lif i16", NeuronKind::Lif, WeightFormat::I16, 3),
        random_case("clif i8", NeuronKind::Clif, WeightFormat::I8, 4),
        shipped_idp_case(),
    ];
    for case in &cases {
        let (file, refp) = write_case(case, &dir);
        let s = check(
            &python,
            "nircheck.py",
            &[&file, Path::new("--reference"), &refp],
        );
        let n = s["observations"].as_u64().unwrap();
        assert_eq!(n, case.observations.len() as u64);
        assert_eq!(s["graph_exact_observations"], n, "{}: {s:#}", case.name);
        let rate = s["output_firing_rate"].as_f64().unwrap();
        assert!(
            (0.02..0.9).contains(&rate),
            "{}: output firing rate {rate} makes a weak comparison",
            case.name
        );
        println!(
            "{}: {n} observations, graph counts exact on all, metadata encoder end to end exact \
             on {}, output firing rate {rate:.3}",
            case.name, s["end_to_end_exact_observations"]
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

fn lif_spec() -> ModelSpec {
    random_spec(5, NeuronKind::Lif, 4, 2, &[16], 2.0)
}

#[test]
fn actors_nir_cannot_express_are_refused_and_nothing_is_written() {
    let dir = scratch("refuse");
    let mut no_leak = lif_spec();
    no_leak.neuron.v_decay = 1.0;
    let arch = |encoder, decoder, intra| Architecture {
        encoder,
        decoder,
        intra,
        ..Architecture::POPSAN
    };
    let cases = [
        (
            random_spec(5, NeuronKind::Dn, 4, 2, &[16], 2.0),
            "DN neurons",
        ),
        (
            with_architecture(lif_spec(), arch(Encoder::Current, Decoder::Rate, false), 1),
            "current encoder",
        ),
        (
            with_architecture(lif_spec(), arch(Encoder::Spike, Decoder::Rate, true), 1),
            "intra-layer connections",
        ),
        (
            with_architecture(lif_spec(), arch(Encoder::Spike, Decoder::LastMem, false), 1),
            "membrane decoders",
        ),
        (no_leak, "v_decay = 1"),
    ];
    let out = dir.join("refused.nir");
    for (spec, what) in cases {
        let bytes = spec.to_bytes(WeightFormat::F32).unwrap();
        let buf = AlignedBuf::new(&bytes);
        let model = Model::from_bytes(buf.bytes()).unwrap();
        let err = nir::write(&model, &out).unwrap_err();
        assert!(
            matches!(err, NirError::Unsupported(_) | NirError::NoLeak { .. }),
            "{what}: {err:?}"
        );
        assert!(err.to_string().contains(what), "{what}: {err}");
        assert!(err.to_string().contains("--format snn"), "{err}");
    }
    let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert!(left.is_empty(), "files left behind: {left:?}");
    std::fs::remove_dir_all(&dir).ok();
}

fn host_trainer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_host-trainer"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn export_writes_nir_from_a_run_or_a_model_file_and_never_overwrites_silently() {
    let python = nir_python();
    let dir = scratch("cli");
    let run = dir.join("run");
    let cfg = TrainConfig {
        steps: 300,
        start_steps: 200,
        eval_every: 1_000,
        eval_episodes: 1,
        log_every: 1_000,
        checkpoint_every: 1_000,
        td3: host_trainer::td3::Hyper {
            batch_size: 16,
            ..Default::default()
        },
        snn_hidden: vec![16, 16],
        proxy_hidden: vec![16, 16],
        critic_hidden: vec![16, 16],
        out: run.clone(),
        ..TrainConfig::paper(IDP, ActorKind::Clif, TargetKind::Proxy)
    };
    let stop = AtomicBool::new(false);
    let ctl = RunControl {
        progress: Progress::Silent,
        stop: &stop,
        halt_after: None,
        force: false,
    };
    train(&cfg, &ctl).unwrap();

    let (run_s, out) = (run.to_str().unwrap(), dir.join("actor.nir"));
    let out_s = out.to_str().unwrap();
    let export = ["export", "--run", run_s, "--format", "nir", "--out", out_s];
    let o = host_trainer(&[&export[..], &["--episodes", "1"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("NIR graph of 3 clif layers, F32 weights"),
        "{stdout}"
    );
    let s = check(&python, "nircheck.py", &[&out]);
    assert_eq!(s["neuron"], "clif");
    assert!(s["metadata"].to_string().contains("provenance"), "{s:#}");

    let before = std::fs::read(&out).unwrap();
    let o = host_trainer(&[&export[..], &["--episodes", "1", "--quant", "i8"]].concat());
    assert!(
        !o.status.success(),
        "an existing file was replaced without --force"
    );
    assert!(stderr(&o).contains("pass --force"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the refused export touched the file"
    );
    let o = host_trainer(
        &[
            &export[..],
            &["--episodes", "1", "--quant", "i8", "--force"],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("I8 weights"));
    assert_ne!(std::fs::read(&out).unwrap(), before);

    let model = root().join("models/pt-lif-idp.snn");
    let model_s = model.to_str().unwrap();
    let from_model = dir.join("idp.nir");
    let from_model_s = from_model.to_str().unwrap();
    let convert = ["export", "--model", model_s, "--out", from_model_s];
    let o = host_trainer(&[&convert[..], &["--format", "nir"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let s = check(&python, "nircheck.py", &[&from_model]);
    assert_eq!(s["nodes"]["hidden1_neurons"], "LIF");
    let o = host_trainer(&convert);
    assert!(stderr(&o).contains("add --format nir"), "{}", stderr(&o));
    let o = host_trainer(
        &[
            &convert[..],
            &["--format", "nir", "--quant", "i8", "--force"],
        ]
        .concat(),
    );
    assert!(
        stderr(&o).contains("--quant applies to a run"),
        "{}",
        stderr(&o)
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Larger random actors beside the default test's: the paper's 256-wide layers.
fn consumer_cases() -> Vec<Case> {
    let wide = |name, kind, format, seed| {
        let spec = random_spec(seed, kind, 11, 3, &[256, 256], 2.5);
        Case {
            name,
            bytes: spec.to_bytes(format).unwrap(),
            observations: random_observations(1000, 11, seed),
        }
    };
    vec![
        shipped_idp_case(),
        wide("lif f32 256-256", NeuronKind::Lif, WeightFormat::F32, 11),
        wide("clif f32 256-256", NeuronKind::Clif, WeightFormat::F32, 12),
        wide("lif i16 256-256", NeuronKind::Lif, WeightFormat::I16, 13),
        wide("clif i8 256-256", NeuronKind::Clif, WeightFormat::I8, 14),
    ]
}

#[test]
#[ignore = "needs the 5.5 GB snnTorch venv: scripts/nir/make-venv.sh snntorch (docs/nir.md)"]
fn snntorch_import_from_nir_reproduces_the_f32_spike_counts() {
    let python = venv_python("snntorch-venv", "scripts/nir/make-venv.sh snntorch");
    let dir = scratch("snntorch");
    for case in consumer_cases() {
        let (file, refp) = write_case(&case, &dir);
        let s = check(&python, "snntorch_check.py", &[&file, &refp]);
        println!("{}: {s:#}", case.name);
    }
    std::fs::remove_dir_all(&dir).ok();
}
