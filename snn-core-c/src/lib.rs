//! The C API of snn-core: validate a model in place, run its actor in caller-owned memory, read
//! the activity counters.
//!
//! Every function checks each pointer (NULL, alignment, overlap) and length it is given and
//! reports failures as an [`SnnStatus`]; none unwinds into C. `include/snn_core.h` is generated
//! from this file by cbindgen (`tests/header.rs` fails when it drifts), so the doc comments here
//! are the header's documentation.
#![cfg_attr(target_os = "none", no_std)]

use core::ffi::{c_char, c_void};
use core::mem::{ManuallyDrop, align_of, size_of};
use core::ptr::{self, addr_of, addr_of_mut};
use snn_core::model::MAX_LAYERS;
use snn_core::scalar::{Q16_FRAC, f32_to_fixed_bits};
use snn_core::{
    Counters, F32Actor, F32Path, FixedActor, FixedPath, InferError, Model, ModelError, NeuronKind,
    Q16, WeightFormat, Workspace,
};

/// Populations an activity counter covers: the encoder and up to 7 spiking layers.
pub const SNN_MAX_POPULATIONS: usize = 8;
/// Alignment in bytes that the memory given to `snn_actor_init` must have (on every target).
pub const SNN_MEMORY_ALIGN: usize = 8;

/// Workspace state words: `SNN_CORE_C_STATE_WORDS` at build time, else a controller's, so that
/// every model a controller accepts (`hil_link::deploy`) fits.
const STATE_WORDS: usize = capacity(
    option_env!("SNN_CORE_C_STATE_WORDS"),
    hil_link::WORKSPACE_STATE,
);
/// Widest population a workspace holds: `SNN_CORE_C_WIDTH` at build time, else a controller's.
const WIDTH: usize = capacity(option_env!("SNN_CORE_C_WIDTH"), hil_link::WORKSPACE_WIDTH);

/// A build-time capacity: the decimal value of `var`, or `default` when it is unset.
const fn capacity(var: Option<&str>, default: usize) -> usize {
    let Some(s) = var else {
        return default;
    };
    let digits = s.as_bytes();
    assert!(
        !digits.is_empty(),
        "SNN_CORE_C_STATE_WORDS and SNN_CORE_C_WIDTH must be decimal numbers"
    );
    let mut n = 0usize;
    let mut i = 0;
    while i < digits.len() {
        assert!(
            digits[i].is_ascii_digit(),
            "SNN_CORE_C_STATE_WORDS and SNN_CORE_C_WIDTH must be decimal numbers"
        );
        n = n * 10 + (digits[i] - b'0') as usize;
        i += 1;
    }
    n
}

const _: () = assert!(SNN_MAX_POPULATIONS == MAX_LAYERS + 1);
const _: () = assert!(align_of::<SnnActor>() <= SNN_MEMORY_ALIGN);

