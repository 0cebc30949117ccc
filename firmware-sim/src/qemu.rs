//! The QEMU backend: the Cortex-M4F firmware on `mps2-an386`, linked by two host FIFOs.
//!
//! The firmware opens `to-mcu.fifo` (requests) and `from-mcu.fifo` (replies) through semihosting,
//! relative to QEMU's working directory, which is a fresh temporary directory per instance. Every
//! wait on the firmware has a deadline, so a hung or dead firmware is an error, never a hang.

use crate::controller::{Controller, ControllerError, Cost, Inference};
use hil_link::{
    FrameReader, MAX_CHUNK, MAX_FRAME, MAX_OBS, MAX_RAW, Observation, Propagation, REJECTED_SEQ,
    Request, Response, Scanned, Status,
};
use std::collections::VecDeque;
use std::ffi::CString;
use std::fs::{File, OpenOptions};
use std::io::{ErrorKind, Read, Write};
use std::os::fd::AsRawFd;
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

/// Traffic on one link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Request frames sent.
    pub frames_sent: u64,
    /// Bytes sent, delimiters included.
    pub bytes_sent: u64,
    /// Reply frames received.
    pub frames_received: u64,
    /// Bytes received.
    pub bytes_received: u64,
    /// Reply frames that failed the checks.
    pub rejected_replies: u64,
    /// Replies to earlier requests, skipped (they arrive after a timeout).
    pub stale_replies: u64,
}

/// The firmware running under QEMU; QEMU is killed when this is dropped.
pub struct QemuMcu {
    child: Child,
    dir: tempfile::TempDir,
    tx: Option<File>,
    rx: File,
    reader: FrameReader<MAX_FRAME>,
    pending: VecDeque<u8>,
    seq: u16,
    timeout: Duration,
    stats: LinkStats,
}

fn io(context: &'static str) -> impl FnOnce(std::io::Error) -> ControllerError {
    move |source| ControllerError::Io { context, source }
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

/// Waits until `file` is ready for `events` or `deadline` passes; returns the revents.
fn poll(file: &File, events: libc::c_short, deadline: Instant) -> Result<libc::c_short, ()> {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(());
        }
        let mut fd = libc::pollfd {
            fd: file.as_raw_fd(),
            events,
            revents: 0,
        };
        let ms = left.as_millis().clamp(1, i32::MAX as u128) as libc::c_int;
        // SAFETY: one valid pollfd.
        let n = unsafe { libc::poll(&mut fd, 1, ms) };
        if n > 0 {
            return Ok(fd.revents);
        }
        // n == 0 is a timeout (checked at the top); n < 0 is EINTR, retried.
    }
}

