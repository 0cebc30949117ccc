//! Deterministic evaluation episodes, of any policy or of a run's checkpointed actor.

use crate::checkpoint::Checkpoint;
use crate::checkpoint::state::restore_actor;
use crate::control_loop::LoopedEnv;
use crate::learner::{ann_actor, env_shape, spiking_actor};
use crate::run_dir::Snapshot;
use crate::td3::Actor;
use crate::td3::GemmPlan;
use anyhow::Result;
use loop_conditions::LoopConditions;
use std::path::Path;

/// Where and how a policy is evaluated: the task, the loop and the actor's command history.
#[derive(Clone, Copy, Debug)]
pub struct EvalLoop<'a> {
    /// Gymnasium task id.
    pub env: &'a str,
    /// Loop conditions (the ideal loop for nominal evaluations).
    pub conditions: &'a LoopConditions,
    /// Commands the actor keeps as input.
    pub history: usize,
}

impl<'a> EvalLoop<'a> {
    /// The ideal loop on `env` for an actor without history.
    pub fn ideal(env: &'a str) -> Self {
        static IDEAL: std::sync::LazyLock<LoopConditions> =
            std::sync::LazyLock::new(LoopConditions::default);
        EvalLoop {
            env,
            conditions: &IDEAL,
            history: 0,
        }
    }
}

/// Runs `episodes` deterministic episodes on a fresh env seeded `seed` once (then unseeded);
/// episode e's loop faults are seeded `seed + e`. `policy` maps the actor's input (sensor
/// values, then the command history) to a command; it is not asked in periods whose sensor
/// frame is lost.
pub fn evaluate(
    at: EvalLoop<'_>,
    seed: u64,
    episodes: usize,
    policy: &mut dyn FnMut(&[f32], &mut [f32]),
) -> Result<(Vec<f64>, Vec<usize>)> {
    let mut env = LoopedEnv::new(at.env, at.conditions, at.history)?;
    let mut act = vec![0f32; env.env().action_dim()];
    let (mut returns, mut lens) = (Vec::new(), Vec::new());
    for ep in 0..episodes {
        env.reset(if ep == 0 { Some(seed) } else { None }, seed + ep as u64)?;
        let (mut ret, mut len) = (0.0f64, 0usize);
        loop {
            if env.delivered() {
                policy(env.input(), &mut act);
            }
            let r = env.step(&act)?;
            ret += r.reward;
            len += 1;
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

/// Evaluates the actor `which` of the run in `dir` on `episodes` episodes, seed+100, in the loop
/// it was trained in (the run's own evaluations, so the best actor repeats its logged return).
pub fn evaluate_run(
    dir: &Path,
    which: Snapshot,
    episodes: usize,
) -> Result<(Vec<f64>, Vec<usize>)> {
    let ck = Checkpoint::load(&which.path(dir))?;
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
        let at = EvalLoop {
            env: &cfg.env,
            conditions: &cfg.conditions,
            history: cfg.history(),
        };
        evaluate(at, cfg.seed + 100, episodes, &mut |o, a| {
            a.copy_from_slice(actor.forward(&engine, o))
        })
    }
    match cfg.actor.neuron() {
        Some(_) => run(spiking_actor(cfg, &shape)?, &ck, episodes),
        None => run(ann_actor(cfg, &shape)?, &ck, episodes),
    }
}
