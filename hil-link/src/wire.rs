//! The messages in postcard's encoding, read and written without serde: the firmware's side.
//!
//! Byte for byte what [`crate::encode`] and [`crate::decode`] produce and accept through
//! postcard (`tests/wire.rs` checks both directions), but with no serde code in the firmware
//! and no fixed-capacity vectors on its stack: a request's values stay borrowed from the frame
//! and a reply's from the firmware's own buffers. Postcard's rules, as used by the messages:
//! `u8` is one raw byte; wider integers are LEB128 varints, signed ones zigzag-mapped first; an
//! enum is its variant index as a varint, then its fields; a struct is its fields in order; a
//! sequence or byte slice is its length as a varint, then its elements.

use crate::adc::AdcError;
use crate::frame::{FrameError, frame_capacity, frame_raw, unframe};
use crate::msg::{
    FirmwareError, InferFault, MAX_OBS, MAX_OUTPUT_COUNTS, McuState, ModelFault, Propagation,
    Status, TickSource, UploadFault,
};

/// Bytes of the longest varint of a `u32`.
const VARINT32: usize = 5;
/// Bytes of the longest varint of a `u64`.
const VARINT64: usize = 10;

/// Largest `seq ‖ request` body the firmware must read for observations of `obs` values.
///
/// Upload chunks are not counted: a firmware without an upload buffer refuses them anyway.
pub const fn request_capacity(obs: usize) -> usize {
    // Bench: variant, length, values, kernel; Sense adds the observation variant and, for ADC
    // counts, the resolution byte and full scale (but 3-byte counts instead of 5-byte values).
    let bench = 1 + VARINT32 + obs * VARINT32 + 1;
    let adc = 1 + 1 + 1 + VARINT32 + VARINT32 + obs * 3;
    let q16 = 1 + bench;
    let small = 1 + 2 * VARINT32;
    2 + max(max(bench, adc), max(q16, small))
}

/// Largest `seq ‖ reply` body the firmware sends for a model of these sizes.
pub const fn reply_capacity(act: usize, populations: usize, outputs: usize) -> usize {
    let activity = VARINT32 + populations * VARINT32 + 2 * VARINT64;
    let bench = 1 + VARINT32 + act * VARINT32 + activity + VARINT32 + outputs;
    let status = 1 + 3 + 1 + 3 + 3 + 4 * VARINT32 + 1 + VARINT32;
    // Error(Model(Unsupported(WorkspaceTooSmall { .. }))) is the longest error.
    let error = 4 + 2 * VARINT32;
    2 + max(max(bench, status), error)
}

/// The frame buffer both ways for a model of these sizes (see [`frame_capacity`]).
pub const fn link_capacity(obs: usize, act: usize, populations: usize, outputs: usize) -> usize {
    frame_capacity(max(
        request_capacity(obs),
        reply_capacity(act, populations, outputs),
    ))
}

const fn max(a: usize, b: usize) -> usize {
    if a > b { a } else { b }
}

/// Reads postcard's primitives; every failure is [`FrameError::Decode`], as in [`crate::decode`].
struct Reader<'a> {
    buf: &'a [u8],
}

impl<'a> Reader<'a> {
    fn byte(&mut self) -> Result<u8, FrameError> {
        let (&b, rest) = self.buf.split_first().ok_or(FrameError::Decode)?;
        self.buf = rest;
        Ok(b)
    }

    /// A varint of at most `bytes` bytes whose last byte is at most `last_max` (postcard's
    /// check that the value fits its type).
    fn varint(&mut self, bytes: usize, last_max: u8) -> Result<u64, FrameError> {
        let mut out = 0u64;
        for i in 0..bytes {
            let b = self.byte()?;
            out |= ((b & 0x7f) as u64) << (7 * i);
            if b & 0x80 == 0 {
                return if i == bytes - 1 && b > last_max {
                    Err(FrameError::Decode)
                } else {
                    Ok(out)
                };
            }
        }
        Err(FrameError::Decode)
    }

    fn u16(&mut self) -> Result<u16, FrameError> {
        Ok(self.varint(3, 0x03)? as u16)
    }

    fn u32(&mut self) -> Result<u32, FrameError> {
        Ok(self.varint(VARINT32, 0x0f)? as u32)
    }

    fn i32(&mut self) -> Result<i32, FrameError> {
        Ok(unzigzag(self.u32()?))
    }

    /// A length as the host writes it (`usize` is 64 bits there).
    fn len(&mut self) -> Result<usize, FrameError> {
        usize::try_from(self.varint(VARINT64, 0x01)?).map_err(|_| FrameError::Decode)
    }

    fn variant(&mut self, count: u32) -> Result<u32, FrameError> {
        match self.u32()? {
            v if v < count => Ok(v),
            _ => Err(FrameError::Decode),
        }
    }