/// Result of every call that can fail: `SNN_STATUS_OK` (0) or the reason (stable codes).
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SnnStatus {
    /// Success.
    Ok = 0,
    /// A pointer that must not be NULL is NULL.
    NullPointer = 1,
    /// A pointer is not aligned for its type (the actor memory: to `SNN_MEMORY_ALIGN`).
    MisalignedPointer = 2,
    /// A buffer's length in bytes does not fit the address space.
    InvalidLength = 3,
    /// A buffer the call writes overlaps another buffer of the call (or the actor's memory).
    OverlappingBuffers = 4,
    /// The actor memory (`snn_memory_size`) or the output-count buffer is too small.
    BufferTooSmall = 5,
    /// The actor pointer is not an actor that `snn_actor_init` initialised successfully.
    InvalidActor = 6,
    /// No inference has succeeded on this actor yet, so there are no output counts.
    NoInference = 7,
    /// Model file: it ends before its preamble, header or a blob does.
    ModelTruncated = 16,
    /// Model file: the first four bytes are not `SNNM`.
    ModelBadMagic = 17,
    /// Model file: a format version this build does not read (it reads versions 1 to 4).
    ModelUnsupportedVersion = 18,
    /// Model file: the reserved preamble field is not zero.
    ModelReservedNonZero = 19,
    /// Model file: the header could not be decoded.
    ModelHeaderDecode = 20,
    /// Model file: bytes follow the last blob.
    ModelTrailingBytes = 21,
    /// Model file: the CRC-32 over header and blobs does not match.
    ModelChecksumMismatch = 22,
    /// Model file: the buffer is not 4-byte aligned, so its arrays cannot be used in place.
    ModelMisaligned = 23,
    /// Model file: sizes contradict each other or the format's limits.
    ModelInconsistentSizes = 24,
    /// Model file: a parameter is NaN or infinite.
    ModelNonFinite = 25,
    /// Model file: a parameter is outside its valid range.
    ModelParamOutOfRange = 26,
    /// Model file: a layer's quantisation shift is outside 0..=24.
    ModelScaleOutOfRange = 27,
    /// Inference: `obs_len` is not the model's `obs_dim`.
    ObservationLength = 32,
    /// Inference: `action_len` is not the model's `act_dim`.
    ActionLength = 33,
    /// Inference: an f32 observation is NaN or infinite.
    NonFiniteObservation = 34,
    /// The model needs more state words or a wider population than this build's workspace.
    WorkspaceTooSmall = 35,
    /// The fixed-point path needs a quantised model (i16 or i8 weights).
    NotQuantised = 36,
    /// A build compiled for the PopSAN architecture only refused another (this build runs all).
    ArchitectureNotBuilt = 37,
}

impl SnnStatus {
    /// Every status, for `snn_status_str` (tests/header.rs checks it against the header).
    const ALL: [SnnStatus; 26] = [
        SnnStatus::Ok,
        SnnStatus::NullPointer,
        SnnStatus::MisalignedPointer,
        SnnStatus::InvalidLength,
        SnnStatus::OverlappingBuffers,
        SnnStatus::BufferTooSmall,
        SnnStatus::InvalidActor,
        SnnStatus::NoInference,
        SnnStatus::ModelTruncated,
        SnnStatus::ModelBadMagic,
        SnnStatus::ModelUnsupportedVersion,
        SnnStatus::ModelReservedNonZero,
        SnnStatus::ModelHeaderDecode,
        SnnStatus::ModelTrailingBytes,
        SnnStatus::ModelChecksumMismatch,
        SnnStatus::ModelMisaligned,
        SnnStatus::ModelInconsistentSizes,
        SnnStatus::ModelNonFinite,
        SnnStatus::ModelParamOutOfRange,
        SnnStatus::ModelScaleOutOfRange,
        SnnStatus::ObservationLength,
        SnnStatus::ActionLength,
        SnnStatus::NonFiniteObservation,
        SnnStatus::WorkspaceTooSmall,
        SnnStatus::NotQuantised,
        SnnStatus::ArchitectureNotBuilt,
    ];

    /// A short English description, for logs.
    fn message(self) -> &'static core::ffi::CStr {
        match self {
            SnnStatus::Ok => c"ok",
            SnnStatus::NullPointer => c"a required pointer is NULL",
            SnnStatus::MisalignedPointer => c"a pointer is not aligned for its type",
            SnnStatus::InvalidLength => c"a buffer length does not fit the address space",
            SnnStatus::OverlappingBuffers => c"a written buffer overlaps another buffer",
            SnnStatus::BufferTooSmall => c"a buffer is smaller than needed",
            SnnStatus::InvalidActor => c"not an initialised actor",
            SnnStatus::NoInference => c"no inference has succeeded yet",
            SnnStatus::ModelTruncated => c"model: file truncated",
            SnnStatus::ModelBadMagic => c"model: not a model file (bad magic)",
            SnnStatus::ModelUnsupportedVersion => c"model: unsupported format version",
            SnnStatus::ModelReservedNonZero => c"model: reserved preamble field is not zero",
            SnnStatus::ModelHeaderDecode => c"model: header could not be decoded",
            SnnStatus::ModelTrailingBytes => c"model: unexpected bytes after the last blob",
            SnnStatus::ModelChecksumMismatch => c"model: checksum mismatch",
            SnnStatus::ModelMisaligned => c"model: buffer is not 4-byte aligned",
            SnnStatus::ModelInconsistentSizes => c"model: inconsistent sizes",
            SnnStatus::ModelNonFinite => c"model: non-finite parameter",
            SnnStatus::ModelParamOutOfRange => c"model: parameter out of range",
            SnnStatus::ModelScaleOutOfRange => c"model: weight scale out of range",
            SnnStatus::ObservationLength => c"observation length is not the model's",
            SnnStatus::ActionLength => c"action length is not the model's",
            SnnStatus::NonFiniteObservation => c"observation is not finite",
            SnnStatus::WorkspaceTooSmall => c"model needs a larger workspace than this build's",
            SnnStatus::NotQuantised => c"the fixed-point path needs a quantised model",
            SnnStatus::ArchitectureNotBuilt => c"architecture not built",
        }
    }
}

