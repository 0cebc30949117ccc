//! The training loop (sfujim/TD3 `main.py`): exploration, replay, updates, evaluation and logs.

use crate::checkpoint::{Checkpoint, CheckpointError, Meta, RngState};
use crate::config::{ActorKind, TargetKind, TrainConfig};
use crate::nn::Adam;
use crate::nn::{MlpActor, TanhScale, TwinCritic};
use crate::replay_buffer::ReplayBuffer;
use crate::spiking::{SpikingActor, SpikingConfig, Surrogate};
use crate::td3::{Actor, Proxy, Target, Td3};
use anyhow::{Context, Result};
use mujoco_tasks::{self as env, Env};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use snn_core::neuron::NeuronParams;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// One evaluation: mean and std of the episode returns, mean episode length.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalRow {
    /// Env steps taken when the evaluation ran.
    pub step: u64,
    /// Mean return over the episodes.
    pub return_mean: f64,
    /// Standard deviation of the returns (population).
    pub return_std: f64,
    /// Mean episode length.
    pub episode_len_mean: f64,
}

/// Training metrics averaged over one logging interval.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MetricRow {
    /// Env steps taken at the end of the interval.
    pub step: u64,
    /// Mean critic loss.
    pub critic_loss: f64,
    /// Mean actor loss (none if the actor was not updated in the interval).
    pub actor_loss: Option<f64>,
    /// Mean proxy loss (none without a proxy).
    pub proxy_loss: Option<f64>,
    /// MSE between target and online actions on the last batch (paper Fig. 2(d)).
    pub target_gap: f64,
    /// Firing rate of each spiking layer in the last actor update.
    pub firing_rates: Vec<f32>,
    /// Env steps per second over the interval (wall clock; not part of determinism).
    pub steps_per_s: f64,
}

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

/// Writes `bytes` to `path` through a temporary file and a rename, so readers never see a partial file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

fn evals_csv(rows: &[EvalRow]) -> String {
    let mut s = String::from("step,return_mean,return_std,episode_len_mean\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{}",
            r.step, r.return_mean, r.return_std, r.episode_len_mean
        );
    }
    s
}

fn metrics_csv(rows: &[MetricRow], layers: usize) -> String {
    let mut s = String::from("step,critic_loss,actor_loss,proxy_loss,target_gap");
    for l in 0..layers {
        let _ = write!(s, ",firing_rate_l{}", l + 1);
    }
    s.push_str(",steps_per_s\n");
    for r in rows {
        let opt = |x: Option<f64>| x.map_or("NaN".to_string(), |v| v.to_string());
        let _ = write!(
            s,
            "{},{},{},{},{}",
            r.step,
            r.critic_loss,
            opt(r.actor_loss),
            opt(r.proxy_loss),
            r.target_gap
        );
        for l in 0..layers {
            let _ = write!(s, ",{}", r.firing_rates.get(l).copied().unwrap_or(f32::NAN));
        }
        let _ = writeln!(s, ",{:.2}", r.steps_per_s);
    }
    s
}

/// The spiking actor a configuration describes.
pub fn spiking_config(cfg: &TrainConfig) -> Option<SpikingConfig> {
    let kind = cfg.actor.neuron()?;
    Some(SpikingConfig {
        neuron: NeuronParams {
            dn_theta_u_sign: cfg.dn_theta_u_sign,
            ..NeuronParams::reference(kind)
        },
        timesteps: cfg.timesteps,
        enc_pop: cfg.enc_pop,
        dec_pop: cfg.dec_pop,
        hidden: cfg.snn_hidden.clone(),
        enc_threshold: snn_core::encoder::REFERENCE_THRESHOLD,
        reset_grad: cfg.reset_grad,
        surrogate: Surrogate::REFERENCE,
    })
}

