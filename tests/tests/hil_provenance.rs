//! `firmware-sim run` and the model's provenance: the recorded task is the default, another task
//! is refused unless allowed, a model that records none needs one named; the float actor runs
//! only what a controller could run.

use firmware_sim::HilError;
use firmware_sim::report::{self, Backend, ProvenanceReport, RunOptions, float_episode};
use snn_core::{AlignedBuf, InferError, NeuronKind, Provenance, WeightFormat, random_spec};
use std::path::{Path, PathBuf};
use tempfile::TempDir;

const CHEETAH: &str = "HalfCheetah-v4";
/// Same observation and action sizes as HalfCheetah-v4 (17, 6): the mix-up provenance catches.
const WALKER: &str = "Walker2d-v4";

const PROVENANCE: Provenance<'static> = Provenance {
    env: CHEETAH,
    method: "pt-lif",
    run: "cheetah-pt-lif-s3",
    trainer_version: "host-trainer 0.1.0 (git 0000000)",
    steps: 1_000_000,
    seed: 3,
    eval_return: 4321.5,
};

/// A small HalfCheetah-shaped LIF actor that records `PROVENANCE`, in `dir`.
fn cheetah_model(dir: &TempDir) -> PathBuf {
    let bytes = random_spec(11, NeuronKind::Lif, 17, 6, &[32], 2.0)
        .to_bytes_with_provenance(WeightFormat::I16, &PROVENANCE)
        .unwrap();
    write(dir, "cheetah.snn", &bytes)
}

fn write(dir: &TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn options(model: &Path, env: Option<&str>) -> RunOptions {
    RunOptions {
        env: env.map(str::to_owned),
        episodes: 1,
        ..RunOptions::new(model, Backend::Host)
    }
}

#[test]
fn run_defaults_to_the_recorded_task_and_reports_the_provenance() {
    let dir = TempDir::new().unwrap();
    let model = cheetah_model(&dir);
    let r = report::run(&options(&model, None)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.env, CHEETAH);
    // HalfCheetah never terminates: the run really stepped that task.
    assert_eq!(r.episodes[0].hil_steps, 1000);
    let want = ProvenanceReport {
        env: CHEETAH.into(),
        method: "pt-lif".into(),
        run: "cheetah-pt-lif-s3".into(),
        trainer_version: "host-trainer 0.1.0 (git 0000000)".into(),
        steps: 1_000_000,
        seed: 3,
        eval_return: 4321.5,
    };
    assert_eq!(r.provenance.as_ref(), Some(&want));
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["provenance"]["env"], CHEETAH);
    assert_eq!(json["provenance"]["run"], "cheetah-pt-lif-s3");
    assert_eq!(json["provenance"]["steps"], 1_000_000);
    assert_eq!(json["provenance"]["eval_return"], 4321.5);
    // Naming the recorded task is the same run.
    let named = report::run(&options(&model, Some(CHEETAH))).unwrap();
    assert_eq!(named.episodes[0].hil_return, r.episodes[0].hil_return);
}

#[test]
fn another_task_is_refused_unless_the_mismatch_is_allowed() {
    let dir = TempDir::new().unwrap();
    let model = cheetah_model(&dir);
    let err = report::run(&options(&model, Some(WALKER))).unwrap_err();
    let HilError::EnvMismatch {
        requested,
        recorded,
        ..
    } = &err
    else {
        panic!("expected EnvMismatch, got {err}");
    };
    assert_eq!((requested.as_str(), recorded.as_str()), (WALKER, CHEETAH));
    let message = err.to_string();
    assert!(
        message.contains(WALKER) && message.contains(CHEETAH),
        "{message}"
    );
    let r = report::run(&RunOptions {
        allow_env_mismatch: true,
        ..options(&model, Some(WALKER))
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.env, WALKER);
    assert_eq!(r.provenance.unwrap().env, CHEETAH);
}

#[test]
fn a_model_without_provenance_needs_a_task() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = TempDir::new().unwrap();
    let unrecorded = random_spec(11, NeuronKind::Lif, 17, 6, &[32], 2.0)
        .to_bytes(WeightFormat::I16)
        .unwrap();
    for model in [
        // The shipped actor is format version 1.
        root.join("models/pt-lif-idp.snn"),
        write(&dir, "unrecorded.snn", &unrecorded),
    ] {
        let err = report::run(&options(&model, None)).unwrap_err();
        assert!(matches!(err, HilError::NoEnv { .. }), "{err}");
        assert!(err.to_string().contains("records no task"), "{err}");
    }
    let r = report::run(&options(&root.join("models/pt-lif-idp.snn"), Some(WALKER)));
    // Named explicitly it runs, here on a task of other sizes, which the shape check refuses.
    assert!(
        matches!(&r, Err(HilError::Config(m)) if m.contains("11 observations")),
        "{:?}",
        r.err()
    );
}

#[test]
fn progress_reports_each_episode_as_it_finishes() {
    let dir = TempDir::new().unwrap();
    let model = cheetah_model(&dir);
    let mut seen = Vec::new();
    let r = report::run_with_progress(
        &RunOptions {
            episodes: 2,
            seed: 5,
            ..options(&model, None)
        },
        |e, row| seen.push((e, row.seed, row.hil_return, row.float_return)),
    )
    .unwrap();
    let want: Vec<_> = r
        .episodes
        .iter()
        .enumerate()
        .map(|(e, row)| (e, row.seed, row.hil_return, row.float_return))
        .collect();
    assert_eq!(seen, want);
    assert_eq!((seen[0].1, seen[1].1), (5, 6));
}

#[test]
fn the_float_actor_runs_only_what_a_controller_can() {
    let mut env = mujoco_tasks::make("InvertedDoublePendulum-v4").unwrap();
    let fits = random_spec(2, NeuronKind::Lif, 11, 1, &[hil_link::WORKSPACE_WIDTH], 2.0)
        .to_bytes(WeightFormat::I16)
        .unwrap();
    let buf = AlignedBuf::new(&fits);
    assert!(float_episode(&buf.model().unwrap(), &mut *env, 0).is_ok());
    let too_wide = random_spec(
        2,
        NeuronKind::Lif,
        11,
        1,
        &[hil_link::WORKSPACE_WIDTH + 1],
        2.0,
    )
    .to_bytes(WeightFormat::I16)
    .unwrap();
    let buf = AlignedBuf::new(&too_wide);
    assert!(matches!(
        float_episode(&buf.model().unwrap(), &mut *env, 0),
        Err(HilError::Infer(InferError::WorkspaceTooSmall { width, .. }))
            if width == hil_link::WORKSPACE_WIDTH + 1
    ));
}
