//! `host-trainer env-replay` against the gymnasium fixtures of mujoco-tasks.

#[path = "../../mujoco-tasks/tests/common/fixture.rs"]
mod fixture;

use fixture::{load, max_diff};
use std::fs;
use std::process::Command;

/// `host-trainer env-replay` prints what gymnasium recorded, one JSON line per step, and stops at
/// the terminating step.
#[test]
fn env_replay_cli_matches_gymnasium() {
    for (stem, options) in [
        ("hopper", None),
        (
            "ant_contact_forces",
            Some(r#"{"use_contact_forces": true, "terminate_when_unhealthy": true}"#),
        ),
    ] {
        let fixture = load(stem);
        let ep = &fixture.episodes[0];
        assert!(
            ep.steps.last().unwrap().terminated,
            "{stem}: the first episode should terminate"
        );
        // Extra actions after the terminating step must be ignored.
        let mut actions = ep.actions.clone();
        actions.extend(ep.actions.iter().take(5).cloned());
        let mut input = serde_json::json!({ "qpos": ep.qpos, "qvel": ep.qvel, "actions": actions });
        if let Some(options) = options {
            input["options"] = serde_json::from_str(options).unwrap();
        }
        let path =
            std::env::temp_dir().join(format!("env-replay-{}-{stem}.json", std::process::id()));
        fs::write(&path, serde_json::to_string(&input).unwrap()).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_host-trainer"))
            .args(["env-replay", "--env", &fixture.env, "--input"])
            .arg(&path)
            .output()
            .unwrap();
        fs::remove_file(&path).unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), ep.steps.len(), "{stem}");
        for (line, want) in lines.iter().zip(&ep.steps) {
            let obs: Vec<f64> = serde_json::from_value(line["obs"].clone()).unwrap();
            assert_eq!(max_diff(&obs, &want.obs), 0.0);
            assert_eq!(line["reward"].as_f64().unwrap(), want.reward);
            assert_eq!(line["terminated"].as_bool().unwrap(), want.terminated);
            assert_eq!(line["truncated"].as_bool().unwrap(), want.truncated);
        }
    }
}

#[test]
fn env_replay_cli_rejects_bad_input() {
    let path = std::env::temp_dir().join(format!("env-replay-{}-bad.json", std::process::id()));
    fs::write(
        &path,
        r#"{"qpos": [0,1.25,0,0,0,0], "qvel": [0,0,0,0,0,0], "actions": [[0, 0]]}"#,
    )
    .unwrap();
    let run = |env: &str| {
        Command::new(env!("CARGO_BIN_EXE_host-trainer"))
            .args(["env-replay", "--env", env, "--input"])
            .arg(&path)
            .output()
            .unwrap()
    };
    let wrong_length = run("Hopper-v4");
    let unknown = run("Hopper-v5");
    fs::remove_file(&path).unwrap();
    assert!(!wrong_length.status.success());
    assert!(String::from_utf8_lossy(&wrong_length.stderr).contains("expected 3"));
    assert!(!unknown.status.success());
    assert!(String::from_utf8_lossy(&unknown.stderr).contains("Walker2d-v4"));
}
