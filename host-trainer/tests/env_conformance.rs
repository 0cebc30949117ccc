//! Replays trajectories recorded from gymnasium 1.4.0 + mujoco 3.17.0 (tools/conformance/run.sh)
//! and requires qpos, qvel, obs, reward, terminated and truncated to be exactly equal.

use std::fs::{self, File};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

use flate2::read::GzDecoder;
use host_trainer::env::{self, EnvOptions};
use serde::Deserialize;

/// Every fixture tools/conformance/record.py writes; a missing one fails the test.
const FIXTURES: [&str; 11] = [
    "inverted_double_pendulum",
    "hopper",
    "hopper_out_of_bounds",
    "hopper_noterm",
    "walker2d",
    "walker2d_noterm",
    "half_cheetah",
    "half_cheetah_short",
    "ant",
    "ant_contact_forces",
    "ant_contact_forces_noterm",
];

#[derive(Deserialize)]
struct Fixture {
    env: String,
    options: EnvOptions,
    episodes: Vec<Episode>,
}

#[derive(Deserialize)]
struct Episode {
    seed: u64,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    obs: Vec<f64>,
    actions: Vec<Vec<f64>>,
    steps: Vec<Step>,
}

#[derive(Deserialize)]
struct Step {
    obs: Vec<f64>,
    reward: f64,
    terminated: bool,
    truncated: bool,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
}

fn fixture_path(stem: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(format!("{stem}.json.gz"))
}

