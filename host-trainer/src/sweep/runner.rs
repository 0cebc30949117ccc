//! One run of a sweep, started or continued idempotently: the same call serves the local
//! executor's child processes and Slurm's array tasks.

use super::plan::{Plan, Run};
use super::status::{
    DONE, DoneInfo, FAILED, FailedInfo, RUNNING, RunningInfo, SWEEP, SweepInfo, hostname, now,
    write_json,
};
use crate::config::TrainConfig;
use crate::run_dir::{CHECKPOINT, CONFIG};
use crate::train::{self, Progress, ResumeChanges, RunControl};
use crate::version::trainer_version;
use anyhow::{Context, Result, bail};
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// Exit status of a run that checkpointed on a signal before its budget: "requeue me".
pub const EXIT_REQUEUE: i32 = 75;
/// Exit status of `run-one` when another process holds the run.
pub const EXIT_BUSY: i32 = 73;

/// Whether `run` has finished the budget the plan gives it now (a grown budget makes a finished
/// run unfinished again).
pub fn is_done(run: &Run) -> bool {
    std::fs::read_to_string(run.config.out.join(DONE))
        .ok()
        .and_then(|t| serde_json::from_str::<DoneInfo>(&t).ok())
        .is_some_and(|d| d.steps >= run.config.start_steps + run.config.steps)
}

/// An exclusive lock on a run folder for the life of the value: two processes never work on one
/// run, whatever started them (two sweeps, a Slurm array resubmitted over a running one).
struct RunLock {
    _held: std::fs::File,
}

impl RunLock {
    /// The lock, or `None` if another process holds it.
    fn try_take(dir: &Path) -> Result<Option<RunLock>> {
        let path = dir.join(".lock");
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        use std::os::fd::AsRawFd;
        // SAFETY: flock(2) on a descriptor this value owns; released when the file is closed.
        let rc = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc == 0 {
            return Ok(Some(RunLock { _held: f }));
        }
        let e = std::io::Error::last_os_error();
        if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
            Ok(None)
        } else {
            Err(e).with_context(|| format!("locking {}", path.display()))
        }
    }
}

/// How one call of [`run_one`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The run had finished before; nothing was done.
    AlreadyDone,
    /// Another process works on the run; nothing was done.
    Busy,
    /// The run reached its budget.
    Finished,
    /// A stop request came; the run checkpointed and continues on the next call.
    Stopped,
}

/// The keys that may differ between a run folder's config and the plan's: the folder and the
/// thread count are the executor's choice, the budget may grow.
fn comparable(cfg: &TrainConfig) -> TrainConfig {
    TrainConfig {
        threads: 1,
        steps: 0,
        out: Default::default(),
        ..cfg.clone()
    }
}

/// Refuses a run folder that holds another configuration than the plan gives it now.
fn check_same_run(run: &Run, dir: &Path) -> Result<()> {
    let path = dir.join(CONFIG);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(());
    };
    let existing: TrainConfig =
        toml::from_str(&text).with_context(|| format!("reading {}", path.display()))?;
    if comparable(&existing) != comparable(&run.config) {
        let (a, b) = (
            toml::Table::try_from(comparable(&existing))?,
            toml::Table::try_from(comparable(&run.config))?,
        );
        let keys: Vec<_> = b
            .keys()
            .filter(|k| a.get(*k) != b.get(*k))
            .cloned()
            .collect();
        bail!(
            "{} holds run {} with another configuration than the plan gives it ({}): the plan \
             changed; give it a new `out` folder, or remove the run folder",
            dir.display(),
            run.id,
            keys.join(", ")
        );
    }
    Ok(())
}

/// Runs `run` of `plan` to its budget with `threads` threads, resuming its checkpoint if it has
/// one; returns early, checkpointed, when `stop` is set. Writes the sweep markers.
pub fn run_one(plan: &Plan, run: &Run, threads: usize, stop: &AtomicBool) -> Result<Outcome> {
    let dir = &run.config.out;
    if is_done(run) {
        return Ok(Outcome::AlreadyDone);
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let Some(_lock) = RunLock::try_take(dir)? else {
        return Ok(Outcome::Busy);
    };
    // Under the lock: another process may have finished it meanwhile.
    if is_done(run) {
        return Ok(Outcome::AlreadyDone);
    }
    check_same_run(run, dir)?;
    write_json(
        &dir.join(SWEEP),
        &SweepInfo {
            id: run.id.clone(),
            plan: plan.path.display().to_string(),
            plan_hash: plan.hash.clone(),
            trainer_version: trainer_version(),
        },
    )?;
    write_json(
        &dir.join(RUNNING),
        &RunningInfo {
            host: hostname(),
            pid: std::process::id(),
            since: now(),
        },
    )?;
    let _ = std::fs::remove_file(dir.join(FAILED));
    // A larger budget continues a finished run: it is not done until it reaches it.
    let _ = std::fs::remove_file(dir.join(DONE));
    let result = attempt(run, threads, stop);
    let _ = std::fs::remove_file(dir.join(RUNNING));
    match result {
        Ok(summary) if summary.interrupted => Ok(Outcome::Stopped),
        Ok(summary) => {
            let best = summary
                .evals
                .iter()
                .map(|e| e.return_mean)
                .fold(f64::NEG_INFINITY, f64::max);
            write_json(
                &dir.join(DONE),
                &DoneInfo {
                    steps: summary.steps,
                    best_return: best,
                    finished: now(),
                },
            )?;
            Ok(Outcome::Finished)
        }
        Err(e) => {
            write_json(
                &dir.join(FAILED),
                &FailedInfo {
                    error: format!("{e:#}"),
                    at: now(),
                },
            )?;
            Err(e)
        }
    }
}

fn attempt(run: &Run, threads: usize, stop: &AtomicBool) -> Result<train::Summary> {
    let dir = &run.config.out;
    let ctl = RunControl {
        progress: Progress::Lines,
        stop,
        halt_after: None,
        // Files of an attempt that died before its first checkpoint are replaced.
        force: true,
    };
    let has_checkpoint = dir
        .join(CHECKPOINT)
        .try_exists()
        .with_context(|| format!("looking for {}/{CHECKPOINT}", dir.display()))?;
    let last_eval = crate::sweep::status::read_evals(dir)
        .last()
        .map_or(0, |e| e.step);
    let first_checkpoint = run.config.checkpoint_every + mujoco_tasks::MAX_EPISODE_STEPS as u64;
    if !has_checkpoint && last_eval > first_checkpoint {
        // Logs past the first checkpoint's step but no checkpoint: the checkpoint was lost or
        // removed, and starting over would overwrite the run's results.
        bail!(
            "{} has evaluations up to a later step but no {CHECKPOINT}: it cannot be resumed, and \
             starting over would overwrite its logs; move the folder away to rerun it",
            dir.display()
        );
    }
    if has_checkpoint {
        let changes = ResumeChanges {
            threads: Some(threads),
            steps: Some(run.config.steps),
        };
        train::resume_with(dir, &changes, &ctl)
    } else {
        let cfg = TrainConfig {
            threads,
            ..run.config.clone()
        };
        train::train(&cfg, &ctl)
    }
}
