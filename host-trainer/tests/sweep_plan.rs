//! Sweep plans: the shipped plans parse; malformed ones are refused before anything runs, with
//! the file, line and key named.

use host_trainer::method::Method;
use host_trainer::sweep::{Plan, PlanError};
use std::path::{Path, PathBuf};

fn parse(text: &str) -> Result<Plan, PlanError> {
    Plan::parse(text, Path::new("test-plan.toml"))
}

const GOOD: &str = r#"out = "sweeps/t"
tasks = ["InvertedDoublePendulum-v4", "Hopper-v4"]
methods = ["td3", "pt-lif"]
seeds = [0, 1, 2]
steps = { default = 2000, "Hopper-v4" = 5000 }
start_steps = 1000

[train]
eval_every = 500

[method.pt-lif]
proxy_iters = 1

[task."Hopper-v4"]
expl_noise = 0.2
"#;

#[test]
fn a_plan_resolves_every_run() {
    let plan = parse(GOOD).unwrap();
    assert_eq!(plan.runs.len(), 2 * 2 * 3);
    let r = plan.run("Hopper-v4__pt-lif__s2").unwrap();
    assert_eq!(r.method, Method::PtLif);
    assert_eq!(
        (r.config.seed, r.config.start_steps, r.config.steps),
        (2, 1000, 4000)
    );
    assert_eq!(r.config.proxy_iters, 1);
    assert_eq!(r.config.expl_noise, 0.2);
    assert_eq!(r.config.eval_every, 500);
    assert_eq!(
        r.config.out,
        PathBuf::from("sweeps/t/Hopper-v4__pt-lif__s2")
    );
    let idp = plan.run("InvertedDoublePendulum-v4__td3__s0").unwrap();
    assert_eq!(idp.config.steps, 1000);
    assert_eq!(
        idp.config.proxy_iters, 3,
        "method overrides stay with their method"
    );
    assert_eq!(
        idp.config.expl_noise, 0.1,
        "task overrides stay with their task"
    );
    assert_eq!(plan.hash.len(), 8);
}

#[test]
fn the_shipped_plans_parse() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../plans");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let plan = Plan::load(&p).unwrap_or_else(|e| panic!("{e}"));
            assert!(!plan.runs.is_empty());
            n += 1;
        }
    }
    assert!(
        n >= 3,
        "plans/ holds the paper's, this machine's and the smoke plan"
    );
    let paper = Plan::load(&dir.join("paper-table1.toml")).unwrap();
    assert_eq!(paper.runs.len(), 5 * 10 * 5);
}

/// The error for `text` with line `line` replaced by `with`.
fn refused(line: usize, with: &str) -> String {
    let mut lines: Vec<&str> = GOOD.lines().collect();
    lines[line - 1] = with;
    let text = lines.join("\n");
    match parse(&text) {
        Ok(_) => panic!("accepted a plan with line {line} = {with:?}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn malformed_plans_name_file_line_and_key() {
    let cases = [
        (
            2,
            r#"tasks = ["InvertedDoublePendulum-v4", "Hopper-v5"]"#,
            "line 2",
            "Hopper-v5",
        ),
        (
            3,
            r#"methods = ["td3", "pt-lif", "pt-lyf"]"#,
            "line 3",
            "pt-lyf",
        ),
        (3, "methods = []", "line 3", "empty"),
        (4, "seeds = [0, 1, 1]", "line 4", "share the id"),
        (4, "seeds = { count = 0 }", "line 4", "empty"),
        (6, "start_steps = 2000", "line 5", "not above"),
        (
            5,
            r#"steps = { default = 2000, "Hopper-v5" = 1 }"#,
            "line 5",
            "steps.Hopper-v5",
        ),
        (9, "eval_evry = 500", "line 9", "train.eval_evry"),
        (9, "seed = 3", "line 9", "train.seed"),
        (
            9,
            "eval_every = 0",
            "line 9",
            "eval_every must be at least 1",
        ),
        (
            12,
            "proxy_iterz = 1",
            "line 12",
            "method.pt-lif.proxy_iterz",
        ),
        (14, r#"[task."Walker2d-v4"]"#, "line 14", "task.Walker2d-v4"),
        (1, r#"output = "sweeps/t""#, "line 1", "output"),
    ];
    for (line, with, want_line, want) in cases {
        let e = refused(line, with);
        assert!(e.contains("test-plan.toml"), "{with}: no file in {e}");
        assert!(e.contains(want_line), "{with}: expected {want_line} in {e}");
        assert!(e.contains(want), "{with}: expected {want:?} in {e}");
    }
}
