//! The shipped PT-LIF InvertedDoublePendulum actor keeps its float return through the loop.

use firmware_sim::report::{self, Backend, RunOptions};
use std::path::PathBuf;

/// Episodes compared (seeds 0..EPISODES); a good actor runs the full 1000 steps each.
const EPISODES: usize = 3;
/// The float actor's mean return must stay at this: the shipped actor returns about 9349, so a
/// broken float path (or model) cannot pass with an equally broken loop.
const FLOAT_FLOOR: f64 = 9000.0;

#[test]
fn hil_pt_lif_idp_fixed_point_return_is_within_2_percent_of_float() {
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/pt-lif-idp.snn");
    assert!(
        model.is_file(),
        "{} is missing: export the shipped PT-LIF IDP actor with \
         `cargo run --release -p host-trainer -- export --run runs/idp-pt-lif-s0 \
         --out models/pt-lif-idp.snn --quant i16`",
        model.display()
    );
    // Default quantisation (12-bit ADC, 12-bit PWM), no faults, host backend (bit-identical to
    // the firmware, see hil_loop.rs). The file is format version 1, which records no task.
    let opts = RunOptions {
        env: Some("InvertedDoublePendulum-v4".to_owned()),
        episodes: EPISODES,
        seed: 0,
        ..RunOptions::new(&model, Backend::Host)
    };
    let r = report::run(&opts).unwrap_or_else(|e| panic!("{e}"));
    let per_episode: Vec<_> = r
        .episodes
        .iter()
        .map(|e| (e.seed, e.hil_return, e.float_return))
        .collect();
    assert!(
        r.float_mean >= FLOAT_FLOOR,
        "float mean return {:.1} < {FLOAT_FLOOR}; (seed, HIL, float): {per_episode:?}",
        r.float_mean
    );
    assert!(
        r.relative_difference.abs() <= 0.02,
        "HIL mean return {:.1} vs float {:.1} ({:+.2} %); (seed, HIL, float): {per_episode:?}",
        r.hil_mean,
        r.float_mean,
        100.0 * r.relative_difference
    );
}
