//! A sweep run's state, read from its folder alone, so that every executor (local processes,
//! Slurm array tasks on other nodes) reports through the same files.
//!
//! Markers beside the trainer's own files: `sweep.json` (which plan, which trainer), `running.json`
//! (host and pid while a process works on it), `done.json` and `failed.json`.

use crate::logs::EvalRow;
use crate::run_dir::{CHECKPOINT, EVALS, METRICS, write_atomic};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Marker of the plan and trainer a run folder belongs to.
pub const SWEEP: &str = "sweep.json";
/// Marker of a process working on the run.
pub const RUNNING: &str = "running.json";
/// Marker of a finished run.
pub const DONE: &str = "done.json";
/// Marker of a run whose last attempt failed.
pub const FAILED: &str = "failed.json";

/// What `sweep.json` records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepInfo {
    /// The run id.
    pub id: String,
    /// The plan file.
    pub plan: String,
    /// CRC-32 of the plan file.
    pub plan_hash: String,
    /// The trainer that ran it (with its git commit where known).
    pub trainer_version: String,
}

/// Who is working on a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningInfo {
    /// Host name.
    pub host: String,
    /// Process id on that host.
    pub pid: u32,
    /// Seconds since the Unix epoch at the start.
    pub since: u64,
}

/// What `done.json` records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DoneInfo {
    /// Env steps taken.
    pub steps: u64,
    /// Best mean evaluation return.
    pub best_return: f64,
    /// Seconds since the Unix epoch at the end.
    pub finished: u64,
}

/// What `failed.json` records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FailedInfo {
    /// The error.
    pub error: String,
    /// Seconds since the Unix epoch.
    pub at: u64,
}

/// Where a run stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum State {
    /// Not started.
    Pending,
    /// A process is working on it.
    Running,
    /// Started and stopped before its budget (it resumes from its checkpoint).
    Interrupted,
    /// Its last attempt failed.
    Failed,
    /// Finished its budget.
    Done,
}

impl State {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            State::Pending => "pending",
            State::Running => "running",
            State::Interrupted => "interrupted",
            State::Failed => "failed",
            State::Done => "done",
        }
    }
}

/// A run's state and progress as its folder shows them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunStatus {
    /// The run id (the folder name).
    pub id: String,
    /// Where it stands.
    pub state: State,
    /// Env steps reached (from the logs).
    pub step: u64,
    /// Best mean evaluation return so far.
    pub best_return: Option<f64>,
    /// The failure, for failed runs.
    pub error: Option<String>,
}

/// Seconds since the Unix epoch.
pub fn now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// This machine's name, as `running.json` records it.
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Option<T> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// Writes `value` as JSON to `path`, atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(std::io::Error::other)? + "\n";
    write_atomic(path, text.as_bytes())
}

/// The evaluations in a run folder's `evals.csv` (empty if there is none).
pub fn read_evals(dir: &Path) -> Vec<EvalRow> {
    let Ok(text) = std::fs::read_to_string(dir.join(EVALS)) else {
        return Vec::new();
    };
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some(EvalRow {
                step: f.first()?.parse().ok()?,
                return_mean: f.get(1)?.parse().ok()?,
                return_std: f.get(2)?.parse().ok()?,
                episode_len_mean: f.get(3)?.parse().ok()?,
            })
        })
        .collect()
}

/// The last step in a run folder's `metrics.csv`.
fn last_metric_step(dir: &Path) -> u64 {
    std::fs::read_to_string(dir.join(METRICS))
        .ok()
        .and_then(|t| t.lines().last()?.split(',').next()?.parse().ok())
        .unwrap_or(0)
}

/// Whether a process recorded in `running.json` still works on the run: alive if on this host;
/// trusted if on another one (a node's processes cannot be checked from here).
fn still_running(info: &RunningInfo) -> bool {
    if info.host != hostname() {
        return true;
    }
    // A killed run's pid may linger as a zombie, or be reused by another program.
    let stat = std::fs::read_to_string(format!("/proc/{}/stat", info.pid)).unwrap_or_default();
    let state = stat
        .rsplit_once(')')
        .and_then(|(_, r)| r.split_whitespace().next());
    let cmdline = std::fs::read(format!("/proc/{}/cmdline", info.pid)).unwrap_or_default();
    let ours = String::from_utf8_lossy(&cmdline).contains("run-one");
    ours && !matches!(state, None | Some("Z") | Some("X"))
}

/// The state of the run `id` in folder `dir`.
pub fn run_status(id: &str, dir: &Path) -> RunStatus {
    let evals = read_evals(dir);
    let best_return = evals
        .iter()
        .map(|e| e.return_mean)
        .fold(None, |b: Option<f64>, x| Some(b.map_or(x, |b| b.max(x))));
    let step = evals
        .last()
        .map_or(0, |e| e.step)
        .max(last_metric_step(dir));
    let failed: Option<FailedInfo> = read_json(&dir.join(FAILED));
    let running: Option<RunningInfo> = read_json(&dir.join(RUNNING));
    let done: Option<DoneInfo> = read_json(&dir.join(DONE));
    let state = if done.is_some() {
        State::Done
    } else if running.as_ref().is_some_and(still_running) {
        State::Running
    } else if failed.is_some() {
        State::Failed
    } else if dir.join(CHECKPOINT).exists() || !evals.is_empty() {
        State::Interrupted
    } else {
        State::Pending
    };
    RunStatus {
        id: id.to_string(),
        state,
        step: done.as_ref().map_or(step, |d| d.steps.max(step)),
        best_return,
        error: failed.map(|f| f.error),
    }
}

/// The status of every run folder in `dir` (sub-folders holding a `sweep.json`), by id.
pub fn sweep_status(dir: &Path) -> std::io::Result<Vec<RunStatus>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let p = e?.path();
        if p.join(SWEEP).is_file() {
            let id = p
                .file_name()
                .map_or(String::new(), |n| n.to_string_lossy().into_owned());
            out.push(run_status(&id, &p));
        }
    }
    out.sort_by(|a, b| a.id.cmp(&b.id));
    Ok(out)
}

/// A Markdown table of run states, with a count per state.
pub fn status_table(runs: &[RunStatus]) -> String {
    let mut s = String::from("| run | state | step | best return |\n|---|---|---|---|\n");
    for r in runs {
        let best = r.best_return.map_or("–".to_string(), |b| format!("{b:.1}"));
        s += &format!("| {} | {} | {} | {best} |\n", r.id, r.state.name(), r.step);
    }
    let count = |st: State| runs.iter().filter(|r| r.state == st).count();
    s += &format!(
        "\n{} runs: {} done, {} running, {} interrupted, {} failed, {} pending\n",
        runs.len(),
        count(State::Done),
        count(State::Running),
        count(State::Interrupted),
        count(State::Failed),
        count(State::Pending)
    );
    for r in runs.iter().filter(|r| r.state == State::Failed) {
        s += &format!("{} failed: {}\n", r.id, r.error.as_deref().unwrap_or("?"));
    }
    s
}
