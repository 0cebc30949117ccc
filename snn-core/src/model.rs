//! The versioned model file: a 16-byte preamble, a postcard header, aligned little-endian blobs.
//!
//! The layout is specified in `docs/model-format.md`. [`Model::from_bytes`] borrows every weight
//! array straight from the input bytes (e.g. from flash) and validates everything first; it never
//! panics on any input.

use crate::arch::{Architecture, Decoder};
use crate::control::{LoopRecord, MAX_HISTORY};
use crate::crc::crc32;
use crate::neuron::{NeuronKind, NeuronParams};
use heapless::Vec as HVec;
use serde::{Deserialize, Serialize};

/// Encoder widths at or below this (in magnitude) are refused: the fixed-point path takes 1/σ
/// in Q15.16, and such a neuron fires only where the observation equals its mean.
pub const MIN_ENC_SIGMA: f32 = 1e-4;

/// First four bytes of every model file.
pub const MAGIC: [u8; 4] = *b"SNNM";
/// The newest format version this build reads and writes (version 4: a loop record).
pub const FORMAT_VERSION: u16 = 4;
/// The version written for models that version 3 can describe ([`LoopRecord::NOMINAL`]).
pub const ARCH_FORMAT_VERSION: u16 = 3;
/// The version written for models that version 2 can describe ([`Architecture::POPSAN`]), so
/// readers built before version 3 keep reading them.
pub const POPSAN_FORMAT_VERSION: u16 = 2;
/// The oldest format version this build reads: version 1, which has no provenance record.
pub const OLDEST_FORMAT_VERSION: u16 = 1;
/// Length of the fixed preamble (magic, version, reserved, header length, CRC-32).
pub const PREAMBLE_LEN: usize = 16;
/// Every blob starts at a multiple of this many bytes from the start of the file.
pub const BLOB_ALIGN: usize = 16;
/// Most hidden layers a model may have.
pub const MAX_HIDDEN: usize = 6;
/// Most spiking layers (hidden layers plus the output population).
pub const MAX_LAYERS: usize = MAX_HIDDEN + 1;
/// Most action dimensions.
pub const MAX_ACT: usize = 32;
/// Widest layer (including the encoder population); keeps i16 sums inside an i32 accumulator.
pub const MAX_WIDTH: usize = 8192;
/// Largest encoder or decoder population per dimension.
pub const MAX_POP: u8 = 64;
/// Most timesteps per inference (spike counts are kept in a u8).
pub const MAX_TIMESTEPS: u8 = 255;
/// Largest power-of-two weight shift accepted for quantised layers.
pub const MAX_SHIFT: u8 = 24;
/// Longest string of a provenance record, in bytes (UTF-8).
pub const MAX_PROVENANCE_STR: usize = 255;

/// How the spiking layers' weights are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum WeightFormat {
    /// f32; runs on the f32 path only.
    F32,
    /// i16 with a per-layer power-of-two scale; runs on both paths.
    I16,
    /// i8 with a per-layer power-of-two scale; runs on both paths.
    I8,
}

impl WeightFormat {
    /// Bytes per stored weight.
    pub const fn bytes(self) -> usize {
        match self {
            WeightFormat::F32 => 4,
            WeightFormat::I16 => 2,
            WeightFormat::I8 => 1,
        }
    }

    /// Whether the fixed-point path (and its quantised side blobs) is available.
    pub const fn is_quantised(self) -> bool {
        !matches!(self, WeightFormat::F32)
    }
}

/// The postcard-encoded header: everything about the network except the arrays.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Neuron model and its constants.
    pub neuron: NeuronParams,
    /// Timesteps T per inference.
    pub timesteps: u8,
    /// Observation dimension M_s.
    pub obs_dim: u16,
    /// Action dimension M_a.
    pub act_dim: u16,
    /// Encoder neurons per observation dimension.
    pub enc_pop: u8,
    /// Output-population neurons per action dimension.
    pub dec_pop: u8,
    /// Encoder IF threshold V_E.
    pub enc_threshold: f32,
    /// Hidden layer widths.
    pub hidden: HVec<u16, MAX_HIDDEN>,
    /// Storage of the spiking layers' weights.
    pub weights: WeightFormat,
    /// Per spiking layer: stored weight = round(w · 2^shift); empty for f32 weights.
    pub shifts: HVec<u8, MAX_LAYERS>,
    /// Lower action bounds.
    pub action_low: HVec<f32, MAX_ACT>,
    /// Upper action bounds.
    pub action_high: HVec<f32, MAX_ACT>,
}

