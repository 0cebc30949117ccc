//! The Arm CMSDK APB UART (mps2-an386's UART0 at 0x4000_4000, and many Cortex-M SoCs'), polled.
//!
//! The link is lockstep (the host sends the next request only after the reply), so nothing
//! arrives while an inference runs and polling loses no byte even with the UART's one-byte
//! receive buffer; a byte lost anyway (an overrun) spoils its frame, which the CRC rejects.

use crate::transport::Transport;
use core::convert::Infallible;
use core::ptr::{read_volatile, write_volatile};

/// DATA: received byte (read), byte to send (write).
const DATA: usize = 0x00;
/// STATE: bit 0 TX full, bit 1 RX full, bit 2 TX overrun, bit 3 RX overrun (write 1 to clear).
const STATE: usize = 0x04;
/// CTRL: bit 0 TX enable, bit 1 RX enable.
const CTRL: usize = 0x08;
/// BAUDDIV: UART clock / baud rate, at least 16.
const BAUDDIV: usize = 0x10;

const TX_FULL: u32 = 1 << 0;
const RX_FULL: u32 = 1 << 1;
const RX_OVERRUN: u32 = 1 << 3;

/// Base address of mps2-an386's UART0, the one QEMU's first `-serial` connects.
pub const MPS2_UART0: usize = 0x4000_4000;
/// The mps2 boards' UART (and core) clock.
pub const MPS2_UART_HZ: u32 = 25_000_000;

/// A CMSDK APB UART, 8N1, polled.
pub struct CmsdkUart {
    base: usize,
}

impl CmsdkUart {
    /// Enables the UART at `base`, clocked at `uart_hz`, at `baud` (the divisor is clamped to
    /// the UART's minimum of 16).
    ///
    /// # Safety
    /// `base` must be the address of a CMSDK APB UART that nothing else drives.
    pub unsafe fn new(base: usize, uart_hz: u32, baud: u32) -> Self {
        let uart = CmsdkUart { base };
        uart.set(CTRL, 0);
        uart.set(BAUDDIV, (uart_hz / baud.max(1)).max(16));
        uart.set(STATE, RX_OVERRUN);
        uart.set(CTRL, 0b11);
        uart
    }

    fn reg(&self, offset: usize) -> u32 {
        // SAFETY: `new`'s contract: `base` is a CMSDK UART, whose registers are these offsets.
        unsafe { read_volatile((self.base + offset) as *const u32) }
    }

    fn set(&self, offset: usize, value: u32) {
        // SAFETY: as in `read`.
        unsafe { write_volatile((self.base + offset) as *mut u32, value) }
    }
}

impl Transport for CmsdkUart {
    /// A UART has no end: it waits for bytes for ever.
    type Error = Infallible;

    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
        let mut n = 0;
        while n < buf.len() {
            let state = self.reg(STATE);
            if state & RX_OVERRUN != 0 {
                self.set(STATE, RX_OVERRUN);
            }
            if state & RX_FULL != 0 {
                buf[n] = self.reg(DATA) as u8;
                n += 1;
            } else if n > 0 {
                break;
            }
        }
        Ok(n)
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), Infallible> {
        for &b in bytes {
            while self.reg(STATE) & TX_FULL != 0 {}
            self.set(DATA, b as u32);
        }
        Ok(())
    }
}
