//! The Slurm executor on a real Slurm (scripts/slurm-cluster.sh starts a one-node cluster; CI
//! does, and sets SNN_REQUIRE_SLURM=1 so that a missing cluster fails instead of skipping):
//! a tiny plan runs to completion through sbatch, and an array task told to checkpoint
//! (`scancel --signal=USR1 --batch`) requeues itself and ends with the logs of an uninterrupted run.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn cluster_up() -> bool {
    let up = Command::new("sinfo")
        .args(["-h", "-o", "%t"])
        .output()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("idle"));
    if !up {
        assert!(
            std::env::var_os("SNN_REQUIRE_SLURM").is_none(),
            "SNN_REQUIRE_SLURM is set but no Slurm cluster answers (scripts/slurm-cluster.sh start)"
        );
        eprintln!("skipped: no Slurm cluster (start one with scripts/slurm-cluster.sh start)");
    }
    up
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("snn-slurm-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write_plan(dir: &Path, tasks: &str, methods: &str, seeds: usize, steps: u64) -> PathBuf {
    let text = format!(
        r#"out = "{}"
tasks = [{tasks}]
methods = [{methods}]
seeds = {{ first = 0, count = {seeds} }}
steps = {steps}
start_steps = 200

[train]
eval_every = 500
eval_episodes = 2
log_every = 250
checkpoint_every = 100000
replay_size = 20000
snn_hidden = [32, 32]
proxy_hidden = [32, 32]
critic_hidden = [32, 32]
ann_hidden = [32, 32]

[train.td3]
batch_size = 32
"#,
        dir.join("out").display()
    );
    let p = dir.join("plan.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn host_trainer(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_host-trainer"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
    )
}

fn submit(plan: &Path) -> String {
    let (ok, text) = host_trainer(&["sweep", plan.to_str().unwrap(), "--executor", "slurm"]);
    assert!(ok, "{text}");
    text.lines()
        .find_map(|l| l.strip_prefix("submitted job array "))
        .and_then(|l| l.split(';').next())
        .and_then(|l| l.split_whitespace().next())
        .unwrap_or_else(|| panic!("no job id in {text}"))
        .to_string()
}

fn wait_done(out: &Path, runs: usize, timeout: Duration) -> String {
    let t0 = Instant::now();
    loop {
        let (_, status) = host_trainer(&["sweep", "status", out.to_str().unwrap()]);
        if status.contains(&format!("{runs} runs: {runs} done")) {
            return status;
        }
        assert!(!status.contains(" failed: "), "a run failed:\n{status}");
        assert!(
            t0.elapsed() < timeout,
            "not done after {timeout:?}:\n{status}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
}

#[test]
fn a_tiny_plan_runs_to_completion_through_sbatch() {
    if !cluster_up() {
        return;
    }
    let dir = scratch("tiny");
    let plan = write_plan(
        &dir,
        r#""InvertedDoublePendulum-v4", "Hopper-v4""#,
        r#""td3", "pt-lif""#,
        2,
        500,
    );
    let _job = submit(&plan);
    let status = wait_done(&dir.join("out"), 8, Duration::from_secs(600));
    assert!(
        status.contains("Hopper-v4__pt-lif__s1 | done | 500"),
        "{status}"
    );
    let script = std::fs::read_to_string(dir.join("out/slurm/sweep.sbatch")).unwrap();
    for line in [
        "--array=0-7",
        "--requeue",
        "--signal=B:USR1@120",
        "--cpus-per-task=1",
    ] {
        assert!(script.contains(line), "script lacks {line}");
    }
    let (ok, table) = host_trainer(&[
        "table",
        dir.join("out").to_str().unwrap(),
        "--resamples",
        "1000",
    ]);
    assert!(ok, "{table}");
    for row in ["| td3 | ", "| pt-lif | "] {
        assert!(table.contains(row), "table lacks {row}:\n{table}");
    }
    assert!(
        table.contains("(n=2, 500)"),
        "two seeds at 500 steps:\n{table}"
    );
    // Everything done: a second submission has nothing to do.
    let (ok, text) = host_trainer(&["sweep", plan.to_str().unwrap(), "--executor", "slurm"]);
    assert!(ok && text.contains("is done"), "{text}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_signalled_task_checkpoints_requeues_and_matches_an_uninterrupted_run() {
    if !cluster_up() {
        return;
    }
    let dir = scratch("preempt");
    let plan = write_plan(
        &dir,
        r#""InvertedDoublePendulum-v4""#,
        r#""pt-lif""#,
        1,
        6000,
    );
    let out = dir.join("out");
    let run = out.join("InvertedDoublePendulum-v4__pt-lif__s0");
    let job = submit(&plan);
    // Signal once the run is under way (it has logged metrics), well before its end.
    let t0 = Instant::now();
    while !run.join("metrics.csv").exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "the task never started"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let sig = Command::new("scancel")
        .args(["--signal=USR1", "--batch", &format!("{job}_0")])
        .status()
        .unwrap();
    assert!(sig.success());
    wait_done(&out, 1, Duration::from_secs(600));
    let log: String = std::fs::read_dir(out.join("slurm"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "out"))
        .map(|e| std::fs::read_to_string(e.path()).unwrap())
        .collect();
    assert!(
        log.contains("requeueing"),
        "the task did not requeue:\n{log}"
    );
    assert!(log.contains("restart 1"), "no restarted task:\n{log}");

    // The same run uninterrupted, through the local path.
    let reference = dir.join("reference");
    std::fs::create_dir_all(&reference).unwrap();
    let ref_plan = std::fs::read_to_string(&plan).unwrap().replace(
        &out.display().to_string(),
        &reference.join("out").display().to_string(),
    );
    let ref_path = reference.join("plan.toml");
    std::fs::write(&ref_path, ref_plan).unwrap();
    let (ok, text) = host_trainer(&["sweep", ref_path.to_str().unwrap()]);
    assert!(ok, "{text}");
    let read = |d: &Path| {
        std::fs::read(d.join("InvertedDoublePendulum-v4__pt-lif__s0/evals.csv")).unwrap()
    };
    assert_eq!(
        read(&out),
        read(&reference.join("out")),
        "evals.csv differs after the requeue"
    );
    std::fs::remove_dir_all(&dir).ok();
}
