//! Replays trajectories recorded from gymnasium 1.4.0 + mujoco 3.17.0 (tools/conformance/run.sh)
//! and requires qpos, qvel, obs, reward, terminated and truncated to be exactly equal.

mod common;

use common::fixture::{Fixture, fixture_path, load, max_diff};
use mujoco_tasks as env;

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
        .map(|s| std::fs::metadata(fixture_path(s)).unwrap().len())
        .sum();
    assert!(total < 3_000_000, "fixtures take {total} bytes");
}
