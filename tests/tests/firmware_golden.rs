//! The QEMU firmware reproduces snn-core's golden vectors bit for bit, on both kernels.
//!
//! One firmware instance serves all the golden models: lif_i16 (format version 1) is embedded at
//! build time, the others are uploaded over the link, lif_i16_v2 as a version-2 file and the
//! baselines' architectures (mdc_i16, ilc_i16, mem_i8) as version-3 files, hist_i16 (a command
//! history) as a version-4 file.

use firmware_sim::{Controller, QemuConfig, QemuMcu};
use hil_link::{McuState, Observation, Propagation};
use serde_json::Value;
use std::path::PathBuf;

fn golden(name: &str) -> (Vec<u8>, Vec<Value>) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../snn-core/tests/golden");
    let model = std::fs::read(dir.join(format!("{name}.snn"))).unwrap();
    // lif_i16_v2 is lif_i16 with a provenance record, so it has lif_i16's vectors.
    let json = std::fs::read_to_string(dir.join(format!("{}.json", name.trim_end_matches("_v2"))))
        .unwrap();
    let Value::Array(cases) = serde_json::from_str(&json).unwrap() else {
        panic!("{name}.json is not an array");
    };
    (model, cases)
}

fn ints<T: TryFrom<i64>>(v: &Value) -> Vec<T> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| T::try_from(x.as_i64().unwrap()).ok().unwrap())
        .collect()
}

fn start() -> QemuMcu {
    let config = QemuConfig::locate().unwrap_or_else(|e| panic!("{e}"));
    QemuMcu::start(&config).unwrap_or_else(|e| panic!("starting the firmware under QEMU: {e}"))
}

/// Every case through `Bench` on both kernels and, for models without a command history (whose
/// sensor frame is the whole input), through `Sense` too.
fn check(mcu: &mut QemuMcu, name: &str, cases: &[Value]) {
    let sensor_dim = mcu.status().unwrap().obs_dim as usize;
    for (i, case) in cases.iter().enumerate() {
        let obs: Vec<i32> = ints(&case["obs_bits"]);
        for kernel in [Propagation::Event, Propagation::Dense] {
            let got = mcu.bench(&obs, kernel).unwrap();
            let what = format!("{name} case {i} {kernel:?}");
            assert_eq!(
                got.action_bits,
                ints::<i32>(&case["action_bits"]),
                "{what}: action"
            );
            assert_eq!(got.spikes, ints::<u32>(&case["spikes"]), "{what}: spikes");
            assert_eq!(
                got.output_counts,
                ints::<u8>(&case["output_counts"]),
                "{what}: output counts"
            );
            assert_eq!(got.sops, case["sops"].as_u64().unwrap(), "{what}: sops");
        }
        if obs.len() != sensor_dim {
            continue;
        }
        // The control-loop frame runs the same inference.
        let step = mcu
            .sense(
                1,
                &Observation::Q16(heapless::Vec::from_slice(&obs).unwrap()),
            )
            .unwrap();
        assert_eq!(
            step.action_bits,
            ints::<i32>(&case["action_bits"]),
            "{name} case {i}: sense"
        );
    }
}

#[test]
fn firmware_matches_golden_vectors_of_every_model() {
    let mut mcu = start();
    let (builtin, cases) = golden("lif_i16");
    let status = mcu.status().unwrap();
    assert_eq!(status.state, McuState::Ready);
    assert_eq!(
        status.model_crc,
        hil_link::model_crc(&builtin),
        "the ELF embeds lif_i16"
    );
    check(&mut mcu, "lif_i16 (embedded)", &cases);
    // Then the others, the version-3 models (the baselines' architectures: current encoder,
    // intra-layer connections, membrane decoders) and the version-4 one (a command history).
    for name in [
        "clif_i16", "dn_i16", "lif_i8", "lif_i16", "mdc_i16", "ilc_i16", "mem_i8", "hist_i16",
    ] {
        let (model, cases) = golden(name);
        let status = mcu.load_model(&model).unwrap();
        assert_eq!(
            (status.state, status.model_crc, status.model_len),
            (
                McuState::Ready,
                hil_link::model_crc(&model),
                model.len() as u32
            )
        );
        check(&mut mcu, name, &cases);
    }
    // A version-2 file with a provenance record (the others are version 1) runs alike.
    let (v2, cases) = golden("lif_i16_v2");
    let status = mcu.load_model(&v2).unwrap();
    assert_eq!(
        (status.state, status.model_crc),
        (McuState::Ready, hil_link::model_crc(&v2))
    );
    check(&mut mcu, "lif_i16_v2", &cases);
    assert_eq!(mcu.stats().rejected_replies, 0);
}
