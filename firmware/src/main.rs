//! Cortex-M4F firmware: the snn-core fixed-point actor behind the hil-link protocol.
//!
//! Boots, opens the semihosting FIFO link (`to-mcu.fifo` / `from-mcu.fifo` in QEMU's working
//! directory), loads the model embedded at build time (`SNN_MODEL`, see actor/build.rs) and
//! serves requests until the host closes the link, then prints its peak stack use (see
//! [`stack`]) and exits QEMU.
//!
//! Features: `dsp` selects snn-core's packed i16 event kernel; `embedded-only` is a deployed
//! controller's footprint: the model compiled in (no parser, no upload buffer), a static
//! workspace and link buffers sized for it, 32 interrupt vectors and a panic handler that
//! formats nothing.
#![no_std]
#![no_main]

mod server;
mod stack;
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
/// Without uploads, the longest request or reply of the embedded model's sizes.
#[cfg(feature = "embedded-only")]
const FRAME: usize = {
    use hil_firmware_actor::{ACT, OBS, OUTPUTS, POPULATIONS};
    hil_link::wire::link_capacity(OBS, ACT, POPULATIONS, OUTPUTS)
};
#[cfg(feature = "embedded-only")]
const READ: usize = 64;

/// The workspace: exactly the embedded model's size, in `.bss` so the footprint shows it.
#[cfg(feature = "embedded-only")]
static mut WORKSPACE: hil_firmware_actor::Ws = hil_firmware_actor::Ws::new();

/// The device interrupts of mps2-an386 (32, none of them used): cortex-m-rt would otherwise
/// reserve all 240 that ARMv7-M allows, 832 bytes of flash more.
#[cfg(feature = "embedded-only")]
#[unsafe(link_section = ".vector_table.interrupts")]
#[unsafe(no_mangle)]
static __INTERRUPTS: [unsafe extern "C" fn(); 32] = [DefaultHandler; 32];

#[cfg(feature = "embedded-only")]
unsafe extern "C" {
    /// cortex-m-rt's handler for every exception and interrupt without one of its own.
    fn DefaultHandler();
}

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
    stack::paint();
    let builtin = hil_firmware_actor::builtin();
    #[cfg(not(feature = "embedded-only"))]
    let upload = {
        let upload = &raw mut UPLOAD;
        // SAFETY: `main` runs once and is the only code that names UPLOAD, so this is the sole
        // reference to it for the program's lifetime.
        unsafe { &mut (*upload).0 }
    };
    if let Some(p) = cortex_m::Peripherals::take() {
        ticks::start(p.SYST);
    }
    #[cfg(not(feature = "embedded-only"))]
    let mut ws = hil_firmware_actor::Ws::new();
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
            #[cfg(not(feature = "embedded-only"))]
            let _closed = server::run(&mut link, builtin, upload, ws);
            #[cfg(feature = "embedded-only")]
            let _closed = server::run_compiled(&mut link, &hil_firmware_actor::MODEL, builtin, ws);
            stack::report();
            debug::exit(EXIT_SUCCESS);
        }
        Err(_) => debug::exit(EXIT_FAILURE),
    }
    loop {
        cortex_m::asm::wfi();
    }
}
