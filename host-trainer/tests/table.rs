//! `table` on run folders with known evaluations: the paper's max average return, mean ± std,
//! APG (Eq. 12) by hand, and the normalised IQM of the baseline itself.

use host_trainer::config::{ActorKind, TargetKind, TrainConfig};
use host_trainer::method::Method;
use host_trainer::stats::BootstrapConfig;
use host_trainer::table::table;
use std::path::{Path, PathBuf};

fn run(root: &Path, task: &str, actor: ActorKind, target: TargetKind, seed: u64, evals: &[f64]) {
    let dir = root.join(format!("{task}-{actor:?}-{target:?}-{seed}"));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = TrainConfig {
        seed,
        out: dir.clone(),
        ..TrainConfig::paper(task, actor, target)
    };
    std::fs::write(dir.join("config.toml"), toml::to_string(&cfg).unwrap()).unwrap();
    let mut csv = String::from("step,return_mean,return_std,episode_len_mean\n");
    for (i, r) in evals.iter().enumerate() {
        csv += &format!("{},{r},0,1000\n", i * 5000);
    }
    std::fs::write(dir.join("evals.csv"), csv).unwrap();
}

#[test]
fn table_of_known_runs() {
    let root: PathBuf = std::env::temp_dir().join(format!("snn-table-{}", std::process::id()));
    std::fs::remove_dir_all(&root).ok();
    let (idp, hop) = ("InvertedDoublePendulum-v4", "Hopper-v4");
    use ActorKind::*;
    use TargetKind::*;
    // TD3: IDP maxima 9000 and 8000, Hopper 2000 and 3000; PT-LIF: IDP 9300, 9100; Hopper 3300, 3100.
    run(&root, idp, Ann, Polyak, 0, &[50.0, 9000.0, 8500.0]);
    run(&root, idp, Ann, Polyak, 1, &[60.0, 8000.0, 7000.0]);
    run(&root, hop, Ann, Polyak, 0, &[10.0, 2000.0]);
    run(&root, hop, Ann, Polyak, 1, &[30.0, 3000.0]);
    run(&root, idp, Lif, Proxy, 0, &[40.0, 9300.0]);
    run(&root, idp, Lif, Proxy, 1, &[50.0, 9100.0, 9000.0]);
    run(&root, hop, Lif, Proxy, 0, &[20.0, 3300.0]);
    run(&root, hop, Lif, Proxy, 1, &[20.0, 3100.0]);
    let boot = BootstrapConfig {
        resamples: 2000,
        ..Default::default()
    };
    let t = table(std::slice::from_ref(&root), Method::Td3, &boot).unwrap();
    let cell = |task: &str, m: &str| t.cells[task][m].clone();
    assert_eq!(
        (cell(idp, "td3").mean, cell(idp, "td3").std),
        (8500.0, 500.0)
    );
    assert_eq!(
        (cell(hop, "pt-lif").mean, cell(hop, "pt-lif").std),
        (3200.0, 100.0)
    );
    assert_eq!(
        cell(idp, "pt-lif").steps,
        5000,
        "fewest steps reached over seeds"
    );
    let want_apg = ((9200.0 / 8500.0 + 3200.0 / 2500.0) / 2.0 - 1.0) * 100.0;
    let apg = t.aggregates["pt-lif"].apg.unwrap();
    assert!((apg - want_apg).abs() < 1e-9, "{apg} vs {want_apg}");
    assert_eq!(t.aggregates["td3"].apg, Some(0.0));
    // Normalised to the baseline's mean, the baseline's IQM is 1 only by symmetry here: its two
    // seeds sit symmetrically around their mean on both tasks.
    let [p, lo, hi] = t.aggregates["td3"].iqm.unwrap();
    assert!(
        (p - 1.0).abs() < 1e-12 && lo < 1.0 && hi > 1.0,
        "{p} [{lo}, {hi}]"
    );
    // Every PT-LIF seed beats every TD3 seed on Hopper; on IDP 9300 and 9100 beat both.
    let [pi, ..] = t.aggregates["pt-lif"].p_improve.unwrap();
    assert_eq!(pi, 1.0);
    let md = t.markdown();
    assert!(
        md.contains("| pt-lif | 9200 ± 100 (n=2, 5k) | 3200 ± 100 (n=2, 5k) | +18.12 % |"),
        "{md}"
    );
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn energy_table_prices_measured_operations() {
    use host_trainer::train::{Progress, RunControl, train};
    let root: PathBuf = std::env::temp_dir().join(format!("snn-energy-{}", std::process::id()));
    std::fs::remove_dir_all(&root).ok();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let ctl = RunControl {
        progress: Progress::Silent,
        stop: &stop,
        halt_after: None,
        force: false,
    };
    for (actor, target) in [
        (ActorKind::Ann, TargetKind::Polyak),
        (ActorKind::Lif, TargetKind::Proxy),
    ] {
        let cfg = TrainConfig {
            steps: 300,
            start_steps: 200,
            eval_every: 250,
            eval_episodes: 1,
            td3: host_trainer::td3::Hyper {
                batch_size: 32,
                ..Default::default()
            },
            snn_hidden: vec![32, 32],
            ann_hidden: vec![32, 16],
            out: root.join(format!("{actor:?}")),
            ..TrainConfig::paper("Hopper-v4", actor, target)
        };
        train(&cfg, &ctl).unwrap();
    }
    let model = snn_core::EnergyModel {
        pj_per_sop: 0.1,
        pj_per_mac: 2.0,
    };
    let t = host_trainer::table::energy_table(std::slice::from_ref(&root), &model, 1).unwrap();
    let cells = &t.cells["Hopper-v4"];
    // Hopper: 11 observations, 3 actions; the ANN actor 11-32-16-3.
    let macs = (11 * 32 + 32 * 16 + 16 * 3) as f64;
    assert_eq!(cells["td3"].nj, macs * 2.0 / 1000.0);
    assert_eq!(cells["td3"].same_shape_ann_nj, None);
    let snn = &cells["pt-lif"];
    // Its dense counterpart: an ANN with the same hidden layers, 11 → 32 → 32 → 3.
    let dense = (11 * 32 + 32 * 32 + 32 * 3) as f64;
    assert_eq!(snn.same_shape_ann_nj, Some(dense * 2.0 / 1000.0));
    // SOPs: at most every synapse of the 110-32-32-30 network, T = 5 times.
    let synapses = (110 * 32 + 32 * 32 + 32 * 30) as f64;
    assert!(
        snn.nj > 0.0 && snn.nj <= 5.0 * synapses * 0.1 / 1000.0,
        "{}",
        snn.nj
    );
    std::fs::remove_dir_all(&root).ok();
}
