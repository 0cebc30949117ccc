//! An episode saved mid-way and continued in a fresh env gives bit for bit the steps the
//! uninterrupted episode gives; a state from elsewhere is refused.

use mujoco_tasks::{self as env, EnvError, StepResult};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn actions(n: usize, dim: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| (0..dim).map(|_| r.random_range(-1.0..1.0)).collect())
        .collect()
}

#[test]
fn continued_episodes_equal_uninterrupted_ones() {
    for name in env::ENV_NAMES {
        let mut a = env::make(name).unwrap();
        assert!(a.episode_state().is_none(), "{name}: state before reset");
        a.reset(Some(3));
        let acts = actions(60, a.action_dim(), 4);
        for act in &acts[..25] {
            a.step(act).unwrap();
        }
        let saved = a.episode_state().unwrap();
        let rest: Vec<StepResult> = acts[25..].iter().map(|x| a.step(x).unwrap()).collect();

        // A fresh env that has run another episode first, so nothing is left over by chance.
        let mut b = env::make(name).unwrap();
        b.reset(Some(99));
        b.step(&acts[0]).unwrap();
        b.restore_episode(&saved).unwrap();
        assert_eq!(b.obs(), saved.obs.as_slice());
        assert_eq!(b.elapsed_steps(), 25);
        let again: Vec<StepResult> = acts[25..].iter().map(|x| b.step(x).unwrap()).collect();
        assert_eq!(rest, again, "{name}: continued episode differs");
        assert_eq!(a.qpos(), b.qpos(), "{name}");
    }
}

#[test]
fn foreign_or_damaged_states_are_refused() {
    let mut hopper = env::make("Hopper-v4").unwrap();
    hopper.reset(Some(0));
    let good = hopper.episode_state().unwrap();
    let mut walker = env::make("Walker2d-v4").unwrap();
    let err = walker.restore_episode(&good).unwrap_err();
    assert!(matches!(err, EnvError::EpisodeState { .. }), "{err}");
    let mut short = good.clone();
    short.physics.pop();
    let mut nan = good.clone();
    nan.physics[3] = f64::NAN;
    let mut over = good.clone();
    over.elapsed_steps = 1000;
    for bad in [short, nan, over] {
        let err = hopper.restore_episode(&bad).unwrap_err().to_string();
        assert!(err.contains("Hopper-v4"), "{err}");
    }
    hopper.restore_episode(&good).unwrap();
}
