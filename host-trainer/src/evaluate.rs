//! Deterministic evaluation episodes, of any policy or of a run's checkpointed actor.

use crate::checkpoint::Checkpoint;
use crate::checkpoint::state::restore_actor;
use crate::learner::{ann_actor, env_shape, spiking_actor};
use crate::run_dir::CHECKPOINT;
use crate::td3::Actor;
use crate::td3::GemmPlan;
use anyhow::Result;
use mujoco_tasks as env;
use std::path::Path;

/// Runs `episodes` deterministic episodes on a fresh env seeded `seed` once (then unseeded).
pub fn evaluate(
    env_name: &str,
    seed: u64,
    episodes: usize,
    policy: &mut dyn FnMut(&[f32], &mut [f32]),
) -> Result<(Vec<f64>, Vec<usize>)> {
    let mut env = env::make(env_name)?;
    let mut obs = vec![0f32; env.obs_dim()];
    let mut act = vec![0f32; env.action_dim()];
    let (mut returns, mut lens) = (Vec::new(), Vec::new());
    for ep in 0..episodes {
        let o = env.reset(if ep == 0 { Some(seed) } else { None });
        obs.iter_mut().zip(&o).for_each(|(a, &b)| *a = b as f32);
        let (mut ret, mut len) = (0.0f64, 0usize);
        loop {
            policy(&obs, &mut act);
            let r = env.step(&act)?;
            ret += r.reward;
            len += 1;
            obs.iter_mut().zip(&r.obs).for_each(|(a, &b)| *a = b as f32);
            if r.terminated || r.truncated {
                break;
            }
        }
        returns.push(ret);
        lens.push(len);
    }
    Ok((returns, lens))
}

/// Mean and population standard deviation.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len().max(1) as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, v.sqrt())
}

/// Evaluates the actor of the run in `dir` (from its checkpoint) on `episodes` episodes, seed+100.
pub fn evaluate_run(dir: &Path, episodes: usize) -> Result<(Vec<f64>, Vec<usize>)> {
    let ck = Checkpoint::load(&dir.join(CHECKPOINT))?;
    let cfg = &ck.meta.config;
    let shape = env_shape(cfg)?;
    fn run<A: Actor>(
        mut actor: A,
        ck: &Checkpoint,
        episodes: usize,
    ) -> Result<(Vec<f64>, Vec<usize>)> {
        restore_actor(ck, &mut actor)?;
        let cfg = &ck.meta.config;
        let engine = GemmPlan::for_threads(1).narrow;
        evaluate(&cfg.env, cfg.seed + 100, episodes, &mut |o, a| {
            a.copy_from_slice(actor.forward(&engine, o))
        })
    }
    match cfg.actor.neuron() {
        Some(_) => run(spiking_actor(cfg, &shape)?, &ck, episodes),
        None => run(ann_actor(cfg, &shape)?, &ck, episodes),
    }
}
