//! The `firmware-sim` command line: the shared weight-format choice, the task taken from the
//! model's provenance, and per-episode progress.

use snn_core::{NeuronKind, Provenance, WeightFormat, random_spec};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use tempfile::TempDir;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn firmware_sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(args)
        .output()
        .expect("firmware-sim runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A small HalfCheetah-shaped actor recording that it was trained on HalfCheetah-v4.
fn cheetah_model(dir: &TempDir) -> PathBuf {
    let provenance = Provenance {
        env: "HalfCheetah-v4",
        method: "pt-lif",
        run: "cheetah",
        trainer_version: "test",
        steps: 1,
        seed: 0,
        eval_return: 0.0,
    };
    let bytes = random_spec(11, NeuronKind::Lif, 17, 6, &[32], 2.0)
        .to_bytes_with_provenance(WeightFormat::I16, &provenance)
        .unwrap();
    let path = dir.path().join("cheetah.snn");
    std::fs::write(&path, bytes).unwrap();
    path
}

fn arg(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn random_model_writes_the_embedded_firmware_model() {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("hopper-i8.snn");
    let o = firmware_sim(&[
        "random-model",
        "--shape",
        "hopper",
        "--weights",
        "i8",
        "--out",
        arg(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        std::fs::read(&out).unwrap()
            == std::fs::read(root().join("firmware/models/hopper-i8.snn")).unwrap(),
        "firmware/models/hopper-i8.snn is not `random-model --shape hopper --weights i8`"
    );
    let o = firmware_sim(&[
        "random-model",
        "--shape",
        "hopper",
        "--weights",
        "f32",
        "--out",
        arg(&out),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("[possible values: i16, i8]"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn run_takes_the_recorded_task_and_prints_progress_per_episode() {
    let dir = TempDir::new().unwrap();
    let model = cheetah_model(&dir);
    let json = dir.path().join("report.json");
    let o = firmware_sim(&[
        "run",
        "--model",
        arg(&model),
        "--episodes",
        "2",
        "--seed",
        "4",
        "--json",
        arg(&json),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("episode ")).collect();
    assert_eq!(lines.len(), 2, "{err}");
    assert!(
        lines[0].starts_with("episode 1/2 (seed 4): HIL return "),
        "{err}"
    );
    assert!(
        lines[1].starts_with("episode 2/2 (seed 5): HIL return "),
        "{err}"
    );
    assert!(lines[1].ends_with("in 1000 steps"), "{err}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["env"], "HalfCheetah-v4");
    assert_eq!(report["provenance"]["env"], "HalfCheetah-v4");
    assert_eq!(report["provenance"]["run"], "cheetah");
}

#[test]
fn run_refuses_another_task_unless_allowed() {
    let dir = TempDir::new().unwrap();
    let model = cheetah_model(&dir);
    let args = [
        "run",
        "--model",
        arg(&model),
        "--episodes",
        "1",
        "--env",
        "Walker2d-v4",
    ];
    let o = firmware_sim(&args);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("was trained on HalfCheetah-v4, not Walker2d-v4")
            && err.contains("--allow-env-mismatch"),
        "{err}"
    );
    let o = firmware_sim(&[&args[..], &["--allow-env-mismatch"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("on Walker2d-v4 (Host backend)"), "{out}");
    assert!(out.contains("trained: pt-lif on HalfCheetah-v4"), "{out}");
}

#[test]
fn run_needs_a_task_for_a_model_that_records_none() {
    let model = root().join("models/pt-lif-idp.snn");
    let o = firmware_sim(&["run", "--model", arg(&model), "--episodes", "1"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("records no task"), "{}", stderr(&o));
}
