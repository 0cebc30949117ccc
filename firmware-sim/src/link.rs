//! Frames over a pair of byte streams (a FIFO pair, a serial device): hil-link requests out,
//! replies in, every wait bounded by a deadline so a silent peer is an error, never a hang.

use crate::controller::{Controller, ControllerError, Cost, Inference};
use hil_link::{
    FrameReader, MAX_CHUNK, MAX_FRAME, MAX_OBS, MAX_RAW, Propagation, REJECTED_SEQ, Request,
    Response, Scanned, Status,
};
use std::collections::VecDeque;
use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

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

/// The host's end of a frame link.
pub struct FrameLink {
    tx: Option<File>,
    rx: File,
    reader: FrameReader<MAX_FRAME>,
    pending: VecDeque<u8>,
    seq: u16,
    timeout: Duration,
    stats: LinkStats,
    /// What one inference's ticks cost, on the peer's clock.
    cost: fn(u64) -> Cost,
}

/// An I/O error with what was being done.
pub(crate) fn io(context: &'static str) -> impl FnOnce(std::io::Error) -> ControllerError {
    move |source| ControllerError::Io { context, source }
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

impl FrameLink {
    /// A link writing requests to `tx` and reading replies from `rx`, both non-blocking;
    /// `cost` turns the ticks a reply reports into what the inference cost.
    pub fn new(tx: File, rx: File, timeout: Duration, cost: fn(u64) -> Cost) -> Self {
        FrameLink {
            tx: Some(tx),
            rx,
            reader: FrameReader::new(),
            pending: VecDeque::new(),
            seq: 0,
            timeout,
            stats: LinkStats::default(),
            cost,
        }
    }

    /// Changes the reply timeout.
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.timeout = timeout;
    }

    /// The reply timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Traffic so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Closes the request direction (a FIFO peer sees the end of its input).
    pub fn close_tx(&mut self) {
        self.tx = None;
    }

    /// The receiving descriptor (for the serial port's flush).
    pub(crate) fn rx_fd(&self) -> std::os::fd::RawFd {
        self.rx.as_raw_fd()
    }

    /// Discards every byte received and not yet read (a resynchronised link's stale replies).
    pub fn discard_pending(&mut self) {
        self.pending.clear();
        self.reader = FrameReader::new();
    }

    fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        // REJECTED_SEQ is reserved for the firmware's answers to frames it could not read.
        if self.seq == REJECTED_SEQ {
            self.seq = 0;
        }
        self.seq
    }

    /// Writes every byte of `bytes` within the timeout.
    pub fn write_all(&mut self, mut bytes: &[u8]) -> Result<(), ControllerError> {
        let deadline = Instant::now() + self.timeout;
        while !bytes.is_empty() {
            let Some(tx) = self.tx.as_mut() else {
                return Err(ControllerError::Unexpected("write after close"));
            };
            match tx.write(bytes) {
                Ok(n) => bytes = &bytes[n..],
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    if poll(tx, libc::POLLOUT, deadline).is_err() {
                        return Err(ControllerError::Timeout {
                            after: self.timeout,
                        });
                    }
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if matches!(e.kind(), ErrorKind::BrokenPipe) => {
                    return Err(ControllerError::LinkClosed);
                }
                // A pty whose other end (QEMU) has gone, or an unplugged USB serial device.
                Err(e) if matches!(e.raw_os_error(), Some(libc::EIO | libc::ENXIO)) => {
                    return Err(ControllerError::LinkClosed);
                }
                Err(e) => return Err(io("write request")(e)),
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
            let Ok(revents) = poll(&self.rx, libc::POLLIN, deadline) else {
                return Err(ControllerError::Timeout {
                    after: self.timeout,
                });
            };
            let mut buf = [0u8; 4096];
            match self.rx.read(&mut buf) {
                Ok(0) => return Err(ControllerError::LinkClosed),
                Ok(n) => self.pending.extend(&buf[..n]),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {
                    // POLLHUP without data means the writer is gone; otherwise spurious.
                    if revents & libc::POLLHUP != 0 && revents & libc::POLLIN == 0 {
                        return Err(ControllerError::LinkClosed);
                    }
                }
                Err(e) if matches!(e.raw_os_error(), Some(libc::EIO | libc::ENXIO)) => {
                    return Err(ControllerError::LinkClosed);
                }
                Err(e) => return Err(io("read reply")(e)),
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

    /// [`FrameLink::transact`] with the caller's sequence number (a plant numbering its periods).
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

    fn inference(
        &self,
        action: &[i32],
        activity: &hil_link::Activity,
        counts: Vec<u8>,
    ) -> Inference {
        Inference {
            action_bits: action.to_vec(),
            spikes: activity.spikes.to_vec(),
            sops: activity.sops,
            output_counts: counts,
            cost: (self.cost)(activity.ticks),
        }
    }
}

impl Controller for FrameLink {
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

    fn sense(
        &mut self,
        seq: u16,
        obs: &hil_link::Observation,
    ) -> Result<Inference, ControllerError> {
        match self.transact_as(seq, &Request::Sense(obs.clone()))? {
            Response::Actuate(a) => Ok(self.inference(&a.action, &a.activity, Vec::new())),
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
            Response::Bench(b) => {
                Ok(self.inference(&b.action, &b.activity, b.output_counts.to_vec()))
            }
            _ => Err(ControllerError::Unexpected("Bench")),
        }
    }
}
