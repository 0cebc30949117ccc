//! The shipped fault-aware InvertedDoublePendulum actors: each records the loop it was trained
//! for (format version 4), keeps at least 9000 in that loop without its lost frames, corruptions
//! and noise (its latency kept), and in the full loop either meets issue 14's goal of 9000 or,
//! where the training budget did not reach it (docs/RESULTS.md), still returns several times what
//! the nominal actor returns there. On the host controller (bit-identical to the QEMU firmware,
//! `loop_agreement.rs`), over a short evaluation.

use firmware_sim::report::{self, Backend, RunOptions};
use loop_conditions::FaultConfig;
use std::path::{Path, PathBuf};

/// Episodes run (seeds 0..EPISODES); a good actor runs the full 1000 steps each.
const EPISODES: usize = 3;
/// The goal of issue 14, which the recorded 10-episode QEMU returns are measured against.
const FLOOR: f64 = 9000.0;

/// What a shipped actor must keep in its full loop.
enum InLoop {
    /// The goal: at least [`FLOOR`].
    Goal,
    /// At least this many times the nominal actor's return in the same loop on the same seeds.
    TimesNominal(f64),
}

/// The shipped fault-aware actors (`models/pt-lif-idp-NAME.snn`).
const SHIPPED: &[(&str, InLoop)] = &[
    ("latency1", InLoop::Goal),
    ("drops", InLoop::TimesNominal(5.0)),
    ("faults", InLoop::TimesNominal(5.0)),
];

fn model(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../models/{name}.snn"))
}

fn mean_return(path: &Path, latency: usize, faults: FaultConfig) -> (f64, Vec<f64>) {
    let opts = RunOptions {
        env: Some("InvertedDoublePendulum-v4".into()),
        episodes: EPISODES,
        latency,
        faults,
        ..RunOptions::new(path, Backend::Host)
    };
    let r = report::run(&opts).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (
        r.hil_mean,
        r.episodes.iter().map(|e| e.hil_return).collect(),
    )
}

#[test]
fn hil_fault_aware_idp_actors_keep_their_return_in_their_loop() {
    for (name, in_loop) in SHIPPED {
        let path = model(&format!("pt-lif-idp-{name}"));
        let bytes = std::fs::read(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (see docs/RESULTS.md, issue 14)", path.display()));
        let buf = snn_core::AlignedBuf::new(&bytes);
        let c = buf.model().expect("a valid model").control;
        assert_eq!((c.obs_bits, c.act_bits), (12, 12), "{name}");
        // One command of history per period of delay, and at least the held one where frames
        // can be lost (loop_conditions::LoopConditions::history).
        let lossy = c.drop_rate > 0.0 || c.corrupt_rate > 0.0;
        assert_eq!(
            c.history,
            c.latency.max(lossy as u8),
            "{name}: command history"
        );
        let latency = c.latency as usize;
        let faults = FaultConfig {
            noise: c.noise as f64,
            drop_rate: c.drop_rate as f64,
            corrupt_rate: c.corrupt_rate as f64,
        };
        let (clean, per) = mean_return(&path, latency, FaultConfig::default());
        assert!(
            clean >= FLOOR,
            "{name}: {clean:.1} at latency {latency} without faults < {FLOOR}; per episode {per:?}"
        );
        let (faulty, per) = mean_return(&path, latency, faults);
        match in_loop {
            InLoop::Goal => assert!(
                faulty >= FLOOR,
                "{name}: {faulty:.1} in its loop < {FLOOR}; per episode {per:?}"
            ),
            InLoop::TimesNominal(k) => {
                let (nominal, _) = mean_return(&model("pt-lif-idp"), latency, faults);
                assert!(
                    faulty >= k * nominal,
                    "{name}: {faulty:.1} in its loop, not {k}x the nominal actor's {nominal:.1}; \
                     per episode {per:?}"
                );
            }
        }
    }
}