/// Seeded generator for one purpose of a run (networks, exploration, …), independent of the others.
pub fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// Summary of a finished (or stopped) run.
#[derive(Clone, Debug)]
pub struct Summary {
    /// Every evaluation.
    pub evals: Vec<EvalRow>,
    /// Env steps taken.
    pub steps: u64,
    /// Mean env steps per second (env + updates) after the start steps.
    pub train_steps_per_s: f64,
    /// Whether the run stopped early (Ctrl-C or `halt_after`) after writing a checkpoint.
    pub interrupted: bool,
}

/// How a run is driven from outside.
pub struct RunControl<'a> {
    /// Show a progress bar.
    pub progress: bool,
    /// Set (e.g. by Ctrl-C) to checkpoint at the next episode end and stop.
    pub stop: &'a AtomicBool,
    /// Stop at the first checkpoint after this many env steps (simulates an interruption).
    pub halt_after: Option<u64>,
}

/// Name of the checkpoint file in a run folder.
pub const CHECKPOINT: &str = "checkpoint.bin";

/// Starts a new run as `cfg` says, writing config, logs and checkpoints into `cfg.out`.
pub fn train(cfg: &TrainConfig, ctl: &RunControl<'_>) -> Result<Summary> {
    std::fs::create_dir_all(&cfg.out).with_context(|| format!("creating {}", cfg.out.display()))?;
    write_atomic(
        &cfg.out.join("config.toml"),
        toml::to_string(cfg)?.as_bytes(),
    )?;
    launch(cfg, None, ctl)
}

/// Continues the run in `dir` from its checkpoint, with the configuration stored in it.
pub fn resume(dir: &Path, ctl: &RunControl<'_>) -> Result<Summary> {
    resume_with(dir, &ResumeChanges::default(), ctl)
}

/// What may change when a run continues (both are recorded in the run's config.toml).
#[derive(Clone, Copy, Debug, Default)]
pub struct ResumeChanges {
    /// Threads for the updates. Data-parallel halves sum their gradients in another order than
    /// one thread does, so the continuation is deterministic but not bit-identical to one that
    /// kept the old count.
    pub threads: Option<usize>,
    /// A new training budget (after the start steps), e.g. to extend a finished run.
    pub steps: Option<u64>,
}

/// [`resume`] with a different thread count or budget.
pub fn resume_with(dir: &Path, changes: &ResumeChanges, ctl: &RunControl<'_>) -> Result<Summary> {
    let ck = Checkpoint::load(&dir.join(CHECKPOINT))?;
    let mut cfg = ck.meta.config.clone();
    // The folder may have moved since the run started.
    cfg.out = dir.to_path_buf();
    if let Some(threads) = changes.threads {
        cfg.threads = threads;
    }
    if let Some(steps) = changes.steps {
        cfg.steps = steps;
    }
    cfg.validate()?;
    if changes.threads.is_some() || changes.steps.is_some() {
        write_atomic(&dir.join("config.toml"), toml::to_string(&cfg)?.as_bytes())?;
    }
    launch(&cfg, Some(ck), ctl)
}

fn launch(cfg: &TrainConfig, ck: Option<Checkpoint>, ctl: &RunControl<'_>) -> Result<Summary> {
    match spiking_config(cfg) {
        Some(_) => run_loop(cfg, build_spiking(cfg)?, ck, ctl),
        None => run_loop(cfg, build_ann(cfg)?, ck, ctl),
    }
}

fn env_shape(cfg: &TrainConfig) -> Result<(usize, Vec<f32>, Vec<f32>)> {
    let probe = env::make(&cfg.env)?;
    Ok((
        probe.obs_dim(),
        probe.action_low().to_vec(),
        probe.action_high().to_vec(),
    ))
}