impl From<ModelError> for SnnStatus {
    fn from(e: ModelError) -> Self {
        match e {
            ModelError::Truncated { .. } => SnnStatus::ModelTruncated,
            ModelError::BadMagic => SnnStatus::ModelBadMagic,
            ModelError::UnsupportedVersion { .. } => SnnStatus::ModelUnsupportedVersion,
            ModelError::ReservedNonZero(_) => SnnStatus::ModelReservedNonZero,
            ModelError::HeaderDecode => SnnStatus::ModelHeaderDecode,
            ModelError::TrailingBytes(_) => SnnStatus::ModelTrailingBytes,
            ModelError::ChecksumMismatch { .. } => SnnStatus::ModelChecksumMismatch,
            ModelError::Misaligned => SnnStatus::ModelMisaligned,
            ModelError::InconsistentSizes(_) => SnnStatus::ModelInconsistentSizes,
            ModelError::NonFinite(_) => SnnStatus::ModelNonFinite,
            ModelError::ParamOutOfRange(_) => SnnStatus::ModelParamOutOfRange,
            ModelError::ScaleOutOfRange { .. } => SnnStatus::ModelScaleOutOfRange,
        }
    }
}

impl From<InferError> for SnnStatus {
    fn from(e: InferError) -> Self {
        match e {
            InferError::ObservationLength { .. } => SnnStatus::ObservationLength,
            InferError::ActionLength { .. } => SnnStatus::ActionLength,
            InferError::NonFiniteObservation(_) => SnnStatus::NonFiniteObservation,
            InferError::WorkspaceTooSmall { .. } => SnnStatus::WorkspaceTooSmall,
            InferError::NotQuantised => SnnStatus::NotQuantised,
            InferError::ArchitectureNotBuilt => SnnStatus::ArchitectureNotBuilt,
        }
    }
}

/// Neuron model of a model's spiking layers.
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SnnNeuronKind {
    /// Leaky integrate-and-fire.
    Lif = 0,
    /// Current-based LIF (PopSAN).
    Clif = 1,
    /// Second-order dynamic neuron (MDC-SAN).
    Dn = 2,
}

/// How a model stores its weights.
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SnnWeightFormat {
    /// f32: the f32 path only.
    F32 = 0,
    /// i16 with a power-of-two scale: both paths.
    I16 = 1,
    /// i8 with a power-of-two scale: both paths.
    I8 = 2,
}

/// What a validated model needs and produces.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SnnModelInfo {
    /// Values of one observation (`obs_len`): the sensor values, then `history` past commands.
    pub obs_dim: u32,
    /// Sensor values per observation: `obs_dim - history * act_dim`.
    pub sensor_dim: u32,
    /// Past commands the model expects after the sensor values, oldest first (format version 4).
    pub history: u32,
    /// Values of one action (`action_len`).
    pub act_dim: u32,
    /// Timesteps per inference.
    pub timesteps: u32,
    /// Populations the counters cover: the encoder and every spiking layer.
    pub populations: u32,
    /// Output-population neurons: the values `snn_output_counts` writes.
    pub output_neurons: u32,
    /// Workspace state words the model needs (this build holds `snn_capacity_state_words()`).
    pub state_words: u32,
    /// Widest population of the model (this build holds `snn_capacity_width()`).
    pub width: u32,
    /// Neuron model of the spiking layers.
    pub neuron: SnnNeuronKind,
    /// Weight storage: `SNN_WEIGHT_FORMAT_F32` models run on the f32 path only.
    pub weights: SnnWeightFormat,
}

