//! A learner and its loop state as a [`Checkpoint`], and back: arrays by name, optimiser steps,
//! replay cursor and the generator's exact position.

use super::{Checkpoint, CheckpointError, Meta, RngState};
use crate::config::TrainConfig;
use crate::control_loop::LoopEpisode;
use crate::logs::{EvalRow, IntervalSums, MetricRow};
use crate::nn::Adam;
use crate::replay_buffer::ReplayBuffer;
use crate::td3::{Actor, Target, Td3};
use mujoco_tasks::EpisodeState;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Everything of a run beyond the networks: counters, generator, replay and logs.
pub struct RunState {
    /// Env steps taken.
    pub t: u64,
    /// The trainer's generator (exploration, minibatches, noise, episode seeds).
    pub rng: ChaCha8Rng,
    /// The replay buffer.
    pub replay: ReplayBuffer,
    /// Evaluations so far.
    pub evals: Vec<EvalRow>,
    /// Metric rows so far.
    pub metrics: Vec<MetricRow>,
    /// Sums of the current logging interval.
    pub interval: IntervalSums,
    /// The episode in progress when the checkpoint was taken mid-episode, with the loop's side.
    pub episode: Option<(EpisodeState, LoopEpisode)>,
    /// The seed of the episode in progress.
    pub episode_seed: u64,
    /// Evaluations in the ideal loop (runs trained under other conditions).
    pub nominal_evals: Vec<EvalRow>,
}

fn adam_arrays<'a>(
    name: &str,
    adam: &'a Adam,
    out: &mut Vec<(String, &'a [f32])>,
    steps: &mut Vec<(String, u64)>,
) {
    let (n, m, v) = adam.state();
    out.push((format!("{name}.adam.m"), m));
    out.push((format!("{name}.adam.v"), v));
    steps.push((name.to_string(), n));
}

/// The checkpoint of a run with configuration `cfg`, learner `td3` and loop state `st`.
pub fn snapshot<A: Actor>(cfg: &TrainConfig, td3: &Td3<A>, st: &RunState) -> Checkpoint {
    let mut arrays: Vec<(String, &[f32])> = Vec::new();
    let mut steps = Vec::new();
    arrays.push(("actor".into(), &td3.actor.params().values));
    adam_arrays("actor", &td3.actor_adam, &mut arrays, &mut steps);
    arrays.push(("critic".into(), &td3.critic.params.values));
    arrays.push(("critic_target".into(), &td3.critic_target.params.values));
    adam_arrays("critic", &td3.critic_adam, &mut arrays, &mut steps);
    match &td3.target {
        Target::Polyak(a) => arrays.push(("actor_target".into(), &a.params().values)),
        Target::Proxy(p) => {
            arrays.push(("proxy".into(), &p.net.params.values));
            adam_arrays("proxy", &p.adam, &mut arrays, &mut steps);
        }
    }
    for (name, a) in st.replay.arrays() {
        arrays.push((name.into(), a));
    }
    Checkpoint {
        meta: meta(cfg, td3, st, &arrays, steps),
        data: arrays.into_iter().map(|(_, a)| a.to_vec()).collect(),
    }
}

/// The online actor of a run alone ([`crate::run_dir::BEST_ACTOR`]): the header of
/// [`snapshot`] with only the `actor` array, so it can be evaluated and exported but not resumed.
pub fn actor_snapshot<A: Actor>(cfg: &TrainConfig, td3: &Td3<A>, st: &RunState) -> Checkpoint {
    let arrays: Vec<(String, &[f32])> = vec![("actor".into(), &td3.actor.params().values)];
    let meta = Meta {
        episode: None,
        loop_episode: None,
        ..meta(cfg, td3, st, &arrays, Vec::new())
    };
    Checkpoint {
        meta,
        data: vec![td3.actor.params().values.clone()],
    }
}

fn meta<A: Actor>(
    cfg: &TrainConfig,
    td3: &Td3<A>,
    st: &RunState,
    arrays: &[(String, &[f32])],
    adam: Vec<(String, u64)>,
) -> Meta {
    let (len, next) = st.replay.cursor();
    let rng = RngState {
        seed: st.rng.get_seed(),
        stream: st.rng.get_stream(),
        word_pos: st.rng.get_word_pos().to_string(),
    };
    Meta {
        config: cfg.clone(),
        t: st.t,
        total_it: td3.total_it,
        rng,
        interval: st.interval,
        evals: st.evals.clone(),
        metrics: st.metrics.clone(),
        replay: [st.replay.capacity(), len, next],
        episode: st.episode.as_ref().map(|(e, _)| e.clone()),
        loop_episode: st.episode.as_ref().map(|(_, l)| l.clone()),
        episode_seed: st.episode_seed,
        nominal_evals: st.nominal_evals.clone(),
        adam,
        arrays: arrays.iter().map(|(n, a)| (n.clone(), a.len())).collect(),
    }
}

