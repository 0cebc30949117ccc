//! The QEMU backend: the Cortex-M4F firmware on `mps2-an386`, linked by two host FIFOs or by
//! its UART.
//!
//! Over [`QemuLink::Semihosting`] the firmware opens `to-mcu.fifo` (requests) and
//! `from-mcu.fifo` (replies) through semihosting, relative to QEMU's working directory, which is
//! a fresh temporary directory per instance. Over [`QemuLink::Uart`] QEMU exposes the board's
//! UART0 as a pty, which the host opens as a serial port ([`crate::serial`]), as it would a
//! board's. Every wait on the firmware has a deadline, so a hung or dead firmware is an error,
//! never a hang.

use crate::controller::{Controller, ControllerError, Cost, Inference};
use crate::link::{FrameLink, LinkStats, io};
use crate::serial::SerialPort;
use hil_link::{Observation, Propagation, Request, Response, Status};
use std::ffi::CString;
use std::fs::{File, OpenOptions};
use std::io::ErrorKind;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Guest instructions per SysTick tick under `-icount shift=0` (1 ns per instruction, 25 MHz).
pub const INSNS_PER_TICK: u64 = 40;
/// File name of the firmware ELF under `firmware/target/thumbv7em-none-eabihf/release/`.
pub const FIRMWARE_NAME: &str = "hil-firmware";

/// How to start the firmware.
#[derive(Clone, Debug)]
pub struct QemuConfig {
    /// The `qemu-system-arm` executable.
    pub qemu: PathBuf,
    /// The firmware ELF.
    pub elf: PathBuf,
    /// Longest wait for one reply.
    pub timeout: Duration,
    /// Longest wait for the firmware to open the link after QEMU starts.
    pub startup_timeout: Duration,
    /// Which of the firmware's links the host talks over.
    pub link: QemuLink,
}

/// The byte link between the host and the firmware under QEMU (one ELF serves both).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum QemuLink {
    /// Two host FIFOs opened by the firmware through semihosting.
    #[default]
    Semihosting,
    /// The board's UART0 as a host pty, driven by the firmware's CMSDK UART driver.
    Uart,
}

impl QemuConfig {
    /// The firmware built by `./scripts/setup.sh` and QEMU from `PATH`.
    ///
    /// `HIL_FIRMWARE_ELF` and `HIL_QEMU` override the two paths. Fails with a message naming
    /// the set-up script if either is missing.
    pub fn locate() -> Result<Self, ControllerError> {
        let elf = std::env::var_os("HIL_FIRMWARE_ELF")
            .map(PathBuf::from)
            .unwrap_or_else(default_elf);
        Self::for_elf(elf)
    }

    /// The firmware `elf` and QEMU from `PATH` (or `HIL_QEMU`); fails if either is missing.
    pub fn for_elf(elf: PathBuf) -> Result<Self, ControllerError> {
        // Canonical, so messages show the real path rather than firmware-sim/../firmware.
        let elf = elf.canonicalize().unwrap_or(elf);
        if !elf.is_file() {
            return Err(ControllerError::Missing {
                what: "firmware ELF",
                path: elf,
            });
        }
        let qemu = match std::env::var_os("HIL_QEMU") {
            Some(q) => PathBuf::from(q),
            None => find_on_path("qemu-system-arm").ok_or(ControllerError::Missing {
                what: "qemu-system-arm",
                path: PathBuf::from("$PATH"),
            })?,
        };
        if !qemu.is_file() {
            return Err(ControllerError::Missing {
                what: "qemu-system-arm",
                path: qemu,
            });
        }
        Ok(QemuConfig {
            qemu,
            elf,
            timeout: Duration::from_secs(5),
            startup_timeout: Duration::from_secs(5),
            link: QemuLink::Semihosting,
        })
    }
}

fn default_elf() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../firmware/target/thumbv7em-none-eabihf/release")
        .join(FIRMWARE_NAME)
}

