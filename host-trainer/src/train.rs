//! The training loop (sfujim/TD3 `main.py`): exploration, replay, updates, evaluation and logs.

use crate::config::{ActorKind, TargetKind, TrainConfig};
use crate::env::{self, Env};
use crate::nn::{MlpActor, TanhScale, TwinCritic};
use crate::replay::ReplayBuffer;
use crate::spiking::{SpikingActor, SpikingConfig, Surrogate};
use crate::td3::{Actor, Proxy, Target, Td3};
use anyhow::{Context, Result, bail};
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
    /// Mean actor loss (NaN before the first actor update).
    pub actor_loss: f64,
    /// Mean proxy loss (NaN without a proxy).
    pub proxy_loss: f64,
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
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

fn evals_csv(rows: &[EvalRow]) -> String {
    let mut s = String::from("step,return_mean,return_std,episode_len_mean\n");
    for r in rows {
        let _ = writeln!(s, "{},{},{},{}", r.step, r.return_mean, r.return_std, r.episode_len_mean);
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
        let _ = write!(s, "{},{},{},{},{}", r.step, r.critic_loss, r.actor_loss, r.proxy_loss, r.target_gap);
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
        neuron: NeuronParams { dn_theta_u_sign: cfg.dn_theta_u_sign, ..NeuronParams::reference(kind) },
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
    /// Mean env steps per second after the start steps.
    pub train_steps_per_s: f64,
}

/// Trains as `cfg` says, writing config, logs and checkpoints into `cfg.out`.
pub fn train(cfg: &TrainConfig, show_progress: bool, stop: &AtomicBool) -> Result<Summary> {
    let probe = env::make(&cfg.env)?;
    let (obs_dim, low, high) = (probe.obs_dim(), probe.action_low().to_vec(), probe.action_high().to_vec());
    drop(probe);
    std::fs::create_dir_all(&cfg.out).with_context(|| format!("creating {}", cfg.out.display()))?;
    write_atomic(&cfg.out.join("config.toml"), toml::to_string(cfg)?.as_bytes())?;
    let bounds = TanhScale::from_bounds(&low, &high)?;
    let n = cfg.td3.batch_size;
    let critic = TwinCritic::new(obs_dim, low.len(), &cfg.critic_hidden, n, &mut rng_for(cfg.seed, 1))?;
    let proxy = || -> Result<MlpActor> {
        Ok(MlpActor::new(obs_dim, &cfg.proxy_hidden, bounds.clone(), n, &mut rng_for(cfg.seed, 3))?)
    };
    match spiking_config(cfg) {
        Some(sc) => {
            let actor = SpikingActor::new(obs_dim, bounds.clone(), sc, n, &mut rng_for(cfg.seed, 2))?;
            let target = match cfg.target {
                TargetKind::Proxy => Target::Proxy(Box::new(Proxy::new(proxy()?, cfg.proxy_lr, cfg.proxy_iters, cfg.proxy_loss))),
                TargetKind::Polyak => Target::Polyak(actor.clone()),
            };
            let td3 = Td3::new(actor, cfg.actor_lr, critic, cfg.critic_lr, target, cfg.td3, &low, &high, obs_dim, cfg.threads);
            run_loop(cfg, td3, show_progress, stop)
        }
        None => {
            debug_assert_eq!(cfg.actor, ActorKind::Ann);
            let actor = MlpActor::new(obs_dim, &cfg.ann_hidden, bounds.clone(), n, &mut rng_for(cfg.seed, 2))?;
            let target = match cfg.target {
                TargetKind::Proxy => Target::Proxy(Box::new(Proxy::new(proxy()?, cfg.proxy_lr, cfg.proxy_iters, cfg.proxy_loss))),
                TargetKind::Polyak => Target::Polyak(actor.clone()),
            };
            let td3 = Td3::new(actor, cfg.actor_lr, critic, cfg.critic_lr, target, cfg.td3, &low, &high, obs_dim, cfg.threads);
            run_loop(cfg, td3, show_progress, stop)
        }
    }
}

fn run_loop<A: Actor>(cfg: &TrainConfig, mut td3: Td3<A>, show_progress: bool, stop: &AtomicBool) -> Result<Summary> {
    let mut env: Box<dyn Env> = env::make(&cfg.env)?;
    let (obs_dim, act_dim) = (env.obs_dim(), env.action_dim());
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let max_action = td3.max_action().to_vec();
    let max_steps = env.max_episode_steps();
    let mut rng = rng_for(cfg.seed, 0);
    let mut replay = ReplayBuffer::new(cfg.replay_size, obs_dim, act_dim);
    let total = cfg.start_steps + cfg.steps;
    let layers = cfg.snn_hidden.len() + 1;
    let n_layers = if cfg.actor == ActorKind::Ann { 0 } else { layers };

    let mut evals: Vec<EvalRow> = Vec::new();
    let mut metrics: Vec<MetricRow> = Vec::new();
    let eval_seed = cfg.seed + 100;
    let do_eval = |td3: &mut Td3<A>, step: u64, evals: &mut Vec<EvalRow>| -> Result<EvalRow> {
        let (returns, lens) = evaluate(&cfg.env, eval_seed, cfg.eval_episodes, &mut |o, a| {
            a.copy_from_slice(td3.act(o));
        })?;
        let (m, s) = mean_std(&returns);
        let row = EvalRow {
            step,
            return_mean: m,
            return_std: s,
            episode_len_mean: lens.iter().sum::<usize>() as f64 / lens.len().max(1) as f64,
        };
        evals.push(row);
        write_atomic(&cfg.out.join("evals.csv"), evals_csv(evals).as_bytes())?;
        Ok(row)
    };
    let mut last_eval = do_eval(&mut td3, 0, &mut evals)?;

    let bar = if show_progress { indicatif::ProgressBar::new(total) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} env steps  {per_sec}  eta {eta}  {msg}")
            .expect("valid template"),
    );

    let mut obs: Vec<f32> = to_f32(&env.reset(Some(rng.random())));
    let mut next_obs = vec![0f32; obs_dim];
    let mut action = vec![0f32; act_dim];
    let mut episode_steps = 0usize;
    let (mut sum_c, mut sum_a, mut n_a, mut sum_p, mut n_p, mut n_c) = (0f64, 0f64, 0u64, 0f64, 0u64, 0u64);
    let mut interval_start = Instant::now();
    let mut train_time = 0f64;
    let mut t = 0u64;
    while t < total {
        let step_start = Instant::now();
        if t < cfg.start_steps {
            for (d, a) in action.iter_mut().enumerate() {
                *a = rng.random_range(low[d]..=high[d]);
            }
        } else {
            let a = td3.act(&obs);
            for (d, (x, &y)) in action.iter_mut().zip(a).enumerate() {
                let eps: f32 = StandardNormal.sample(&mut rng);
                *x = (y + eps * max_action[d] * cfg.expl_noise).clamp(low[d], high[d]);
            }
        }
        let r = env.step(&action)?;
        episode_steps += 1;
        next_obs.iter_mut().zip(&r.obs).for_each(|(a, &b)| *a = b as f32);
        // sfujim: a time-limit end is stored as not-done, even if it coincides with termination.
        let done = r.terminated || r.truncated;
        let done_bool = done && episode_steps < max_steps;
        replay.push(&obs, &action, r.reward as f32, &next_obs, done_bool);
        std::mem::swap(&mut obs, &mut next_obs);
        if t >= cfg.start_steps {
            let s = td3.train_step(&replay, &mut rng);
            sum_c += s.critic_loss as f64;
            n_c += 1;
            if let Some(a) = s.actor_loss {
                sum_a += a as f64;
                n_a += 1;
            }
            if let Some(p) = s.proxy_loss {
                sum_p += p as f64;
                n_p += 1;
            }
            train_time += step_start.elapsed().as_secs_f64();
        }
        if done {
            obs = to_f32(&env.reset(Some(rng.random())));
            episode_steps = 0;
        }
        t += 1;
        bar.inc(1);

        if t % cfg.log_every == 0 && n_c > 0 {
            let firing_rates = td3.actor.firing_rates();
            let target_gap = td3.target_gap() as f64;
            let mean = |s: f64, n: u64| if n == 0 { f64::NAN } else { s / n as f64 };
            metrics.push(MetricRow {
                step: t,
                critic_loss: mean(sum_c, n_c),
                actor_loss: mean(sum_a, n_a),
                proxy_loss: mean(sum_p, n_p),
                target_gap,
                firing_rates,
                steps_per_s: cfg.log_every as f64 / interval_start.elapsed().as_secs_f64(),
            });
            write_atomic(&cfg.out.join("metrics.csv"), metrics_csv(&metrics, n_layers).as_bytes())?;
            (sum_c, sum_a, n_a, sum_p, n_p, n_c) = (0.0, 0.0, 0, 0.0, 0, 0);
            interval_start = Instant::now();
        }
        if t % cfg.eval_every == 0 {
            last_eval = do_eval(&mut td3, t, &mut evals)?;
        }
        bar.set_message(format!("last eval {:.1} @ {}", last_eval.return_mean, last_eval.step));
        if stop.load(Ordering::Relaxed) && episode_steps == 0 {
            break;
        }
    }
    bar.finish();
    if stop.load(Ordering::Relaxed) && t < total {
        bail!("stopped at env step {t}");
    }
    let trained = t.saturating_sub(cfg.start_steps);
    Ok(Summary { evals, steps: t, train_steps_per_s: if train_time > 0.0 { trained as f64 / train_time } else { 0.0 } })
}

fn to_f32(x: &[f64]) -> Vec<f32> {
    x.iter().map(|&v| v as f32).collect()
}
