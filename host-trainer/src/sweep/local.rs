//! The local executor: a plan's runs as child processes, J at a time, each with T threads.
//!
//! Every child is `host-trainer sweep run-one PLAN --index I --plan-hash H`, so a crash, a Ctrl-C
//! or a reboot loses at most what the runs had not checkpointed: the same command again skips
//! finished runs and resumes the others. The hash makes a child refuse a plan edited since the
//! sweep started, whose index I may name another run.

use super::plan::Plan;
use super::runner::{EXIT_BUSY, EXIT_REQUEUE, is_done};
use super::status::{State, run_status};
use anyhow::{Context, Result};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What a local sweep did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LocalSummary {
    /// Runs that finished in this call.
    pub finished: usize,
    /// Runs found finished and skipped.
    pub skipped: usize,
    /// Runs that failed.
    pub failed: usize,
    /// Runs stopped by a stop request (they resume next time).
    pub stopped: usize,
}

/// Runs every unfinished run of `plan`, `jobs` at a time with `threads` threads each, using the
/// `host-trainer` binary at `exe`; `stop` (Ctrl-C) stops launching and lets running runs
/// checkpoint (they receive the same signal as this process).
pub fn run_local(
    plan: &Plan,
    plan_path: &Path,
    exe: &Path,
    jobs: usize,
    threads: usize,
    stop: &AtomicBool,
) -> Result<LocalSummary> {
    let mut summary = LocalSummary::default();
    let mut queue = Vec::new();
    for (i, run) in plan.runs.iter().enumerate() {
        if is_done(run) {
            summary.skipped += 1;
        } else if run_status(&run.id, &run.config.out).state == State::Running {
            eprintln!("{}: another process is running it; skipped", run.id);
        } else {
            queue.push(i);
        }
    }
    let total = queue.len();
    println!(
        "sweep {}: {} runs, {} done before, {total} to run, {jobs} at a time with {threads} thread(s) each",
        plan.path.display(),
        plan.runs.len(),
        summary.skipped
    );
    let mut queue = queue.into_iter();
    let mut running: Vec<(usize, Child, Instant)> = Vec::new();
    let mut forwarded = false;
    loop {
        if stop.load(Ordering::Relaxed) && !forwarded {
            // A terminal's Ctrl-C reaches the children too; a `kill` (SIGTERM) of this process does not.
            for (_, child, _) in &running {
                // SAFETY: kill(2) with a child's pid and SIGINT has no memory effects here.
                unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
            }
            forwarded = true;
        }
        while running.len() < jobs.max(1) && !stop.load(Ordering::Relaxed) {
            let Some(i) = queue.next() else { break };
            let run = &plan.runs[i];
            // Another sweep may have finished it since the queue was made.
            if is_done(run) {
                summary.skipped += 1;
                continue;
            }
            std::fs::create_dir_all(&run.config.out)?;
            let log = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(run.config.out.join("train.log"))
                .with_context(|| format!("opening {}/train.log", run.config.out.display()))?;
            let child = Command::new(exe)
                .args(["sweep", "run-one"])
                .arg(plan_path)
                .args(["--index", &i.to_string(), "--threads", &threads.to_string()])
                // A plan edited while the sweep runs could give index i to another run.
                .args(["--plan-hash", &plan.hash])
                .stdout(Stdio::from(log.try_clone()?))
                .stderr(Stdio::from(log))
                .spawn()
                .with_context(|| format!("starting {}", exe.display()))?;
            println!("started {}", run.id);
            running.push((i, child, Instant::now()));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
        let mut k = 0;
        while k < running.len() {
            let Some(status) = running[k].1.try_wait()? else {
                k += 1;
                continue;
            };
            let (i, _, started) = running.swap_remove(k);
            let run = &plan.runs[i];
            let st = run_status(&run.id, &run.config.out);
            let minutes = started.elapsed().as_secs_f64() / 60.0;
            let outcome = match status.code() {
                Some(0) => {
                    summary.finished += 1;
                    "done"
                }
                Some(EXIT_REQUEUE) => {
                    summary.stopped += 1;
                    "stopped (resumes next time)"
                }
                Some(EXIT_BUSY) => {
                    summary.skipped += 1;
                    "skipped (another process runs it)"
                }
                _ => {
                    summary.failed += 1;
                    "FAILED (see its train.log)"
                }
            };
            let best = st.best_return.map_or("–".into(), |b| format!("{b:.1}"));
            println!(
                "[{}/{total} finished, {} running, {} failed] {} {outcome} after {minutes:.1} min at step {}, best return {best}",
                summary.finished,
                running.len(),
                summary.failed,
                run.id,
                st.step
            );
        }
    }
    Ok(summary)
}
