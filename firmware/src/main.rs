//! Cortex-M4F firmware: the snn-core fixed-point actor behind the hil-link protocol.
//!
//! Boots, opens the semihosting FIFO link (`to-mcu.fifo` / `from-mcu.fifo` in QEMU's working
//! directory), loads the model embedded at build time (`SNN_MODEL`, see build.rs) and serves
//! requests until the host closes the link, then exits QEMU.
#![no_std]
#![no_main]

mod server;
mod ticks;
mod transport;

use cortex_m_rt::entry;
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
use panic_semihosting as _;
use snn_core::Aligned;
use transport::SemihostingFifo;

/// Largest model an upload may send (an Ant-shaped 256-256 i16 model is about 320 KB).
const UPLOAD_CAPACITY: usize = 1 << 20;

static mut UPLOAD: Aligned<UPLOAD_CAPACITY> = Aligned([0; UPLOAD_CAPACITY]);

#[entry]
fn main() -> ! {
    let builtin = snn_core::include_model!(concat!(env!("OUT_DIR"), "/model.snn"));
    // SAFETY: `main` runs once and is the only code that names UPLOAD, so this is the sole
    // reference to it for the program's lifetime.
    let upload = &raw mut UPLOAD;
    let upload = unsafe { &mut (*upload).0 };
    if let Some(p) = cortex_m::Peripherals::take() {
        ticks::start(p.SYST);
    }
    let mut ws = hil_link::ControllerWorkspace::new();
    match SemihostingFifo::open(c"to-mcu.fifo", c"from-mcu.fifo") {
        Ok(fifo) => {
            let mut link = server::Link::new(fifo);
            // Returns only when the host has closed the link: the normal way to stop.
            let _closed = server::run(&mut link, builtin, upload, &mut ws);
            debug::exit(EXIT_SUCCESS);
        }
        Err(_) => debug::exit(EXIT_FAILURE),
    }
    loop {
        cortex_m::asm::wfi();
    }
}