impl Header {
    /// Number of encoder neurons, M_s · enc_pop.
    pub fn encoder_neurons(&self) -> usize {
        self.obs_dim as usize * self.enc_pop as usize
    }

    /// Number of output-population neurons, M_a · dec_pop.
    pub fn output_neurons(&self) -> usize {
        self.act_dim as usize * self.dec_pop as usize
    }

    /// Number of spiking layers (hidden layers plus the output population).
    pub fn layer_count(&self) -> usize {
        self.hidden.len() + 1
    }

    /// (inputs, outputs) of spiking layer `l`.
    pub fn layer_shape(&self, l: usize) -> (usize, usize) {
        let inputs = if l == 0 {
            self.encoder_neurons()
        } else {
            self.hidden[l - 1] as usize
        };
        let outputs = if l < self.hidden.len() {
            self.hidden[l] as usize
        } else {
            self.output_neurons()
        };
        (inputs, outputs)
    }

    /// Byte length of every blob, in file order (see docs/model-format.md).
    pub(crate) fn blob_lengths(&self, arch: &Architecture) -> BlobLengths {
        let mut b = BlobLengths::default();
        let enc = self.encoder_neurons() * 4;
        let mut push = |n: usize| {
            // Capacity is MAX_BLOBS, which covers the largest header the decoder accepts.
            let _ = b.lens.push(n);
        };
        push(enc);
        push(enc);
        for l in 0..self.layer_count() {
            let (i, o) = self.layer_shape(l);
            push(i * o * self.weights.bytes());
            push(o * 4);
        }
        push(self.output_neurons() * 4);
        push(self.act_dim as usize * 4);
        if arch.intra {
            push(self.output_neurons() * self.dec_pop as usize * self.weights.bytes());
            push(self.output_neurons() * 4);
        }
        if self.weights.is_quantised() {
            push(enc);
            push(enc);
            for l in 0..self.layer_count() {
                push(self.layer_shape(l).1 * 4);
            }
            push(self.output_neurons() * 4);
            push(self.act_dim as usize * 4);
            if arch.intra {
                push(self.output_neurons() * 4);
            }
        }
        b
    }
}

/// The sizes of a network that decide its workspace's state words.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StateSizes {
    /// Encoder neurons, obs_dim · enc_pop.
    pub encoder_neurons: usize,
    /// Neurons of the first spiking layer.
    pub first_width: usize,
    /// Neurons of all spiking layers (hidden layers and the output population).
    pub spiking_neurons: usize,
    /// Output-population neurons, act_dim · dec_pop.
    pub output_neurons: usize,
    /// Action dimensions.
    pub act_dim: usize,
}

/// State words a workspace needs for a network of this shape, as [`crate::network`] lays them
/// out: the encoder's potentials and stimulations; with the current encoder the first layer's
/// input currents (the same at every timestep, computed once); `kind.state_words()` per neuron of
/// the spiking layers; with intra-layer connections the output population's spikes of the
/// previous timestep; with a membrane decoder four words per action (its integrator, sum,
/// maximum and minimum).
///
/// A function of the shape alone, so deployment limits can be checked before a model exists;
/// [`Model::state_words`] is this of a loaded model. Saturates instead of overflowing.
pub const fn state_words(kind: NeuronKind, arch: &Architecture, s: &StateSizes) -> usize {
    let cache = match arch.encoder {
        crate::Encoder::Spike => 0,
        crate::Encoder::Current => s.first_width,
    };
    let prev = if arch.intra { s.output_neurons } else { 0 };
    let readout = if arch.decoder.is_membrane() {
        s.act_dim.saturating_mul(4)
    } else {
        0
    };
    s.encoder_neurons
        .saturating_mul(2)
        .saturating_add(cache)
        .saturating_add(kind.state_words().saturating_mul(s.spiking_neurons))
        .saturating_add(prev)
        .saturating_add(readout)
}

