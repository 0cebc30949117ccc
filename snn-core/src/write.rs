//! Writing model files (feature `std`): the one writer the trainer, tests and tools share.

use crate::arch::Architecture;
use crate::control::LoopRecord;
use crate::crc::crc32;
use crate::model::{
    ARCH_FORMAT_VERSION, BLOB_ALIGN, FORMAT_VERSION, Header, MAGIC, MAX_SHIFT, Model, ModelError,
    POPSAN_FORMAT_VERSION, PREAMBLE_LEN, Provenance, WeightFormat, Weights, align_up,
};
use crate::neuron::NeuronParams;
use crate::scalar::{Q16_FRAC, f32_to_fixed_bits};
use std::vec::Vec;

/// One spiking layer in f32: weights laid out per presynaptic neuron, `w[j·outputs + k]`.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerSpec {
    /// Weights, `inputs × outputs`, row j holding presynaptic neuron j's outgoing weights.
    pub weights: Vec<f32>,
    /// Biases, one per neuron of the layer.
    pub bias: Vec<f32>,
}

/// A complete spiking actor in f32, the input of [`ModelSpec::to_bytes`].
#[derive(Clone, Debug, PartialEq)]
pub struct ModelSpec {
    /// Neuron model and constants.
    pub neuron: NeuronParams,
    /// Timesteps T.
    pub timesteps: u8,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// Encoder neurons per observation dimension.
    pub enc_pop: usize,
    /// Output neurons per action dimension.
    pub dec_pop: usize,
    /// Encoder threshold.
    pub enc_threshold: f32,
    /// Encoder means, `enc_pop` per observation dimension.
    pub enc_mu: Vec<f32>,
    /// Encoder widths.
    pub enc_sigma: Vec<f32>,
    /// Hidden layers then the output population.
    pub layers: Vec<LayerSpec>,
    /// Decoder weights, `dec_pop` per action.
    pub dec_w: Vec<f32>,
    /// Decoder biases.
    pub dec_b: Vec<f32>,
    /// Lower action bounds.
    pub action_low: Vec<f32>,
    /// Upper action bounds.
    pub action_high: Vec<f32>,
    /// Encoder, decoder and connections; `intra_shift` is chosen by the writer.
    pub arch: Architecture,
    /// The output population's intra-layer weights (`act_dim·dec_pop × dec_pop`, row J holding
    /// output neuron J's weights to the `dec_pop` neurons of its group) and biases; present iff
    /// `arch.intra`.
    pub intra: Option<LayerSpec>,
    /// Command history and trained loop conditions; with a history, `obs_dim` counts the
    /// appended commands too (`history · act_dim` of the inputs).
    pub control: LoopRecord,
}

/// Largest shift s with `max_abs · 2^s ≤ qmax`, clamped to 0..=MAX_SHIFT.
fn shift_for(max_abs: f32, qmax: f32) -> u8 {
    // NaN and all-zero layers get the finest scale; the loader rejects NaN weights anyway.
    if max_abs.is_nan() || max_abs <= 0.0 {
        return MAX_SHIFT;
    }
    let s = libm::floorf(libm::log2f(qmax / max_abs));
    let mut s = s.clamp(0.0, MAX_SHIFT as f32) as u8;
    // log2 rounding can overshoot by one at exact powers of two.
    while s > 0 && max_abs * libm::exp2f(s as f32) > qmax {
        s -= 1;
    }
    s
}

fn quantise(w: &[f32], shift: u8, qmax: f32) -> impl Iterator<Item = i32> + '_ {
    let scale = libm::exp2f(shift as f32);
    w.iter()
        .map(move |&x| libm::roundf(x * scale).clamp(-qmax, qmax) as i32)
}

fn push_f32(out: &mut Vec<u8>, xs: &[f32]) {
    xs.iter()
        .for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
}

fn push_q16(out: &mut Vec<u8>, xs: impl Iterator<Item = f32>) {
    xs.for_each(|x| out.extend_from_slice(&f32_to_fixed_bits(x, Q16_FRAC).to_le_bytes()));
}

