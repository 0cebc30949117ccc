//! The messages: host → firmware [`Request`]s and firmware → host [`Response`]s.
//!
//! Observations travel either as Q15.16 bits (the firmware runs them as they are) or as raw ADC
//! counts with the converter's resolution and full scale (the firmware reconstructs Q15.16 with
//! [`crate::adc::to_q16`], as a board reading its own ADC would). Actions always come back as
//! Q15.16 bits; turning them into PWM duty is the plant's business.

use crate::adc::AdcError;
use crate::frame::FrameError;
use heapless::Vec;
use serde::{Deserialize, Serialize};
pub use snn_core::Propagation;
use snn_core::model::{MAX_ACT, MAX_LAYERS};
use snn_core::{InferError, ModelError};

/// Bumped on any incompatible change of the messages.
pub const PROTOCOL_VERSION: u16 = 3;
/// Most observation values one frame carries.
pub const MAX_OBS: usize = 128;
/// Most action values one frame carries (snn-core's limit).
pub const MAX_ACTIONS: usize = MAX_ACT;
/// Most populations with spike counts (encoder plus spiking layers).
pub const MAX_POPULATIONS: usize = MAX_LAYERS + 1;
/// Most output-population counts a benchmark report carries.
pub const MAX_OUTPUT_COUNTS: usize = 1024;
/// Most model bytes per upload chunk.
pub const MAX_CHUNK: usize = 1536;

/// One sensor reading as the firmware receives it.
#[allow(
    clippy::large_enum_variant,
    reason = "no_std without an allocator: messages are built in place, boxing is not an option"
)]
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Observation {
    /// Q15.16 raw bits, one per observation dimension.
    Q16(Vec<i32, MAX_OBS>),
    /// Raw ADC counts of a `bits`-bit converter spanning ±`full_scale` (Q15.16 bits).
    Adc {
        /// Converter resolution, 1..=16.
        bits: u8,
        /// Half range in Q15.16 bits, the same for every channel.
        full_scale: i32,
        /// One count per observation dimension.
        counts: Vec<u16, MAX_OBS>,
    },
}

impl Observation {
    /// The Q15.16 bits the actor runs on, written to `out` (length = observation dimension).
    pub fn to_q16(&self, out: &mut Vec<i32, MAX_OBS>) -> Result<(), AdcError> {
        out.clear();
        match self {
            Observation::Q16(v) => {
                // Same capacity, so this cannot fail.
                let _ = out.extend_from_slice(v);
            }
            Observation::Adc {
                bits,
                full_scale,
                counts,
            } => {
                for &c in counts {
                    let _ = out.push(crate::adc::to_q16(c, *bits, *full_scale)?);
                }
            }
        }
        Ok(())
    }
}

/// Host → firmware.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Request<'a> {
    /// Asks for [`Response::Status`].
    Status,
    /// A control step: sensor frame in, [`Response::Actuate`] out (event kernel).
    Sense(Observation),
    /// One measured inference with a chosen kernel; answered by [`Response::Bench`].
    Bench {
        /// Q15.16 observation bits.
        obs: Vec<i32, MAX_OBS>,
        /// Propagation to run.
        kernel: Propagation,
    },
    /// Starts replacing the model with `len` bytes sent in chunks.
    UploadBegin {
        /// Total model file length.
        len: u32,
    },
    /// Model bytes at `offset` (chunks must come in order).
    UploadChunk {
        /// Byte offset of `data` in the model file.
        offset: u32,
        /// The bytes, at most [`MAX_CHUNK`].
        #[serde(borrow)]
        data: &'a [u8],
    },
    /// Ends the upload; `crc` is the CRC-32 of the whole file, then the model is loaded.
    UploadEnd {
        /// CRC-32 of the model file as sent.
        crc: u32,
    },
    /// Starts an episode: the controller forgets its command history and numbers the frames
    /// that follow from this request's sequence number; answered by [`Response::Status`].
    Reset,
}

/// What the firmware is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum McuState {
    /// A model is loaded and requests are served.
    Ready,
    /// An upload is in progress; inference requests are refused.
    Uploading,
    /// The model was rejected; every request is answered with that error.
    Faulted,
}