/// Where a model came from: the training run that exported it (format version 2).
///
/// Strings are borrowed from the model file; the loader checks that each is UTF-8 of at most
/// [`MAX_PROVENANCE_STR`] bytes without control characters, and that `eval_return` is finite.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance<'a> {
    /// Gymnasium task id the actor was trained on, e.g. `InvertedDoublePendulum-v4`.
    pub env: &'a str,
    /// Training method, e.g. `pt-lif`.
    pub method: &'a str,
    /// Name of the run (its folder).
    pub run: &'a str,
    /// The trainer that wrote the file, e.g. `host-trainer 0.1.0 (git abc1234)`.
    pub trainer_version: &'a str,
    /// Environment steps of training.
    pub steps: u64,
    /// Training seed.
    pub seed: u64,
    /// Mean evaluation return at export.
    pub eval_return: f32,
}

impl Provenance<'_> {
    /// The loader's checks of the record's values (the writer runs the loader too).
    fn check(&self) -> Result<(), ModelError> {
        for s in [self.env, self.method, self.run, self.trainer_version] {
            if s.len() > MAX_PROVENANCE_STR {
                return Err(ModelError::InconsistentSizes(
                    "provenance string longer than MAX_PROVENANCE_STR bytes",
                ));
            }
            // Names end up in terminals and logs; control characters there can rewrite them.
            if s.chars().any(char::is_control) {
                return Err(ModelError::ParamOutOfRange("provenance strings"));
            }
        }
        if !self.eval_return.is_finite() {
            return Err(ModelError::NonFinite("eval_return"));
        }
        Ok(())
    }
}

const MAX_BLOBS: usize = 4 + 2 * MAX_LAYERS + 2 + 4 + MAX_LAYERS + 2 + 1;

#[derive(Default)]
pub(crate) struct BlobLengths {
    pub(crate) lens: HVec<usize, MAX_BLOBS>,
}

/// Rounds `n` up to the blob alignment.
pub(crate) const fn align_up(n: usize) -> usize {
    n.div_ceil(BLOB_ALIGN) * BLOB_ALIGN
}