fn find_on_path(name: &str) -> Option<PathBuf> {
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// The firmware running under QEMU; QEMU is killed when this is dropped.
pub struct QemuMcu {
    qemu: QemuProcess,
    link: FrameLink,
}

/// Guest instructions of `ticks` SysTick ticks under `-icount shift=0`.
pub const fn guest_instructions(ticks: u64) -> u64 {
    ticks * INSNS_PER_TICK
}

/// The ticks the firmware reports under QEMU, as guest instructions.
fn instructions(ticks: u64) -> Cost {
    Cost::Instructions(guest_instructions(ticks))
}

fn mkfifo(path: &Path) -> Result<(), ControllerError> {
    let c = CString::new(path.as_os_str().as_bytes()).map_err(|_| ControllerError::Io {
        context: "FIFO path",
        source: ErrorKind::InvalidInput.into(),
    })?;
    // SAFETY: `c` is a valid NUL-terminated path.
    if unsafe { libc::mkfifo(c.as_ptr(), 0o600) } != 0 {
        return Err(io("mkfifo")(std::io::Error::last_os_error()));
    }
    Ok(())
}

/// A running `qemu-system-arm` on the firmware, in its own temporary directory; killed on drop.
pub struct QemuProcess {
    child: Child,
    dir: tempfile::TempDir,
}

impl QemuProcess {
    /// Starts QEMU on `config.elf` with the firmware's `link` (the FIFOs must already exist in
    /// `dir` for [`QemuLink::Semihosting`]).
    fn spawn(config: &QemuConfig, dir: tempfile::TempDir) -> Result<Self, ControllerError> {
        let log = File::create(dir.path().join("qemu.log")).map_err(io("QEMU log"))?;
        let log2 = log.try_clone().map_err(io("QEMU log"))?;
        let mut cmd = Command::new(&config.qemu);
        cmd.args(["-machine", "mps2-an386", "-cpu", "cortex-m4"])
            .args(["-display", "none", "-monitor", "none"]);
        match config.link {
            QemuLink::Semihosting => cmd
                .args(["-serial", "none"])
                .args(["-semihosting-config", "enable=on,target=native"]),
            // Without FIFOs in its working directory the firmware serves its UART (its main.rs).
            QemuLink::Uart => cmd
                .args(["-serial", "pty"])
                .args(["-semihosting-config", "enable=on,target=native"]),
        };
        let child = cmd
            .args(["-icount", "shift=0,align=off,sleep=off"])
            .arg("-kernel")
            .arg(&config.elf)
            .current_dir(dir.path())
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(log2)
            .spawn()
            .map_err(io("spawn qemu-system-arm"))?;
        Ok(QemuProcess { child, dir })
    }

    /// Starts QEMU with the firmware on its UART and returns once the pty exists.
    pub fn start_uart(config: &QemuConfig) -> Result<(Self, PathBuf), ControllerError> {
        let dir = temp_dir()?;
        let config = QemuConfig {
            link: QemuLink::Uart,
            ..config.clone()
        };
        let mut qemu = QemuProcess::spawn(&config, dir)?;
        // QEMU names the pty on stderr: "char device redirected to /dev/pts/N (label serial0)".
        let pty = qemu.wait_for(config.startup_timeout, |q| {
            Ok(q.log().lines().find_map(|l| {
                l.split_once("redirected to ")
                    .and_then(|(_, rest)| rest.split_whitespace().next())
                    .map(PathBuf::from)
            }))
        })?;
        Ok((qemu, pty))
    }

    /// Polls `ready` until it gives a value, QEMU exits or `timeout` passes (a startup failure
    /// with QEMU's log).
    fn wait_for<T>(
        &mut self,
        timeout: Duration,
        mut ready: impl FnMut(&QemuProcess) -> Result<Option<T>, ControllerError>,
    ) -> Result<T, ControllerError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(value) = ready(self)? {
                return Ok(value);
            }
            self.check_alive()?;
            if Instant::now() >= deadline {
                return Err(ControllerError::Startup {
                    after: timeout,
                    log: self.log(),
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// QEMU's process id (for fault-injection tests that stop or kill it).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// QEMU's output (semihosting console and errors) so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("qemu.log")).unwrap_or_default()
    }

    /// An error if QEMU has exited.
    fn check_alive(&mut self) -> Result<(), ControllerError> {
        match self.child.try_wait().map_err(io("wait for QEMU"))? {
            Some(status) => Err(ControllerError::Exited {
                status: status.to_string(),
                log: self.log(),
            }),
            None => Ok(()),
        }
    }

    /// The error to report once the link has failed: QEMU's exit if it has exited.
    fn dead(&mut self, otherwise: ControllerError) -> ControllerError {
        let closed = matches!(otherwise, ControllerError::LinkClosed);
        if !closed && !matches!(otherwise, ControllerError::Timeout { .. }) {
            return otherwise;
        }
        // Give a QEMU that is exiting a moment to be reaped, so the cause is reported.
        for _ in 0..20 {
            if let Ok(Some(status)) = self.child.try_wait() {
                return ControllerError::Exited {
                    status: status.to_string(),
                    log: self.log(),
                };
            }
            if !closed {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        match closed {
            true => ControllerError::Exited {
                status: "link closed".into(),
                log: String::new(),
            },
            false => otherwise,
        }
    }
}

impl Drop for QemuProcess {
    fn drop(&mut self) {
        // A firmware whose request FIFO was closed exits on its own; kill is the fallback.
        for _ in 0..10 {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn temp_dir() -> Result<tempfile::TempDir, ControllerError> {
    tempfile::Builder::new()
        .prefix("hil-qemu-")
        .tempdir()
        .map_err(io("temporary directory"))
}

impl QemuMcu {
    /// Starts QEMU on the firmware and waits until the link is open and the firmware answers.
    pub fn start(config: &QemuConfig) -> Result<Self, ControllerError> {
        let mut mcu = match config.link {
            QemuLink::Semihosting => Self::start_fifos(config)?,
            QemuLink::Uart => {
                let (qemu, pty) = QemuProcess::start_uart(config)?;
                let port = SerialPort::open(&pty, crate::serial::DEFAULT_BAUD)?;
                let link = port.into_link(config.timeout, instructions)?;
                QemuMcu { qemu, link }
            }
        };
        // A firmware that refused its model still answers, with error frames: the link is up.
        match mcu.status() {
            Ok(_) | Err(ControllerError::Firmware(_)) => Ok(mcu),
            Err(e) => Err(e),
        }
    }

    fn start_fifos(config: &QemuConfig) -> Result<Self, ControllerError> {
        let dir = temp_dir()?;
        let to_mcu = dir.path().join("to-mcu.fifo");
        let from_mcu = dir.path().join("from-mcu.fifo");
        mkfifo(&to_mcu)?;
        mkfifo(&from_mcu)?;
        // Opening the read end first and non-blocking lets the firmware's write-open succeed.
        let rx = OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(&from_mcu)
            .map_err(io("open from-mcu.fifo"))?;
        let mut qemu = QemuProcess::spawn(config, dir)?;
        // ENXIO until the firmware has opened the read end of to-mcu.fifo.
        let tx = qemu.wait_for(config.startup_timeout, |_| {
            match OpenOptions::new()
                .write(true)
                .custom_flags(libc::O_NONBLOCK)
                .open(&to_mcu)
            {
                Ok(f) => Ok(Some(f)),
                Err(e) if e.raw_os_error() == Some(libc::ENXIO) => Ok(None),
                Err(e) => Err(io("open to-mcu.fifo")(e)),
            }
        })?;
        let link = FrameLink::new(tx, rx, config.timeout, instructions);
        Ok(QemuMcu { qemu, link })
    }

    /// Changes the reply timeout.
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.link.set_timeout(timeout);
    }

    /// QEMU's process id (for fault-injection tests that stop or kill it).
    pub fn pid(&self) -> u32 {
        self.qemu.pid()
    }

    /// Traffic so far.
    pub fn stats(&self) -> LinkStats {
        self.link.stats()
    }

    /// QEMU's output (semihosting console and errors) so far.
    pub fn log(&self) -> String {
        self.qemu.log()
    }

    /// Closes the link, waits for the firmware to exit on its own and returns QEMU's output.
    ///
    /// Over the UART the firmware serves for ever, as on a board, so QEMU is stopped instead.
    pub fn close(mut self) -> Result<String, ControllerError> {
        self.link.close_tx();
        let deadline = Instant::now() + self.link.timeout();
        loop {
            match self.qemu.child.try_wait().map_err(io("wait for QEMU"))? {
                Some(status) if status.success() => return Ok(self.log()),
                Some(status) => {
                    return Err(ControllerError::Exited {
                        status: status.to_string(),
                        log: self.log(),
                    });
                }
                None => {}
            }
            if Instant::now() >= deadline {
                return Err(ControllerError::Timeout {
                    after: self.link.timeout(),
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Sends pre-encoded frame bytes as they are and returns the next reply with its sequence
    /// number (for fault injection: the bytes may be corrupt).
    pub fn transact_frame(&mut self, frame: &[u8]) -> Result<(u16, Response), ControllerError> {
        self.link
            .transact_frame(frame)
            .map_err(|e| self.qemu.dead(e))
    }

    /// Sends one request and returns its reply, checking the sequence number.
    ///
    /// Replies to earlier requests (late answers after a timeout) are skipped and counted.
    pub fn transact(&mut self, request: &Request<'_>) -> Result<Response, ControllerError> {
        self.link.transact(request).map_err(|e| self.qemu.dead(e))
    }

    /// [`QemuMcu::transact`] with the caller's sequence number (a plant numbering its periods).
    pub fn transact_as(
        &mut self,
        seq: u16,
        request: &Request<'_>,
    ) -> Result<Response, ControllerError> {
        self.link
            .transact_as(seq, request)
            .map_err(|e| self.qemu.dead(e))
    }
}

impl Controller for QemuMcu {
    fn status(&mut self) -> Result<Status, ControllerError> {
        self.link.status().map_err(|e| self.qemu.dead(e))
    }

    fn load_model(&mut self, bytes: &[u8]) -> Result<Status, ControllerError> {
        self.link.load_model(bytes).map_err(|e| self.qemu.dead(e))
    }

    fn reset(&mut self, seq: u16) -> Result<Status, ControllerError> {
        self.link.reset(seq).map_err(|e| self.qemu.dead(e))
    }

    fn sense(&mut self, seq: u16, obs: &Observation) -> Result<Inference, ControllerError> {
        self.link.sense(seq, obs).map_err(|e| self.qemu.dead(e))
    }

    fn bench(
        &mut self,
        obs_bits: &[i32],
        kernel: Propagation,
    ) -> Result<Inference, ControllerError> {
        self.link
            .bench(obs_bits, kernel)
            .map_err(|e| self.qemu.dead(e))
    }
}

impl Drop for QemuMcu {
    fn drop(&mut self) {
        // Closing the request FIFO makes the firmware exit on its own (QemuProcess waits, then kills).
        self.link.close_tx();
    }
}
