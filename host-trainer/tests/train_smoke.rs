//! Short training runs end to end: logs, determinism, checkpoint and exact resume.

use host_trainer::checkpoint::Checkpoint;
use host_trainer::config::{ActorKind, TargetKind, TrainConfig};
use host_trainer::evaluate::evaluate_run;
use host_trainer::logs::EvalRow;
use host_trainer::run_dir::{BEST_ACTOR, CHECKPOINT, Snapshot};
use host_trainer::train::{Progress, RunControl, resume, train};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

fn short(actor: ActorKind, target: TargetKind, out: &Path) -> TrainConfig {
    TrainConfig {
        steps: 1_500,
        start_steps: 500,
        eval_every: 1_000,
        eval_episodes: 2,
        log_every: 500,
        checkpoint_every: 600,
        td3: host_trainer::td3::Hyper {
            batch_size: 32,
            ..Default::default()
        },
        snn_hidden: vec![64, 64],
        proxy_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        ann_hidden: vec![64, 64],
        out: out.to_path_buf(),
        ..TrainConfig::paper("InvertedDoublePendulum-v4", actor, target)
    }
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("snn-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    d
}

fn ctl(stop: &AtomicBool, halt_after: Option<u64>) -> RunControl<'_> {
    RunControl {
        progress: Progress::Silent,
        stop,
        halt_after,
        force: false,
    }
}