fn pad(out: &mut Vec<u8>) {
    out.resize(align_up(out.len()), 0);
}

impl ModelSpec {
    /// Hidden widths (every layer but the output population).
    pub fn hidden(&self) -> Vec<usize> {
        self.layers[..self.layers.len().saturating_sub(1)]
            .iter()
            .map(|l| l.bias.len())
            .collect()
    }

    /// Serialises the model with the given weight storage, without a provenance record
    /// ([`Model::provenance`] reads `None`); the result is checked by the loader. The file is
    /// version 2 if that version can describe the model ([`Architecture::POPSAN`]), else 3, and 4
    /// only with a loop record ([`LoopRecord::is_nominal`] false).
    pub fn to_bytes(&self, format: WeightFormat) -> Result<Vec<u8>, ModelError> {
        self.write(format, None)
    }

    /// Serialises the model like [`ModelSpec::to_bytes`], recording where it came from.
    pub fn to_bytes_with_provenance(
        &self,
        format: WeightFormat,
        provenance: &Provenance<'_>,
    ) -> Result<Vec<u8>, ModelError> {
        self.write(format, Some(provenance))
    }

    fn write(
        &self,
        format: WeightFormat,
        provenance: Option<&Provenance<'_>>,
    ) -> Result<Vec<u8>, ModelError> {
        use ModelError::InconsistentSizes as Bad;
        if self.layers.is_empty() {
            return Err(Bad("a model needs at least the output layer"));
        }
        let narrow = |x: usize, what| u16::try_from(x).map_err(|_| Bad(what));
        let narrow8 = |x: usize, what| u8::try_from(x).map_err(|_| Bad(what));
        let mut hidden = heapless::Vec::new();
        for w in self.hidden() {
            hidden
                .push(narrow(w, "hidden width")?)
                .map_err(|_| Bad("too many hidden layers"))?;
        }
        let qmax = match format {
            WeightFormat::F32 => 0.0,
            WeightFormat::I16 => i16::MAX as f32,
            WeightFormat::I8 => i8::MAX as f32,
        };
        let max_abs = |w: &[f32]| w.iter().fold(0.0f32, |m, w| m.max(w.abs()));
        let mut shifts = heapless::Vec::new();
        if format.is_quantised() {
            for l in &self.layers {
                shifts
                    .push(shift_for(max_abs(&l.weights), qmax))
                    .map_err(|_| Bad("too many layers"))?;
            }
        }
        if self.arch.intra != self.intra.is_some() {
            return Err(Bad(
                "intra-layer weights are given iff the architecture has intra-layer connections",
            ));
        }
        let arch = Architecture {
            intra_shift: match &self.intra {
                Some(intra) if format.is_quantised() => shift_for(max_abs(&intra.weights), qmax),
                _ => 0,
            },
            ..self.arch
        };
        let version = if !self.control.is_nominal() {
            FORMAT_VERSION
        } else if arch.is_popsan() {
            POPSAN_FORMAT_VERSION
        } else {
            ARCH_FORMAT_VERSION
        };
        let header = Header {
            neuron: self.neuron,
            timesteps: self.timesteps,
            obs_dim: narrow(self.obs_dim, "observation dimension")?,
            act_dim: narrow(self.act_dim, "action dimension")?,
            enc_pop: narrow8(self.enc_pop, "encoder population")?,
            dec_pop: narrow8(self.dec_pop, "decoder population")?,
            enc_threshold: self.enc_threshold,
            hidden,
            weights: format,
            shifts,
            action_low: heapless::Vec::from_slice(&self.action_low)
                .map_err(|_| Bad("too many action bounds"))?,
            action_high: heapless::Vec::from_slice(&self.action_high)
                .map_err(|_| Bad("too many action bounds"))?,
        };
        self.check_spec(&header)?;

        // The header region: the header, (version 3) the architecture, (version 4) the loop
        // record, the optional provenance.
        let header_bytes = postcard::to_stdvec(&header)
            .and_then(|h| match version {
                POPSAN_FORMAT_VERSION => Ok(h),
                _ => postcard::to_extend(&arch, h),
            })
            .and_then(|h| match version {
                FORMAT_VERSION => postcard::to_extend(&self.control, h),
                _ => Ok(h),
            })
            .and_then(|h| postcard::to_extend(&provenance, h))
            .map_err(|_| ModelError::HeaderDecode)?;
        let mut out = Vec::with_capacity(
            PREAMBLE_LEN + header_bytes.len() + 4 * self.parameter_count() + 64 * BLOB_ALIGN,
        );
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&version.to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes());
        out.extend_from_slice(&(header_bytes.len() as u32).to_le_bytes());
        out.extend_from_slice(&0u32.to_le_bytes());
        out.extend_from_slice(&header_bytes);
        pad(&mut out);
        let blob = |out: &mut Vec<u8>, fill: &dyn Fn(&mut Vec<u8>)| {
            fill(out);
            pad(out);
        };
        blob(&mut out, &|o| push_f32(o, &self.enc_mu));
        blob(&mut out, &|o| push_f32(o, &self.enc_sigma));
        for (l, layer) in self.layers.iter().enumerate() {
            blob(&mut out, &|o| match format {
                WeightFormat::F32 => push_f32(o, &layer.weights),
                WeightFormat::I16 => quantise(&layer.weights, header.shifts[l], qmax)
                    .for_each(|q| o.extend_from_slice(&(q as i16).to_le_bytes())),
                WeightFormat::I8 => quantise(&layer.weights, header.shifts[l], qmax)
                    .for_each(|q| o.extend_from_slice(&(q as i8).to_le_bytes())),
            });
            blob(&mut out, &|o| push_f32(o, &layer.bias));
        }
        blob(&mut out, &|o| push_f32(o, &self.dec_w));
        blob(&mut out, &|o| push_f32(o, &self.dec_b));
        if let Some(intra) = &self.intra {
            blob(&mut out, &|o| match format {
                WeightFormat::F32 => push_f32(o, &intra.weights),
                WeightFormat::I16 => quantise(&intra.weights, arch.intra_shift, qmax)
                    .for_each(|q| o.extend_from_slice(&(q as i16).to_le_bytes())),
                WeightFormat::I8 => quantise(&intra.weights, arch.intra_shift, qmax)
                    .for_each(|q| o.extend_from_slice(&(q as i8).to_le_bytes())),
            });
            blob(&mut out, &|o| push_f32(o, &intra.bias));
        }
        if format.is_quantised() {
            blob(&mut out, &|o| push_q16(o, self.enc_mu.iter().copied()));
            blob(&mut out, &|o| {
                push_q16(o, self.enc_sigma.iter().map(|s| 1.0 / s))
            });
            for layer in &self.layers {
                blob(&mut out, &|o| push_q16(o, layer.bias.iter().copied()));
            }
            blob(&mut out, &|o| push_q16(o, self.dec_w.iter().copied()));
            blob(&mut out, &|o| push_q16(o, self.dec_b.iter().copied()));
            if let Some(intra) = &self.intra {
                blob(&mut out, &|o| push_q16(o, intra.bias.iter().copied()));
            }
        }
        let crc = crc32(&out[PREAMBLE_LEN..]);
        out[12..16].copy_from_slice(&crc.to_le_bytes());
        // The writer emits only what the loader accepts (NaN, ranges, shapes).
        crate::AlignedBuf::new(&out).model()?;
        Ok(out)
    }

    fn check_spec(&self, h: &Header) -> Result<(), ModelError> {
        use ModelError::InconsistentSizes as Bad;
        let enc = h.encoder_neurons();
        if self.enc_mu.len() != enc || self.enc_sigma.len() != enc {
            return Err(Bad("encoder parameters do not match obs_dim × enc_pop"));
        }
        if self.dec_w.len() != h.output_neurons() || self.dec_b.len() != self.act_dim {
            return Err(Bad("decoder parameters do not match act_dim × dec_pop"));
        }
        for (l, layer) in self.layers.iter().enumerate() {
            let (i, o) = h.layer_shape(l);
            if layer.bias.len() != o || layer.weights.len() != i * o {
                return Err(Bad("layer weights or biases do not match the layer shape"));
            }
            // Quantisation would turn a NaN into a plausible integer; refuse it here.
            if layer.weights.iter().any(|w| !w.is_finite()) {
                return Err(ModelError::NonFinite("layer weights"));
            }
        }
        if let Some(intra) = &self.intra {
            let n = h.output_neurons();
            if intra.bias.len() != n || intra.weights.len() != n * h.dec_pop as usize {
                return Err(Bad(
                    "intra-layer weights or biases do not match act_dim × dec_pop × dec_pop",
                ));
            }
            if intra.weights.iter().any(|w| !w.is_finite()) {
                return Err(ModelError::NonFinite("intra-layer weights"));
            }
        }
        Ok(())
    }

    fn parameter_count(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.weights.len() + l.bias.len())
            .sum::<usize>()
            + 2 * self.enc_mu.len()
            + self.dec_w.len()
            + self.dec_b.len()
            + self
                .intra
                .as_ref()
                .map_or(0, |l| l.weights.len() + l.bias.len())
    }

    /// The f32 parameters of a loaded model (quantised weights dequantised exactly).
    pub fn from_model(m: &Model<'_>) -> ModelSpec {
        let h = &m.header;
        let dequantise = |weights: &Weights<'_>| match *weights {
            Weights::F32(w) => w.to_vec(),
            Weights::I16 { w, shift } => w
                .iter()
                .map(|&q| q as f32 / libm::exp2f(shift as f32))
                .collect(),
            Weights::I8 { w, shift } => w
                .iter()
                .map(|&q| q as f32 / libm::exp2f(shift as f32))
                .collect(),
        };
        let layers = m
            .layers
            .iter()
            .map(|l| LayerSpec {
                weights: dequantise(&l.weights),
                bias: l.bias.to_vec(),
            })
            .collect();
        ModelSpec {
            neuron: h.neuron,
            timesteps: h.timesteps,
            obs_dim: h.obs_dim as usize,
            act_dim: h.act_dim as usize,
            enc_pop: h.enc_pop as usize,
            dec_pop: h.dec_pop as usize,
            enc_threshold: h.enc_threshold,
            enc_mu: m.enc_mu.to_vec(),
            enc_sigma: m.enc_sigma.to_vec(),
            layers,
            dec_w: m.dec_w.to_vec(),
            dec_b: m.dec_b.to_vec(),
            action_low: h.action_low.to_vec(),
            action_high: h.action_high.to_vec(),
            arch: Architecture {
                intra_shift: 0,
                ..m.arch
            },
            intra: m.intra.as_ref().map(|i| LayerSpec {
                weights: dequantise(&i.weights),
                bias: i.bias.to_vec(),
            }),
            control: m.control,
        }
    }
}

