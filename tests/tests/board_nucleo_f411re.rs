//! The Nucleo-F411RE board image (firmware/boards/nucleo-f411re) with the Hopper i8 model fits
//! the STM32F411RE (512 KiB flash, 128 KiB RAM) and stays within 4 KiB of flash of issue 6's
//! 130 KB budget for the mps2-an386 embedded-only build of the same model and server: the HAL's
//! clock, GPIO and USART set-up and the F411's 86 device vectors are all a board may add.
//!
//! Nothing here runs the image (no QEMU machine models the F411); the server code it links is the
//! one `firmware_embedded.rs` runs on mps2-an386, where its stack is measured too.

use firmware_sim::footprint::footprint;
use std::path::PathBuf;

const DEVICE_FLASH: u64 = 512 * 1024;
const DEVICE_RAM: u64 = 128 * 1024;
const FLASH_BUDGET: u64 = 130_000 + 4 * 1024;
/// Static RAM only: the mps2 build's 8 KB budget covers its static RAM plus the painted stack.
const RAM_BUDGET: u64 = 8 * 1024;

const BUILD: &str = "cd firmware/boards/nucleo-f411re && \
                     SNN_MODEL=models/hopper-i8.snn cargo build --profile embedded";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn elf() -> PathBuf {
    let elf = root()
        .join("firmware/boards/nucleo-f411re/target/thumbv7em-none-eabihf/embedded/nucleo-f411re");
    assert!(
        elf.is_file(),
        "{} is missing: build it with `{BUILD}` (./scripts/setup.sh does)",
        elf.display()
    );
    elf
}

#[test]
fn nucleo_f411re_image_embeds_the_hopper_i8_model() {
    let model = std::fs::read(root().join("firmware/models/hopper-i8.snn")).unwrap();
    let image = std::fs::read(elf()).unwrap();
    assert!(
        image.windows(model.len()).any(|w| w == model),
        "the board image does not embed firmware/models/hopper-i8.snn: rebuild it with `{BUILD}`"
    );
}

#[test]
fn nucleo_f411re_image_fits_the_board_and_its_budget() {
    let f = footprint(&elf()).unwrap();
    eprintln!(
        "Nucleo-F411RE, Hopper i8: flash {} B (.text {}, .rodata {}, .data {}), static RAM {} B \
         (.data {}, .bss {})",
        f.flash(),
        f.text,
        f.rodata,
        f.data,
        f.ram(),
        f.data,
        f.bss
    );
    assert!(
        f.flash() <= DEVICE_FLASH,
        "flash {} B > the F411RE's {DEVICE_FLASH} B",
        f.flash()
    );
    assert!(
        f.ram() <= DEVICE_RAM,
        "static RAM {} B > the F411RE's {DEVICE_RAM} B",
        f.ram()
    );
    assert!(
        f.flash() <= FLASH_BUDGET,
        "flash {} B > {FLASH_BUDGET} B",
        f.flash()
    );
    assert!(
        f.ram() <= RAM_BUDGET,
        "static RAM {} B > {RAM_BUDGET} B",
        f.ram()
    );
}
