//! Cortex-M4F firmware: the snn-core fixed-point actor behind the hil-link protocol.
//!
//! Boots, opens the semihosting FIFO link (`to-mcu.fifo` / `from-mcu.fifo` in QEMU's working
//! directory), loads the model embedded at build time (`SNN_MODEL`, see build.rs) and serves
//! requests until the host closes the link, then exits QEMU.
//!
//! Features: `dsp` selects snn-core's packed i16 event kernel; `embedded-only` drops the upload
//! buffer and sizes a static workspace for the embedded model (a deployed controller's footprint).
#![no_std]
#![no_main]

mod server;
mod ticks;
mod transport;

use cortex_m_rt::entry;
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
// The default build reports panics over semihosting; that pulls in core::fmt (about 10 KB of
// flash), which the embedded-only build leaves out.
#[cfg(not(feature = "embedded-only"))]
use panic_semihosting as _;
use transport::SemihostingFifo;

/// Largest model an upload may send (an Ant-shaped 256-256 i16 model is about 320 KB).
#[cfg(not(feature = "embedded-only"))]
const UPLOAD_CAPACITY: usize = 1 << 20;

#[cfg(not(feature = "embedded-only"))]
static mut UPLOAD: snn_core::Aligned<UPLOAD_CAPACITY> = snn_core::Aligned([0; UPLOAD_CAPACITY]);

/// Longest frame (the protocol's maximum, so uploads fit) and transport read size.
#[cfg(not(feature = "embedded-only"))]
const FRAME: usize = hil_link::MAX_FRAME;
#[cfg(not(feature = "embedded-only"))]
const READ: usize = 512;
/// Without uploads every request and reply of a Hopper/Ant-sized model fits in 256 bytes.
#[cfg(feature = "embedded-only")]
const FRAME: usize = 256;
#[cfg(feature = "embedded-only")]
const READ: usize = 64;

/// Capacities of the embedded model, written by build.rs.
#[cfg(feature = "embedded-only")]
mod dims {
    include!(concat!(env!("OUT_DIR"), "/model_dims.rs"));
}

/// The workspace: exactly the embedded model's size, in `.bss` so the footprint shows it.
#[cfg(feature = "embedded-only")]
static mut WORKSPACE: snn_core::Workspace<snn_core::FixedPath, { dims::STATE }, { dims::WIDTH }> =
    snn_core::Workspace::new();

/// Ends the program without formatting anything: QEMU exits with a failure code, a board halts.
#[cfg(feature = "embedded-only")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    debug::exit(EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

#[entry]
fn main() -> ! {
    let builtin = snn_core::include_model!(concat!(env!("OUT_DIR"), "/model.snn"));
    #[cfg(not(feature = "embedded-only"))]
    let upload = {
        let upload = &raw mut UPLOAD;
        // SAFETY: `main` runs once and is the only code that names UPLOAD, so this is the sole
        // reference to it for the program's lifetime.
        unsafe { &mut (*upload).0 }
    };
    // No buffer: every upload is refused as too large for capacity 0.
    #[cfg(feature = "embedded-only")]
    let upload: &mut [u8] = &mut [];
    if let Some(p) = cortex_m::Peripherals::take() {
        ticks::start(p.SYST);
    }
    #[cfg(not(feature = "embedded-only"))]
    let mut ws = hil_link::ControllerWorkspace::new();
    #[cfg(not(feature = "embedded-only"))]
    let ws = &mut ws;
    #[cfg(feature = "embedded-only")]
    let ws = {
        let ws = &raw mut WORKSPACE;
        // SAFETY: as for UPLOAD, `main` holds the only reference to WORKSPACE.
        unsafe { &mut *ws }
    };
    match SemihostingFifo::open(c"to-mcu.fifo", c"from-mcu.fifo") {
        Ok(fifo) => {
            let mut link = server::Link::<_, FRAME, READ>::new(fifo);
            // Returns only when the host has closed the link: the normal way to stop.
            let _closed = server::run(&mut link, builtin, upload, ws);
            debug::exit(EXIT_SUCCESS);
        }
        Err(_) => debug::exit(EXIT_FAILURE),
    }
    loop {
        cortex_m::asm::wfi();
    }
}
