//! The serial backend: hil-link frames over a serial device, a board's USB-serial port
//! (`/dev/ttyACM0`) or QEMU's UART exposed as a pty.
//!
//! The port is opened raw (8N1, no flow control, no echo) with termios, locked against a second
//! user with `flock`, and read and written non-blocking with the deadlines of [`FrameLink`], so
//! a silent board, a wrong baud rate or line noise ends in a timeout or in counted rejected
//! frames, never in a hang.

use crate::controller::{Controller, ControllerError, Cost};
use crate::link::FrameLink;
use hil_link::Status;
use std::fs::{File, OpenOptions};
use std::io::ErrorKind;
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The firmware's UART rate (`firmware/src/main.rs`, the board crates).
pub const DEFAULT_BAUD: u32 = 115_200;

/// The rates termios can set, with their constants.
const RATES: [(u32, libc::speed_t); 16] = [
    (9_600, libc::B9600),
    (19_200, libc::B19200),
    (38_400, libc::B38400),
    (57_600, libc::B57600),
    (115_200, libc::B115200),
    (230_400, libc::B230400),
    (460_800, libc::B460800),
    (500_000, libc::B500000),
    (576_000, libc::B576000),
    (921_600, libc::B921600),
    (1_000_000, libc::B1000000),
    (1_152_000, libc::B1152000),
    (1_500_000, libc::B1500000),
    (2_000_000, libc::B2000000),
    (3_000_000, libc::B3000000),
    (4_000_000, libc::B4000000),
];

/// An open, configured, exclusively locked serial device.
pub struct SerialPort {
    file: File,
    path: PathBuf,
}

impl SerialPort {
    /// Opens `path` raw at `baud`; fails with the reason (missing, busy, not a serial device,
    /// a rate termios cannot set) instead of hanging.
    pub fn open(path: &Path, baud: u32) -> Result<Self, ControllerError> {
        let fail = |reason: String| ControllerError::Serial {
            path: path.to_path_buf(),
            reason,
        };
        let speed = RATES
            .iter()
            .find(|(b, _)| *b == baud)
            .map(|&(_, s)| s)
            .ok_or_else(|| {
                let rates: Vec<String> = RATES.iter().map(|(b, _)| b.to_string()).collect();
                fail(format!(
                    "baud rate {baud} is not one of {}",
                    rates.join(", ")
                ))
            })?;
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
            .open(path)
            .map_err(|e| match e.kind() {
                ErrorKind::NotFound => fail("no such device (is the board plugged in?)".into()),
                ErrorKind::PermissionDenied => {
                    fail("permission denied (is the user in the dialout group?)".into())
                }
                _ => fail(e.to_string()),
            })?;
        let fd = file.as_raw_fd();
        // SAFETY: `fd` is open for the life of `file`.
        if unsafe { libc::flock(fd, libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            return Err(fail("busy: another program has it open".into()));
        }
        // SAFETY: termios is plain data, filled in by tcgetattr before it is read.
        let mut tio: libc::termios = unsafe { std::mem::zeroed() };
        // SAFETY: `fd` is open and `tio` is a valid termios to write into.
        if unsafe { libc::tcgetattr(fd, &mut tio) } != 0 {
            return Err(fail(format!(
                "not a serial device ({})",
                std::io::Error::last_os_error()
            )));
        }
        // SAFETY: `tio` is a valid termios; these only modify it.
        unsafe {
            libc::cfmakeraw(&mut tio);
            libc::cfsetispeed(&mut tio, speed);
            libc::cfsetospeed(&mut tio, speed);
        }
        tio.c_cflag |= libc::CLOCAL | libc::CREAD;
        tio.c_cflag &= !(libc::CRTSCTS | libc::CSTOPB | libc::PARENB);
        tio.c_cc[libc::VMIN] = 0;
        tio.c_cc[libc::VTIME] = 0;
        // SAFETY: `fd` is open and `tio` a valid termios.
        if unsafe { libc::tcsetattr(fd, libc::TCSANOW, &tio) } != 0 {
            return Err(fail(format!(
                "cannot configure it ({})",
                std::io::Error::last_os_error()
            )));
        }
        Ok(SerialPort {
            file,
            path: path.to_path_buf(),
        })
    }

    /// The device path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The frame link over this port, resynchronised: one frame delimiter ends whatever partial
    /// frame the firmware was holding, and whatever the port had buffered is discarded.
    pub fn into_link(
        self,
        timeout: Duration,
        cost: fn(u64) -> Cost,
    ) -> Result<FrameLink, ControllerError> {
        let rx = self
            .file
            .try_clone()
            .map_err(crate::link::io("serial port"))?;
        let mut link = FrameLink::new(self.file, rx, timeout, cost);
        link.write_all(&[0])?;
        // SAFETY: the descriptor is open (owned by `link`'s files, duplicates of this one).
        unsafe { libc::tcflush(link.rx_fd(), libc::TCIFLUSH) };
        Ok(link)
    }
}

/// Opens a board (or QEMU's UART) at `path` and `baud` and checks that its firmware answers
/// within `timeout`: the frame link to it, a [`Controller`] whose costs are core ticks.
pub fn connect(path: &Path, baud: u32, timeout: Duration) -> Result<FrameLink, ControllerError> {
    let mut link = SerialPort::open(path, baud)?.into_link(timeout, Cost::CoreTicks)?;
    handshake(&mut link, path, baud)?;
    Ok(link)
}

/// The first Status: a reply to the garbage the resync ended may come first (rejected), so a few
/// tries; silence means no firmware or the wrong rate.
fn handshake(link: &mut FrameLink, path: &Path, baud: u32) -> Result<Status, ControllerError> {
    let fail = |reason: String| ControllerError::Serial {
        path: path.to_path_buf(),
        reason,
    };
    let deadline = Instant::now() + link.timeout() * 3;
    loop {
        match link.status() {
            Ok(s) => return Ok(s),
            // A firmware that refused its model still answers, with error frames.
            Err(ControllerError::Firmware(e)) => return Err(ControllerError::Firmware(e)),
            Err(ControllerError::Timeout { after }) => {
                return Err(fail(format!(
                    "no reply within {after:?}: is the firmware running, and at {baud} baud?"
                )));
            }
            Err(e) if Instant::now() >= deadline => {
                return Err(fail(format!(
                    "no valid reply ({e}): line noise, or a rate other than {baud} baud?"
                )));
            }
            Err(_) => link.discard_pending(),
        }
    }
}
