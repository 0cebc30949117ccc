//! Fig. 2's mechanism on a small trained spiking actor: its Polyak spiking target moves in jumps,
//! the Polyak ANN target does not, and the proxy ends closest to the online actor.

use host_trainer::config::{ActorKind, TargetKind, TrainConfig};
use host_trainer::smoothness::{SmoothnessConfig, measure};
use host_trainer::train::{Progress, RunControl, train};

#[test]
fn spiking_targets_jump_where_ann_targets_do_not() {
    let dir = std::env::temp_dir().join(format!("snn-smooth-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let cfg = TrainConfig {
        steps: 1500,
        start_steps: 300,
        eval_every: 1000,
        eval_episodes: 1,
        td3: host_trainer::td3::Hyper {
            batch_size: 32,
            ..Default::default()
        },
        snn_hidden: vec![64, 64],
        proxy_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        out: dir.clone(),
        ..TrainConfig::paper("Hopper-v4", ActorKind::Lif, TargetKind::Proxy)
    };
    let ctl = RunControl {
        progress: Progress::Silent,
        stop: &stop,
        halt_after: None,
        force: false,
    };
    train(&cfg, &ctl).unwrap();
    let m = SmoothnessConfig {
        updates: 400,
        states: 64,
        ann_fit_steps: 300,
        ..Default::default()
    };
    let s = measure(&dir, &m).unwrap();
    let names: Vec<&str> = s.iter().map(|x| x.name.as_str()).collect();
    assert_eq!(names, ["snn-polyak", "ann-polyak", "proxy"]);
    let jumps = |i: usize| s[i].jumps.iter().sum::<f64>();
    let largest = |i: usize| s[i].max_jump.iter().cloned().fold(0.0, f64::max);
    assert!(
        jumps(0) > 1.0,
        "the spiking target should jump: {:?}",
        s[0].jumps
    );
    assert_eq!(
        jumps(1),
        0.0,
        "τ = 0.005 moves an ANN target smoothly: {:?}",
        s[1].jumps
    );
    assert!(
        largest(0) > 5.0 * largest(1),
        "{} vs {}",
        largest(0),
        largest(1)
    );
    assert!(
        s[2].final_gap < s[0].final_gap,
        "{} vs {}",
        s[2].final_gap,
        s[0].final_gap
    );
    assert_eq!(s[0].first_state.len(), 400);
    std::fs::remove_dir_all(&dir).ok();
}