/// Why a model file was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ModelError {
    /// The file ends before the preamble, the header or a blob does.
    #[error("model file truncated: {needed} bytes needed, {actual} present")]
    Truncated {
        /// Bytes the file must have.
        needed: usize,
        /// Bytes it has.
        actual: usize,
    },
    /// The first four bytes are not `SNNM`.
    #[error("not a model file: bad magic")]
    BadMagic,
    /// A format version this build does not read.
    #[error(
        "unsupported model format version {found} (this build reads versions {oldest} to {supported})",
        oldest = OLDEST_FORMAT_VERSION
    )]
    UnsupportedVersion {
        /// Version in the file.
        found: u16,
        /// Newest version this build reads.
        supported: u16,
    },
    /// The reserved preamble field is not zero.
    #[error("reserved preamble field is {0:#06x}, expected 0")]
    ReservedNonZero(u16),
    /// postcard could not decode the header.
    #[error("model header could not be decoded")]
    HeaderDecode,
    /// Bytes follow the last blob.
    #[error("{0} unexpected bytes after the last blob")]
    TrailingBytes(usize),
    /// The CRC-32 over header and blobs does not match.
    #[error("checksum mismatch: stored {stored:#010x}, computed {computed:#010x}")]
    ChecksumMismatch {
        /// CRC in the preamble.
        stored: u32,
        /// CRC of the bytes present.
        computed: u32,
    },
    /// The buffer does not start on a 4-byte boundary, so blobs cannot be used in place.
    #[error("model buffer is not 4-byte aligned (wrap it in `snn_core::Aligned`)")]
    Misaligned,
    /// Sizes in the header contradict each other or the limits.
    #[error("inconsistent sizes: {0}")]
    InconsistentSizes(&'static str),
    /// A NaN or infinite parameter.
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
    /// A finite parameter outside its valid range.
    #[error("parameter {0} out of range")]
    ParamOutOfRange(&'static str),
    /// A quantisation shift outside 0..=MAX_SHIFT.
    #[error("weight scale of layer {layer} out of range: shift {shift} (max {MAX_SHIFT})")]
    ScaleOutOfRange {
        /// Spiking layer index.
        layer: usize,
        /// Stored shift.
        shift: u8,
    },
}

/// A spiking layer's weights as stored, laid out per presynaptic neuron: `w[j·outputs + k]`.
#[derive(Clone, Copy, Debug)]
pub enum Weights<'a> {
    /// f32 weights.
    F32(&'a [f32]),
    /// i16 weights; the real weight is `w · 2^−shift`.
    I16 {
        /// Stored weights.
        w: &'a [i16],
        /// Power-of-two scale.
        shift: u8,
    },
    /// i8 weights; the real weight is `w · 2^−shift`.
    I8 {
        /// Stored weights.
        w: &'a [i8],
        /// Power-of-two scale.
        shift: u8,
    },
}

/// One spiking layer, borrowed from the model bytes.
#[derive(Clone, Copy, Debug)]
pub struct Layer<'a> {
    /// Presynaptic neurons.
    pub inputs: usize,
    /// Neurons in this layer.
    pub outputs: usize,
    /// Weights, one row of `outputs` per presynaptic neuron.
    pub weights: Weights<'a>,
    /// f32 biases.
    pub bias: &'a [f32],
    /// Q15.16 biases (empty for f32 models).
    pub bias_q: &'a [i32],
}

/// The output population's intra-layer connections (format version 3), borrowed from the file.
#[derive(Clone, Copy, Debug)]
pub struct Intra<'a> {
    /// Weights per presynaptic output neuron J = g·pop + j: `w[J·pop + i]` feeds neuron g·pop + i
    /// of the same action group g (self for i = j, lateral otherwise); scale as the layers'.
    pub weights: Weights<'a>,
    /// f32 biases, one per output neuron.
    pub bias: &'a [f32],
    /// Q15.16 biases (empty for f32 models).
    pub bias_q: &'a [i32],
}

/// The fixed-point side parameters of a quantised model, all Q15.16.
#[derive(Clone, Copy, Debug)]
pub struct FixedParams<'a> {
    /// Encoder means.
    pub enc_mu: &'a [i32],
    /// Encoder inverse widths 1/σ.
    pub enc_inv_sigma: &'a [i32],
    /// Decoder weights, `dec_pop` per action.
    pub dec_w: &'a [i32],
    /// Decoder biases.
    pub dec_b: &'a [i32],
}

/// A validated model whose arrays borrow from the file bytes.
#[derive(Clone, Debug)]
pub struct Model<'a> {
    /// The decoded header.
    pub header: Header,
    /// Encoder means µ, `enc_pop` per observation dimension.
    pub enc_mu: &'a [f32],
    /// Encoder widths σ.
    pub enc_sigma: &'a [f32],
    /// Spiking layers, hidden first, output population last.
    pub layers: HVec<Layer<'a>, MAX_LAYERS>,
    /// Decoder weights, `dec_pop` per action.
    pub dec_w: &'a [f32],
    /// Decoder biases.
    pub dec_b: &'a [f32],
    /// Present iff the weights are quantised.
    pub fixed: Option<FixedParams<'a>>,
    /// Encoder, decoder and connections ([`Architecture::POPSAN`] for versions 1 and 2).
    pub arch: Architecture,
    /// Present iff `arch.intra`.
    pub intra: Option<Intra<'a>>,
    /// Command history and trained loop conditions ([`LoopRecord::NOMINAL`] before version 4).
    pub control: LoopRecord,
    /// Where the model came from; `None` for version-1 files and files written without it.
    pub provenance: Option<Provenance<'a>>,
}

