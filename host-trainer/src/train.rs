//! The training loop (sfujim/TD3 `main.py`): exploration, replay, updates, evaluation and logs.
//!
//! A run lives in its folder ([`crate::run_dir`]): [`train`] starts one in an empty folder,
//! [`resume`] continues one from its checkpoint exactly (same seed, same result).

use crate::checkpoint::Checkpoint;
use crate::checkpoint::state::{RunState, actor_snapshot, restore, snapshot};
use crate::config::{ActorKind, TrainConfig};
use crate::control_loop::LoopedEnv;
use crate::evaluate::{EvalLoop, evaluate};
use crate::learner::{build_ann, build_spiking, rng_for};
use crate::logs::{EvalRow, IntervalSums, MetricRow, evals_csv, metrics_csv};
use crate::replay_buffer::ReplayBuffer;
use crate::run_dir::{
    BEST_ACTOR, CHECKPOINT, CONFIG, EVALS, EVALS_NOMINAL, METRICS, prepare_new_run, write_atomic,
};
use crate::td3::{Actor, Td3};
use anyhow::Result;
use loop_conditions::LoopConditions;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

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

/// What a run shows while it trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// A progress bar on the terminal.
    Bar,
    /// One status line per evaluation on stdout (logs, batch jobs).
    Lines,
    /// Nothing (tests, benchmarks).
    Silent,
}

/// How a run is driven from outside.
pub struct RunControl<'a> {
    /// What to show while training.
    pub progress: Progress,
    /// Set (e.g. by Ctrl-C or a scheduler's signal) to checkpoint after the current update and stop.
    pub stop: &'a AtomicBool,
    /// Checkpoint and stop after this many env steps, mid-episode (simulates an interruption).
    pub halt_after: Option<u64>,
    /// Start a new run in a folder that is not empty, replacing its run files.
    pub force: bool,
}

/// Starts a new run as `cfg` says, writing config, logs and checkpoints into `cfg.out`, which
/// must be empty or missing (unless `ctl.force`): a new run never overwrites another's results.
pub fn train(cfg: &TrainConfig, ctl: &RunControl<'_>) -> Result<Summary> {
    cfg.validate()?;
    prepare_new_run(&cfg.out, ctl.force)?;
    write_atomic(&cfg.out.join(CONFIG), toml::to_string(cfg)?.as_bytes())?;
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
        write_atomic(&dir.join(CONFIG), toml::to_string(&cfg)?.as_bytes())?;
    }
    launch(&cfg, Some(ck), ctl)
}

fn launch(cfg: &TrainConfig, ck: Option<Checkpoint>, ctl: &RunControl<'_>) -> Result<Summary> {
    match cfg.actor {
        ActorKind::Ann => run_loop(cfg, build_ann(cfg)?, ck, ctl),
        _ => run_loop(cfg, build_spiking(cfg)?, ck, ctl),
    }
}

/// Shows the run's progress as [`Progress`] says.
struct Reporter {
    bar: indicatif::ProgressBar,
    lines: bool,
    total: u64,
}

impl Reporter {
    fn new(progress: Progress, total: u64, at: u64) -> Self {
        let bar = match progress {
            Progress::Bar => indicatif::ProgressBar::new(total),
            _ => indicatif::ProgressBar::hidden(),
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} env steps  {per_sec}  eta {eta}  {msg}",
            )
            .expect("valid template"),
        );
        bar.set_position(at);
        Reporter {
            bar,
            lines: progress == Progress::Lines,
            total,
        }
    }

    fn evaluated(&self, evals: &[EvalRow], steps_per_s: Option<f64>) {
        let Some(last) = evals.last() else { return };
        self.bar
            .set_message(format!("last eval {:.1} @ {}", last.return_mean, last.step));
        if self.lines {
            let best = evals
                .iter()
                .map(|e| e.return_mean)
                .fold(f64::NEG_INFINITY, f64::max);
            let speed = steps_per_s.map_or(String::new(), |s| format!(", {s:.1} env steps/s"));
            println!(
                "step {}/{}: return {:.1} ± {:.1} (best {best:.1}){speed}",
                last.step, self.total, last.return_mean, last.return_std
            );
        }
    }
}