/// Model bytes copied into 16-byte-aligned heap memory, for hosts reading files from disk.
#[derive(Clone, Debug)]
pub struct AlignedBuf {
    words: Vec<u128>,
    len: usize,
}

impl AlignedBuf {
    /// Copies `bytes` into aligned storage.
    pub fn new(bytes: &[u8]) -> Self {
        let mut words = std::vec![0u128; bytes.len().div_ceil(16)];
        bytemuck::cast_slice_mut::<u128, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        AlignedBuf {
            words,
            len: bytes.len(),
        }
    }

    /// The bytes, aligned.
    pub fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u128, u8>(&self.words)[..self.len]
    }

    /// Parses the bytes as a model.
    pub fn model(&self) -> Result<Model<'_>, ModelError> {
        Model::from_bytes(self.bytes())
    }
}

/// A random model of the given shape (10 encoder and decoder neurons per dimension, T = 5) for
/// tests, benchmarks and firmware-sim's `random-model`, fixed by `seed`.
///
/// Weights and biases are PyTorch-default uniform draws scaled by `gain`; `gain` > 1 raises firing
/// toward what trained actors show (15-35 %), and biases get a positive offset so deep layers do
/// not fall silent. Encoder means and widths are jittered around the reference encoder.
pub fn random_spec(
    seed: u64,
    kind: crate::NeuronKind,
    obs: usize,
    act: usize,
    hidden: &[usize],
    gain: f32,
) -> ModelSpec {
    random_spec_pop(seed, kind, obs, act, [10, 10], hidden, gain)
}