    /// `len` elements read by `each`, checked, returned as the bytes they occupy.
    fn seq(
        &mut self,
        cap: usize,
        mut each: impl FnMut(&mut Self) -> Result<(), FrameError>,
    ) -> Result<Varints<'a>, FrameError> {
        let len = self.len()?;
        if len > cap {
            return Err(FrameError::Decode);
        }
        let start = self.buf;
        for _ in 0..len {
            each(self)?;
        }
        let bytes = &start[..start.len() - self.buf.len()];
        Ok(Varints { bytes, len })
    }
}

fn unzigzag(u: u32) -> i32 {
    ((u >> 1) as i32) ^ -((u & 1) as i32)
}

fn zigzag(i: i32) -> u32 {
    ((i << 1) ^ (i >> 31)) as u32
}

/// A checked sequence of varints borrowed from a request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Varints<'a> {
    bytes: &'a [u8],
    len: usize,
}

impl<'a> Varints<'a> {
    /// Number of values.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn raw(self) -> impl Iterator<Item = u32> + 'a {
        let mut r = Reader { buf: self.bytes };
        // Checked when the request was decoded, so the fallback is never taken.
        (0..self.len).map(move |_| r.u32().unwrap_or(0))
    }

    /// The values as signed (zigzag) integers: Q15.16 bits.
    pub fn i32s(self) -> impl Iterator<Item = i32> + 'a {
        self.raw().map(unzigzag)
    }

    /// The values as unsigned integers: ADC counts.
    pub fn u16s(self) -> impl Iterator<Item = u16> + 'a {
        self.raw().map(|v| v as u16)
    }
}

/// A [`crate::Observation`] in place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObservationView<'a> {
    /// Q15.16 bits ([`Varints::i32s`]).
    Q16(Varints<'a>),
    /// Raw ADC counts ([`Varints::u16s`]) of a `bits`-bit converter spanning ±`full_scale`.
    Adc {
        /// Converter resolution.
        bits: u8,
        /// Half range in Q15.16 bits.
        full_scale: i32,
        /// One count per observation dimension.
        counts: Varints<'a>,
    },
}

/// A [`crate::Request`] in place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RequestView<'a> {
    /// [`crate::Request::Status`].
    Status,
    /// [`crate::Request::Sense`].
    Sense(ObservationView<'a>),
    /// [`crate::Request::Bench`].
    Bench {
        /// Q15.16 observation bits ([`Varints::i32s`]).
        obs: Varints<'a>,
        /// Propagation to run.
        kernel: Propagation,
    },
    /// [`crate::Request::UploadBegin`].
    UploadBegin {
        /// Total model file length.
        len: u32,
    },
    /// [`crate::Request::UploadChunk`].
    UploadChunk {
        /// Byte offset of `data` in the model file.
        offset: u32,
        /// The bytes.
        data: &'a [u8],
    },
    /// [`crate::Request::UploadEnd`].
    UploadEnd {
        /// CRC-32 of the model file as sent.
        crc: u32,
    },
    /// [`crate::Request::Reset`].
    Reset,
}

/// Decodes a request's message (after [`unframe`]) exactly as postcard decodes a
/// [`crate::Request`] (`Trailing` if bytes are left over).
pub fn parse_request(raw: &[u8]) -> Result<RequestView<'_>, FrameError> {
    let mut r = Reader { buf: raw };
    let q16 = |r: &mut Reader<'_>| r.i32().map(drop);
    let req = match r.variant(7)? {
        0 => RequestView::Status,
        1 => RequestView::Sense(match r.variant(2)? {
            0 => ObservationView::Q16(r.seq(MAX_OBS, q16)?),
            _ => ObservationView::Adc {
                bits: r.byte()?,
                full_scale: r.i32()?,
                counts: r.seq(MAX_OBS, |r| r.u16().map(drop))?,
            },
        }),
        2 => RequestView::Bench {
            obs: r.seq(MAX_OBS, q16)?,
            kernel: match r.variant(2)? {
                0 => Propagation::Event,
                _ => Propagation::Dense,
            },
        },
        3 => RequestView::UploadBegin { len: r.u32()? },
        4 => {
            let offset = r.u32()?;
            let n = r.len()?;
            if n > r.buf.len() {
                return Err(FrameError::Decode);
            }
            let (data, rest) = r.buf.split_at(n);
            r.buf = rest;
            RequestView::UploadChunk { offset, data }
        }
        5 => RequestView::UploadEnd { crc: r.u32()? },
        _ => RequestView::Reset,
    };
    if !r.buf.is_empty() {
        return Err(FrameError::Trailing(r.buf.len() as u16));
    }
    Ok(req)
}

