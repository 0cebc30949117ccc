//! Every actor shipped in `models/` still loads as a controller would load it and repeats, on the
//! first episodes of its export, the fixed-point returns its export report (`.json`) recorded.

use host_trainer::export::evaluate_model;
use snn_core::{AlignedBuf, Model};
use std::path::PathBuf;

/// The shipped actors (file stem in `models/`) and the task each was trained on.
const SHIPPED: &[(&str, &str)] = &[
    ("pt-lif-idp", "InvertedDoublePendulum-v4"),
    ("pt-lif-idp-latency1", "InvertedDoublePendulum-v4"),
    ("pt-lif-idp-drops", "InvertedDoublePendulum-v4"),
    ("pt-lif-idp-faults", "InvertedDoublePendulum-v4"),
    ("pt-lif-hopper", "Hopper-v4"),
    ("pt-lif-hopper-faults", "Hopper-v4"),
    ("pt-lif-walker2d", "Walker2d-v4"),
    ("pt-lif-halfcheetah", "HalfCheetah-v4"),
    ("pt-lif-halfcheetah-i8", "HalfCheetah-v4"),
    ("pt-lif-ant", "Ant-v4"),
];
/// Episodes re-run per actor (the report's first ones: the export seeds a fresh env once).
const EPISODES: usize = 2;

#[test]
fn shipped_actors_load_and_repeat_their_recorded_fixed_point_returns() {
    let models = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models");
    for &(name, env) in SHIPPED {
        let path = models.join(format!("{name}.snn"));
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let report = path.with_extension("json");
        let report: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(&report)
                .unwrap_or_else(|e| panic!("{}: {e}", report.display())),
        )
        .unwrap();
        let recorded: Vec<f64> = report["fixed_returns"]
            .as_array()
            .unwrap_or_else(|| panic!("{name}.json has no fixed_returns"))
            .iter()
            .map(|r| r.as_f64().unwrap())
            .collect();
        assert!(recorded.len() >= EPISODES, "{name}: {recorded:?}");
        let buf = AlignedBuf::new(&bytes);
        let model = Model::from_bytes(buf.bytes()).unwrap_or_else(|e| panic!("{name}: {e:?}"));
        // The export evaluates on seed + 100; the first shipped file predates provenance (its
        // run used seed 0).
        let seed = match model.provenance() {
            Some(p) => {
                assert_eq!(p.env, env, "{name} records another task");
                p.seed
            }
            None => 0,
        };
        let returns = evaluate_model(&bytes, env, seed + 100, EPISODES)
            .unwrap_or_else(|e| panic!("{name}: {e:#}"));
        for (i, (&now, &then)) in returns.fixed_returns.iter().zip(&recorded).enumerate() {
            assert!(
                (now - then).abs() <= 1e-6 * then.abs().max(1.0),
                "{name}, episode {i}: fixed-point return {now} now, {then} when exported"
            );
        }
    }
}