fn build<A: Actor>(
    cfg: &TrainConfig,
    actor: A,
    obs_dim: usize,
    low: &[f32],
    high: &[f32],
) -> Result<Td3<A>> {
    let n = cfg.td3.batch_size;
    let critic = TwinCritic::new(
        obs_dim,
        low.len(),
        &cfg.critic_hidden,
        n,
        &mut rng_for(cfg.seed, 1),
    )?;
    let target = match cfg.target {
        TargetKind::Proxy => {
            let bounds = TanhScale::from_bounds(low, high)?;
            let net = MlpActor::new(
                obs_dim,
                &cfg.proxy_hidden,
                bounds,
                n,
                &mut rng_for(cfg.seed, 3),
            )?;
            Target::Proxy(Box::new(Proxy::new(
                net,
                cfg.proxy_lr,
                cfg.proxy_iters,
                cfg.proxy_loss,
            )))
        }
        TargetKind::Polyak => Target::Polyak(actor.clone()),
    };
    Ok(Td3::new(
        actor,
        cfg.actor_lr,
        critic,
        cfg.critic_lr,
        target,
        cfg.td3,
        low,
        high,
        obs_dim,
        cfg.threads,
    ))
}

/// The learner of a spiking-actor configuration, freshly initialised from the seed.
pub fn build_spiking(cfg: &TrainConfig) -> Result<Td3<SpikingActor>> {
    let (obs_dim, low, high) = env_shape(cfg)?;
    let sc = spiking_config(cfg).context("not a spiking actor configuration")?;
    let bounds = TanhScale::from_bounds(&low, &high)?;
    let actor = SpikingActor::new(
        obs_dim,
        bounds,
        sc,
        cfg.td3.batch_size,
        &mut rng_for(cfg.seed, 2),
    )?;
    build(cfg, actor, obs_dim, &low, &high)
}

/// The learner of an ANN-actor configuration, freshly initialised from the seed.
pub fn build_ann(cfg: &TrainConfig) -> Result<Td3<MlpActor>> {
    let (obs_dim, low, high) = env_shape(cfg)?;
    let bounds = TanhScale::from_bounds(&low, &high)?;
    let actor = MlpActor::new(
        obs_dim,
        &cfg.ann_hidden,
        bounds,
        cfg.td3.batch_size,
        &mut rng_for(cfg.seed, 2),
    )?;
    build(cfg, actor, obs_dim, &low, &high)
}

