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
