//! The gymnasium fixtures of tools/conformance/record.py: episodes with their start state,
//! actions and every recorded step. Shared by this crate's conformance test and host-trainer's
//! `env-replay` test (included there by path).

use flate2::read::GzDecoder;
use mujoco_tasks::EnvOptions;
use serde::Deserialize;
use std::fs::File;
use std::io::Read;
use std::path::PathBuf;

/// One recorded file: an env with its options and some episodes.
#[derive(Deserialize)]
#[allow(dead_code)]
pub struct Fixture {
    pub env: String,
    pub options: EnvOptions,
    pub episodes: Vec<Episode>,
}

/// One episode: reset seed, start state, the actions applied and every step gymnasium returned.
#[derive(Deserialize)]
#[allow(dead_code)]
pub struct Episode {
    pub seed: u64,
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
    pub obs: Vec<f64>,
    pub actions: Vec<Vec<f64>>,
    pub steps: Vec<Step>,
}

/// What gymnasium returned for one step, with the physics state after it.
#[derive(Deserialize)]
#[allow(dead_code)]
pub struct Step {
    pub obs: Vec<f64>,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
}

/// The fixture file `stem`; the path goes through the workspace so both crates find it.
pub fn fixture_path(stem: &str) -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../mujoco-tasks/tests/fixtures"
    ))
    .join(format!("{stem}.json.gz"))
}

/// Reads and parses the fixture `stem`.
pub fn load(stem: &str) -> Fixture {
    let path = fixture_path(stem);
    let mut text = String::new();
    GzDecoder::new(File::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .read_to_string(&mut text)
        .unwrap();
    serde_json::from_str(&text).unwrap()
}

/// Largest absolute difference; NaN on either side only matches NaN, and counts as infinite otherwise.
pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length");
    a.iter()
        .zip(b)
        .map(|(x, y)| match (x.is_nan(), y.is_nan()) {
            (true, true) => 0.0,
            (false, false) if x == y => 0.0,
            (false, false) => (x - y).abs(),
            _ => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}