/// The firmware's answer to [`Request::Status`] and to a completed upload.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Status {
    /// [`PROTOCOL_VERSION`] of the firmware.
    pub protocol: u16,
    /// Current state.
    pub state: McuState,
    /// Observation dimension of the loaded model.
    pub obs_dim: u16,
    /// Action dimension of the loaded model.
    pub act_dim: u16,
    /// CRC-32 of the loaded model file.
    pub model_crc: u32,
    /// Length of the loaded model file.
    pub model_len: u32,
    /// Largest model file an upload may send.
    pub upload_capacity: u32,
    /// Frames the firmware received and rejected since boot.
    pub rejected_frames: u32,
    /// What [`Activity::ticks`] counts.
    pub tick_source: TickSource,
    /// Core clock in Hz (the rate of both tick sources; 0 for the in-process controller).
    pub core_hz: u32,
}

/// The timer behind the inference times the firmware reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum TickSource {
    /// SysTick on the core clock: under QEMU `-icount shift=0` on mps2, 40 instructions a tick.
    SysTick,
    /// The DWT cycle counter (CYCCNT): core cycles, where the core has one that counts.
    CycleCounter,
}

/// Activity of one inference as measured on the controller.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Activity {
    /// Spikes over all timesteps per population (encoder first).
    pub spikes: Vec<u32, MAX_POPULATIONS>,
    /// Synaptic operations.
    pub sops: u64,
    /// Core-clock ticks spent in the inference, of [`Status::tick_source`].
    pub ticks: u64,
}

/// An actuator command: the answer to [`Request::Sense`].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Actuation {
    /// Q15.16 action bits.
    pub action: Vec<i32, MAX_ACTIONS>,
    /// What the inference cost.
    pub activity: Activity,
}

/// The answer to [`Request::Bench`]: an actuation plus the output population's spike counts.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BenchReport {
    /// Q15.16 action bits.
    pub action: Vec<i32, MAX_ACTIONS>,
    /// What the inference cost.
    pub activity: Activity,
    /// Spike count of every output neuron (empty if above [`MAX_OUTPUT_COUNTS`]).
    pub output_counts: Vec<u8, MAX_OUTPUT_COUNTS>,
}

/// A model file the firmware refused, as on the wire (mirrors [`ModelError`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ModelFault {
    /// The file is shorter than its sizes say.
    Truncated {
        /// Bytes needed.
        needed: u32,
        /// Bytes present.
        actual: u32,
    },
    /// Not a model file.
    BadMagic,
    /// Format version not supported.
    UnsupportedVersion(u16),
    /// Reserved preamble field set.
    ReservedNonZero(u16),
    /// Header not decodable.
    HeaderDecode,
    /// Bytes after the last blob.
    TrailingBytes(u32),
    /// The file's own CRC does not match.
    ChecksumMismatch {
        /// CRC stored in the file.
        stored: u32,
        /// CRC computed.
        computed: u32,
    },
    /// Buffer not 4-byte aligned.
    Misaligned,
    /// Sizes contradict each other or the limits.
    InconsistentSizes,
    /// A NaN or infinite parameter.
    NonFinite,
    /// A parameter out of range.
    ParamOutOfRange,
    /// A weight shift out of range.
    ScaleOutOfRange {
        /// Layer index.
        layer: u8,
        /// Stored shift.
        shift: u8,
    },
    /// Valid, but not runnable here (f32 weights, or larger than the firmware's workspace).
    Unsupported(InferFault),
}

impl From<&ModelError> for ModelFault {
    fn from(e: &ModelError) -> Self {
        use ModelError as E;
        match *e {
            E::Truncated { needed, actual } => ModelFault::Truncated {
                needed: needed as u32,
                actual: actual as u32,
            },
            E::BadMagic => ModelFault::BadMagic,
            E::UnsupportedVersion { found, .. } => ModelFault::UnsupportedVersion(found),
            E::ReservedNonZero(r) => ModelFault::ReservedNonZero(r),
            E::HeaderDecode => ModelFault::HeaderDecode,
            E::TrailingBytes(n) => ModelFault::TrailingBytes(n as u32),
            E::ChecksumMismatch { stored, computed } => {
                ModelFault::ChecksumMismatch { stored, computed }
            }
            E::Misaligned => ModelFault::Misaligned,
            E::InconsistentSizes(_) => ModelFault::InconsistentSizes,
            E::NonFinite(_) => ModelFault::NonFinite,
            E::ParamOutOfRange(_) => ModelFault::ParamOutOfRange,
            E::ScaleOutOfRange { layer, shift } => ModelFault::ScaleOutOfRange {
                layer: layer as u8,
                shift,
            },
        }
    }
}