/// Checks one frame (without its delimiter) and decodes its request in place in `scratch`.
pub fn decode_request<'a>(
    frame: &[u8],
    scratch: &'a mut [u8],
) -> Result<(u16, RequestView<'a>), FrameError> {
    let (seq, raw) = unframe(frame, scratch)?;
    Ok((seq, parse_request(raw)?))
}

/// A [`crate::Response`] built from borrowed parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reply<'a> {
    /// [`crate::Response::Status`].
    Status(Status),
    /// [`crate::Response::Actuate`], flattened.
    Actuate {
        /// Q15.16 action bits.
        action: &'a [i32],
        /// Spikes per population.
        spikes: &'a [u32],
        /// Synaptic operations.
        sops: u64,
        /// SysTick ticks.
        ticks: u64,
    },
    /// [`crate::Response::Bench`], flattened.
    Bench {
        /// Q15.16 action bits.
        action: &'a [i32],
        /// Spikes per population.
        spikes: &'a [u32],
        /// Synaptic operations.
        sops: u64,
        /// SysTick ticks.
        ticks: u64,
        /// Spike count of every output neuron (at most [`MAX_OUTPUT_COUNTS`]).
        output_counts: &'a [u8],
    },
    /// [`crate::Response::UploadAck`].
    UploadAck {
        /// Bytes received.
        received: u32,
    },
    /// [`crate::Response::Rejected`].
    Rejected {
        /// Why the frame was refused.
        error: FrameError,
        /// Frames rejected since boot.
        rejected_frames: u32,
    },
    /// [`crate::Response::Error`].
    Error(FirmwareError),
}

