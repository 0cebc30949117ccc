//! Framing: a sequence number, a postcard message, COBS and a CRC-32 over the wire bytes.
//!
//! Layout of one frame on the wire (`0x00` never occurs before the delimiter):
//!
//! ```text
//! COBS(seq_lo seq_hi postcard…)  COBS(crc_0 crc_1 crc_2 crc_3)  0x00
//! └──────── body, ≤ MAX_FRAME ──┘└──── trailer, always 5 B ───┘
//! ```
//!
//! `crc = crc32(body)`. Checking the CRC over the encoded body (not the decoded bytes) and
//! re-encoding the trailer on receipt means a frame with any one byte changed is always rejected:
//! a change in the body is a burst of ≤ 8 bits, which CRC-32 always detects; a change in the
//! trailer either fails to decode or no longer matches the canonical encoding of the CRC; a byte
//! that became `0x00` is a framing error.

use serde::{Deserialize, Serialize};
use snn_core::crc32;

/// Largest decoded body (sequence number plus postcard message).
pub const MAX_RAW: usize = 2048;
/// Bytes of the encoded CRC trailer (COBS of 4 bytes is always 5).
const TRAILER: usize = 5;
/// Largest frame on the wire, delimiter included.
pub const MAX_FRAME: usize = frame_capacity(MAX_RAW);

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
pub enum FrameError {
    /// The frame is shorter than a trailer plus a sequence number.
    #[error("frame too short ({0} bytes)")]
    TooShort(u16),
    /// The frame or its message does not fit the fixed buffers.
    #[error("frame longer than the link's buffers")]
    TooLong,
    /// A `0x00` inside the frame or an invalid COBS code.
    #[error("COBS framing is invalid")]
    Cobs,
    /// The CRC-32 trailer does not match the frame body.
    #[error("checksum mismatch: trailer {stored:#010x}, body {computed:#010x}")]
    Checksum {
        /// CRC carried in the trailer.
        stored: u32,
        /// CRC of the received body.
        computed: u32,
    },
    /// The checksum is right but the message could not be decoded (e.g. another protocol).
    #[error("message could not be decoded")]
    Decode,
    /// Bytes follow the decoded message.
    #[error("{0} bytes after the message")]
    Trailing(u16),
}

/// Serialises `msg` with sequence number `seq` into `out` as one frame, delimiter included.
///
/// Returns the frame length.
pub fn encode<T: Serialize>(seq: u16, msg: &T, out: &mut [u8]) -> Result<usize, FrameError> {
    let mut raw = [0u8; MAX_RAW];
    raw[..2].copy_from_slice(&seq.to_le_bytes());
    let n = 2 + postcard::to_slice(msg, &mut raw[2..])
        .map_err(|_| FrameError::TooLong)?
        .len();
    frame_raw(&raw[..n], out)
}

/// Frames `raw` (`seq ‖ message`, already serialised) into `out`, delimiter included.
///
/// Returns the frame length.
pub fn frame_raw(raw: &[u8], out: &mut [u8]) -> Result<usize, FrameError> {
    let body = cobs::try_encode(raw, out).map_err(|_| FrameError::TooLong)?;
    let crc = crc32(&out[..body]).to_le_bytes();
    let rest = out.get_mut(body..).ok_or(FrameError::TooLong)?;
    let trailer = cobs::try_encode(&crc, rest).map_err(|_| FrameError::TooLong)?;
    let end = body + trailer;
    *out.get_mut(end).ok_or(FrameError::TooLong)? = 0;
    Ok(end + 1)
}

/// Checks and decodes one frame (without its `0x00` delimiter), borrowing from `scratch`.
///
/// Returns the sequence number and the message; never panics on any input.
pub fn decode<'a, T: Deserialize<'a>>(
    frame: &[u8],
    scratch: &'a mut [u8],
) -> Result<(u16, T), FrameError> {
    let (seq, raw) = unframe(frame, scratch)?;
    let (msg, rest) = postcard::take_from_bytes::<T>(raw).map_err(|_| FrameError::Decode)?;
    if !rest.is_empty() {
        return Err(FrameError::Trailing(rest.len() as u16));
    }
    Ok((seq, msg))
}

/// Checks one frame (without its `0x00` delimiter) and returns its sequence number and its
/// still serialised message, COBS-decoded into `scratch`; never panics on any input.
pub fn unframe<'a>(frame: &[u8], scratch: &'a mut [u8]) -> Result<(u16, &'a [u8]), FrameError> {
    if frame.len() < TRAILER + 3 {
        return Err(FrameError::TooShort(frame.len() as u16));
    }
    if frame.contains(&0) {
        return Err(FrameError::Cobs);
    }
    let (body, trailer) = frame.split_at(frame.len() - TRAILER);
    let mut crc = [0u8; 8];
    let n = cobs::decode(trailer, &mut crc).map_err(|_| FrameError::Cobs)?;
    if n != 4 {
        return Err(FrameError::Cobs);
    }
    let stored = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    // Only the canonical trailer is accepted, so no two trailers mean the same CRC.
    let mut canonical = [0u8; 8];
    let m =
        cobs::try_encode(&stored.to_le_bytes(), &mut canonical).map_err(|_| FrameError::Cobs)?;
    if canonical[..m] != *trailer {
        return Err(FrameError::Cobs);
    }
    let computed = crc32(body);
    if stored != computed {
        return Err(FrameError::Checksum { stored, computed });
    }
    let n = cobs::decode(body, scratch).map_err(|_| FrameError::Cobs)?;
    if n < 2 {
        return Err(FrameError::TooShort(n as u16));
    }
    let raw: &'a [u8] = &scratch[..n];
    Ok((u16::from_le_bytes([raw[0], raw[1]]), &raw[2..]))
}

/// Largest frame on the wire, delimiter included, for a `seq ‖ message` body of `raw` bytes.
pub const fn frame_capacity(raw: usize) -> usize {
    raw + raw / 254 + 1 + TRAILER + 1
}

/// What [`FrameReader::push`] found after one byte.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scanned {
    /// No frame is complete yet.
    Pending,
    /// A frame of this many bytes is complete; read it with [`FrameReader::frame`].
    Frame(usize),
    /// A frame longer than the buffer ended here and was dropped.
    Overflow,
}

/// Splits a byte stream at `0x00` delimiters into frames, resynchronising after garbage.
pub struct FrameReader<const N: usize> {
    buf: [u8; N],
    len: usize,
    ready: usize,
    overflow: bool,
}

impl<const N: usize> FrameReader<N> {
    /// An empty reader.
    pub const fn new() -> Self {
        FrameReader {
            buf: [0; N],
            len: 0,
            ready: 0,
            overflow: false,
        }
    }

    /// Consumes one byte of the stream.
    pub fn push(&mut self, byte: u8) -> Scanned {
        self.ready = 0;
        if byte != 0 {
            if self.len < N {
                self.buf[self.len] = byte;
                self.len += 1;
            } else {
                self.overflow = true;
            }
            return Scanned::Pending;
        }
        let len = core::mem::take(&mut self.len);
        if core::mem::take(&mut self.overflow) {
            return Scanned::Overflow;
        }
        // Repeated delimiters are idle line, not empty frames.
        if len == 0 {
            return Scanned::Pending;
        }
        self.ready = len;
        Scanned::Frame(len)
    }

    /// The frame completed by the last [`push`](Self::push) (empty if none), without delimiter.
    pub fn frame(&self) -> &[u8] {
        &self.buf[..self.ready]
    }
}

impl<const N: usize> Default for FrameReader<N> {
    fn default() -> Self {
        Self::new()
    }
}
