//! Peak stack use, measured by painting: the unused stack is filled with a pattern at boot, and
//! the lowest word that no longer holds it marks the deepest the stack (exception frames
//! included) has reached. A function that happened to store the pattern itself at the deepest
//! point would be under-counted by at most that word's distance to the next changed one.

use cortex_m_semihosting::syscall1;

/// The paint: odd, not a plausible address, length or small integer.
const PAINT: u32 = 0xcdcd_cdcd;
/// How far below the top of RAM the stack is painted (the default build needs about 60 KB).
const WINDOW: usize = 256 * 1024;

unsafe extern "C" {
    /// Initial stack pointer (top of RAM), from cortex-m-rt's linker script.
    static _stack_start: u32;
    /// End of `.bss`/`.uninit`, the lowest address the stack could grow down to.
    static __sheap: u32;
}

fn top() -> usize {
    &raw const _stack_start as usize
}

fn bottom() -> usize {
    (&raw const __sheap as usize).max(top() - WINDOW)
}

/// Paints from the bottom of the window up to the current stack pointer.
///
/// Inlined, so that it runs in the caller's frame and writes nothing the caller still uses.
#[inline(always)]
pub fn paint() {
    let sp = cortex_m::register::msp::read() as usize;
    let mut p = bottom();
    while p < sp {
        // SAFETY: [bottom, sp) is RAM below the live stack and above every static.
        unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
}

/// Bytes of stack used so far at most (the whole window if the paint is gone entirely).
pub fn peak() -> usize {
    let mut p = bottom();
    // SAFETY: reads of RAM inside the painted window.
    while p < top() && unsafe { core::ptr::read_volatile(p as *const u32) } == PAINT {
        p += 4;
    }
    top() - p
}

/// Writes `stack high-water: N B` to the semihosting console.
pub fn report() {
    const PREFIX: &[u8] = b"stack high-water: ";
    let peak = peak();
    let mut digits = 1;
    while peak / 10usize.pow(digits) > 0 {
        digits += 1;
    }
    let end = PREFIX.len() + digits as usize;
    // Room for the prefix, 10 digits, " B\n" and the NUL, which the zeroed tail provides.
    let mut line = [0u8; 40];
    line[..PREFIX.len()].copy_from_slice(PREFIX);
    let mut n = peak;
    for d in line[PREFIX.len()..end].iter_mut().rev() {
        *d = b'0' + (n % 10) as u8;
        n /= 10;
    }
    line[end..end + 3].copy_from_slice(b" B\n");
    // SAFETY: `line` is NUL-terminated (its tail is zero) and outlives the call.
    unsafe { syscall1!(WRITE0, line.as_ptr()) };
}