/// Writes postcard's primitives; running out of room is [`FrameError::TooLong`].
struct Writer<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl Writer<'_> {
    fn byte(&mut self, b: u8) -> Result<(), FrameError> {
        *self.buf.get_mut(self.len).ok_or(FrameError::TooLong)? = b;
        self.len += 1;
        Ok(())
    }

    fn varint(&mut self, mut v: u64) -> Result<(), FrameError> {
        while v >= 0x80 {
            self.byte(v as u8 | 0x80)?;
            v >>= 7;
        }
        self.byte(v as u8)
    }

    fn i32(&mut self, v: i32) -> Result<(), FrameError> {
        self.varint(zigzag(v) as u64)
    }

    /// An enum variant index (all are below 128, so one byte) and then u32 varint fields.
    fn variant(&mut self, index: u8, fields: &[u32]) -> Result<(), FrameError> {
        self.byte(index)?;
        fields.iter().try_for_each(|&f| self.varint(f as u64))
    }

    fn activity(
        &mut self,
        action: &[i32],
        spikes: &[u32],
        sops: u64,
        ticks: u64,
    ) -> Result<(), FrameError> {
        self.varint(action.len() as u64)?;
        action.iter().try_for_each(|&a| self.i32(a))?;
        self.varint(spikes.len() as u64)?;
        spikes.iter().try_for_each(|&s| self.varint(s as u64))?;
        self.varint(sops)?;
        self.varint(ticks)
    }

    fn frame_error(&mut self, e: FrameError) -> Result<(), FrameError> {
        match e {
            FrameError::TooShort(n) => self.variant(0, &[n as u32]),
            FrameError::TooLong => self.variant(1, &[]),
            FrameError::Cobs => self.variant(2, &[]),
            FrameError::Checksum { stored, computed } => self.variant(3, &[stored, computed]),
            FrameError::Decode => self.variant(4, &[]),
            FrameError::Trailing(n) => self.variant(5, &[n as u32]),
        }
    }

    fn infer_fault(&mut self, f: InferFault) -> Result<(), FrameError> {
        match f {
            InferFault::ObservationLength { expected, got } => {
                self.variant(0, &[expected as u32, got as u32])
            }
            InferFault::ActionLength { expected, got } => {
                self.variant(1, &[expected as u32, got as u32])
            }
            InferFault::NonFiniteObservation(i) => self.variant(2, &[i as u32]),
            InferFault::WorkspaceTooSmall { state_words, width } => {
                self.variant(3, &[state_words, width])
            }
            InferFault::NotQuantised => self.variant(4, &[]),
            InferFault::ArchitectureNotBuilt => self.variant(5, &[]),
        }
    }

    fn model_fault(&mut self, f: ModelFault) -> Result<(), FrameError> {
        match f {
            ModelFault::Truncated { needed, actual } => self.variant(0, &[needed, actual]),
            ModelFault::BadMagic => self.variant(1, &[]),
            ModelFault::UnsupportedVersion(v) => self.variant(2, &[v as u32]),
            ModelFault::ReservedNonZero(r) => self.variant(3, &[r as u32]),
            ModelFault::HeaderDecode => self.variant(4, &[]),
            ModelFault::TrailingBytes(n) => self.variant(5, &[n]),
            ModelFault::ChecksumMismatch { stored, computed } => {
                self.variant(6, &[stored, computed])
            }
            ModelFault::Misaligned => self.variant(7, &[]),
            ModelFault::InconsistentSizes => self.variant(8, &[]),
            ModelFault::NonFinite => self.variant(9, &[]),
            ModelFault::ParamOutOfRange => self.variant(10, &[]),
            ModelFault::ScaleOutOfRange { layer, shift } => {
                self.variant(11, &[])?;
                self.byte(layer)?;
                self.byte(shift)
            }
            ModelFault::Unsupported(f) => {
                self.variant(12, &[])?;
                self.infer_fault(f)
            }
        }
    }

    fn firmware_error(&mut self, e: FirmwareError) -> Result<(), FrameError> {
        match e {
            FirmwareError::Model(f) => {
                self.variant(0, &[])?;
                self.model_fault(f)
            }
            FirmwareError::Infer(f) => {
                self.variant(1, &[])?;
                self.infer_fault(f)
            }
            FirmwareError::Adc(a) => {
                self.variant(2, &[])?;
                match a {
                    AdcError::Bits(b) => {
                        self.variant(0, &[])?;
                        self.byte(b)
                    }
                    AdcError::FullScale(f) => {
                        self.variant(1, &[])?;
                        self.i32(f)
                    }
                    AdcError::Count { count, bits } => {
                        self.variant(2, &[count as u32])?;
                        self.byte(bits)
                    }
                }
            }
            FirmwareError::Upload(u) => {
                self.variant(3, &[])?;
                match u {
                    UploadFault::TooLarge { len, capacity } => self.variant(0, &[len, capacity]),
                    UploadFault::OutOfOrder { expected, got } => self.variant(1, &[expected, got]),
                    UploadFault::Incomplete { expected, got } => self.variant(2, &[expected, got]),
                    UploadFault::Crc { expected, computed } => {
                        self.variant(3, &[expected, computed])
                    }
                    UploadFault::NotUploading => self.variant(4, &[]),
                    UploadFault::Busy => self.variant(5, &[]),
                }
            }
        }
    }

    fn reply(&mut self, reply: &Reply<'_>) -> Result<(), FrameError> {
        match *reply {
            Reply::Status(s) => {
                self.variant(0, &[s.protocol as u32])?;
                let state = match s.state {
                    McuState::Ready => 0,
                    McuState::Uploading => 1,
                    McuState::Faulted => 2,
                };
                self.variant(state, &[s.obs_dim as u32, s.act_dim as u32, s.model_crc])?;
                [s.model_len, s.upload_capacity, s.rejected_frames]
                    .iter()
                    .try_for_each(|&f| self.varint(f as u64))?;
                let source = match s.tick_source {
                    TickSource::SysTick => 0,
                    TickSource::CycleCounter => 1,
                };
                self.variant(source, &[s.core_hz])
            }
            Reply::Actuate {
                action,
                spikes,
                sops,
                ticks,
            } => {
                self.variant(1, &[])?;
                self.activity(action, spikes, sops, ticks)
            }
            Reply::Bench {
                action,
                spikes,
                sops,
                ticks,
                output_counts,
            } => {
                if output_counts.len() > MAX_OUTPUT_COUNTS {
                    return Err(FrameError::TooLong);
                }
                self.variant(2, &[])?;
                self.activity(action, spikes, sops, ticks)?;
                self.varint(output_counts.len() as u64)?;
                output_counts.iter().try_for_each(|&c| self.byte(c))
            }
            Reply::UploadAck { received } => self.variant(3, &[received]),
            Reply::Rejected {
                error,
                rejected_frames,
            } => {
                self.variant(4, &[])?;
                self.frame_error(error)?;
                self.varint(rejected_frames as u64)
            }
            Reply::Error(e) => {
                self.variant(5, &[])?;
                self.firmware_error(e)
            }
        }
    }
}

/// Serialises `reply` as postcard serialises the corresponding [`crate::Response`], with the
/// sequence number in front, into `raw`; returns the body length (see [`crate::frame_raw`]).
pub fn write_reply(seq: u16, reply: &Reply<'_>, raw: &mut [u8]) -> Result<usize, FrameError> {
    let mut w = Writer { buf: raw, len: 0 };
    seq.to_le_bytes().iter().try_for_each(|&b| w.byte(b))?;
    w.reply(reply)?;
    Ok(w.len)
}

/// [`write_reply`] into `raw`, then framed into `out` (delimiter included); returns its length.
pub fn encode_reply(
    seq: u16,
    reply: &Reply<'_>,
    raw: &mut [u8],
    out: &mut [u8],
) -> Result<usize, FrameError> {
    let n = write_reply(seq, reply, raw)?;
    frame_raw(&raw[..n], out)
}
