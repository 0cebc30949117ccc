//! A short training run end to end: logs are written and parse, and a seed fixes the run.

use host_trainer::config::{ActorKind, TargetKind, TrainConfig};
use host_trainer::train::train;
use std::sync::atomic::AtomicBool;

fn short(actor: ActorKind, target: TargetKind, out: &std::path::Path) -> TrainConfig {
    TrainConfig {
        steps: 1_500,
        start_steps: 500,
        eval_every: 1_000,
        eval_episodes: 2,
        log_every: 500,
        td3: host_trainer::td3::Hyper { batch_size: 64, ..Default::default() },
        out: out.to_path_buf(),
        ..TrainConfig::paper("InvertedDoublePendulum-v4", actor, target)
    }
}

#[test]
fn pt_lif_smoke_run_writes_logs_and_is_deterministic() {
    let dir = std::env::temp_dir().join(format!("snn-smoke-{}", std::process::id()));
    let stop = AtomicBool::new(false);
    let a = train(&short(ActorKind::Lif, TargetKind::Proxy, &dir.join("a")), false, &stop).unwrap();
    let b = train(&short(ActorKind::Lif, TargetKind::Proxy, &dir.join("b")), false, &stop).unwrap();
    assert_eq!(a.steps, 2_000);
    assert_eq!(a.evals.len(), 3, "evaluations at 0, 1000 and 2000 steps");
    assert_eq!(a.evals, b.evals, "same seed, same evaluations");
    let evals = std::fs::read_to_string(dir.join("a/evals.csv")).unwrap();
    assert!(evals.starts_with("step,return_mean,return_std,episode_len_mean\n0,"));
    let metrics = std::fs::read_to_string(dir.join("a/metrics.csv")).unwrap();
    let header = metrics.lines().next().unwrap();
    assert_eq!(header, "step,critic_loss,actor_loss,proxy_loss,target_gap,firing_rate_l1,firing_rate_l2,firing_rate_l3,steps_per_s");
    assert_eq!(metrics.lines().count(), 1 + 3, "rows at 1000, 1500, 2000");
    let last: Vec<f64> = metrics.lines().last().unwrap().split(',').map(|x| x.parse().unwrap()).collect();
    assert!(last[1..].iter().all(|x| x.is_finite()), "metrics {last:?}");
    let cfg: TrainConfig = toml::from_str(&std::fs::read_to_string(dir.join("a/config.toml")).unwrap()).unwrap();
    assert_eq!(cfg, short(ActorKind::Lif, TargetKind::Proxy, &dir.join("a")));
    println!("PT-LIF smoke: {:.1} training steps/s, evals {:?}", a.train_steps_per_s, a.evals);
    std::fs::remove_dir_all(&dir).ok();
}
