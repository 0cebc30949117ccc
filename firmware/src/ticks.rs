//! Elapsed SysTick ticks, extended past the 24-bit counter by counting wraps in the exception.
//!
//! QEMU does not emulate DWT CYCCNT, but its SysTick runs on the virtual clock: under
//! `-icount shift=0` one tick of the 25 MHz mps2 core clock is exactly 40 instructions. On a real
//! board the same ticks are core cycles.

use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::exception;

const RELOAD: u32 = 0x00FF_FFFF;
static WRAPS: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// Starts SysTick free-running from the core clock with the wrap interrupt enabled.
pub fn start(mut syst: SYST) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(RELOAD);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
}

/// Ticks since [`start`] (monotonic).
pub fn now() -> u64 {
    loop {
        let before = WRAPS.load(Ordering::Relaxed);
        let current = SYST::get_current();
        // A wrap between the two loads would pair the new count with the old wrap total.
        if WRAPS.load(Ordering::Relaxed) == before {
            return ((before as u64) << 24) + (RELOAD - current) as u64;
        }
    }
}