fn restore_params(ck: &Checkpoint, name: &str, dst: &mut [f32]) -> Result<(), CheckpointError> {
    let src = ck.array(name)?;
    if src.len() != dst.len() {
        return Err(CheckpointError::Mismatch(format!(
            "{name} has {} values, the network {}",
            src.len(),
            dst.len()
        )));
    }
    dst.copy_from_slice(src);
    Ok(())
}

fn restore_adam(ck: &Checkpoint, name: &str, adam: &mut Adam) -> Result<(), CheckpointError> {
    let steps = ck
        .meta
        .adam
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, s)| *s);
    let steps =
        steps.ok_or_else(|| CheckpointError::Mismatch(format!("optimiser {name} missing")))?;
    let (m, v) = (
        ck.array(&format!("{name}.adam.m"))?,
        ck.array(&format!("{name}.adam.v"))?,
    );
    if adam.set_state(steps, m, v) {
        Ok(())
    } else {
        Err(CheckpointError::Mismatch(format!(
            "optimiser {name} has the wrong size"
        )))
    }
}

/// Loads the online actor's parameters of `ck` into `actor` (built from the same configuration).
pub fn restore_actor<A: Actor>(ck: &Checkpoint, actor: &mut A) -> Result<(), CheckpointError> {
    restore_params(ck, "actor", &mut actor.params_mut().values)
}

/// Loads every network and optimiser of `ck` into `td3` and returns the loop state.
pub fn restore<A: Actor>(ck: &Checkpoint, td3: &mut Td3<A>) -> Result<RunState, CheckpointError> {
    let m = &ck.meta;
    restore_actor(ck, &mut td3.actor)?;
    restore_adam(ck, "actor", &mut td3.actor_adam)?;
    restore_params(ck, "critic", &mut td3.critic.params.values)?;
    restore_params(ck, "critic_target", &mut td3.critic_target.params.values)?;
    restore_adam(ck, "critic", &mut td3.critic_adam)?;
    match &mut td3.target {
        Target::Polyak(a) => restore_params(ck, "actor_target", &mut a.params_mut().values)?,
        Target::Proxy(p) => {
            restore_params(ck, "proxy", &mut p.net.params.values)?;
            restore_adam(ck, "proxy", &mut p.adam)?;
        }
    }
    td3.total_it = m.total_it;
    let mut arrays: [Vec<f32>; 5] = Default::default();
    for (a, n) in arrays.iter_mut().zip(ReplayBuffer::ARRAY_NAMES) {
        *a = ck.array(n)?.to_vec();
    }
    let [capacity, len, next] = m.replay;
    let (od, ad) = (td3.obs_dim(), td3.max_action().len());
    let replay = ReplayBuffer::restore(capacity, od, ad, (len, next), arrays).ok_or_else(|| {
        CheckpointError::Mismatch("replay buffer arrays do not fit together".into())
    })?;
    let word_pos: u128 = m
        .rng
        .word_pos
        .parse()
        .map_err(|_| CheckpointError::Mismatch("bad generator position".into()))?;
    let mut rng = ChaCha8Rng::from_seed(m.rng.seed);
    rng.set_stream(m.rng.stream);
    rng.set_word_pos(word_pos);
    Ok(RunState {
        t: m.t,
        rng,
        replay,
        evals: m.evals.clone(),
        metrics: m.metrics.clone(),
        interval: m.interval,
        episode: m.episode.as_ref().map(|e| {
            let lp = m.loop_episode.clone().unwrap_or_else(|| LoopEpisode {
                plant: None,
                history: Vec::new(),
                last: Vec::new(),
                input: e.obs.iter().map(|&x| x as f32).collect(),
                delivered: true,
            });
            (e.clone(), lp)
        }),
        episode_seed: m.episode_seed,
        nominal_evals: m.nominal_evals.clone(),
    })
}