/// Loop state beyond the networks.
struct LoopState {
    t: u64,
    rng: ChaCha8Rng,
    replay: ReplayBuffer,
    evals: Vec<EvalRow>,
    metrics: Vec<MetricRow>,
    interval: [f64; 6],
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

fn snapshot<A: Actor>(cfg: &TrainConfig, td3: &Td3<A>, st: &LoopState) -> Checkpoint {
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
    let (len, next) = st.replay.cursor();
    let rng = RngState {
        seed: st.rng.get_seed(),
        stream: st.rng.get_stream(),
        word_pos: st.rng.get_word_pos().to_string(),
    };
    Checkpoint {
        meta: Meta {
            config: cfg.clone(),
            t: st.t,
            total_it: td3.total_it,
            rng,
            interval: st.interval,
            evals: st.evals.clone(),
            metrics: st.metrics.clone(),
            replay: [st.replay.capacity(), len, next],
            adam: steps,
            arrays: arrays.iter().map(|(n, a)| (n.clone(), a.len())).collect(),
        },
        data: arrays.into_iter().map(|(_, a)| a.to_vec()).collect(),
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

fn restore<A: Actor>(ck: &Checkpoint, td3: &mut Td3<A>) -> Result<LoopState, CheckpointError> {
    let m = &ck.meta;
    restore_params(ck, "actor", &mut td3.actor.params_mut().values)?;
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
    let names = [
        "replay.obs",
        "replay.action",
        "replay.reward",
        "replay.next_obs",
        "replay.not_done",
    ];
    let mut arrays: [Vec<f32>; 5] = Default::default();
    for (a, n) in arrays.iter_mut().zip(names) {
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
    Ok(LoopState {
        t: m.t,
        rng,
        replay,
        evals: m.evals.clone(),
        metrics: m.metrics.clone(),
        interval: m.interval,
    })
}

fn run_loop<A: Actor>(
    cfg: &TrainConfig,
    mut td3: Td3<A>,
    ck: Option<Checkpoint>,
    ctl: &RunControl<'_>,
) -> Result<Summary> {
    let mut env: Box<dyn Env> = env::make(&cfg.env)?;
    let (obs_dim, act_dim) = (env.obs_dim(), env.action_dim());
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let max_action = td3.max_action().to_vec();
    let max_steps = env.max_episode_steps();
    let total = cfg.start_steps + cfg.steps;
    let n_layers = if cfg.actor == ActorKind::Ann {
        0
    } else {
        cfg.snn_hidden.len() + 1
    };
    let ck_path = cfg.out.join(CHECKPOINT);

    let eval_seed = cfg.seed + 100;
    let do_eval = |td3: &mut Td3<A>, step: u64, evals: &mut Vec<EvalRow>| -> Result<()> {
        let (returns, lens) = evaluate(&cfg.env, eval_seed, cfg.eval_episodes, &mut |o, a| {
            a.copy_from_slice(td3.act(o));
        })?;
        let (m, s) = mean_std(&returns);
        evals.push(EvalRow {
            step,
            return_mean: m,
            return_std: s,
            episode_len_mean: lens.iter().sum::<usize>() as f64 / lens.len().max(1) as f64,
        });
        write_atomic(&cfg.out.join("evals.csv"), evals_csv(evals).as_bytes())
    };
    let mut st = match ck {
        Some(ck) => {
            let st = restore(&ck, &mut td3)?;
            // Logs written after the checkpoint belong to the abandoned continuation.
            write_atomic(&cfg.out.join("evals.csv"), evals_csv(&st.evals).as_bytes())?;
            write_atomic(
                &cfg.out.join("metrics.csv"),
                metrics_csv(&st.metrics, n_layers).as_bytes(),
            )?;
            st
        }
        None => {
            let mut st = LoopState {
                t: 0,
                rng: rng_for(cfg.seed, 0),
                replay: ReplayBuffer::new(cfg.replay_size, obs_dim, act_dim),
                evals: Vec::new(),
                metrics: Vec::new(),
                interval: [0.0; 6],
            };
            do_eval(&mut td3, 0, &mut st.evals)?;
            st
        }
    };

    let bar = if ctl.progress {
        indicatif::ProgressBar::new(total)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} env steps  {per_sec}  eta {eta}  {msg}",
        )
        .expect("valid template"),
    );
    bar.set_position(st.t);

    let mut obs = vec![0f32; obs_dim];
    let mut next_obs = vec![0f32; obs_dim];
    let mut action = vec![0f32; act_dim];
    let mut episode_steps = 0usize;
    let mut need_reset = true;
    let mut next_checkpoint = (st.t / cfg.checkpoint_every + 1) * cfg.checkpoint_every;
    let mut interval_start = Instant::now();
    let (mut train_time, mut trained) = (0f64, 0u64);
    let mut interrupted = false;
    while st.t < total {
        if need_reset {
            // Checkpoints sit at episode boundaries, where the env holds no state worth saving.
            let halt =
                ctl.stop.load(Ordering::Relaxed) || ctl.halt_after.is_some_and(|h| st.t >= h);
            if st.t >= next_checkpoint || halt {
                snapshot(cfg, &td3, &st).save(&ck_path)?;
                next_checkpoint = (st.t / cfg.checkpoint_every + 1) * cfg.checkpoint_every;
                if halt {
                    interrupted = true;
                    break;
                }
            }
            obs = to_f32(&env.reset(Some(st.rng.random())));
            episode_steps = 0;
        }
        let step_start = Instant::now();
        if st.t < cfg.start_steps {
            for (d, a) in action.iter_mut().enumerate() {
                *a = st.rng.random_range(low[d]..=high[d]);
            }
        } else {
            let a = td3.act(&obs);
            for (d, (x, &y)) in action.iter_mut().zip(a).enumerate() {
                let eps: f32 = StandardNormal.sample(&mut st.rng);
                *x = (y + eps * max_action[d] * cfg.expl_noise).clamp(low[d], high[d]);
            }
        }
        let r = env.step(&action)?;
        episode_steps += 1;
        next_obs
            .iter_mut()
            .zip(&r.obs)
            .for_each(|(a, &b)| *a = b as f32);
        // sfujim: a time-limit end is stored as not-done, even if it coincides with termination.
        let done = r.terminated || r.truncated;
        st.replay.push(
            &obs,
            &action,
            r.reward as f32,
            &next_obs,
            done && episode_steps < max_steps,
        );
        std::mem::swap(&mut obs, &mut next_obs);
        if st.t >= cfg.start_steps {
            let s = td3.train_step(&st.replay, &mut st.rng);
            let iv = &mut st.interval;
            iv[0] += s.critic_loss as f64;
            iv[1] += 1.0;
            if let Some(a) = s.actor_loss {
                iv[2] += a as f64;
                iv[3] += 1.0;
            }
            if let Some(p) = s.proxy_loss {
                iv[4] += p as f64;
                iv[5] += 1.0;
            }
            train_time += step_start.elapsed().as_secs_f64();
            trained += 1;
        }
        need_reset = done;
        st.t += 1;
        bar.inc(1);

        if st.t % cfg.log_every == 0 && st.interval[1] > 0.0 {
            let iv = st.interval;
            let mean = |s: f64, n: f64| (n > 0.0).then(|| s / n);
            st.metrics.push(MetricRow {
                step: st.t,
                critic_loss: iv[0] / iv[1],
                actor_loss: mean(iv[2], iv[3]),
                proxy_loss: mean(iv[4], iv[5]),
                target_gap: td3.target_gap() as f64,
                firing_rates: td3.actor.firing_rates(),
                steps_per_s: cfg.log_every as f64 / interval_start.elapsed().as_secs_f64(),
            });
            write_atomic(
                &cfg.out.join("metrics.csv"),
                metrics_csv(&st.metrics, n_layers).as_bytes(),
            )?;
            st.interval = [0.0; 6];
            interval_start = Instant::now();
        }
        if st.t % cfg.eval_every == 0 {
            do_eval(&mut td3, st.t, &mut st.evals)?;
            let last = st.evals.last().expect("just evaluated");
            bar.set_message(format!("last eval {:.1} @ {}", last.return_mean, last.step));
        }
    }
    if !interrupted {
        snapshot(cfg, &td3, &st).save(&ck_path)?;
    }
    bar.finish();
    Ok(Summary {
        evals: st.evals,
        steps: st.t,
        train_steps_per_s: if train_time > 0.0 {
            trained as f64 / train_time
        } else {
            0.0
        },
        interrupted,
    })
}

fn to_f32(x: &[f64]) -> Vec<f32> {
    x.iter().map(|&v| v as f32).collect()
}

/// Evaluates the actor of the run in `dir` (from its checkpoint) on `episodes` episodes, seed+100.
pub fn evaluate_run(dir: &Path, episodes: usize) -> Result<(Vec<f64>, Vec<usize>)> {
    let ck = Checkpoint::load(&dir.join(CHECKPOINT))?;
    let cfg = &ck.meta.config;
    fn run<A: Actor>(
        mut td3: Td3<A>,
        ck: &Checkpoint,
        episodes: usize,
    ) -> Result<(Vec<f64>, Vec<usize>)> {
        let cfg = &ck.meta.config;
        restore_params(ck, "actor", &mut td3.actor.params_mut().values)?;
        evaluate(&cfg.env, cfg.seed + 100, episodes, &mut |o, a| {
            a.copy_from_slice(td3.act(o))
        })
    }
    match spiking_config(cfg) {
        Some(_) => run(build_spiking(cfg)?, &ck, episodes),
        None => run(build_ann(cfg)?, &ck, episodes),
    }
}
