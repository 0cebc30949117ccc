//! The embedded-only firmware with the Hopper-shaped i8 model (110-256-256-30, T = 5, LIF):
//! the same bits as the host on both kernels, within issue 6's budget of 130 KB (130 000 B) of
//! flash and 8 KB (8192 B) of RAM, counting static RAM plus the painted peak stack.

use firmware_sim::bench::{HOPPER, observations, random_spec};
use firmware_sim::footprint::{footprint, peak_stack};
use firmware_sim::{Controller, Cost, HostMcu, QemuConfig, QemuMcu};
use hil_link::{Observation, Propagation};
use snn_core::WeightFormat;
use std::path::PathBuf;

const FLASH_BUDGET: u64 = 130_000;
const RAM_BUDGET: u64 = 8 * 1024;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `HIL_FIRMWARE_EMBEDDED_ELF`, else where `./scripts/setup.sh` builds it.
fn config() -> QemuConfig {
    let elf = std::env::var_os("HIL_FIRMWARE_EMBEDDED_ELF")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            root().join("firmware/target/thumbv7em-none-eabihf/embedded/hil-firmware")
        });
    QemuConfig::for_elf(elf).unwrap_or_else(|e| panic!("{e}"))
}

/// The embedded model: `firmware-sim random-model --shape hopper --weights i8` (seed 7).
fn model() -> Vec<u8> {
    let bytes = std::fs::read(root().join("firmware/models/hopper-i8.snn")).unwrap();
    let spec = random_spec(7, HOPPER).to_bytes(WeightFormat::I8).unwrap();
    assert!(
        bytes == spec,
        "firmware/models/hopper-i8.snn is not the seed-7 Hopper i8 model"
    );
    bytes
}

#[test]
fn embedded_hopper_i8_matches_the_host_bit_for_bit() {
    let bytes = model();
    let mut qemu = QemuMcu::start(&config()).unwrap_or_else(|e| panic!("{e}"));
    let mut host = HostMcu::new(&bytes);
    let status = qemu.status().unwrap();
    assert_eq!(
        status.model_crc,
        hil_link::model_crc(&bytes),
        "the ELF embeds the model"
    );
    assert_eq!(status.upload_capacity, 0);
    let mut insns = Vec::new();
    // The bench's observations (seed 7, 20 samples), so the median is comparable with its rows.
    for (i, obs) in observations(7, 20, HOPPER.obs).into_iter().enumerate() {
        for kernel in [Propagation::Event, Propagation::Dense] {
            let (got, want) = (
                qemu.bench(&obs, kernel).unwrap(),
                host.bench(&obs, kernel).unwrap(),
            );
            assert_eq!(
                (&got.action_bits, &got.spikes, &got.output_counts, got.sops),
                (
                    &want.action_bits,
                    &want.spikes,
                    &want.output_counts,
                    want.sops
                ),
                "observation {i}, {kernel:?}"
            );
            if let (Propagation::Event, Cost::Instructions(n)) = (kernel, got.cost) {
                insns.push(n);
            }
        }
        let o = Observation::Q16(heapless::Vec::from_slice(&obs).unwrap());
        assert_eq!(
            qemu.sense(1, &o).unwrap().action_bits,
            host.sense(1, &o).unwrap().action_bits
        );
    }
    insns.sort_unstable();
    eprintln!(
        "embedded Hopper i8, event kernel: median {} insns per inference",
        insns[10]
    );
}

#[test]
fn embedded_hopper_i8_fits_130_kb_flash_and_8_kb_ram() {
    model();
    let config = config();
    let f = footprint(&config.elf).unwrap();
    let stack = peak_stack(&config).unwrap_or_else(|e| panic!("{e}"));
    let ram = f.ram() + stack;
    eprintln!(
        "embedded Hopper i8: flash {} B (.text {}, .rodata {}, .data {}), RAM {ram} B (.bss {}, stack {stack})",
        f.flash(),
        f.text,
        f.rodata,
        f.data,
        f.bss
    );
    assert!(
        f.flash() <= FLASH_BUDGET,
        "flash {} B > {FLASH_BUDGET} B",
        f.flash()
    );
    assert!(ram <= RAM_BUDGET, "RAM {ram} B > {RAM_BUDGET} B");
}
