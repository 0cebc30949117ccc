//! `firmware-sim robustness`: the grid runs every cell on the same seeds, its ideal cell is
//! `firmware-sim run`'s loop, and the report draws.

use firmware_sim::report::{self, Backend, RunOptions};
use firmware_sim::robustness::{self, Axes, Reference};
use loop_conditions::FaultConfig;
use snn_core::{NeuronKind, WeightFormat};

#[test]
fn a_grid_runs_every_cell_and_its_ideal_cell_is_the_run_commands_loop() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.snn");
    let bytes = snn_core::random_spec(3, NeuronKind::Lif, 11, 1, &[64, 64], 2.0)
        .to_bytes(WeightFormat::I16)
        .unwrap();
    std::fs::write(&model, bytes).unwrap();
    let opts = RunOptions {
        episodes: 3,
        seed: 4,
        env: Some("InvertedDoublePendulum-v4".into()),
        ..RunOptions::new(&model, Backend::Host)
    };
    let axes = Axes {
        latency: vec![0, 1],
        drop_rate: vec![0.0, 0.3],
        corrupt_rate: vec![0.0],
        noise: vec![0.0],
        obs_bits: vec![12],
        act_bits: vec![12],
    };
    let mut seen = 0;
    let r = robustness::run(&opts, &axes, Reference::FloatIdealLoop, |i, n, _| {
        assert_eq!((i, n), (seen, 4));
        seen += 1;
    })
    .unwrap();
    assert_eq!(r.cells.len(), 4);
    let ideal = report::run(&opts).unwrap();
    assert_eq!(r.cells[0].mean, ideal.hil_mean, "cell (latency 0, drop 0)");
    assert_eq!(r.float_nominal, ideal.float_mean);
    let dropped = report::run(&RunOptions {
        latency: 1,
        faults: FaultConfig {
            drop_rate: 0.3,
            ..FaultConfig::default()
        },
        ..opts.clone()
    })
    .unwrap();
    assert_eq!(
        r.cells[3].mean, dropped.hil_mean,
        "cell (latency 1, drop 0.3)"
    );
    assert!(r.cells[3].dropped > 0 && r.cells[0].dropped == 0);
    for c in &r.cells {
        assert_eq!(c.relative, c.mean / r.float_nominal);
    }
    let (rows, cols, col, values) = r.table();
    assert_eq!(rows, ["latency 0", "latency 1"]);
    assert_eq!(cols, ["0", "0.3"]);
    assert_eq!(col, "drop");
    assert_eq!(values[1][1], r.cells[3].relative);
    let png = dir.path().join("m.png");
    firmware_sim::heatmap::draw(&r, &png).unwrap();
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
    let bad = Axes {
        drop_rate: vec![0.0, 1.5],
        ..axes.clone()
    };
    let err = robustness::run(&opts, &bad, Reference::FloatIdealLoop, |_, _, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("--drop-rate 1.5"), "{err}");

    // A given reference puts every cell on its scale; the float actor's return is still reported.
    let one = Axes {
        latency: vec![1],
        drop_rate: vec![0.3],
        ..axes.clone()
    };
    let given = robustness::run(&opts, &one, Reference::Given(1000.0), |_, _, _| {}).unwrap();
    assert_eq!(
        (given.reference, given.float_nominal),
        (1000.0, r.float_nominal)
    );
    assert_eq!(given.cells[0].mean, r.cells[3].mean);
    assert_eq!(given.cells[0].relative, r.cells[3].mean / 1000.0);
    let err = robustness::run(&opts, &one, Reference::Given(0.0), |_, _, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("reference return"), "{err}");
}
