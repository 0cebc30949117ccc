//! Training throughput: env steps per second (env step, exploration action and TD3 update) after
//! the random start steps, measured by the trainer's own loop on Hopper-v4.
//!
//! `cargo bench -p host-trainer --bench train_throughput [-- --steps N] [--threads T]
//! [--from RUN_DIR ...]`. Without `--from`, PT-LIF (K = 3 and K = 1), vanilla LIF and ANN TD3 each
//! start fresh (25,000 random steps, then N = 2,000 training steps). A freshly initialised spiking
//! actor fires less than a trained one, so `--from runs/NAME` instead continues copies of trained
//! runs from their checkpoints for N steps, finished runs too (the runs themselves are not
//! touched).

#[path = "../../tools/bench/machine.rs"]
mod machine;

use host_trainer::config::{ActorKind, TargetKind, TrainConfig};
use host_trainer::run_dir::CHECKPOINT;
use host_trainer::train::{self, Progress, ResumeChanges, RunControl};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// Steps per second of the authors' PyTorch code on this 2-core machine, and the goals.
const REFERENCE: [(&str, f64, f64); 4] = [
    ("pt-lif", 7.4, 33.0),
    ("pt-lif (K=1)", f64::NAN, f64::NAN),
    ("lif", 28.0, 80.0),
    ("ann", 85.0, 160.0),
];

fn arg_value(args: &[String], flag: &str) -> Option<String> {
    args.iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1).cloned())
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("train-throughput-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Cargo runs benches in the package folder: relative run folders are taken from the
/// workspace root when they do not exist here.
fn resolve(path: &str) -> PathBuf {
    let p = PathBuf::from(path);
    if p.is_relative() && !p.exists() {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
    } else {
        p
    }
}

fn copy_run(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        if entry.file_type()?.is_file() {
            std::fs::copy(entry.path(), to.join(entry.file_name()))?;
        }
    }
    Ok(())
}

/// One table row; the authors' figures and the goals are for Hopper-v4.
fn print_row(label: &str, env: &str, method: &str, steps_per_s: f64) {
    let (authors, goal) = REFERENCE
        .iter()
        .find(|(m, _, _)| *m == method && env == "Hopper-v4")
        .map(|&(_, a, g)| (a, g))
        .unwrap_or((f64::NAN, f64::NAN));
    let fmt = |x: f64| {
        if x.is_nan() {
            "-".to_string()
        } else {
            format!("{x:.1}")
        }
    };
    println!(
        "| {label} | {steps_per_s:.1} | {} | {} |",
        fmt(authors),
        fmt(goal)
    );
}

fn main() -> anyhow::Result<()> {
    println!("{}", machine::describe());
    let args: Vec<String> = std::env::args().collect();
    let steps: u64 = arg_value(&args, "--steps")
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(2_000);
    let threads: usize = arg_value(&args, "--threads")
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(2);
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()?;
    let froms: Vec<PathBuf> = args
        .windows(2)
        .filter(|w| w[0] == "--from")
        .map(|w| resolve(&w[1]))
        .collect();
    let stop = AtomicBool::new(false);

    println!("{steps} training steps, {threads} threads");
    println!("| run | env steps/s | authors' code | goal |");
    println!("|---|---|---|---|");
    if froms.is_empty() {
        let methods = [
            ("PT-LIF K=3", "pt-lif", ActorKind::Lif, TargetKind::Proxy, 3),
            (
                "PT-LIF K=1",
                "pt-lif (K=1)",
                ActorKind::Lif,
                TargetKind::Proxy,
                1,
            ),
            ("vanilla LIF", "lif", ActorKind::Lif, TargetKind::Polyak, 3),
            ("ANN TD3", "ann", ActorKind::Ann, TargetKind::Polyak, 3),
        ];
        for (label, method, actor, target, k) in methods {
            let label = format!("fresh Hopper-v4 {label}");
            let mut cfg = TrainConfig::paper("Hopper-v4", actor, target);
            cfg.steps = steps;
            cfg.proxy_iters = k;
            cfg.threads = threads;
            cfg.eval_every = u64::MAX / 2;
            cfg.out = scratch(method);
            let ctl = RunControl {
                progress: Progress::Silent,
                stop: &stop,
                halt_after: None,
                force: false,
            };
            let summary = train::train(&cfg, &ctl)?;
            print_row(&label, "Hopper-v4", method, summary.train_steps_per_s);
            std::fs::remove_dir_all(&cfg.out)?;
        }
    } else {
        for from in froms {
            let dir = scratch(&from.file_name().unwrap_or_default().to_string_lossy());
            copy_run(&from, &dir)?;
            let ck = host_trainer::checkpoint::Checkpoint::load(&dir.join(CHECKPOINT))?;
            let cfg = &ck.meta.config;
            let method = match (cfg.target, cfg.proxy_iters) {
                (TargetKind::Proxy, 1) => format!("{} (K=1)", cfg.method()),
                _ => cfg.method(),
            };
            let (env, at) = (cfg.env.clone(), ck.meta.t);
            // A finished run gets budget for N more steps.
            let budget = (at + steps).saturating_sub(cfg.start_steps) + 1;
            let budget = cfg.steps.max(budget);
            drop(ck);
            let ctl = RunControl {
                progress: Progress::Silent,
                stop: &stop,
                halt_after: Some(at + steps),
                force: false,
            };
            // The run may have been trained on another thread count.
            let changes = ResumeChanges {
                threads: Some(threads),
                steps: Some(budget),
            };
            let summary = train::resume_with(&dir, &changes, &ctl)?;
            let name = from.file_name().unwrap_or_default().to_string_lossy();
            let label = format!("{name} ({env}, {method}) from step {at}");
            print_row(&label, &env, &method, summary.train_steps_per_s);
            std::fs::remove_dir_all(&dir)?;
        }
    }
    Ok(())
}