/// An inference the firmware refused, as on the wire (mirrors [`InferError`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum InferFault {
    /// Wrong observation length.
    ObservationLength {
        /// Expected.
        expected: u16,
        /// Received.
        got: u16,
    },
    /// Wrong action length.
    ActionLength {
        /// Expected.
        expected: u16,
        /// Given.
        got: u16,
    },
    /// A non-finite observation (f32 path only).
    NonFiniteObservation(u16),
    /// The model needs a larger workspace than the firmware has.
    WorkspaceTooSmall {
        /// State words needed.
        state_words: u32,
        /// Width needed.
        width: u32,
    },
    /// The model has f32 weights.
    NotQuantised,
    /// The firmware was built for the PopSAN architecture only and the model has another.
    ArchitectureNotBuilt,
}

impl From<&InferError> for InferFault {
    fn from(e: &InferError) -> Self {
        use InferError as E;
        match *e {
            E::ObservationLength { expected, got } => InferFault::ObservationLength {
                expected: expected as u16,
                got: got as u16,
            },
            E::ActionLength { expected, got } => InferFault::ActionLength {
                expected: expected as u16,
                got: got as u16,
            },
            E::NonFiniteObservation(i) => InferFault::NonFiniteObservation(i as u16),
            E::WorkspaceTooSmall { state_words, width } => InferFault::WorkspaceTooSmall {
                state_words: state_words as u32,
                width: width as u32,
            },
            E::NotQuantised => InferFault::NotQuantised,
            E::ArchitectureNotBuilt => InferFault::ArchitectureNotBuilt,
        }
    }
}

/// A model upload the firmware refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum UploadFault {
    /// The file is larger than the upload buffer.
    TooLarge {
        /// Bytes announced.
        len: u32,
        /// Buffer capacity.
        capacity: u32,
    },
    /// A chunk did not start where the previous one ended, or ran past the announced length.
    OutOfOrder {
        /// Offset expected next.
        expected: u32,
        /// Offset received.
        got: u32,
    },
    /// `UploadEnd` before all bytes arrived.
    Incomplete {
        /// Bytes announced.
        expected: u32,
        /// Bytes received.
        got: u32,
    },
    /// The CRC of the received file differs from the one the host sent.
    Crc {
        /// CRC the host sent.
        expected: u32,
        /// CRC of the bytes received.
        computed: u32,
    },
    /// A chunk or end without a preceding `UploadBegin`.
    NotUploading,
    /// An inference request arrived while an upload is in progress.
    Busy,
}

/// A request the firmware understood but could not serve.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum FirmwareError {
    /// The model was rejected; the firmware stays faulted and repeats this to every request.
    Model(ModelFault),
    /// The inference was refused.
    Infer(InferFault),
    /// The ADC sample could not be converted.
    Adc(AdcError),
    /// The upload was refused.
    Upload(UploadFault),
}

/// Firmware → host.
#[allow(
    clippy::large_enum_variant,
    reason = "no_std without an allocator: messages are built in place, boxing is not an option"
)]
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Response {
    /// State of the firmware and its model.
    Status(Status),
    /// The actuator command for a [`Request::Sense`].
    Actuate(Actuation),
    /// The result of a [`Request::Bench`].
    Bench(BenchReport),
    /// Model bytes received so far.
    UploadAck {
        /// Bytes received.
        received: u32,
    },
    /// The request frame was corrupt and dropped (its sequence number is unknown, so this
    /// frame carries sequence number [`REJECTED_SEQ`]).
    Rejected {
        /// Why the frame was refused.
        error: FrameError,
        /// Frames rejected since boot, this one included.
        rejected_frames: u32,
    },
    /// The request could not be served.
    Error(FirmwareError),
}

/// Sequence number of a [`Response::Rejected`] frame, whose request's number is unknown.
pub const REJECTED_SEQ: u16 = u16::MAX;
