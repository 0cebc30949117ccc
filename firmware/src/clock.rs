//! Core-clock ticks for timing inferences: the DWT cycle counter where the core has one that
//! counts, SysTick otherwise.
//!
//! QEMU does not emulate DWT CYCCNT (its registers read as zero), but its SysTick runs on the
//! virtual clock: under `-icount shift=0` one tick of the 25 MHz mps2 core clock is exactly 40
//! instructions. On a real Cortex-M4 the cycle counter counts core cycles, and so does SysTick.

use core::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::{DCB, DWT, SYST};
use cortex_m_rt::exception;
use hil_link::TickSource;

const RELOAD: u32 = 0x00FF_FFFF;
static WRAPS: AtomicU32 = AtomicU32::new(0);
static CYCLE_COUNTER: AtomicBool = AtomicBool::new(false);
static CORE_HZ: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// Starts SysTick free-running from the core clock (`core_hz`) and, where it counts, the DWT
/// cycle counter; [`source`] tells which one [`now`] reads.
pub fn start(mut syst: SYST, dcb: &mut DCB, dwt: &mut DWT, core_hz: u32) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(RELOAD);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
    CORE_HZ.store(core_hz, Ordering::Relaxed);
    if DWT::has_cycle_counter() {
        dcb.enable_trace();
        DWT::unlock();
        dwt.enable_cycle_counter();
        let before = DWT::cycle_count();
        cortex_m::asm::delay(64);
        // A counter that reads the same after 64 cycles is not there (QEMU reads it as zero).
        CYCLE_COUNTER.store(DWT::cycle_count() != before, Ordering::Relaxed);
    }
}

/// The timer [`now`] reads.
pub fn source() -> TickSource {
    if CYCLE_COUNTER.load(Ordering::Relaxed) {
        TickSource::CycleCounter
    } else {
        TickSource::SysTick
    }
}

/// The core clock given to [`start`], in Hz.
pub fn core_hz() -> u32 {
    CORE_HZ.load(Ordering::Relaxed)
}

/// A point in time, for [`Instant::elapsed`].
#[derive(Clone, Copy)]
pub struct Instant(u64);

/// Now, on the timer of [`source`].
pub fn now() -> Instant {
    if CYCLE_COUNTER.load(Ordering::Relaxed) {
        Instant(DWT::cycle_count() as u64)
    } else {
        Instant(systick_ticks())
    }
}

impl Instant {
    /// Ticks since `self` (the 32-bit cycle counter wraps after 2^32 cycles, far longer than any
    /// inference, so the wrapping difference is exact).
    pub fn elapsed(self) -> u64 {
        let Instant(then) = now();
        if CYCLE_COUNTER.load(Ordering::Relaxed) {
            (then as u32).wrapping_sub(self.0 as u32) as u64
        } else {
            then - self.0
        }
    }
}

/// SysTick ticks since [`start`] (monotonic), extended past the 24-bit counter by the wraps.
fn systick_ticks() -> u64 {
    loop {
        let before = WRAPS.load(Ordering::Relaxed);
        let current = SYST::get_current();
        // A wrap between the two loads would pair the new count with the old wrap total.
        if WRAPS.load(Ordering::Relaxed) == before {
            return ((before as u64) << 24) + (RELOAD - current) as u64;
        }
    }
}