fn load(stem: &str) -> Fixture {
    let path = fixture_path(stem);
    let mut text = String::new();
    GzDecoder::new(File::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .read_to_string(&mut text)
        .unwrap();
    serde_json::from_str(&text).unwrap()
}

/// Largest absolute difference; NaN on either side only matches NaN, and counts as infinite otherwise.
fn max_diff(a: &[f64], b: &[f64]) -> f64 {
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

#[derive(Default)]
struct Diffs {
    steps: usize,
    physics: f64,
    obs: f64,
    /// InvertedDoublePendulum's sin/cos observations (obs[1..5]), kept apart from `obs`: NumPy's
    /// np.sin/np.cos can dispatch to its own SIMD kernels (AVX-512), whereas Rust calls libm, so
    /// on some CPUs they may differ in the last bit. They are identical where the fixtures were
    /// made; the test allows 1e-12 (a few ulps would be ~1e-16) rather than fail on such a CPU.
    trig_obs: f64,
    reward: f64,
    flag_mismatches: usize,
}

impl Diffs {
    /// Observation differences, split into the exact part and InvertedDoublePendulum's sin/cos.
    fn add_obs(&mut self, env: &str, got: &[f64], want: &[f64]) {
        if env == "InvertedDoublePendulum-v4" {
            self.trig_obs = self.trig_obs.max(max_diff(&got[1..5], &want[1..5]));
            let rest = |o: &[f64]| [&o[..1], &o[5..]].concat();
            self.obs = self.obs.max(max_diff(&rest(got), &rest(want)));
        } else {
            self.obs = self.obs.max(max_diff(got, want));
        }
    }
}

fn replay_fixture(stem: &str) -> (String, Diffs) {
    let fixture = load(stem);
    let mut env = env::make_with(&fixture.env, &fixture.options).unwrap();
    let mut d = Diffs::default();
    for ep in &fixture.episodes {
        let obs = env.set_state(&ep.qpos, &ep.qvel).unwrap();
        d.add_obs(&fixture.env, &obs, &ep.obs);
        assert_eq!(ep.actions.len(), ep.steps.len());
        for (i, (action, want)) in ep.actions.iter().zip(&ep.steps).enumerate() {
            // The recorded values are float32 actions widened to f64, so this cast is exact.
            let action: Vec<f32> = action.iter().map(|&a| a as f32).collect();
            let got = env.step(&action).unwrap();
            d.steps += 1;
            d.physics = d.physics.max(max_diff(env.qpos(), &want.qpos));
            d.physics = d.physics.max(max_diff(env.qvel(), &want.qvel));
            d.add_obs(&fixture.env, &got.obs, &want.obs);
            d.reward = d.reward.max(max_diff(&[got.reward], &[want.reward]));
            if (got.terminated, got.truncated) != (want.terminated, want.truncated) {
                d.flag_mismatches += 1;
                eprintln!(
                    "{stem} seed {} step {}: (terminated, truncated) = {:?}, gymnasium {:?}",
                    ep.seed,
                    i + 1,
                    (got.terminated, got.truncated),
                    (want.terminated, want.truncated)
                );
            }
        }
        // An episode the recorder ended early stopped on a terminated or truncated step.
        if let Some(last) = ep.steps.last() {
            assert!(
                ep.steps.len() == 1000 || !last.truncated,
                "{stem}: truncated before 1000"
            );
        }
    }
    (fixture.env, d)
}

#[test]
fn every_fixture_replays_exactly() {
    eprintln!(
        "| fixture | env | steps | max |Δ| qpos/qvel | obs | IDP sin/cos obs | reward | flag mismatches |"
    );
    eprintln!("|---|---|---|---|---|---|---|---|");
    let mut failures = Vec::new();
    for stem in FIXTURES {
        let (env, d) = replay_fixture(stem);
        eprintln!(
            "| {stem} | {env} | {} | {:e} | {:e} | {:e} | {:e} | {} |",
            d.steps, d.physics, d.obs, d.trig_obs, d.reward, d.flag_mismatches
        );
        let exact = d.physics == 0.0 && d.obs == 0.0 && d.reward == 0.0;
        if !exact || d.trig_obs > 1e-12 || d.flag_mismatches != 0 {
            failures.push(stem);
        }
    }
    assert!(failures.is_empty(), "not bit-exact: {failures:?}");
}

#[test]
fn fixtures_cover_the_required_cases() {
    let fixtures: Vec<Fixture> = FIXTURES.iter().map(|s| load(s)).collect();
    for name in env::ENV_NAMES {
        assert!(
            fixtures.iter().any(|f| f.env == name),
            "no fixture for {name}"
        );
    }
    let long_noterm = |name: &str| {
        fixtures.iter().any(|f| {
            f.env == name
                && !f.options.terminate_when_unhealthy
                && f.episodes.iter().any(|e| e.steps.len() >= 250)
        })
    };
    assert!(long_noterm("Hopper-v4") && long_noterm("Walker2d-v4") && long_noterm("Ant-v4"));
    assert!(fixtures.iter().any(|f| f.options.use_contact_forces));
    // gymnasium's TimeLimit itself is in the fixtures: some episode is truncated at step 1000.
    assert!(fixtures.iter().any(|f| {
        f.episodes
            .iter()
            .any(|e| e.steps.len() == 1000 && e.steps.last().is_some_and(|s| s.truncated))
    }));
    let total: u64 = FIXTURES
        .iter()
        .map(|s| fs::metadata(fixture_path(s)).unwrap().len())
        .sum();
    assert!(total < 3_000_000, "fixtures take {total} bytes");
}

/// `host-trainer env-replay` prints what gymnasium recorded, one JSON line per step, and stops at
/// the terminating step.
#[test]
fn env_replay_cli_matches_gymnasium() {
    for (stem, options) in [
        ("hopper", None),
        (
            "ant_contact_forces",
            Some(r#"{"use_contact_forces": true, "terminate_when_unhealthy": true}"#),
        ),
    ] {
        let fixture = load(stem);
        let ep = &fixture.episodes[0];
        assert!(
            ep.steps.last().unwrap().terminated,
            "{stem}: the first episode should terminate"
        );
        // Extra actions after the terminating step must be ignored.
        let mut actions = ep.actions.clone();
        actions.extend(ep.actions.iter().take(5).cloned());
        let mut input = serde_json::json!({ "qpos": ep.qpos, "qvel": ep.qvel, "actions": actions });
        if let Some(options) = options {
            input["options"] = serde_json::from_str(options).unwrap();
        }
        let path =
            std::env::temp_dir().join(format!("env-replay-{}-{stem}.json", std::process::id()));
        fs::write(&path, serde_json::to_string(&input).unwrap()).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_host-trainer"))
            .args(["env-replay", "--env", &fixture.env, "--input"])
            .arg(&path)
            .output()
            .unwrap();
        fs::remove_file(&path).unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), ep.steps.len(), "{stem}");
        for (line, want) in lines.iter().zip(&ep.steps) {
            let obs: Vec<f64> = serde_json::from_value(line["obs"].clone()).unwrap();
            assert_eq!(max_diff(&obs, &want.obs), 0.0);
            assert_eq!(line["reward"].as_f64().unwrap(), want.reward);
            assert_eq!(line["terminated"].as_bool().unwrap(), want.terminated);
            assert_eq!(line["truncated"].as_bool().unwrap(), want.truncated);
        }
    }
}

#[test]
fn env_replay_cli_rejects_bad_input() {
    let path = std::env::temp_dir().join(format!("env-replay-{}-bad.json", std::process::id()));
    fs::write(
        &path,
        r#"{"qpos": [0,1.25,0,0,0,0], "qvel": [0,0,0,0,0,0], "actions": [[0, 0]]}"#,
    )
    .unwrap();
    let run = |env: &str| {
        Command::new(env!("CARGO_BIN_EXE_host-trainer"))
            .args(["env-replay", "--env", env, "--input"])
            .arg(&path)
            .output()
            .unwrap()
    };
    let wrong_length = run("Hopper-v4");
    let unknown = run("Hopper-v5");
    fs::remove_file(&path).unwrap();
    assert!(!wrong_length.status.success());
    assert!(String::from_utf8_lossy(&wrong_length.stderr).contains("expected 3"));
    assert!(!unknown.status.success());
    assert!(String::from_utf8_lossy(&unknown.stderr).contains("Walker2d-v4"));
}