/// [`random_spec`] with `pop` = [encoder, decoder] neurons per dimension instead of 10 each
/// (the same draws in the same order, so `[10, 10]` gives `random_spec`'s model).
///
/// It takes any sizes, zero included (the writer then refuses the model), so tests can hand it
/// shapes outside the limits.
pub fn random_spec_pop(
    seed: u64,
    kind: crate::NeuronKind,
    obs: usize,
    act: usize,
    pop: [usize; 2],
    hidden: &[usize],
    gain: f32,
) -> ModelSpec {
    use crate::encoder::{REFERENCE_SIGMA, REFERENCE_THRESHOLD, reference_mean};
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let [enc_pop, dec_pop] = pop;
    let mut widths = std::vec![obs * enc_pop];
    widths.extend_from_slice(hidden);
    widths.push(act * dec_pop);
    let layers = widths
        .windows(2)
        .map(|w| {
            let (i, o) = (w[0], w[1]);
            // An empty input population would make the bound infinite, and the draws panic.
            let bound = gain / libm::sqrtf(i.max(1) as f32);
            LayerSpec {
                weights: (0..i * o)
                    .map(|_| rng.random_range(-bound..bound))
                    .collect(),
                bias: (0..o)
                    .map(|_| rng.random_range(-bound..bound) + 0.15)
                    .collect(),
            }
        })
        .collect();
    let dec_bound = 1.0 / libm::sqrtf(dec_pop.max(1) as f32);
    ModelSpec {
        neuron: NeuronParams::reference(kind),
        timesteps: 5,
        obs_dim: obs,
        act_dim: act,
        enc_pop,
        dec_pop,
        enc_threshold: REFERENCE_THRESHOLD,
        enc_mu: (0..obs * enc_pop)
            .map(|k| reference_mean(k % enc_pop, enc_pop) + rng.random_range(-0.05..0.05))
            .collect(),
        enc_sigma: (0..obs * enc_pop)
            .map(|_| REFERENCE_SIGMA * rng.random_range(0.8..1.2))
            .collect(),
        layers,
        dec_w: (0..act * dec_pop)
            .map(|_| rng.random_range(-dec_bound..dec_bound) * 3.0)
            .collect(),
        dec_b: (0..act)
            .map(|_| rng.random_range(-dec_bound..dec_bound))
            .collect(),
        action_low: std::vec![-1.0; act],
        action_high: std::vec![1.0; act],
        arch: Architecture::POPSAN,
        intra: None,
        control: LoopRecord::NOMINAL,
    }
}

/// `spec` with architecture `arch`: random intra-layer weights (PyTorch-default draws for a
/// fan-in of `dec_pop`, fixed by `seed`) when it has intra-layer connections, none otherwise.
pub fn with_architecture(mut spec: ModelSpec, arch: Architecture, seed: u64) -> ModelSpec {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n = spec.act_dim * spec.dec_pop;
    let bound = 1.0 / libm::sqrtf(spec.dec_pop.max(1) as f32);
    spec.intra = arch.intra.then(|| LayerSpec {
        weights: (0..n * spec.dec_pop)
            .map(|_| rng.random_range(-bound..bound))
            .collect(),
        bias: (0..n).map(|_| rng.random_range(-bound..bound)).collect(),
    });
    spec.arch = arch;
    spec
}