impl SnnModelInfo {
    /// The numbers of a validated model.
    fn of(m: &Model<'_>) -> Self {
        let h = &m.header;
        // Below 2^32 for every model the loader accepts; saturate rather than wrap if not.
        let n = |x: usize| u32::try_from(x).unwrap_or(u32::MAX);
        SnnModelInfo {
            obs_dim: h.obs_dim.into(),
            sensor_dim: n(m.sensor_dim()),
            history: m.control.history.into(),
            act_dim: h.act_dim.into(),
            timesteps: h.timesteps.into(),
            populations: n(m.layers.len() + 1),
            output_neurons: n(h.output_neurons()),
            state_words: n(m.state_words()),
            width: n(m.max_width()),
            neuron: match h.neuron.kind {
                NeuronKind::Lif => SnnNeuronKind::Lif,
                NeuronKind::Clif => SnnNeuronKind::Clif,
                NeuronKind::Dn => SnnNeuronKind::Dn,
            },
            weights: match h.weights {
                WeightFormat::F32 => SnnWeightFormat::F32,
                WeightFormat::I16 => SnnWeightFormat::I16,
                WeightFormat::I8 => SnnWeightFormat::I8,
            },
        }
    }
}

/// Activity of one inference.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SnnCounters {
    /// Spikes over all timesteps: the encoder at index 0, then each spiking layer.
    pub spikes: [u32; SNN_MAX_POPULATIONS],
    /// Neurons per population, to turn spike counts into firing rates.
    pub neurons: [u32; SNN_MAX_POPULATIONS],
    /// Entries of `spikes` and `neurons` in use (encoder and spiking layers).
    pub populations: u32,
    /// Timesteps of the inference.
    pub timesteps: u32,
    /// Synaptic operations: each presynaptic spike times its fan-out.
    pub sops: u64,
    /// Multiply-accumulates a dense ANN actor of the same shape would need.
    pub dense_macs: u64,
    /// Dense multiply-accumulates of the spiking actor itself (current encoder only, else 0).
    pub macs: u64,
}

impl From<&Counters> for SnnCounters {
    fn from(c: &Counters) -> Self {
        SnnCounters {
            spikes: c.spikes,
            neurons: c.neurons,
            populations: u32::try_from(c.populations).unwrap_or(u32::MAX),
            timesteps: c.timesteps,
            sops: c.sops,
            dense_macs: c.dense_macs,
            macs: c.macs,
        }
    }
}

/// "SNNA": marks memory that holds a successfully initialised actor.
const TAG: u32 = u32::from_le_bytes(*b"SNNA");

/// Which workspace view the last successful inference wrote.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Last {
    None,
    Fixed,
    Float,
}

/// One workspace for both paths: an actor runs one inference at a time.
union Scratch {
    fixed: ManuallyDrop<Workspace<FixedPath, STATE_WORDS, WIDTH>>,
    float: ManuallyDrop<Workspace<F32Path, STATE_WORDS, WIDTH>>,
}

/// An actor (opaque): `snn_memory_size()` bytes of caller memory that `snn_actor_init` fills.
// The model (borrowing the caller's model bytes), the prepared fixed-point actor and the
// workspace. `fixed` borrows `model` from the same memory, so the memory must never move, and
// every access goes through field pointers: a `&mut SnnActor` would claim `model` exclusively
// while `fixed` holds a shared borrow of it.
pub struct SnnActor {
    tag: u32,
    last: Last,
    model_bytes: &'static [u8],
    model: Model<'static>,
    fixed: Option<FixedActor<'static, 'static>>,
    scratch: Scratch,
}