fn run_loop<A: Actor>(
    cfg: &TrainConfig,
    mut td3: Td3<A>,
    ck: Option<Checkpoint>,
    ctl: &RunControl<'_>,
) -> Result<Summary> {
    let history = cfg.history();
    let mut env = LoopedEnv::new(&cfg.env, &cfg.conditions, history)?;
    let act_dim = env.env().action_dim();
    let obs_dim = env.input().len();
    let (low, high) = (
        env.env().action_low().to_vec(),
        env.env().action_high().to_vec(),
    );
    let max_action = td3.max_action().to_vec();
    let max_steps = env.env().max_episode_steps();
    let total = cfg.start_steps + cfg.steps;
    let n_layers = if cfg.actor == ActorKind::Ann {
        0
    } else {
        cfg.snn_hidden.len() + 1
    };
    let ck_path = cfg.out.join(CHECKPOINT);

    let eval_seed = cfg.seed + 100;
    let ideal = LoopConditions::default();
    // Evaluations run in the training loop's conditions; a run trained under others is also
    // evaluated in the ideal loop, logged apart.
    let looped = EvalLoop {
        env: &cfg.env,
        conditions: &cfg.conditions,
        history,
    };
    let nominal = (!cfg.conditions.is_nominal()).then_some(EvalLoop {
        conditions: &ideal,
        ..looped
    });
    let eval_into = |at: EvalLoop<'_>,
                     file: &str,
                     td3: &mut Td3<A>,
                     step: u64,
                     evals: &mut Vec<EvalRow>|
     -> Result<()> {
        let (returns, lens) = evaluate(at, eval_seed, cfg.eval_episodes, &mut |o, a| {
            a.copy_from_slice(td3.act(o));
        })?;
        evals.push(EvalRow::of(step, &returns, &lens));
        write_atomic(&cfg.out.join(file), evals_csv(evals).as_bytes())?;
        Ok(())
    };
    let do_eval = |td3: &mut Td3<A>, step: u64, evals: &mut Vec<EvalRow>| {
        eval_into(looped, EVALS, td3, step, evals)
    };
    let do_nominal_eval = |td3: &mut Td3<A>, step: u64, evals: &mut Vec<EvalRow>| match nominal {
        Some(at) => eval_into(at, EVALS_NOMINAL, td3, step, evals),
        None => Ok(()),
    };
    // The actor is kept at every evaluation that beats all earlier ones (the first included); a
    // resumed run compares with the evaluations its checkpoint carries.
    let best_path = cfg.out.join(BEST_ACTOR);
    let keep_if_best = |td3: &Td3<A>, st: &RunState| -> Result<()> {
        if let Some((last, earlier)) = st.evals.split_last()
            && earlier.iter().all(|e| last.return_mean > e.return_mean)
        {
            actor_snapshot(cfg, td3, st).save(&best_path)?;
        }
        Ok(())
    };
    let resumed = ck.is_some();
    let mut st = match ck {
        Some(ck) => {
            let st = restore(&ck, &mut td3)?;
            // Logs written after the checkpoint belong to the abandoned continuation.
            write_atomic(&cfg.out.join(EVALS), evals_csv(&st.evals).as_bytes())?;
            if nominal.is_some() {
                write_atomic(
                    &cfg.out.join(EVALS_NOMINAL),
                    evals_csv(&st.nominal_evals).as_bytes(),
                )?;
            }
            write_atomic(
                &cfg.out.join(METRICS),
                metrics_csv(&st.metrics, n_layers).as_bytes(),
            )?;
            st
        }
        None => {
            let mut st = RunState {
                t: 0,
                rng: rng_for(cfg.seed, 0),
                replay: ReplayBuffer::new(cfg.replay_size, obs_dim, act_dim),
                evals: Vec::new(),
                metrics: Vec::new(),
                interval: IntervalSums::default(),
                episode: None,
                nominal_evals: Vec::new(),
                episode_seed: 0,
            };
            do_eval(&mut td3, 0, &mut st.evals)?;
            do_nominal_eval(&mut td3, 0, &mut st.nominal_evals)?;
            st
        }
    };

    let report = Reporter::new(ctl.progress, total, st.t);
    if !resumed {
        keep_if_best(&td3, &st)?;
        report.evaluated(&st.evals, None);
    }
    let mut obs = vec![0f32; obs_dim];
    let mut action = vec![0f32; act_dim];
    let mut episode_steps = 0usize;
    let mut need_reset = true;
    let mut next_checkpoint = (st.t / cfg.checkpoint_every + 1) * cfg.checkpoint_every;
    // Rates count the steps since a start that may be a resume, not a whole interval.
    let mut interval_start = (Instant::now(), st.t);
    let mut eval_start = (Instant::now(), st.t);
    let (mut train_time, mut trained) = (0f64, 0u64);
    let mut interrupted = false;
    if let Some((ep, lp)) = &st.episode {
        // Resumed mid-episode (after a signal): continue that episode where it stopped.
        env.restore_episode(ep, lp, st.episode_seed)?;
        obs.copy_from_slice(env.input());
        episode_steps = ep.elapsed_steps;
        need_reset = false;
    }
    while st.t < total {
        // A stop request is honoured at the next update boundary, mid-episode if need be: the
        // checkpoint then carries the episode, so the continuation is exact.
        if ctl.stop.load(Ordering::Relaxed) || ctl.halt_after.is_some_and(|h| st.t >= h) {
            st.episode = if need_reset {
                None
            } else {
                env.episode_state()
            };
            snapshot(cfg, &td3, &st).save(&ck_path)?;
            interrupted = true;
            break;
        }
        if need_reset {
            // Periodic checkpoints sit at episode boundaries, where the env holds nothing to save.
            if st.t >= next_checkpoint {
                st.episode = None;
                snapshot(cfg, &td3, &st).save(&ck_path)?;
                next_checkpoint = (st.t / cfg.checkpoint_every + 1) * cfg.checkpoint_every;
            }
            // One draw seeds both the env and the loop's faults (on their own stream), so an
            // ideal-loop run draws what it always drew.
            st.episode_seed = st.rng.random();
            obs.copy_from_slice(env.reset(Some(st.episode_seed), st.episode_seed)?);
            episode_steps = 0;
        }
        let step_start = Instant::now();
        // The action is drawn and stored even in a period whose frame is lost, where the plant
        // holds its last command instead: a lost frame is then the env's randomness, the held
        // command is in the input (`LoopConditions::history`), and the critics' targets, which
        // assume the next action is the actor's, learn the value of a loop that loses frames.
        // Storing the held command instead teaches the value of the ideal loop.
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
        let r = &env.step(&action)?;
        episode_steps += 1;
        // sfujim: a time-limit end is stored as not-done, even if it coincides with termination.
        let done = r.terminated || r.truncated;
        st.replay.push(
            &obs,
            &action,
            r.reward as f32,
            env.input(),
            done && episode_steps < max_steps,
        );
        obs.copy_from_slice(env.input());
        if st.t >= cfg.start_steps {
            let s = td3.train_step(&st.replay, &mut st.rng);
            st.interval.add(s.critic_loss, s.actor_loss, s.proxy_loss);
            train_time += step_start.elapsed().as_secs_f64();
            trained += 1;
        }
        need_reset = done;
        st.t += 1;
        report.bar.inc(1);

        if st.t % cfg.log_every == 0
            && let (Some(critic_loss), actor_loss, proxy_loss) = st.interval.means()
        {
            st.metrics.push(MetricRow {
                step: st.t,
                critic_loss,
                actor_loss,
                proxy_loss,
                target_gap: td3.target_gap() as f64,
                firing_rates: td3.actor.firing_rates(),
                steps_per_s: (st.t - interval_start.1) as f64
                    / interval_start.0.elapsed().as_secs_f64(),
            });
            write_atomic(
                &cfg.out.join(METRICS),
                metrics_csv(&st.metrics, n_layers).as_bytes(),
            )?;
            st.interval = IntervalSums::default();
            interval_start = (Instant::now(), st.t);
        }
        if st.t % cfg.eval_every == 0 {
            let speed = (st.t - eval_start.1) as f64 / eval_start.0.elapsed().as_secs_f64();
            do_eval(&mut td3, st.t, &mut st.evals)?;
            do_nominal_eval(&mut td3, st.t, &mut st.nominal_evals)?;
            keep_if_best(&td3, &st)?;
            report.evaluated(&st.evals, Some(speed));
            eval_start = (Instant::now(), st.t);
        }
    }
    if !interrupted {
        st.episode = None;
        snapshot(cfg, &td3, &st).save(&ck_path)?;
    }
    report.bar.finish();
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
