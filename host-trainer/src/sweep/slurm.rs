//! The Slurm executor: one job-array script for a plan's unfinished runs, submitted with sbatch.
//!
//! Each array task runs `host-trainer sweep run-one PLAN --index I`. Slurm's warning signal
//! (`--signal=B:USR1@120`) and SIGTERM at preemption reach the trainer, which checkpoints after
//! its current update and exits [`EXIT_REQUEUE`]; the script then requeues its own task (up to
//! `max_restarts` times) and the rerun resumes exactly. See docs/slurm-notes.md for the behaviour
//! this relies on, measured on Slurm 22.05.

use super::plan::{Plan, SlurmSettings};
use super::runner::EXIT_REQUEUE;
use anyhow::{Context, Result, bail};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Requeues per array task unless the plan says otherwise.
const DEFAULT_MAX_RESTARTS: u32 = 20;

/// A written job-array script.
#[derive(Clone, Debug, PartialEq)]
pub struct ArrayJob {
    /// The script.
    pub script: PathBuf,
    /// The plan indices of the runs it covers.
    pub indices: Vec<usize>,
}

/// Compresses sorted indices into Slurm's array syntax, e.g. `0-3,7,9-10`.
fn array_spec(indices: &[usize]) -> String {
    let mut s = String::new();
    let mut i = 0;
    while i < indices.len() {
        let mut j = i;
        while j + 1 < indices.len() && indices[j + 1] == indices[j] + 1 {
            j += 1;
        }
        if !s.is_empty() {
            s.push(',');
        }
        if j > i {
            let _ = write!(s, "{}-{}", indices[i], indices[j]);
        } else {
            let _ = write!(s, "{}", indices[i]);
        }
        i = j + 1;
    }
    s
}

/// Single-quotes `s` for the shell.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Writes `PLAN_OUT/slurm/sweep.sbatch` for the unfinished runs of `plan` (`None` if all are
/// done). `exe` is the host-trainer binary the tasks run, `threads` their cpus-per-task.
pub fn write_array_job(
    plan: &Plan,
    exe: &Path,
    threads: usize,
    settings: &SlurmSettings,
) -> Result<Option<ArrayJob>> {
    let indices: Vec<usize> = plan
        .runs
        .iter()
        .enumerate()
        .filter(|(_, r)| !super::runner::is_done(r))
        .map(|(i, _)| i)
        .collect();
    if indices.is_empty() {
        return Ok(None);
    }
    let cwd = std::env::current_dir()?;
    let abs = |p: &Path| {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            cwd.join(p)
        }
    };
    let slurm_dir = abs(&plan.out).join("slurm");
    // Slurm fails a task whose output folder is missing, and runs one whose --chdir is missing in /tmp.
    std::fs::create_dir_all(&slurm_dir)
        .with_context(|| format!("creating {}", slurm_dir.display()))?;
    for r in &plan.runs {
        std::fs::create_dir_all(abs(&r.config.out))?;
    }
    let plan_path = abs(&plan.path);
    // #SBATCH lines split on whitespace and expand % patterns: such paths cannot be written there.
    for p in [&cwd, &slurm_dir] {
        let text = p.display().to_string();
        if text.contains(char::is_whitespace) || text.contains('%') {
            bail!(
                "{text}: a path with whitespace or % cannot go into an #SBATCH line; use another folder"
            );
        }
    }
    let name = plan
        .path
        .file_stem()
        .map_or("sweep".into(), |s| s.to_string_lossy().into_owned());
    let throttle = settings
        .max_parallel
        .map_or(String::new(), |p| format!("%{p}"));
    let mut s = String::from("#!/bin/bash\n");
    let mut sb = |line: String| {
        let _ = writeln!(s, "#SBATCH {line}");
    };
    sb(format!("--job-name={name}"));
    sb(format!("--array={}{throttle}", array_spec(&indices)));
    sb(format!("--cpus-per-task={threads}"));
    sb("--ntasks=1".into());
    if let Some(m) = &settings.mem {
        sb(format!("--mem={m}"));
    }
    if let Some(t) = &settings.time {
        sb(format!("--time={t}"));
    }
    for (k, v) in [
        ("partition", &settings.partition),
        ("account", &settings.account),
        ("qos", &settings.qos),
    ] {
        if let Some(v) = v {
            sb(format!("--{k}={v}"));
        }
    }
    sb("--requeue".into());
    sb("--open-mode=append".into());
    sb("--signal=B:USR1@120".into());
    sb(format!("--chdir={}", cwd.display()));
    sb(format!("--output={}/%A_%a.out", slurm_dir.display()));
    for e in &settings.extra {
        sb(e.clone());
    }
    let max_restarts = settings.max_restarts.unwrap_or(DEFAULT_MAX_RESTARTS);
    let _ = write!(
        s,
        r#"
# Plan {plan_hash}: task I runs `host-trainer sweep run-one` on run I of the plan.
set -u
echo "task ${{SLURM_ARRAY_TASK_ID}} on $(hostname), restart ${{SLURM_RESTART_COUNT:-0}}, $(date -Is)"
# The trainer runs in the background so that these traps can forward the scheduler's signals.
child=
trap '[ -n "$child" ] && kill -USR1 "$child" 2>/dev/null' USR1
trap '[ -n "$child" ] && kill -TERM "$child" 2>/dev/null' TERM
{exe} sweep run-one {plan} --index "$SLURM_ARRAY_TASK_ID" --threads {threads} --plan-hash {plan_hash} &
child=$!
# A trap interrupts `wait` with 128+signal; wait again until the child's own status comes back
# (bash keeps it even if the child was reaped meanwhile).
wait "$child"
rc=$?
while [ "$rc" -gt 128 ]; do
    wait "$child"
    r=$?
    [ "$r" -eq 127 ] && break
    rc=$r
done
if [ "$rc" -eq {requeue} ]; then
    if [ "${{SLURM_RESTART_COUNT:-0}}" -lt {max_restarts} ]; then
        # Requeueing sends this script SIGTERM at once: the checkpoint is already safe.
        trap '' TERM
        echo "checkpointed; requeueing ${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}"
        scontrol requeue "${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}" || exit {requeue}
        exit 0
    fi
    echo "checkpointed, but {max_restarts} restarts are used up: resubmit the sweep to continue" >&2
fi
exit "$rc"
"#,
        plan_hash = plan.hash,
        exe = quote(&exe.display().to_string()),
        plan = quote(&plan_path.display().to_string()),
        requeue = EXIT_REQUEUE,
    );
    let script = slurm_dir.join("sweep.sbatch");
    crate::run_dir::write_atomic(&script, s.as_bytes())?;
    Ok(Some(ArrayJob { script, indices }))
}

/// Submits `job` with `sbatch --parsable` and returns the job id.
pub fn submit(job: &ArrayJob) -> Result<String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .arg(&job.script)
        .output()
        .context("running sbatch (is Slurm installed and on PATH?)")?;
    if !out.status.success() {
        bail!(
            "sbatch refused {}: {}",
            job.script.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let id = String::from_utf8_lossy(&out.stdout).trim().to_string();
    Ok(id.split(';').next().unwrap_or_default().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_specs_compress_ranges() {
        assert_eq!(array_spec(&[0, 1, 2, 3]), "0-3");
        assert_eq!(array_spec(&[0, 2, 3, 7, 9, 10]), "0,2-3,7,9-10");
        assert_eq!(array_spec(&[5]), "5");
    }

    #[test]
    fn quoting_survives_quotes() {
        assert_eq!(quote("a b"), "'a b'");
        assert_eq!(quote("it's"), r"'it'\''s'");
    }
}