#[test]
fn pt_lif_smoke_run_writes_logs_and_is_deterministic() {
    let dir = scratch("smoke");
    let stop = AtomicBool::new(false);
    let a = train(
        &short(ActorKind::Lif, TargetKind::Proxy, &dir.join("a")),
        &ctl(&stop, None),
    )
    .unwrap();
    let b = train(
        &short(ActorKind::Lif, TargetKind::Proxy, &dir.join("b")),
        &ctl(&stop, None),
    )
    .unwrap();
    assert_eq!(a.steps, 2_000);
    assert_eq!(a.evals.len(), 3, "evaluations at 0, 1000 and 2000 steps");
    assert_eq!(a.evals, b.evals, "same seed, same evaluations");
    let evals = std::fs::read_to_string(dir.join("a/evals.csv")).unwrap();
    assert!(evals.starts_with("step,return_mean,return_std,episode_len_mean\n0,"));
    let metrics = std::fs::read_to_string(dir.join("a/metrics.csv")).unwrap();
    let header = metrics.lines().next().unwrap();
    assert_eq!(
        header,
        "step,critic_loss,actor_loss,proxy_loss,target_gap,firing_rate_l1,firing_rate_l2,firing_rate_l3,steps_per_s"
    );
    assert_eq!(metrics.lines().count(), 1 + 3, "rows at 1000, 1500, 2000");
    let last: Vec<f64> = metrics
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    assert!(last[1..].iter().all(|x| x.is_finite()), "metrics {last:?}");
    let cfg: TrainConfig =
        toml::from_str(&std::fs::read_to_string(dir.join("a/config.toml")).unwrap()).unwrap();
    assert_eq!(
        cfg,
        short(ActorKind::Lif, TargetKind::Proxy, &dir.join("a"))
    );
    println!(
        "PT-LIF smoke: {:.1} training steps/s, evals {:?}",
        a.train_steps_per_s, a.evals
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_best_evaluated_actor_is_kept_and_repeats_its_logged_return() {
    let dir = scratch("best");
    let stop = AtomicBool::new(false);
    let cfg = TrainConfig {
        eval_every: 500,
        ..short(ActorKind::Lif, TargetKind::Proxy, &dir)
    };
    let run = train(&cfg, &ctl(&stop, None)).unwrap();
    let best = run
        .evals
        .iter()
        .fold(None::<&EvalRow>, |b, e| match b {
            Some(b) if b.return_mean >= e.return_mean => Some(b),
            _ => Some(e),
        })
        .unwrap();
    let kept = Checkpoint::load(&dir.join(BEST_ACTOR)).unwrap();
    assert_eq!(
        kept.meta.t, best.step,
        "the first evaluation with the highest return: {:?}",
        run.evals
    );
    assert_eq!(kept.meta.arrays.len(), 1, "the actor alone, no replay");
    // The kept actor, evaluated afresh, returns exactly what the run logged for it; the last
    // checkpoint's actor what the run logged last.
    let episodes = cfg.eval_episodes;
    let (r, l) = evaluate_run(&dir, Snapshot::Best, episodes).unwrap();
    assert_eq!(EvalRow::of(best.step, &r, &l), *best);
    let last = run.evals.last().unwrap();
    let (r, l) = evaluate_run(&dir, Snapshot::Last, episodes).unwrap();
    assert_eq!(EvalRow::of(last.step, &r, &l), *last);
    let exported = host_trainer::export::export(
        &dir,
        Snapshot::Best,
        &dir.join("best.snn"),
        snn_core::WeightFormat::I16,
        1,
        false,
    )
    .unwrap();
    assert_eq!(
        exported.steps, best.step,
        "the export says which actor it is"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn interrupted_and_resumed_runs_equal_uninterrupted_ones() {
    for (actor, target) in [
        (ActorKind::Lif, TargetKind::Proxy),
        (ActorKind::Dn, TargetKind::Polyak),
        (ActorKind::Ann, TargetKind::Polyak),
    ] {
        let dir = scratch(&format!("resume-{}", actor.name()));
        let stop = AtomicBool::new(false);
        let full = train(&short(actor, target, &dir.join("full")), &ctl(&stop, None)).unwrap();
        let cut = dir.join("cut");
        let first = train(&short(actor, target, &cut), &ctl(&stop, Some(1_100))).unwrap();
        assert!(first.interrupted && first.steps < full.steps);
        let halted = Checkpoint::load(&cut.join(CHECKPOINT)).unwrap();
        assert_eq!(
            halted.meta.t, 1_100,
            "{actor:?}: stops right after the step asked"
        );
        assert!(
            halted.meta.episode.is_some(),
            "{actor:?}: the halt should fall mid-episode, so that path is what this test checks"
        );
        // Logs written after the checkpoint must not survive into the resumed run.
        let rest = resume(&cut, &ctl(&stop, None)).unwrap();
        assert_eq!(rest.steps, full.steps);
        assert_eq!(
            rest.evals, full.evals,
            "{actor:?}: evaluations differ after resume"
        );
        let read = |d: &Path, f: &str| std::fs::read_to_string(d.join(f)).unwrap();
        assert_eq!(
            read(&cut, "evals.csv"),
            read(&dir.join("full"), "evals.csv")
        );
        let strip = |s: String| {
            s.lines()
                .map(|l| l.rsplit_once(',').unwrap().0.to_string())
                .collect::<Vec<_>>()
        };
        assert_eq!(
            strip(read(&cut, "metrics.csv")),
            strip(read(&dir.join("full"), "metrics.csv")),
            "metrics except steps/s"
        );
        let a = Checkpoint::load(&dir.join("full").join(CHECKPOINT)).unwrap();
        let b = Checkpoint::load(&cut.join(CHECKPOINT)).unwrap();
        assert_eq!(
            a.data, b.data,
            "{actor:?}: weights, optimiser states or replay differ after resume"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn corrupt_or_truncated_checkpoints_are_refused_and_leave_the_run_alone() {
    let dir = scratch("corrupt");
    let stop = AtomicBool::new(false);
    let run = dir.join("run");
    train(
        &short(ActorKind::Lif, TargetKind::Proxy, &run),
        &ctl(&stop, Some(700)),
    )
    .unwrap();
    let ck = run.join(CHECKPOINT);
    let good = std::fs::read(&ck).unwrap();
    let before: Vec<(String, Vec<u8>)> = std::fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap() != CHECKPOINT)
        .map(|p| (p.display().to_string(), std::fs::read(&p).unwrap()))
        .collect();
    for (what, bytes) in [
        ("truncated", good[..good.len() / 2].to_vec()),
        ("truncated in the header", good[..40].to_vec()),
        ("corrupt", {
            let mut b = good.clone();
            let i = b.len() - 100;
            b[i] ^= 1;
            b
        }),
        ("empty", Vec::new()),
    ] {
        std::fs::write(&ck, &bytes).unwrap();
        let err = resume(&run, &ctl(&stop, None)).unwrap_err().to_string();
        assert!(err.contains("checkpoint"), "{what}: unhelpful error {err}");
        for (p, b) in &before {
            assert_eq!(&std::fs::read(p).unwrap(), b, "{what}: {p} changed");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_new_run_never_overwrites_another_run() {
    let dir = scratch("no-overwrite");
    let stop = AtomicBool::new(false);
    let first = short(ActorKind::Ann, TargetKind::Polyak, &dir);
    let first = TrainConfig {
        steps: 200,
        start_steps: 100,
        ..first
    };
    train(&first, &ctl(&stop, None)).unwrap();
    let files = |d: &Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .map(|p| (p.display().to_string(), std::fs::read(&p).unwrap()))
            .collect();
        v.sort();
        v
    };
    let before = files(&dir);
    let second = TrainConfig {
        seed: 1,
        ..first.clone()
    };
    let err = train(&second, &ctl(&stop, None)).unwrap_err().to_string();
    assert!(
        err.contains("--resume") && err.contains("--force") && err.contains("config.toml"),
        "{err}"
    );
    assert_eq!(files(&dir), before, "the refused run changed the folder");
    let forced = RunControl {
        force: true,
        ..ctl(&stop, None)
    };
    train(&second, &forced).unwrap();
    let cfg: TrainConfig =
        toml::from_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
    assert_eq!(cfg.seed, 1, "--force replaced the run");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn default_folders_differ_between_runs_and_not_within_one() {
    let a = TrainConfig::paper("Hopper-v4", ActorKind::Lif, TargetKind::Proxy);
    let same = TrainConfig::paper("Hopper-v4", ActorKind::Lif, TargetKind::Proxy);
    let other_lr = TrainConfig {
        proxy_lr: 3e-3,
        ..a.clone()
    };
    assert_eq!(a.out, same.out);
    assert_ne!(a.out, other_lr.default_out());
    let name = a.out.display().to_string();
    assert!(name.starts_with("runs/pt-lif-hopper-s0-"), "{name}");
}

#[test]
fn a_run_in_a_faulty_loop_resumes_exactly_and_logs_the_ideal_loop_apart() {
    let dir = scratch("resume-loop");
    let stop = AtomicBool::new(false);
    let looped = |out: &Path| TrainConfig {
        conditions: loop_conditions::LoopConditions {
            latency: 2,
            latency_min: Some(1),
            faults: loop_conditions::FaultConfig {
                noise: 0.01,
                drop_rate: 0.2,
                corrupt_rate: 0.1,
            },
            ..loop_conditions::Profile::Mcu.conditions()
        },
        ..short(ActorKind::Lif, TargetKind::Proxy, out)
    };
    let full = train(&looped(&dir.join("full")), &ctl(&stop, None)).unwrap();
    let cut = dir.join("cut");
    train(&looped(&cut), &ctl(&stop, Some(1_100))).unwrap();
    let halted = Checkpoint::load(&cut.join(CHECKPOINT)).unwrap();
    let lp = halted
        .meta
        .loop_episode
        .as_ref()
        .expect("a mid-episode halt keeps the loop's side of the episode");
    assert!(lp.plant.is_some());
    assert_eq!(lp.history.len(), 2, "two commands of one action");
    assert_eq!(lp.input.len(), 11 + 2);
    let rest = resume(&cut, &ctl(&stop, None)).unwrap();
    assert_eq!(rest.evals, full.evals);
    let read = |d: &Path, f: &str| std::fs::read_to_string(d.join(f)).unwrap();
    for f in ["evals.csv", "evals-nominal.csv"] {
        assert_eq!(read(&cut, f), read(&dir.join("full"), f), "{f}");
    }
    assert_ne!(
        read(&cut, "evals.csv"),
        read(&cut, "evals-nominal.csv"),
        "the faulty and the ideal loop give other returns"
    );
    let a = Checkpoint::load(&dir.join("full").join(CHECKPOINT)).unwrap();
    let b = Checkpoint::load(&cut.join(CHECKPOINT)).unwrap();
    assert_eq!(a.data, b.data, "weights, optimiser states or replay differ");
    let cfg: TrainConfig = toml::from_str(&read(&cut, "config.toml")).unwrap();
    assert_eq!(
        cfg.conditions,
        looped(&cut).conditions,
        "recorded in config.toml"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn loop_settings_a_controller_cannot_honour_are_refused_at_start() {
    let dir = scratch("refused-loop");
    let stop = AtomicBool::new(false);
    let cfg = TrainConfig {
        conditions: loop_conditions::LoopConditions {
            latency: snn_core::MAX_HISTORY + 1,
            ..Default::default()
        },
        ..short(ActorKind::Lif, TargetKind::Proxy, &dir)
    };
    let err = train(&cfg, &ctl(&stop, None)).unwrap_err().to_string();
    assert!(err.contains("snn_core::MAX_HISTORY"), "{err}");
    let ranges = TrainConfig {
        conditions: loop_conditions::LoopConditions {
            obs_range: Some(vec![1.0, 2.0]),
            ..Default::default()
        },
        ..cfg
    };
    let err = train(&ranges, &ctl(&stop, None)).unwrap_err().to_string();
    assert!(err.contains("--obs-range has 2 values for 11"), "{err}");
    assert!(!dir.exists(), "nothing written for a refused run");
}
