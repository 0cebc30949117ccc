//! USART2, the Nucleo's link to the host: the ST-LINK bridges PA2 (TX) / PA3 (RX) to its USB
//! virtual COM port, polled like firmware/src/uart.rs's CMSDK UART.
//!
//! The link is lockstep (the host sends the next request only after the reply), so nothing
//! arrives while an inference runs and polling loses no byte with the USART's one-byte receive
//! register; a byte lost anyway (an overrun) spoils its frame, which the CRC rejects.

use core::convert::Infallible;
use hil_firmware::transport::Transport;
use stm32f4xx_hal::nb;
use stm32f4xx_hal::pac::USART2;
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::serial::Serial;

/// USART2, 8N1, polled, as the host link.
pub struct HostUart(pub Serial<USART2, u8>);

impl Transport for HostUart {
    /// A UART has no end: it waits for bytes for ever.
    type Error = Infallible;

    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
        let mut n = 0;
        while n < buf.len() {
            match self.0.read() {
                Ok(b) => {
                    buf[n] = b;
                    n += 1;
                }
                Err(nb::Error::WouldBlock) if n > 0 => break,
                Err(nb::Error::WouldBlock) => {}
                // Overrun, noise, framing or parity: the HAL has already cleared the flag by
                // reading the data register, and the frame's CRC rejects what was lost.
                Err(nb::Error::Other(_)) => {}
            }
        }
        Ok(n)
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), Infallible> {
        for &b in bytes {
            // The HAL's transmit reports nothing but a full data register (WouldBlock).
            while self.0.write(b).is_err() {}
        }
        Ok(())
    }
}
