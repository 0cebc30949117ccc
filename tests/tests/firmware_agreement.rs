//! The in-process backend and the QEMU firmware give the same bits on the same observations.

use firmware_sim::{Controller, Cost, HostMcu, QemuConfig, QemuMcu};
use hil_link::Observation;
use std::path::PathBuf;

fn start() -> QemuMcu {
    let config = QemuConfig::locate().unwrap_or_else(|e| panic!("{e}"));
    QemuMcu::start(&config).unwrap_or_else(|e| panic!("starting the firmware under QEMU: {e}"))
}

/// A deterministic observation sequence wandering over ±3 (the range of MuJoCo states).
fn trajectory(steps: usize, dim: usize) -> Vec<Vec<i32>> {
    let mut state = 0x2545_f491_u32;
    (0..steps)
        .map(|_| {
            (0..dim)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 17;
                    state ^= state << 5;
                    (state as i32) % (3 << 16)
                })
                .collect()
        })
        .collect()
}

#[test]
fn host_and_qemu_agree_on_an_observation_sequence() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../snn-core/tests/golden");
    let mut qemu = start();
    for name in ["dn_i16", "lif_i8"] {
        let model = std::fs::read(dir.join(format!("{name}.snn"))).unwrap();
        qemu.load_model(&model).unwrap();
        let mut host = HostMcu::new(&model);
        assert_eq!(
            host.status().unwrap().model_crc,
            qemu.status().unwrap().model_crc
        );
        for (t, obs) in trajectory(60, 4).into_iter().enumerate() {
            let q16 = Observation::Q16(heapless::Vec::from_slice(&obs).unwrap());
            // The same reading through a 12-bit ADC spanning ±4.
            let counts = obs
                .iter()
                .map(|&x| hil_link::adc::from_q16(x, 12, 4 << 16).unwrap())
                .collect();
            let adc = Observation::Adc {
                bits: 12,
                full_scale: 4 << 16,
                counts,
            };
            for o in [&q16, &adc] {
                let (a, b) = (host.sense(1, o).unwrap(), qemu.sense(1, o).unwrap());
                assert_eq!(
                    (&a.action_bits, &a.spikes, a.sops),
                    (&b.action_bits, &b.spikes, b.sops),
                    "{name} step {t}"
                );
                assert!(matches!(a.cost, Cost::HostNanos(_)));
                let Cost::Instructions(n) = b.cost else {
                    panic!("QEMU reports instructions");
                };
                assert!(n > 0 && n.is_multiple_of(40), "{n} instructions");
            }
        }
    }
}