fn read_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn read_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn cast<T: bytemuck::Pod>(bytes: &[u8]) -> Result<&[T], ModelError> {
    bytemuck::try_cast_slice(bytes).map_err(|_| ModelError::Misaligned)
}

fn all_finite(xs: &[f32], what: &'static str) -> Result<(), ModelError> {
    if xs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ModelError::NonFinite(what))
    }
}

impl<'a> Model<'a> {
    /// Parses and validates a model file, borrowing its arrays.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, ModelError> {
        let actual = bytes.len();
        if actual < PREAMBLE_LEN {
            return Err(ModelError::Truncated {
                needed: PREAMBLE_LEN,
                actual,
            });
        }
        if bytes[0..4] != MAGIC {
            return Err(ModelError::BadMagic);
        }
        let version = read_u16(bytes, 4);
        if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&version) {
            return Err(ModelError::UnsupportedVersion {
                found: version,
                supported: FORMAT_VERSION,
            });
        }
        let reserved = read_u16(bytes, 6);
        if reserved != 0 {
            return Err(ModelError::ReservedNonZero(reserved));
        }
        let header_len = read_u32(bytes, 8) as usize;
        let stored_crc = read_u32(bytes, 12);
        let header_end = PREAMBLE_LEN
            .checked_add(header_len)
            .ok_or(ModelError::HeaderDecode)?;
        if actual < header_end {
            return Err(ModelError::Truncated {
                needed: header_end,
                actual,
            });
        }
        let (header, rest) = postcard::take_from_bytes::<Header>(&bytes[PREAMBLE_LEN..header_end])
            .map_err(|_| ModelError::HeaderDecode)?;
        // Version 3 follows the header with the architecture record, version 2 with the optional
        // provenance record (version 3 after the architecture); postcard checks the strings are
        // UTF-8 and borrows them from `bytes`.
        let (arch, rest) = if version >= 3 {
            postcard::take_from_bytes::<Architecture>(rest).map_err(|_| ModelError::HeaderDecode)?
        } else {
            (Architecture::POPSAN, rest)
        };
        let (control, rest) = if version >= 4 {
            postcard::take_from_bytes::<LoopRecord>(rest).map_err(|_| ModelError::HeaderDecode)?
        } else {
            (LoopRecord::NOMINAL, rest)
        };
        let (provenance, rest) = if version >= 2 {
            postcard::take_from_bytes::<Option<Provenance<'a>>>(rest)
                .map_err(|_| ModelError::HeaderDecode)?
        } else {
            (None, rest)
        };
        if !rest.is_empty() {
            return Err(ModelError::HeaderDecode);
        }
        check_sizes(&header)?;
        check_arch(&header, &arch)?;
        check_control(&header, &control)?;

        let lens = header.blob_lengths(&arch);
        let mut offsets: HVec<usize, MAX_BLOBS> = HVec::new();
        let mut at = align_up(header_end);
        for &len in &lens.lens {
            let _ = offsets.push(at);
            at += align_up(len);
        }
        let needed = at;
        if actual < needed {
            return Err(ModelError::Truncated { needed, actual });
        }
        if actual > needed {
            return Err(ModelError::TrailingBytes(actual - needed));
        }
        let computed = crc32(&bytes[PREAMBLE_LEN..]);
        if computed != stored_crc {
            return Err(ModelError::ChecksumMismatch {
                stored: stored_crc,
                computed,
            });
        }
        if !(bytes.as_ptr() as usize).is_multiple_of(4) {
            return Err(ModelError::Misaligned);
        }

        let mut next = 0usize;
        let mut blob = || {
            let (off, len) = (offsets[next], lens.lens[next]);
            next += 1;
            &bytes[off..off + len]
        };
        let enc_mu: &[f32] = cast(blob())?;
        let enc_sigma: &[f32] = cast(blob())?;
        let mut layers: HVec<Layer<'a>, MAX_LAYERS> = HVec::new();
        for l in 0..header.layer_count() {
            let (inputs, outputs) = header.layer_shape(l);
            let wb = blob();
            let weights = match header.weights {
                WeightFormat::F32 => Weights::F32(cast(wb)?),
                WeightFormat::I16 => Weights::I16 {
                    w: cast(wb)?,
                    shift: header.shifts[l],
                },
                WeightFormat::I8 => Weights::I8 {
                    w: cast(wb)?,
                    shift: header.shifts[l],
                },
            };
            let bias: &[f32] = cast(blob())?;
            let _ = layers.push(Layer {
                inputs,
                outputs,
                weights,
                bias,
                bias_q: &[],
            });
        }
        let dec_w: &[f32] = cast(blob())?;
        let dec_b: &[f32] = cast(blob())?;
        let mut intra = if arch.intra {
            let wb = blob();
            let weights = match header.weights {
                WeightFormat::F32 => Weights::F32(cast(wb)?),
                WeightFormat::I16 => Weights::I16 {
                    w: cast(wb)?,
                    shift: arch.intra_shift,
                },
                WeightFormat::I8 => Weights::I8 {
                    w: cast(wb)?,
                    shift: arch.intra_shift,
                },
            };
            Some(Intra {
                weights,
                bias: cast(blob())?,
                bias_q: &[],
            })
        } else {
            None
        };
        let fixed = if header.weights.is_quantised() {
            let enc_mu_q: &[i32] = cast(blob())?;
            let enc_inv_sigma: &[i32] = cast(blob())?;
            for layer in layers.iter_mut() {
                layer.bias_q = cast(blob())?;
            }
            let dec_w_q: &[i32] = cast(blob())?;
            let dec_b_q: &[i32] = cast(blob())?;
            if let Some(intra) = intra.as_mut() {
                intra.bias_q = cast(blob())?;
            }
            Some(FixedParams {
                enc_mu: enc_mu_q,
                enc_inv_sigma,
                dec_w: dec_w_q,
                dec_b: dec_b_q,
            })
        } else {
            None
        };
        let model = Model {
            header,
            enc_mu,
            enc_sigma,
            layers,
            dec_w,
            dec_b,
            fixed,
            arch,
            intra,
            control,
            provenance,
        };
        model.check_values()?;
        Ok(model)
    }

    fn check_values(&self) -> Result<(), ModelError> {
        let h = &self.header;
        for (name, x) in h.neuron.named_values() {
            if !x.is_finite() {
                return Err(ModelError::NonFinite(name));
            }
        }
        let p = &h.neuron;
        if !(0.0..=1.0).contains(&p.v_decay) {
            return Err(ModelError::ParamOutOfRange("v_decay"));
        }
        if !(0.0..=1.0).contains(&p.i_decay) {
            return Err(ModelError::ParamOutOfRange("i_decay"));
        }
        if !(p.v_th > 0.0 && p.v_th <= 64.0) {
            return Err(ModelError::ParamOutOfRange("v_th"));
        }
        if p.kind == NeuronKind::Dn {
            for (name, x) in [
                ("dn_theta_v", p.dn_theta_v),
                ("dn_theta_u", p.dn_theta_u),
                ("dn_v_reset", p.dn_v_reset),
                ("dn_theta_s", p.dn_theta_s),
            ] {
                if x.abs() > 4.0 {
                    return Err(ModelError::ParamOutOfRange(name));
                }
            }
        }
        if !h.enc_threshold.is_finite() {
            return Err(ModelError::NonFinite("enc_threshold"));
        }
        if !(h.enc_threshold > 0.0 && h.enc_threshold <= 64.0) {
            return Err(ModelError::ParamOutOfRange("enc_threshold"));
        }
        all_finite(&h.action_low, "action_low")?;
        all_finite(&h.action_high, "action_high")?;
        if h.action_low
            .iter()
            .zip(&h.action_high)
            .any(|(lo, hi)| lo >= hi || hi - lo > 60_000.0)
        {
            return Err(ModelError::ParamOutOfRange("action bounds"));
        }
        all_finite(self.enc_mu, "encoder means")?;
        all_finite(self.enc_sigma, "encoder widths")?;
        if self.enc_sigma.iter().any(|s| s.abs() <= MIN_ENC_SIGMA) {
            return Err(ModelError::ParamOutOfRange("encoder widths"));
        }
        for layer in &self.layers {
            if let Weights::F32(w) = layer.weights {
                all_finite(w, "layer weights")?;
            }
            all_finite(layer.bias, "layer biases")?;
        }
        all_finite(self.dec_w, "decoder weights")?;
        all_finite(self.dec_b, "decoder biases")?;
        if let Some(intra) = &self.intra {
            if let Weights::F32(w) = intra.weights {
                all_finite(w, "intra-layer weights")?;
            }
            all_finite(intra.bias, "intra-layer biases")?;
        }
        if let Some(f) = &self.fixed
            && f.enc_inv_sigma.contains(&0)
        {
            return Err(ModelError::ParamOutOfRange("encoder inverse widths"));
        }
        if let Some(p) = &self.provenance {
            p.check()?;
        }
        Ok(())
    }

    /// Where the model came from; `None` for version-1 files and files written without it.
    pub fn provenance(&self) -> Option<Provenance<'a>> {
        self.provenance
    }

    /// Sensor values the plant sends per inference: the actor's input without the command
    /// history the controller appends itself.
    pub fn sensor_dim(&self) -> usize {
        let h = &self.header;
        h.obs_dim as usize - self.control.history as usize * h.act_dim as usize
    }

    /// Number of encoder neurons.
    pub fn encoder_neurons(&self) -> usize {
        self.header.encoder_neurons()
    }

    /// Widest population (encoder, hidden or output); a workspace needs at least this width.
    pub fn max_width(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.outputs)
            .fold(self.encoder_neurons(), usize::max)
    }

    /// State words a workspace needs: encoder potentials and stimulations plus neuron state.
    pub fn state_words(&self) -> usize {
        let h = &self.header;
        let sizes = StateSizes {
            encoder_neurons: self.encoder_neurons(),
            first_width: self.layers[0].outputs,
            spiking_neurons: self.layers.iter().map(|l| l.outputs).sum(),
            output_neurons: h.output_neurons(),
            act_dim: h.act_dim as usize,
        };
        state_words(h.neuron.kind, &self.arch, &sizes)
    }

    /// Dense multiply-accumulates the spiking actor itself does per inference: the current
    /// encoder's first layer, once (its input is the same at every timestep); 0 otherwise.
    pub fn actor_macs(&self) -> u64 {
        match self.arch.encoder {
            crate::Encoder::Spike => 0,
            crate::Encoder::Current => (self.layers[0].inputs * self.layers[0].outputs) as u64,
        }
    }

    /// Synapses of the spiking layers (the weights a dense pass reads once per timestep).
    pub fn synapses(&self) -> usize {
        self.layers.iter().map(|l| l.inputs * l.outputs).sum()
    }

    /// MACs per inference of a dense ANN actor of the same shape (obs → hidden → action).
    pub fn dense_ann_macs(&self) -> u64 {
        let h = &self.header;
        let mut prev = h.obs_dim as u64;
        let mut macs = 0u64;
        for &w in &h.hidden {
            macs += prev * w as u64;
            prev = w as u64;
        }
        macs + prev * h.act_dim as u64
    }
}