/// Bytes of memory an actor needs (aligned to `SNN_MEMORY_ALIGN`), for any model this build runs.
#[unsafe(no_mangle)]
pub extern "C" fn snn_memory_size() -> usize {
    size_of::<SnnActor>()
}

/// Workspace state words of this build (`SNN_CORE_C_STATE_WORDS` when it was built).
#[unsafe(no_mangle)]
pub extern "C" fn snn_capacity_state_words() -> usize {
    STATE_WORDS
}

/// Widest population this build's workspace holds (`SNN_CORE_C_WIDTH` when it was built).
#[unsafe(no_mangle)]
pub extern "C" fn snn_capacity_width() -> usize {
    WIDTH
}

/// A caller's buffer as an address range.
#[derive(Clone, Copy)]
struct Span {
    start: usize,
    end: usize,
    /// Whether the call writes it.
    written: bool,
}

impl Span {
    /// No bytes: overlaps nothing (an optional buffer that was not given).
    const EMPTY: Span = Span {
        start: 0,
        end: 0,
        written: false,
    };

    /// The range of `len` values of `T` at `ptr`, if `ptr` is not NULL, aligned for `T` and the
    /// range fits the address space (what `core::slice::from_raw_parts` requires).
    fn of<T>(ptr: *const T, len: usize, written: bool) -> Result<Span, SnnStatus> {
        if ptr.is_null() {
            return Err(SnnStatus::NullPointer);
        }
        if !ptr.is_aligned() {
            return Err(SnnStatus::MisalignedPointer);
        }
        let bytes = len
            .checked_mul(size_of::<T>())
            .filter(|&b| b <= isize::MAX as usize)
            .ok_or(SnnStatus::InvalidLength)?;
        let start = ptr as usize;
        let end = start.checked_add(bytes).ok_or(SnnStatus::InvalidLength)?;
        Ok(Span {
            start,
            end,
            written,
        })
    }

    /// Whether the two ranges share a byte.
    fn overlaps(&self, other: &Span) -> bool {
        self.start < self.end
            && other.start < other.end
            && self.start < other.end
            && other.start < self.end
    }
}

/// Refuses calls in which a buffer that is written overlaps any other: Rust may not alias them.
fn disjoint(spans: &[Span]) -> Result<(), SnnStatus> {
    for (i, a) in spans.iter().enumerate() {
        for b in &spans[i + 1..] {
            if (a.written || b.written) && a.overlaps(b) {
                return Err(SnnStatus::OverlappingBuffers);
            }
        }
    }
    Ok(())
}

/// The span of an initialised actor, or why `actor` is not one.
///
/// # Safety
/// `actor` must be NULL or point to at least `snn_memory_size()` readable bytes.
unsafe fn actor_span(actor: *const SnnActor, written: bool) -> Result<Span, SnnStatus> {
    let span = Span::of(actor, 1, written)?;
    // SAFETY: non-NULL and aligned (checked above), readable by the caller's contract.
    if unsafe { addr_of!((*actor).tag).read() } != TAG {
        return Err(SnnStatus::InvalidActor);
    }
    Ok(span)
}

/// Turns a result into the status C sees.
fn status(r: Result<(), SnnStatus>) -> SnnStatus {
    r.err().unwrap_or(SnnStatus::Ok)
}

/// Validates the model file of `model_len` bytes at `model` and describes it in `*info`.
///
/// Needs no actor memory: use it to size a build (`state_words`, `width`) or to check a model
/// before it is stored. `model` must be 4-byte aligned.
///
/// # Safety
/// `model` must point to `model_len` readable bytes and `info` to a writable `snn_model_info`
/// (each may be NULL, which is refused).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn snn_model_inspect(
    model: *const u8,
    model_len: usize,
    info: *mut SnnModelInfo,
) -> SnnStatus {
    status((|| {
        let m = Span::of(model, model_len, false)?;
        let i = Span::of(info, 1, true)?;
        disjoint(&[m, i])?;
        // SAFETY: checked non-NULL, aligned and in the address space; readable by contract.
        let bytes = unsafe { core::slice::from_raw_parts(model, model_len) };
        let parsed = Model::from_bytes(bytes)?;
        // SAFETY: checked non-NULL and aligned, writable by contract, no live reference to it.
        unsafe { info.write(SnnModelInfo::of(&parsed)) };
        Ok(())
    })())
}

