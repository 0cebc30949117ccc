//! Cortex-M4F firmware for mps2-an386: the snn-core fixed-point actor behind the hil-link
//! protocol.
//!
//! Boots, loads the model embedded at build time (`SNN_MODEL`, see actor/build.rs) and serves
//! requests over one of two links, chosen at run time:
//! - the semihosting FIFOs `to-mcu.fifo` / `from-mcu.fifo`, where QEMU's working directory has
//!   them, until the host closes them; then it prints its peak stack use (see [`stack`]) and
//!   exits QEMU;
//! - otherwise UART0 at 115200 baud (QEMU's first `-serial`, e.g. `-serial pty`), for ever, as
//!   on a board.
//!
//! Features: `dsp` selects snn-core's packed i16 event kernel; `embedded-only` is a deployed
//! controller's footprint: the model compiled in (no parser, no upload buffer), a static
//! workspace and link buffers sized for it, 32 interrupt vectors and a panic handler that
//! formats nothing.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
use hil_firmware::transport::{SemihostingError, SemihostingFifo, Transport};
use hil_firmware::uart::{CmsdkUart, MPS2_UART_HZ, MPS2_UART0};
use hil_firmware::{clock, server, stack};
// The default build reports panics over semihosting; that pulls in core::fmt (about 10 KB of
// flash), which the embedded-only build leaves out.
#[cfg(not(feature = "embedded-only"))]
use panic_semihosting as _;

/// The UART link's baud rate (QEMU's pty ignores it; a real CMSDK UART needs it).
const BAUD: u32 = 115_200;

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
    halt(EXIT_FAILURE)
}

#[entry]
fn main() -> ! {
    stack::paint();
    if let Some(mut p) = cortex_m::Peripherals::take() {
        clock::start(p.SYST, &mut p.DCB, &mut p.DWT, MPS2_UART_HZ);
    }
    let link = match SemihostingFifo::open(c"to-mcu.fifo", c"from-mcu.fifo") {
        Ok(fifo) => HostLink::Fifo(fifo),
        // No FIFOs in QEMU's working directory: the host is on the UART, as with a board.
        // SAFETY: UART0 is mps2-an386's, and nothing else in this firmware touches it.
        Err(SemihostingError::Open) => {
            HostLink::Uart(unsafe { CmsdkUart::new(MPS2_UART0, MPS2_UART_HZ, BAUD) })
        }
        Err(_) => halt(EXIT_FAILURE),
    };
    // Returns only when the host has closed the FIFOs (a UART never closes): the normal way to
    // stop under QEMU.
    let _closed = serve(link);
    stack::report();
    halt(EXIT_SUCCESS)
}

/// Exits QEMU with `status`; a board without a debugger halts.
fn halt(status: debug::ExitStatus) -> ! {
    debug::exit(status);
    loop {
        cortex_m::asm::wfi();
    }
}

/// The link chosen at boot. One type rather than `serve` per transport: the server code is then
/// in flash once (about 1.9 KB less for the embedded-only build).
enum HostLink {
    Fifo(SemihostingFifo),
    Uart(CmsdkUart),
}

impl Transport for HostLink {
    type Error = SemihostingError;

    fn read(&mut self, buf: &mut [u8]) -> Result<usize, SemihostingError> {
        match self {
            HostLink::Fifo(f) => f.read(buf),
            HostLink::Uart(u) => Ok(u.read(buf).unwrap_or_else(|e| match e {})),
        }
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), SemihostingError> {
        match self {
            HostLink::Fifo(f) => f.write_all(bytes),
            HostLink::Uart(u) => {
                u.write_all(bytes).unwrap_or_else(|e| match e {});
                Ok(())
            }
        }
    }
}

/// Serves requests over `transport` until it fails; returns that error.
fn serve(transport: HostLink) -> SemihostingError {
    let builtin = hil_firmware_actor::builtin();
    #[cfg(not(feature = "embedded-only"))]
    let upload = {
        let upload = &raw mut UPLOAD;
        // SAFETY: `serve` runs once (each link above never returns to start another) and is the
        // only code that names UPLOAD, so this is the sole reference to it.
        unsafe { &mut (*upload).0 }
    };
    #[cfg(not(feature = "embedded-only"))]
    let mut ws = hil_firmware_actor::Ws::new();
    #[cfg(not(feature = "embedded-only"))]
    let ws = &mut ws;
    #[cfg(feature = "embedded-only")]
    let ws = {
        let ws = &raw mut WORKSPACE;
        // SAFETY: as for UPLOAD, `serve` holds the only reference to WORKSPACE.
        unsafe { &mut *ws }
    };
    let mut link = server::Link::<_, FRAME, READ>::new(transport);
    #[cfg(not(feature = "embedded-only"))]
    return server::run(&mut link, builtin, upload, ws);
    #[cfg(feature = "embedded-only")]
    return server::run_compiled(&mut link, &hil_firmware_actor::MODEL, builtin, ws);
}