fn check_sizes(h: &Header) -> Result<(), ModelError> {
    use ModelError::InconsistentSizes as Bad;
    if h.timesteps == 0 {
        return Err(Bad("timesteps must be at least 1"));
    }
    if h.obs_dim == 0 || h.act_dim == 0 {
        return Err(Bad("observation and action dimensions must be at least 1"));
    }
    if h.act_dim as usize > MAX_ACT {
        return Err(Bad("too many action dimensions"));
    }
    if h.enc_pop == 0 || h.dec_pop == 0 || h.enc_pop > MAX_POP || h.dec_pop > MAX_POP {
        return Err(Bad("population size outside 1..=64"));
    }
    if h.encoder_neurons() > MAX_WIDTH || h.output_neurons() > MAX_WIDTH {
        return Err(Bad("encoder or output population wider than MAX_WIDTH"));
    }
    if h.hidden.iter().any(|&w| w == 0 || w as usize > MAX_WIDTH) {
        return Err(Bad("hidden width outside 1..=MAX_WIDTH"));
    }
    if h.action_low.len() != h.act_dim as usize || h.action_high.len() != h.act_dim as usize {
        return Err(Bad("action bounds do not match the action dimension"));
    }
    let expected_shifts = if h.weights.is_quantised() {
        h.layer_count()
    } else {
        0
    };
    if h.shifts.len() != expected_shifts {
        return Err(Bad(
            "one weight shift per layer is needed for quantised weights, none for f32",
        ));
    }
    if let Some((layer, &shift)) = h.shifts.iter().enumerate().find(|&(_, &s)| s > MAX_SHIFT) {
        return Err(ModelError::ScaleOutOfRange { layer, shift });
    }
    Ok(())
}