/// Validates the model at `model` and builds an actor for it in `memory`; `*actor` receives
/// the handle (the same address as `memory`), or NULL if the call fails.
///
/// `memory` must hold `snn_memory_size()` bytes aligned to `SNN_MEMORY_ALIGN`; `model` must be
/// 4-byte aligned. The actor reads the model in place: keep the model bytes unchanged and the
/// memory where it is (never copy or move it) for as long as the actor is used. Initialising
/// memory that held an actor replaces it; a failed call leaves no valid actor in `memory`.
///
/// # Safety
/// `memory` must point to `memory_len` writable bytes, `model` to `model_len` readable bytes
/// that outlive the actor, and `actor` to a writable pointer (NULLs are refused).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn snn_actor_init(
    memory: *mut c_void,
    memory_len: usize,
    model: *const u8,
    model_len: usize,
    actor: *mut *mut SnnActor,
) -> SnnStatus {
    status((|| {
        let out = Span::of(actor, 1, true)?;
        // SAFETY: checked non-NULL and aligned, writable by contract.
        unsafe { actor.write(ptr::null_mut()) };
        if memory.is_null() {
            return Err(SnnStatus::NullPointer);
        }
        if !(memory as usize).is_multiple_of(SNN_MEMORY_ALIGN) {
            return Err(SnnStatus::MisalignedPointer);
        }
        let mem = Span::of(memory.cast::<u8>(), memory_len, true)?;
        let m = Span::of(model, model_len, false)?;
        disjoint(&[mem, m, out])?;
        if memory_len < size_of::<SnnActor>() {
            return Err(SnnStatus::BufferTooSmall);
        }
        let p = memory.cast::<SnnActor>();
        // SAFETY: `p` is aligned (SNN_MEMORY_ALIGN ≥ the actor's alignment, checked at compile
        // time) and has room for an actor; clearing the tag first means a failure below leaves
        // no valid actor behind.
        unsafe { addr_of_mut!((*p).tag).write(0) };
        // SAFETY: checked non-NULL, aligned and in the address space; the caller keeps the bytes
        // alive and unchanged while the actor is used, which is what 'static stands for here.
        let bytes: &'static [u8] = unsafe { core::slice::from_raw_parts(model, model_len) };
        let parsed = Model::from_bytes(bytes)?;
        if parsed.state_words() > STATE_WORDS || parsed.max_width() > WIDTH {
            return Err(SnnStatus::WorkspaceTooSmall);
        }
        // SAFETY: every field is written through its own pointer before the tag marks the actor
        // valid; `model` gets its final address before `fixed` borrows it there.
        unsafe {
            addr_of_mut!((*p).last).write(Last::None);
            addr_of_mut!((*p).model_bytes).write(bytes);
            addr_of_mut!((*p).model).write(parsed);
            let model: &'static Model<'static> = &*addr_of!((*p).model);
            let fixed = if model.header.weights.is_quantised() {
                Some(FixedActor::new(model)?)
            } else {
                None
            };
            addr_of_mut!((*p).fixed).write(fixed);
            // The workspace holds only integer and f32 arrays (snn-core's network.rs), so zero
            // bytes are a valid workspace for both views (Workspace::new() is exactly that),
            // built in place rather than as a stack temporary of the workspace's size.
            addr_of_mut!((*p).scratch).write_bytes(0, 1);
            addr_of_mut!((*p).tag).write(TAG);
            actor.write(p);
        }
        Ok(())
    })())
}

