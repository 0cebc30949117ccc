//! The shipped fault-aware InvertedDoublePendulum actors: each records the loop it was trained
//! for (format version 4) and still returns at least 9000 in that loop on the host controller
//! (bit-identical to the QEMU firmware, `loop_agreement.rs`) over a short evaluation.

use firmware_sim::report::{self, Backend, RunOptions};
use loop_conditions::FaultConfig;
use std::path::PathBuf;

/// Episodes run (seeds 0..EPISODES); a good actor runs the full 1000 steps each.
const EPISODES: usize = 2;
/// The fault-aware actors shipped so far (drops and faults join when their runs reach the goal,
/// docs/RESULTS.md, issue 14).
const SHIPPED: &[&str] = &["latency1"];
/// The goal of issue 14, which the recorded 10-episode QEMU returns meet.
const FLOOR: f64 = 9000.0;

#[test]
fn hil_fault_aware_idp_actors_keep_their_return_in_their_loop() {
    for name in SHIPPED {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../models/pt-lif-idp-{name}.snn"));
        let bytes = std::fs::read(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (see docs/RESULTS.md, issue 14)", path.display()));
        let buf = snn_core::AlignedBuf::new(&bytes);
        let model = buf.model().expect("a valid model");
        let c = model.control;
        assert_eq!((c.obs_bits, c.act_bits), (12, 12), "{name}");
        assert_eq!(
            c.history, c.latency,
            "{name}: one command of history per period of delay"
        );
        let opts = RunOptions {
            episodes: EPISODES,
            latency: c.latency as usize,
            faults: FaultConfig {
                noise: c.noise as f64,
                drop_rate: c.drop_rate as f64,
                corrupt_rate: c.corrupt_rate as f64,
            },
            ..RunOptions::new(&path, Backend::Host)
        };
        let r = report::run(&opts).unwrap_or_else(|e| panic!("{name}: {e}"));
        let per_episode: Vec<_> = r.episodes.iter().map(|e| (e.seed, e.hil_return)).collect();
        assert!(
            r.hil_mean >= FLOOR,
            "{name}: HIL mean return {:.1} in its loop < {FLOOR}; (seed, return): {per_episode:?}",
            r.hil_mean
        );
    }
}