/// The architecture record's checks that need the header (the values are checked with the rest).
fn check_arch(h: &Header, a: &Architecture) -> Result<(), ModelError> {
    if !a.mem_decay.is_finite() {
        return Err(ModelError::NonFinite("mem_decay"));
    }
    if !(0.0..=1.0).contains(&a.mem_decay) {
        return Err(ModelError::ParamOutOfRange("mem_decay"));
    }
    if a.decoder == Decoder::Rate && a.mem_decay != 1.0 {
        return Err(ModelError::InconsistentSizes(
            "mem_decay is for the membrane decoders; the rate decoder has none",
        ));
    }
    if a.intra_shift > MAX_SHIFT {
        return Err(ModelError::ScaleOutOfRange {
            layer: h.layer_count(),
            shift: a.intra_shift,
        });
    }
    if a.intra_shift != 0 && !(a.intra && h.weights.is_quantised()) {
        return Err(ModelError::InconsistentSizes(
            "an intra-layer weight shift needs quantised intra-layer weights",
        ));
    }
    Ok(())
}

fn check_control(h: &Header, c: &LoopRecord) -> Result<(), ModelError> {
    if c.history as usize > MAX_HISTORY {
        return Err(ModelError::ParamOutOfRange(
            "history (at most MAX_HISTORY commands)",
        ));
    }
    // The history is part of the input, so at least one sensor value must remain.
    if c.history as usize * h.act_dim as usize >= h.obs_dim as usize {
        return Err(ModelError::InconsistentSizes(
            "the command history fills the whole input (obs_dim <= history x act_dim)",
        ));
    }
    if c.latency_min > c.latency {
        return Err(ModelError::ParamOutOfRange("latency_min above latency"));
    }
    if c.obs_bits > 16 || c.act_bits > 16 || c.act_bits == 1 {
        return Err(ModelError::ParamOutOfRange("converter bits"));
    }
    for (name, p) in [("drop_rate", c.drop_rate), ("corrupt_rate", c.corrupt_rate)] {
        if !p.is_finite() {
            return Err(ModelError::NonFinite(name));
        }
        if !(0.0..=1.0).contains(&p) {
            return Err(ModelError::ParamOutOfRange(name));
        }
    }
    if !c.noise.is_finite() {
        return Err(ModelError::NonFinite("noise"));
    }
    if c.noise < 0.0 {
        return Err(ModelError::ParamOutOfRange("noise"));
    }
    Ok(())
}

/// A byte array aligned for in-place use as a model file, e.g. `static M: Aligned<N> = ...`.
#[repr(C, align(16))]
pub struct Aligned<const N: usize>(pub [u8; N]);

/// Embeds a model file in the binary with the alignment [`Model::from_bytes`] needs.
#[macro_export]
macro_rules! include_model {
    ($path:expr) => {{
        const BYTES: &[u8] = include_bytes!($path);
        static ALIGNED: $crate::Aligned<{ BYTES.len() }> = $crate::Aligned(*include_bytes!($path));
        &ALIGNED.0[..]
    }};
}