impl QemuMcu {
    /// Starts QEMU on the firmware and waits until the link is open and the firmware answers.
    pub fn start(config: &QemuConfig) -> Result<Self, ControllerError> {
        let dir = tempfile::Builder::new()
            .prefix("hil-qemu-")
            .tempdir()
            .map_err(io("temporary directory"))?;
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
        let log = File::create(dir.path().join("qemu.log")).map_err(io("QEMU log"))?;
        let log2 = log.try_clone().map_err(io("QEMU log"))?;
        let child = Command::new(&config.qemu)
            .args(["-machine", "mps2-an386", "-cpu", "cortex-m4"])
            .args(["-display", "none", "-monitor", "none", "-serial", "none"])
            .args(["-semihosting-config", "enable=on,target=native"])
            .args(["-icount", "shift=0,align=off,sleep=off"])
            .arg("-kernel")
            .arg(&config.elf)
            .current_dir(dir.path())
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(log2)
            .spawn()
            .map_err(io("spawn qemu-system-arm"))?;
        let mut mcu = QemuMcu {
            child,
            dir,
            tx: None,
            rx,
            reader: FrameReader::new(),
            pending: VecDeque::new(),
            seq: 0,
            timeout: config.timeout,
            stats: LinkStats::default(),
        };
        let deadline = Instant::now() + config.startup_timeout;
        loop {
            // ENXIO until the firmware has opened the read end of to-mcu.fifo.
            match OpenOptions::new()
                .write(true)
                .custom_flags(libc::O_NONBLOCK)
                .open(&to_mcu)
            {
                Ok(f) => {
                    mcu.tx = Some(f);
                    break;
                }
                Err(e) if e.raw_os_error() == Some(libc::ENXIO) => {}
                Err(e) => return Err(io("open to-mcu.fifo")(e)),
            }
            if let Some(status) = mcu.child.try_wait().map_err(io("wait for QEMU"))? {
                return Err(ControllerError::Exited {
                    status: status.to_string(),
                    log: mcu.log(),
                });
            }
            if Instant::now() >= deadline {
                return Err(ControllerError::Startup {
                    after: config.startup_timeout,
                    log: mcu.log(),
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        // A firmware that refused its model still answers, with error frames: the link is up.
        match mcu.status() {
            Ok(_) | Err(ControllerError::Firmware(_)) => Ok(mcu),
            Err(e) => Err(e),
        }
    }

    /// Changes the reply timeout.
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.timeout = timeout;
    }

    /// QEMU's process id (for fault-injection tests that stop or kill it).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Traffic so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// QEMU's output (semihosting console and errors) so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("qemu.log")).unwrap_or_default()
    }

    /// Closes the link, waits for the firmware to exit on its own and returns QEMU's output.
    pub fn close(mut self) -> Result<String, ControllerError> {
        self.tx = None;
        let deadline = Instant::now() + self.timeout;
        loop {
            if let Some(status) = self.child.try_wait().map_err(io("wait for QEMU"))? {
                return if status.success() {
                    Ok(self.log())
                } else {
                    Err(ControllerError::Exited {
                        status: status.to_string(),
                        log: self.log(),
                    })
                };
            }
            if Instant::now() >= deadline {
                return Err(ControllerError::Timeout {
                    after: self.timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        // REJECTED_SEQ is reserved for the firmware's answers to frames it could not read.
        if self.seq == REJECTED_SEQ {
            self.seq = 0;
        }
        self.seq
    }

    /// The error to report once the link has failed: QEMU's exit if it has exited.
    fn dead(&mut self, otherwise: ControllerError) -> ControllerError {
        // Give a QEMU that is exiting a moment to be reaped, so the cause is reported.
        for _ in 0..20 {
            if let Ok(Some(status)) = self.child.try_wait() {
                return ControllerError::Exited {
                    status: status.to_string(),
                    log: self.log(),
                };
            }
            if !matches!(otherwise, ControllerError::Exited { .. }) {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        otherwise
    }

    fn write_all(&mut self, mut bytes: &[u8]) -> Result<(), ControllerError> {
        let deadline = Instant::now() + self.timeout;
        while !bytes.is_empty() {
            let Some(tx) = self.tx.as_mut() else {
                return Err(ControllerError::Unexpected("write after close"));
            };
            match tx.write(bytes) {
                Ok(n) => bytes = &bytes[n..],
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    if poll(tx, libc::POLLOUT, deadline).is_err() {
                        let e = ControllerError::Timeout {
                            after: self.timeout,
                        };
                        return Err(self.dead(e));
                    }
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::BrokenPipe => {
                    let e = ControllerError::Exited {
                        status: "link closed".into(),
                        log: String::new(),
                    };
                    return Err(self.dead(e));
                }
                Err(e) => return Err(io("write to-mcu.fifo")(e)),
            }
        }
        Ok(())
    }

    /// Reads bytes until one frame is complete; returns its bytes (without the delimiter).
    fn read_frame(&mut self, deadline: Instant) -> Result<Vec<u8>, ControllerError> {
        loop {
            while let Some(byte) = self.pending.pop_front() {
                match self.reader.push(byte) {
                    Scanned::Pending => {}
                    Scanned::Overflow => {
                        self.stats.rejected_replies += 1;
                        return Err(ControllerError::Frame(hil_link::FrameError::TooLong));
                    }
                    Scanned::Frame(_) => {
                        let frame = self.reader.frame().to_vec();
                        self.stats.frames_received += 1;
                        self.stats.bytes_received += frame.len() as u64 + 1;
                        return Ok(frame);
                    }
                }
            }
            let revents = match poll(&self.rx, libc::POLLIN, deadline) {
                Ok(r) => r,
                Err(()) => {
                    let e = ControllerError::Timeout {
                        after: self.timeout,
                    };
                    return Err(self.dead(e));
                }
            };
            let mut buf = [0u8; 4096];
            match self.rx.read(&mut buf) {
                Ok(0) => {
                    let e = ControllerError::Exited {
                        status: "link closed".into(),
                        log: String::new(),
                    };
                    return Err(self.dead(e));
                }
                Ok(n) => self.pending.extend(&buf[..n]),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {
                    // POLLHUP without data means the writer is gone; otherwise spurious.
                    if revents & libc::POLLHUP != 0 && revents & libc::POLLIN == 0 {
                        let e = ControllerError::Exited {
                            status: "link closed".into(),
                            log: String::new(),
                        };
                        return Err(self.dead(e));
                    }
                }
                Err(e) => return Err(io("read from-mcu.fifo")(e)),
            }
        }
    }

    /// Reads and decodes the next reply frame.
    fn read_reply(&mut self, deadline: Instant) -> Result<(u16, Response), ControllerError> {
        let frame = self.read_frame(deadline)?;
        let mut scratch = vec![0u8; MAX_RAW.max(frame.len())];
        hil_link::decode::<Response>(&frame, &mut scratch).map_err(|e| {
            self.stats.rejected_replies += 1;
            ControllerError::Frame(e)
        })
    }

    fn send_frame(&mut self, frame: &[u8]) -> Result<Instant, ControllerError> {
        self.write_all(frame)?;
        self.stats.frames_sent += 1;
        self.stats.bytes_sent += frame.len() as u64;
        Ok(Instant::now() + self.timeout)
    }

    /// Sends pre-encoded frame bytes as they are and returns the next reply with its sequence
    /// number (for fault injection: the bytes may be corrupt).
    pub fn transact_frame(&mut self, frame: &[u8]) -> Result<(u16, Response), ControllerError> {
        let deadline = self.send_frame(frame)?;
        self.read_reply(deadline)
    }

    /// Sends one request and returns its reply, checking the sequence number.
    ///
    /// Replies to earlier requests (late answers after a timeout) are skipped and counted.
    pub fn transact(&mut self, request: &Request<'_>) -> Result<Response, ControllerError> {
        let seq = self.next_seq();
        self.transact_as(seq, request)
    }

    /// [`QemuMcu::transact`] with the caller's sequence number (a plant numbering its periods).
    pub fn transact_as(
        &mut self,
        seq: u16,
        request: &Request<'_>,
    ) -> Result<Response, ControllerError> {
        let mut out = vec![0u8; MAX_FRAME];
        let n = hil_link::encode(seq, request, &mut out)
            .map_err(|_| ControllerError::TooLarge("request frame"))?;
        let deadline = self.send_frame(&out[..n])?;
        loop {
            match self.read_reply(deadline)? {
                (
                    _,
                    Response::Rejected {
                        error,
                        rejected_frames,
                    },
                ) => {
                    return Err(ControllerError::Rejected {
                        error,
                        rejected_frames,
                    });
                }
                (got, _) if got != seq => self.stats.stale_replies += 1,
                (_, Response::Error(e)) => return Err(ControllerError::Firmware(e)),
                (_, reply) => return Ok(reply),
            }
        }
    }
}

fn inference(action: &[i32], activity: &hil_link::Activity, output_counts: Vec<u8>) -> Inference {
    Inference {
        action_bits: action.to_vec(),
        spikes: activity.spikes.to_vec(),
        sops: activity.sops,
        output_counts,
        cost: Cost::Instructions(activity.ticks * INSNS_PER_TICK),
    }
}

impl Controller for QemuMcu {
    fn status(&mut self) -> Result<Status, ControllerError> {
        match self.transact(&Request::Status)? {
            Response::Status(s) => Ok(s),
            _ => Err(ControllerError::Unexpected("Status")),
        }
    }

    fn load_model(&mut self, bytes: &[u8]) -> Result<Status, ControllerError> {
        let len = u32::try_from(bytes.len()).map_err(|_| ControllerError::TooLarge("model"))?;
        match self.transact(&Request::UploadBegin { len })? {
            Response::UploadAck { received: 0 } => {}
            _ => return Err(ControllerError::Unexpected("UploadBegin")),
        }
        for (i, data) in bytes.chunks(MAX_CHUNK).enumerate() {
            let offset = (i * MAX_CHUNK) as u32;
            match self.transact(&Request::UploadChunk { offset, data })? {
                Response::UploadAck { received } if received == offset + data.len() as u32 => {}
                _ => return Err(ControllerError::Unexpected("UploadChunk")),
            }
        }
        let crc = snn_core::crc32(bytes);
        match self.transact(&Request::UploadEnd { crc })? {
            Response::Status(s) => Ok(s),
            _ => Err(ControllerError::Unexpected("UploadEnd")),
        }
    }

    fn reset(&mut self, seq: u16) -> Result<Status, ControllerError> {
        match self.transact_as(seq, &Request::Reset)? {
            Response::Status(s) => Ok(s),
            _ => Err(ControllerError::Unexpected("Reset")),
        }
    }

    fn sense(&mut self, seq: u16, obs: &Observation) -> Result<Inference, ControllerError> {
        match self.transact_as(seq, &Request::Sense(obs.clone()))? {
            Response::Actuate(a) => Ok(inference(&a.action, &a.activity, Vec::new())),
            _ => Err(ControllerError::Unexpected("Sense")),
        }
    }

    fn bench(
        &mut self,
        obs_bits: &[i32],
        kernel: Propagation,
    ) -> Result<Inference, ControllerError> {
        let obs = heapless::Vec::<i32, MAX_OBS>::from_slice(obs_bits)
            .map_err(|_| ControllerError::TooLarge("observation"))?;
        match self.transact(&Request::Bench { obs, kernel })? {
            Response::Bench(b) => Ok(inference(&b.action, &b.activity, b.output_counts.to_vec())),
            _ => Err(ControllerError::Unexpected("Bench")),
        }
    }
}

impl Drop for QemuMcu {
    fn drop(&mut self) {
        // Closing the request FIFO makes the firmware exit on its own; kill is the fallback.
        self.tx = None;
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
