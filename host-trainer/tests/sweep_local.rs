//! The local executor: 4 runs with `--jobs 2`; the sweep killed midway (every process, no
//! warning) and started again finishes the rest without redoing finished runs, and every run's
//! logs equal those of an uninterrupted sweep.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn plan(dir: &Path, out: &str) -> PathBuf {
    let text = format!(
        r#"out = "{out}"
tasks = ["InvertedDoublePendulum-v4"]
methods = ["td3", "pt-lif"]
seeds = {{ first = 0, count = 2 }}
steps = 4200
start_steps = 200

[train]
eval_every = 1000
eval_episodes = 2
log_every = 500
checkpoint_every = 500
replay_size = 10000
snn_hidden = [32, 32]
proxy_hidden = [32, 32]
critic_hidden = [32, 32]
ann_hidden = [32, 32]

[train.td3]
batch_size = 32
"#,
        out = dir.join(out).display()
    );
    let p = dir.join(format!("{out}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

fn sweep(plan: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_host-trainer"));
    c.args(["sweep"]).arg(plan).args(["--jobs", "2"]);
    c
}

fn done(out: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(out)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| e.path().join("done.json").exists())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn killed_sweeps_complete_without_redoing_finished_runs() {
    let dir = std::env::temp_dir().join(format!("snn-sweep-local-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();

    let reference = plan(&dir, "reference");
    assert!(sweep(&reference).status().unwrap().success());
    assert_eq!(done(&dir.join("reference")).len(), 4);

    // The same plan, killed (SIGKILL to the whole process group) once the first runs are done.
    let cut = plan(&dir, "cut");
    let mut child = sweep(&cut)
        .process_group(0)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let out = dir.join("cut");
    let t0 = Instant::now();
    while done(&out).is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(300), "no run finished");
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: kill(2) on the sweep's own process group, which this test created.
    unsafe { libc::kill(-(child.id() as i32), libc::SIGKILL) };
    child.wait().unwrap();
    let finished = done(&out);
    assert!(
        finished.len() < 4,
        "the kill came too late to interrupt anything: {finished:?}"
    );
    let stamps: Vec<(String, String)> = finished
        .iter()
        .map(|id| {
            (
                id.clone(),
                std::fs::read_to_string(out.join(id).join("done.json")).unwrap(),
            )
        })
        .collect();

    let again = sweep(&cut).output().unwrap();
    let text = String::from_utf8_lossy(&again.stdout);
    assert!(again.status.success(), "{text}");
    assert!(
        text.contains(&format!("{} skipped", finished.len())),
        "finished runs must be skipped: {text}"
    );
    assert_eq!(done(&out).len(), 4, "{text}");
    for (id, stamp) in stamps {
        assert_eq!(
            std::fs::read_to_string(out.join(&id).join("done.json")).unwrap(),
            stamp,
            "{id} was redone"
        );
    }
    for id in done(&out) {
        let read =
            |d: &str, f: &str| std::fs::read_to_string(dir.join(d).join(&id).join(f)).unwrap();
        assert_eq!(
            read("cut", "evals.csv"),
            read("reference", "evals.csv"),
            "{id}"
        );
    }
    // A third call has nothing left to do.
    let third = sweep(&cut).output().unwrap();
    assert!(String::from_utf8_lossy(&third.stdout).contains("4 skipped"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn one_run_is_never_run_by_two_processes() {
    let dir = std::env::temp_dir().join(format!("snn-sweep-lock-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let p = plan(&dir, "locked");
    let run_one = || {
        let mut c = Command::new(env!("CARGO_BIN_EXE_host-trainer"));
        c.args(["sweep", "run-one"]).arg(&p).args(["--index", "1"]);
        c
    };
    let mut first = run_one().stdout(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    let running = || {
        std::fs::read_dir(dir.join("locked"))
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok())
            .any(|e| e.path().join("running.json").exists())
    };
    while !running() {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the first run never started"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let second = run_one().output().unwrap();
    assert_eq!(
        second.status.code(),
        Some(73),
        "{}",
        String::from_utf8_lossy(&second.stdout)
    );
    assert!(first.wait().unwrap().success());
    std::fs::remove_dir_all(&dir).ok();
}