/// Describes the model of an initialised actor in `*info`.
///
/// # Safety
/// `actor` must come from `snn_actor_init` (or be NULL, which is refused) and `info` must point
/// to a writable `snn_model_info`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn snn_actor_info(
    actor: *const SnnActor,
    info: *mut SnnModelInfo,
) -> SnnStatus {
    status((|| {
        // SAFETY: the caller's contract.
        let a = unsafe { actor_span(actor, false) }?;
        disjoint(&[a, Span::of(info, 1, true)?])?;
        // SAFETY: an initialised actor (tag checked), `info` checked and disjoint from it.
        unsafe { info.write(SnnModelInfo::of(&*addr_of!((*actor).model))) };
        Ok(())
    })())
}

/// The parts of an actor one inference uses.
struct Parts<'a> {
    model: &'static Model<'static>,
    fixed: Option<&'a FixedActor<'static, 'static>>,
    scratch: &'a mut Scratch,
}

/// Checks the buffers of an inference, runs `infer` on them and records what it wrote.
///
/// # Safety
/// `actor`, `obs`, `action` and `counters` as `snn_infer_q16` requires.
unsafe fn run<T>(
    actor: *mut SnnActor,
    (obs, obs_len): (*const T, usize),
    (action, action_len): (*mut T, usize),
    counters: *mut SnnCounters,
    path: Last,
    infer: impl FnOnce(Parts<'_>, &[T], &mut [T], &mut Counters) -> Result<(), InferError>,
) -> Result<(), SnnStatus> {
    // SAFETY: the caller's contract.
    let a = unsafe { actor_span(actor, true) }?;
    // SAFETY: an initialised actor, so `model_bytes` is set.
    let model_bytes = unsafe { *addr_of!((*actor).model_bytes) };
    let model = Span::of(model_bytes.as_ptr(), model_bytes.len(), false)?;
    let o = Span::of(obs, obs_len, false)?;
    let w = Span::of(action.cast_const(), action_len, true)?;
    let c = if counters.is_null() {
        Span::EMPTY
    } else {
        Span::of(counters.cast_const(), 1, true)?
    };
    disjoint(&[a, model, o, w, c])?;
    let mut activity = Counters::default();
    // SAFETY: the actor is initialised (tag checked); the slices were checked above and are
    // disjoint from it and from each other where written. The model and the fixed actor are
    // only read, the workspace is the one part borrowed mutably, through its own pointer.
    let result = unsafe {
        addr_of_mut!((*actor).last).write(Last::None);
        let parts = Parts {
            model: &*addr_of!((*actor).model),
            fixed: (*addr_of!((*actor).fixed)).as_ref(),
            scratch: &mut *addr_of_mut!((*actor).scratch),
        };
        infer(
            parts,
            core::slice::from_raw_parts(obs, obs_len),
            core::slice::from_raw_parts_mut(action, action_len),
            &mut activity,
        )
    };
    result?;
    // SAFETY: as above; the slices' borrows have ended.
    unsafe {
        addr_of_mut!((*actor).last).write(path);
        if !counters.is_null() {
            counters.write(SnnCounters::from(&activity));
        }
    }
    Ok(())
}

/// Runs one fixed-point inference: `obs_len` Q15.16 observation values (raw `int32_t` bits, value
/// * 65536) to `action_len` Q15.16 action values, bit-exact with the firmware and the host.
///
/// `counters` may be NULL; otherwise it receives the inference's activity. The observation is
/// the model's full input: with a command history (`snn_model_info.history`), the sensor values
/// followed by the last commands, oldest first.
///
/// # Safety
/// `actor` must come from `snn_actor_init`, `obs` point to `obs_len` readable values, `action`
/// to `action_len` writable values and `counters` be NULL or writable (NULLs are refused where
/// a buffer is required). No other call may use the actor meanwhile.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn snn_infer_q16(
    actor: *mut SnnActor,
    obs: *const i32,
    obs_len: usize,
    action: *mut i32,
    action_len: usize,
    counters: *mut SnnCounters,
) -> SnnStatus {
    // Q16 is a transparent i32 (the `fixed` crate's FixedI32), so the C bits are its values.
    let (obs, action) = (obs.cast::<Q16>(), action.cast::<Q16>());
    // SAFETY: the caller's contract.
    status(unsafe {
        run(
            actor,
            (obs, obs_len),
            (action, action_len),
            counters,
            Last::Fixed,
            |p, obs, action, c| {
                let actor = p.fixed.ok_or(InferError::NotQuantised)?;
                actor.infer(&mut p.scratch.fixed, obs, action, c)
            },
        )
    })
}

