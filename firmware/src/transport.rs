//! The byte link to the host, behind a trait so a board can swap in a UART or USB-CDC driver.

use core::ffi::CStr;
use cortex_m_semihosting::syscall;

/// A bidirectional byte stream carrying hil-link frames.
pub trait Transport {
    /// Why the link failed (for QEMU: the host closed its end).
    type Error;
    /// Blocks until at least one byte is available and returns how many were read into `buf`.
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Self::Error>;
    /// Writes every byte of `bytes`.
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), Self::Error>;
}

/// The semihosting link failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SemihostingError {
    /// SYS_OPEN refused the path.
    Open,
    /// The host closed the request FIFO (end of file).
    Closed,
    /// SYS_WRITE wrote nothing.
    Write,
}

/// Two host files (FIFOs under QEMU) opened with semihosting: one for requests, one for replies.
///
/// Each SYS_READ moves a whole buffer in one trap and blocks until the host writes, which keeps
/// the firmware in lockstep with the host.
pub struct SemihostingFifo {
    rx: usize,
    tx: usize,
}

/// SYS_OPEN mode "rb".
const MODE_READ: usize = 1;
/// SYS_OPEN mode "wb".
const MODE_WRITE: usize = 5;

fn open(path: &CStr, mode: usize) -> Result<usize, SemihostingError> {
    let len = path.to_bytes().len();
    // SAFETY: SYS_OPEN reads `len` bytes of the NUL-terminated path and nothing else.
    let fd = unsafe { syscall!(OPEN, path.as_ptr(), mode, len) };
    if fd as isize == -1 {
        Err(SemihostingError::Open)
    } else {
        Ok(fd)
    }
}

impl SemihostingFifo {
    /// Opens `rx` for reading and then `tx` for writing, paths relative to QEMU's working directory.
    ///
    /// The order matters: the host opens them the same way round, so neither side deadlocks.
    pub fn open(rx: &CStr, tx: &CStr) -> Result<Self, SemihostingError> {
        let rx = open(rx, MODE_READ)?;
        let tx = open(tx, MODE_WRITE)?;
        Ok(SemihostingFifo { rx, tx })
    }
}

impl Transport for SemihostingFifo {
    type Error = SemihostingError;

    fn read(&mut self, buf: &mut [u8]) -> Result<usize, SemihostingError> {
        // SAFETY: SYS_READ writes at most `buf.len()` bytes into `buf`.
        let not_read = unsafe { syscall!(READ, self.rx, buf.as_mut_ptr(), buf.len()) };
        match buf.len().checked_sub(not_read) {
            Some(0) | None => Err(SemihostingError::Closed),
            Some(n) => Ok(n),
        }
    }

    fn write_all(&mut self, mut bytes: &[u8]) -> Result<(), SemihostingError> {
        while !bytes.is_empty() {
            // SAFETY: SYS_WRITE reads at most `bytes.len()` bytes from `bytes`.
            let not_written = unsafe { syscall!(WRITE, self.tx, bytes.as_ptr(), bytes.len()) };
            match bytes.len().checked_sub(not_written) {
                Some(0) | None => return Err(SemihostingError::Write),
                Some(n) => bytes = &bytes[n..],
            }
        }
        Ok(())
    }
}