/// Runs one inference on the f32 reference path (f32 models too; slower on MCUs without an FPU).
///
/// As `snn_infer_q16`, with f32 values; a NaN or infinite observation is refused.
///
/// # Safety
/// As `snn_infer_q16`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn snn_infer_f32(
    actor: *mut SnnActor,
    obs: *const f32,
    obs_len: usize,
    action: *mut f32,
    action_len: usize,
    counters: *mut SnnCounters,
) -> SnnStatus {
    // SAFETY: the caller's contract.
    status(unsafe {
        run(
            actor,
            (obs, obs_len),
            (action, action_len),
            counters,
            Last::Float,
            // The f32 actor's constants cost a few operations per action, so it is not kept.
            |p, obs, action, c| F32Actor::new(p.model)?.infer(&mut p.scratch.float, obs, action, c),
        )
    })
}

/// Copies the output population's spike counts of the last successful inference (one byte per
/// output neuron, `dec_pop` per action) to `counts`, which holds `counts_len` bytes (at least
/// `snn_model_info.output_neurons`).
///
/// # Safety
/// `actor` must come from `snn_actor_init` and `counts` point to `counts_len` writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn snn_output_counts(
    actor: *const SnnActor,
    counts: *mut u8,
    counts_len: usize,
) -> SnnStatus {
    status((|| {
        // SAFETY: the caller's contract.
        let a = unsafe { actor_span(actor, false) }?;
        disjoint(&[a, Span::of(counts.cast_const(), counts_len, true)?])?;
        // SAFETY: an initialised actor; only read here.
        let (last, model) = unsafe { (*addr_of!((*actor).last), &*addr_of!((*actor).model)) };
        // SAFETY: `last` names the view the last inference wrote (both are valid anyway).
        let src = unsafe {
            let scratch = &*addr_of!((*actor).scratch);
            match last {
                Last::None => return Err(SnnStatus::NoInference),
                Last::Fixed => scratch.fixed.output_counts(),
                Last::Float => scratch.float.output_counts(),
            }
        };
        let n = model.header.output_neurons();
        if counts_len < n {
            return Err(SnnStatus::BufferTooSmall);
        }
        // SAFETY: `counts` checked above, disjoint from the actor, `n` ≤ `counts_len`.
        unsafe { ptr::copy_nonoverlapping(src.as_ptr(), counts, n) };
        Ok(())
    })())
}

/// A static, NUL-terminated description of a status code ("unknown status" for other values).
#[unsafe(no_mangle)]
pub extern "C" fn snn_status_str(status: i32) -> *const c_char {
    SnnStatus::ALL
        .iter()
        .find(|&&s| s as i32 == status)
        .map_or(c"unknown status", |s| s.message())
        .as_ptr()
}

/// Q15.16 bits of `x` as the model's constants are quantised: rounded half away from zero,
/// saturated, NaN to 0 (no floating-point library needed).
#[unsafe(no_mangle)]
pub extern "C" fn snn_q16_from_f32(x: f32) -> i32 {
    f32_to_fixed_bits(x, Q16_FRAC)
}

/// The value of Q15.16 bits, rounded to the nearest f32.
#[unsafe(no_mangle)]
pub extern "C" fn snn_q16_to_f32(bits: i32) -> f32 {
    Q16::from_bits(bits).to_num()
}

/// Stops the core on a panic: none can unwind into C, and none is reachable on inputs that the
/// checks above and the model loader accept; a watchdog or debugger finds the core here.
#[cfg(target_os = "none")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {
        core::hint::spin_loop();
    }
}
