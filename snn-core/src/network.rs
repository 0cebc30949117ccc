//! Inference: observation → encoder → spiking layers over T timesteps → decoder → action.
//!
//! Update order (the definition the trainer follows): at each timestep the encoder fires first,
//! then layer 1, 2, …, the output population; a spike reaches the next layer in the same
//! timestep. All state starts at zero on every call. The architecture record
//! ([`crate::Architecture`]) varies three things: the current encoder feeds the stimulations
//! themselves to layer 1 (one dense product per inference, the same currents every timestep);
//! intra-layer connections add to each output neuron's current `b + Σ_j w_j·S_j,t−1` over its
//! action group's spikes of the previous timestep; a membrane decoder integrates
//! `Σ_j w_kj·S_kj,t + b_k` per action after every timestep and reads the integrator at the end.

use crate::arch::{Encoder, Reading, Readout};
use crate::encoder::{squash_f32, squash_q16, stimulation_f32, stimulation_q16};
use crate::fixmath::tanh_q16;
use crate::model::{Intra, Layer, MAX_ACT, MAX_LAYERS, Model, Weights};

use crate::neuron::{Dynamics, NeuronKind, encoder_step};
use crate::scalar::{Q16, Q16_FRAC, Scalar};

/// How presynaptic spikes are turned into input currents (also carried in hil-link's requests).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Propagation {
    /// Only neurons that spiked touch memory: add their weight rows (the default).
    Event,
    /// Multiply-accumulate over every synapse, spiking or not (the baseline).
    Dense,
}

/// Why an inference call was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum InferError {
    /// The observation slice has the wrong length.
    #[error("observation has {got} values, the model expects {expected}")]
    ObservationLength {
        /// Model's observation dimension.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// The action slice has the wrong length.
    #[error("action buffer has {got} values, the model produces {expected}")]
    ActionLength {
        /// Model's action dimension.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// An observation is NaN or infinite.
    #[error("observation {0} is not finite")]
    NonFiniteObservation(usize),
    /// The workspace's capacities are below what the model needs.
    #[error("workspace too small: model needs {state_words} state words and width {width}")]
    WorkspaceTooSmall {
        /// State words needed.
        state_words: usize,
        /// Width needed.
        width: usize,
    },
    /// The fixed-point path needs quantised (i16/i8) weights.
    #[error("the fixed-point path needs a quantised model (i16 or i8 weights)")]
    NotQuantised,
    /// [`Actor::infer_with`] was built for the PopSAN architecture only and the model has
    /// another (current encoder, intra-layer connections or a membrane decoder).
    #[error(
        "this build runs only spike-encoded, rate-decoded models without intra-layer connections"
    )]
    ArchitectureNotBuilt,
}

/// Activity measured during one inference.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Spikes over all timesteps: encoder at index 0, then each spiking layer.
    pub spikes: [u32; MAX_LAYERS + 1],
    /// Populations counted in `spikes` (encoder + spiking layers).
    pub populations: usize,
    /// Neurons per population, to turn spike counts into firing rates.
    pub neurons: [u32; MAX_LAYERS + 1],
    /// Timesteps of the inference.
    pub timesteps: u32,
    /// Synaptic operations: each presynaptic spike times its fan-out (the output population's
    /// spikes count once each, for their one accumulate into the decoder).
    pub sops: u64,
    /// MACs a dense ANN actor of the same shape would need (paper Table 2's count).
    pub dense_macs: u64,
    /// Dense multiply-accumulates of the spiking actor itself (the current encoder's first
    /// layer, [`Model::actor_macs`]); 0 for spike-encoded models.
    pub macs: u64,
}

impl Counters {
    /// Fraction of neuron-timesteps that spiked in population `p` (0 = encoder).
    pub fn firing_rate(&self, p: usize) -> f32 {
        let slots = self.neurons[p] as f32 * self.timesteps as f32;
        if slots == 0.0 {
            0.0
        } else {
            self.spikes[p] as f32 / slots
        }
    }

    /// Firing rate over all spiking layers (encoder excluded).
    pub fn mean_layer_firing_rate(&self) -> f32 {
        let (mut s, mut n) = (0u64, 0u64);
        for p in 1..self.populations {
            s += self.spikes[p] as u64;
            n += self.neurons[p] as u64 * self.timesteps as u64;
        }
        if n == 0 { 0.0 } else { s as f32 / n as f32 }
    }
}

/// Arithmetic that differs between the f32 and the fixed-point path.
pub trait Numeric {
    /// Scalar of observations, state and actions.
    type S: Scalar;
    /// Accumulator of weighted spike sums.
    type Acc: Copy + Default;
    /// Per-layer constants worked out once, when an actor is built.
    type Plan: Copy + Default + core::fmt::Debug;
    /// The zero accumulator (a constant, so workspaces can be built in a `const` context).
    const ACC_ZERO: Self::Acc;
    /// Works out the per-layer constants of `layer`.
    fn plan(layer: &Layer<'_>) -> Self::Plan;
    /// Works out the constants of the intra-layer connections.
    fn plan_intra(intra: &Intra<'_>) -> Self::Plan;
    /// Dense input currents `b_k + Σ_j x_j·w_jk` of a layer driven by analog inputs `x` (the
    /// current encoder's first layer), summed over j in ascending order; `acc` is scratch.
    fn analog_currents(
        layer: &Layer<'_>,
        plan: &Self::Plan,
        x: &[Self::S],
        acc: &mut [Self::Acc],
        out: &mut [Self::S],
    );
    /// Intra-layer current of output neuron `k`: `b_k + Σ_j w_jk` over the neurons j of its
    /// action group (`pop` neurons) that spiked at the previous timestep (`prev[j]` nonzero), in
    /// ascending j.
    fn intra_current(
        intra: &Intra<'_>,
        plan: &Self::Plan,
        pop: usize,
        prev: &[Self::S],
        k: usize,
    ) -> Self::S;
    /// Membrane decoder drive of action `k`, `z_k = Σ_j w_kj + b_k` over its output neurons
    /// listed in `fired` (ascending, all of action k's group).
    fn drive(model: &Model<'_>, k: usize, fired: &[u16]) -> Self::S;
    /// `sum / t` (the mean-membrane readout).
    fn mean(sum: Self::S, t: u8) -> Self::S;
    /// The squashing of the decoder output.
    fn tanh(x: Self::S) -> Self::S;
    /// Sets `acc[k]` to the sum of row entries `k` of the presynaptic neurons listed in `spikes`.
    fn sum_rows(layer: &Layer<'_>, plan: &Self::Plan, spikes: &[u16], acc: &mut [Self::Acc]);
    /// Adds `flag[j] · row_j` for every presynaptic neuron, spiking or not.
    fn add_dense(layer: &Layer<'_>, flags: &[u8], acc: &mut [Self::Acc]);
    /// Input current of every neuron, bias plus the scaled sum, in neuron order.
    fn currents<'a>(
        layer: &'a Layer<'_>,
        plan: &'a Self::Plan,
        acc: &'a [Self::Acc],
    ) -> impl Iterator<Item = Self::S> + 'a;
    /// Squashes observations and computes every encoder neuron's stimulation.
    fn stimulate(model: &Model<'_>, obs: &[Self::S], out: &mut [Self::S]);
    /// Rate decoder: `a = centre + half·tanh(Σ w·count/T + b)`.
    fn decode(model: &Model<'_>, counts: &[u8], bounds: &Bounds<Self::S>, action: &mut [Self::S]);
    /// Converts a stored f32 constant.
    fn constant(x: f32) -> Self::S;
    /// Rejects observations this path cannot use.
    fn check_obs(obs: &[Self::S]) -> Result<(), InferError>;
    /// Rejects models this path cannot run.
    fn check_model(model: &Model<'_>) -> Result<(), InferError>;
}

/// Action centres and half-ranges, precomputed per path.
#[derive(Clone, Copy, Debug)]
pub struct Bounds<S> {
    centre: [S; MAX_ACT],
    half: [S; MAX_ACT],
}

/// The f32 reference path (runs f32 and quantised weights; the latter dequantised exactly).
#[derive(Clone, Copy, Debug)]
pub struct F32Path;

/// The integer path: Q15.16 state, i16/i8 weights, i32 accumulators.
///
/// With the `dsp` feature, layers whose sums provably fit an i16 use packed i16 accumulation
/// instead (see `packed.rs` for the overflow argument); the results are the same bit for bit.
#[derive(Clone, Copy, Debug)]
pub struct FixedPath;

/// Per-layer constants of the fixed-point path.
#[derive(Clone, Copy, Debug, Default)]
pub struct FixedPlan {
    /// How an accumulator is brought to Q15.16.
    rescale: Rescale,
    /// Whether the packed i16 kernel may run this layer.
    #[cfg(feature = "dsp")]
    narrow: bool,
}

/// `crate::scalar::shift_round(x, r)` for one fixed `r`, in i32 arithmetic only.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Rescale {
    /// Right shift with round-half-up (0 for none).
    right: u32,
    /// Saturating left shift (used when `right` is 0).
    left: u32,
}

impl Rescale {
    /// The rescale of `shift_round(·, r)`, for `r` in −31..=31.
    fn new(r: i32) -> Self {
        if r > 0 {
            Rescale {
                right: r as u32,
                left: 0,
            }
        } else {
            Rescale {
                right: 0,
                left: r.unsigned_abs(),
            }
        }
    }

    /// Same value as `shift_round`, which widens to i64 for the rounding carry and the clamp.
    #[inline(always)]
    fn apply(self, x: i32) -> i32 {
        if self.right > 0 {
            // floor((x + 2^(r−1)) / 2^r) = (x >> r) + bit r−1 of x: the carry cannot overflow.
            (x >> self.right) + ((x >> (self.right - 1)) & 1)
        } else if x > i32::MAX >> self.left {
            i32::MAX
        } else if x < i32::MIN >> self.left {
            i32::MIN
        } else {
            x << self.left
        }
    }
}

/// `sum / t` rounded half away from zero, for `1 ≤ t ≤ 255`: `(sum ± t/2) / t` in i64.
///
/// Long division in 24-bit digits, each step a 32-bit division (the remainder is below 2^8),
/// so 32-bit targets need no 64-bit division routine.
#[inline]
fn div_round_half_away(sum: i64, t: u32) -> i64 {
    let a = sum.unsigned_abs() + (t / 2) as u64;
    let (mut q, mut r) = (0u64, 0u32);
    for shift in [48, 24, 0] {
        let digit = ((a >> shift) & 0xff_ffff) as u32;
        let x = (r << 24) | digit;
        q = (q << 24) | (x / t) as u64;
        r = x % t;
    }
    if sum >= 0 {
        q as i64
    } else {
        (q as i64).wrapping_neg()
    }
}

/// The real value of one stored weight unit: 1 for f32 weights, 2^−shift for quantised ones.
fn weight_scale(w: &Weights<'_>) -> f32 {
    match *w {
        Weights::F32(_) => 1.0,
        Weights::I16 { shift, .. } | Weights::I8 { shift, .. } => pow2_neg(shift),
    }
}

/// 2^−shift exactly, for shift ≤ MAX_SHIFT.
#[inline(always)]
fn pow2_neg(shift: u8) -> f32 {
    f32::from_bits((127 - shift as u32) << 23)
}

/// The event-driven kernel: only the rows of neurons that spiked are read.
#[inline(always)]
fn event_rows<W, A>(w: &[W], spikes: &[u16], n: usize, acc: &mut [A], add: impl Fn(&mut A, &W)) {
    let acc = &mut acc[..n];
    for &j in spikes {
        let row = row(w, j as usize, n);
        // Four lanes per turn: one induction variable and offset addressing for both arrays
        // (the plain zip left the i8 loop with extra pointer arithmetic on Cortex-M4).
        let mut a4 = acc.chunks_exact_mut(4);
        let mut w4 = row.chunks_exact(4);
        for (a, w) in (&mut a4).zip(&mut w4) {
            add(&mut a[0], &w[0]);
            add(&mut a[1], &w[1]);
            add(&mut a[2], &w[2]);
            add(&mut a[3], &w[3]);
        }
        for (a, w) in a4.into_remainder().iter_mut().zip(w4.remainder()) {
            add(a, w);
        }
    }
}

#[inline(always)]
fn row<T>(w: &[T], j: usize, n: usize) -> &[T] {
    &w[j * n..(j + 1) * n]
}

impl Numeric for F32Path {
    type S = f32;
    type Acc = f32;
    /// The weight scale 2^−shift (1 for f32 weights).
    type Plan = f32;
    const ACC_ZERO: f32 = 0.0;

    fn plan(layer: &Layer<'_>) -> f32 {
        weight_scale(&layer.weights)
    }

    fn plan_intra(intra: &Intra<'_>) -> f32 {
        weight_scale(&intra.weights)
    }

    fn analog_currents(layer: &Layer<'_>, plan: &f32, x: &[f32], acc: &mut [f32], out: &mut [f32]) {
        let n = layer.outputs;
        let acc = &mut acc[..n];
        acc.fill(0.0);
        // Row by row: for every k the sum still runs over j in ascending order.
        for (j, &xj) in x.iter().enumerate() {
            match layer.weights {
                Weights::F32(w) => acc
                    .iter_mut()
                    .zip(row(w, j, n))
                    .for_each(|(a, &w)| *a += xj * w),
                Weights::I16 { w, .. } => acc
                    .iter_mut()
                    .zip(row(w, j, n))
                    .for_each(|(a, &w)| *a += xj * w as f32),
                Weights::I8 { w, .. } => acc
                    .iter_mut()
                    .zip(row(w, j, n))
                    .for_each(|(a, &w)| *a += xj * w as f32),
            }
        }
        out[..n]
            .iter_mut()
            .zip(Self::currents(layer, plan, acc))
            .for_each(|(o, i)| *o = i);
    }

    fn intra_current(intra: &Intra<'_>, plan: &f32, pop: usize, prev: &[f32], k: usize) -> f32 {
        let (g, i) = (k / pop, k % pop);
        let mut a = 0.0f32;
        for j in g * pop..(g + 1) * pop {
            if prev[j] != 0.0 {
                a += match intra.weights {
                    Weights::F32(w) => w[j * pop + i],
                    Weights::I16 { w, .. } => w[j * pop + i] as f32,
                    Weights::I8 { w, .. } => w[j * pop + i] as f32,
                };
            }
        }
        match intra.weights {
            Weights::F32(_) => intra.bias[k] + a,
            _ => intra.bias[k] + a * *plan,
        }
    }

    fn drive(model: &Model<'_>, k: usize, fired: &[u16]) -> f32 {
        let mut z = 0.0f32;
        for &j in fired {
            z += model.dec_w[j as usize];
        }
        model.dec_b[k] + z
    }

    fn mean(sum: f32, t: u8) -> f32 {
        sum / t as f32
    }

    fn tanh(x: f32) -> f32 {
        libm::tanhf(x)
    }

    fn sum_rows(layer: &Layer<'_>, _: &f32, spikes: &[u16], acc: &mut [f32]) {
        let n = layer.outputs;
        acc[..n].fill(0.0);
        match layer.weights {
            Weights::F32(w) => event_rows(w, spikes, n, acc, |a, &w| *a += w),
            Weights::I16 { w, .. } => event_rows(w, spikes, n, acc, |a, &w| *a += w as f32),
            Weights::I8 { w, .. } => event_rows(w, spikes, n, acc, |a, &w| *a += w as f32),
        }
    }

    fn add_dense(layer: &Layer<'_>, flags: &[u8], acc: &mut [f32]) {
        let n = layer.outputs;
        for (j, &f) in flags.iter().enumerate() {
            let s = f as f32;
            match layer.weights {
                Weights::F32(w) => acc
                    .iter_mut()
                    .zip(row(w, j, n))
                    .for_each(|(a, &w)| *a += w * s),
                Weights::I16 { w, .. } => acc
                    .iter_mut()
                    .zip(row(w, j, n))
                    .for_each(|(a, &w)| *a += w as f32 * s),
                Weights::I8 { w, .. } => acc
                    .iter_mut()
                    .zip(row(w, j, n))
                    .for_each(|(a, &w)| *a += w as f32 * s),
            }
        }
    }

    fn currents<'a>(
        layer: &'a Layer<'_>,
        plan: &'a f32,
        acc: &'a [f32],
    ) -> impl Iterator<Item = f32> + 'a {
        let scaled = !matches!(layer.weights, Weights::F32(_));
        // f32 weights are used as stored: no multiplication by 1.0, so no rounding step either.
        layer
            .bias
            .iter()
            .zip(acc)
            .map(move |(&b, &a)| if scaled { b + a * *plan } else { b + a })
    }

    fn stimulate(model: &Model<'_>, obs: &[f32], out: &mut [f32]) {
        let pop = model.header.enc_pop as usize;
        for (i, &s) in obs.iter().enumerate() {
            let x = squash_f32(s);
            let r = i * pop..(i + 1) * pop;
            let fields = model.enc_mu[r.clone()]
                .iter()
                .zip(&model.enc_sigma[r.clone()]);
            for (o, (&mu, &sigma)) in out[r].iter_mut().zip(fields) {
                *o = stimulation_f32(x, mu, sigma);
            }
        }
    }

    fn decode(model: &Model<'_>, counts: &[u8], bounds: &Bounds<f32>, action: &mut [f32]) {
        let pop = model.header.dec_pop as usize;
        let t = model.header.timesteps as f32;
        for (k, a) in action.iter_mut().enumerate() {
            let r = k * pop..(k + 1) * pop;
            let mut z = 0.0f32;
            for (&w, &c) in model.dec_w[r.clone()].iter().zip(&counts[r]) {
                z += w * (c as f32 / t);
            }
            z += model.dec_b[k];
            *a = bounds.centre[k] + bounds.half[k] * libm::tanhf(z);
        }
    }

    fn constant(x: f32) -> f32 {
        x
    }

    fn check_obs(obs: &[f32]) -> Result<(), InferError> {
        match obs.iter().position(|x| !x.is_finite()) {
            Some(i) => Err(InferError::NonFiniteObservation(i)),
            None => Ok(()),
        }
    }

    fn check_model(_: &Model<'_>) -> Result<(), InferError> {
        Ok(())
    }
}

impl Numeric for FixedPath {
    type S = Q16;
    type Acc = i32;
    type Plan = FixedPlan;
    const ACC_ZERO: i32 = 0;

    fn plan(layer: &Layer<'_>) -> FixedPlan {
        let shift = match layer.weights {
            Weights::I16 { shift, .. } | Weights::I8 { shift, .. } => shift as i32,
            Weights::F32(_) => Q16_FRAC as i32,
        };
        FixedPlan {
            rescale: Rescale::new(shift - Q16_FRAC as i32),
            #[cfg(feature = "dsp")]
            narrow: crate::packed::fits_i16(&layer.weights, layer.outputs),
        }
    }

    fn plan_intra(intra: &Intra<'_>) -> FixedPlan {
        let shift = match intra.weights {
            Weights::I16 { shift, .. } | Weights::I8 { shift, .. } => shift as i32,
            Weights::F32(_) => Q16_FRAC as i32,
        };
        FixedPlan {
            rescale: Rescale::new(shift - Q16_FRAC as i32),
            #[cfg(feature = "dsp")]
            narrow: false,
        }
    }

    /// Q15.16 stimulations times i16/i8 weights need up to 32 bits per product, so the sums are
    /// kept in i64 (one SMLAL per synapse on Cortex-M4): exact for every width the format allows.
    fn analog_currents(
        layer: &Layer<'_>,
        _: &FixedPlan,
        x: &[Q16],
        _: &mut [i32],
        out: &mut [Q16],
    ) {
        let n = layer.outputs;
        let shift = match layer.weights {
            Weights::I16 { shift, .. } | Weights::I8 { shift, .. } => shift as u32,
            Weights::F32(_) => return,
        };
        for (k, o) in out[..n].iter_mut().enumerate() {
            let mut acc = 0i64;
            match layer.weights {
                Weights::I16 { w, .. } => {
                    for (j, xj) in x.iter().enumerate() {
                        acc += xj.to_bits() as i64 * w[j * n + k] as i64;
                    }
                }
                Weights::I8 { w, .. } => {
                    for (j, xj) in x.iter().enumerate() {
                        acc += xj.to_bits() as i64 * w[j * n + k] as i64;
                    }
                }
                Weights::F32(_) => {}
            }
            // acc is in units of 2^−(16 + shift): round half up to Q15.16 like `Rescale`.
            let q = if shift == 0 {
                acc
            } else {
                (acc + (1i64 << (shift - 1))) >> shift
            };
            let q = q.clamp(i32::MIN as i64, i32::MAX as i64) as i32;
            *o = Q16::from_bits(layer.bias_q[k]).add(Q16::from_bits(q));
        }
    }

    fn intra_current(
        intra: &Intra<'_>,
        plan: &FixedPlan,
        pop: usize,
        prev: &[Q16],
        k: usize,
    ) -> Q16 {
        let (g, i) = (k / pop, k % pop);
        let mut a = 0i32;
        for j in g * pop..(g + 1) * pop {
            if prev[j] != Q16::ZERO {
                a += match intra.weights {
                    Weights::I16 { w, .. } => w[j * pop + i] as i32,
                    Weights::I8 { w, .. } => w[j * pop + i] as i32,
                    Weights::F32(_) => 0,
                };
            }
        }
        Q16::from_bits(intra.bias_q[k]).add(Q16::from_bits(plan.rescale.apply(a)))
    }

    fn drive(model: &Model<'_>, k: usize, fired: &[u16]) -> Q16 {
        let f = model.fixed.as_ref().expect("checked by check_model");
        let mut acc = 0i64;
        for &j in fired {
            acc += f.dec_w[j as usize] as i64;
        }
        let z = (acc + f.dec_b[k] as i64).clamp(i32::MIN as i64, i32::MAX as i64);
        Q16::from_bits(z as i32)
    }

    fn mean(sum: Q16, t: u8) -> Q16 {
        Q16::from_bits(div_round_half_away(sum.to_bits() as i64, t as u32) as i32)
    }

    fn tanh(x: Q16) -> Q16 {
        tanh_q16(x)
    }

    #[cfg_attr(not(feature = "dsp"), allow(unused_variables))]
    fn sum_rows(layer: &Layer<'_>, plan: &FixedPlan, spikes: &[u16], acc: &mut [i32]) {
        let n = layer.outputs;
        #[cfg(feature = "dsp")]
        if plan.narrow {
            match layer.weights {
                Weights::I16 { w, .. } => crate::packed::sum_rows(w, n, spikes, acc),
                Weights::I8 { w, .. } => crate::packed::sum_rows(w, n, spikes, acc),
                Weights::F32(_) => {}
            }
            return;
        }
        acc[..n].fill(0);
        match layer.weights {
            Weights::I16 { w, .. } => event_rows(w, spikes, n, acc, |a, &w| *a += w as i32),
            Weights::I8 { w, .. } => event_rows(w, spikes, n, acc, |a, &w| *a += w as i32),
            // check_model keeps f32 weights off this path.
            Weights::F32(_) => {}
        }
    }

    fn add_dense(layer: &Layer<'_>, flags: &[u8], acc: &mut [i32]) {
        let n = layer.outputs;
        for (j, &f) in flags.iter().enumerate() {
            let s = f as i32;
            match layer.weights {
                Weights::I16 { w, .. } => acc
                    .iter_mut()
                    .zip(row(w, j, n))
                    .for_each(|(a, &w)| *a += w as i32 * s),
                Weights::I8 { w, .. } => acc
                    .iter_mut()
                    .zip(row(w, j, n))
                    .for_each(|(a, &w)| *a += w as i32 * s),
                Weights::F32(_) => {}
            }
        }
    }

    fn currents<'a>(
        layer: &'a Layer<'_>,
        plan: &'a FixedPlan,
        acc: &'a [i32],
    ) -> impl Iterator<Item = Q16> + 'a {
        let r = plan.rescale;
        layer
            .bias_q
            .iter()
            .zip(acc)
            .map(move |(&b, &a)| Q16::from_bits(b).add(Q16::from_bits(r.apply(a))))
    }

    fn stimulate(model: &Model<'_>, obs: &[Q16], out: &mut [Q16]) {
        let f = model.fixed.as_ref().expect("checked by check_model");
        let pop = model.header.enc_pop as usize;
        for (i, &s) in obs.iter().enumerate() {
            let x = squash_q16(s);
            let r = i * pop..(i + 1) * pop;
            let fields = f.enc_mu[r.clone()].iter().zip(&f.enc_inv_sigma[r.clone()]);
            for (o, (&mu, &inv_sigma)) in out[r].iter_mut().zip(fields) {
                *o = stimulation_q16(x, Q16::from_bits(mu), Q16::from_bits(inv_sigma));
            }
        }
    }

    fn decode(model: &Model<'_>, counts: &[u8], bounds: &Bounds<Q16>, action: &mut [Q16]) {
        let f = model.fixed.as_ref().expect("checked by check_model");
        let pop = model.header.dec_pop as usize;
        let t = model.header.timesteps;
        for (k, a) in action.iter_mut().enumerate() {
            let r = k * pop..(k + 1) * pop;
            let sum: i64 = f.dec_w[r.clone()]
                .iter()
                .zip(&counts[r])
                .map(|(&w, &c)| w as i64 * c as i64)
                .sum();
            // Round-half-away division by T keeps the rate term symmetric around zero.
            let rate = div_round_half_away(sum, t as u32);
            let z = (rate + f.dec_b[k] as i64).clamp(i32::MIN as i64, i32::MAX as i64) as i32;
            *a = bounds.centre[k].add(bounds.half[k].mul(tanh_q16(Q16::from_bits(z))));
        }
    }

    fn constant(x: f32) -> Q16 {
        Q16::from_f32(x)
    }

    fn check_obs(_: &[Q16]) -> Result<(), InferError> {
        Ok(())
    }

    fn check_model(model: &Model<'_>) -> Result<(), InferError> {
        if model.fixed.is_some() {
            Ok(())
        } else {
            Err(InferError::NotQuantised)
        }
    }
}

/// Caller-owned memory for one inference: `STATE` scalar words and layers up to `WIDTH` wide.
///
/// [`Model::state_words`] and [`Model::max_width`] give the capacities a model needs.
pub struct Workspace<N: Numeric, const STATE: usize, const WIDTH: usize> {
    state: [N::S; STATE],
    acc: [N::Acc; WIDTH],
    spikes: [[u16; WIDTH]; 2],
    flags: [u8; WIDTH],
    counts: [u8; WIDTH],
}

impl<N: Numeric, const STATE: usize, const WIDTH: usize> Workspace<N, STATE, WIDTH> {
    /// A zeroed workspace; `const`, so it can initialise a `static`.
    pub const fn new() -> Self {
        Workspace {
            state: [<N::S as Scalar>::ZERO; STATE],
            acc: [N::ACC_ZERO; WIDTH],
            spikes: [[0; WIDTH]; 2],
            flags: [0; WIDTH],
            counts: [0; WIDTH],
        }
    }

    /// Output-population spike counts of the last inference, `dec_pop` per action.
    pub fn output_counts(&self) -> &[u8] {
        &self.counts
    }
}

impl<N: Numeric, const STATE: usize, const WIDTH: usize> Default for Workspace<N, STATE, WIDTH> {
    fn default() -> Self {
        Self::new()
    }
}

/// A model ready to run on one numeric path.
#[derive(Clone, Debug)]
pub struct Actor<'m, 'b, N: Numeric> {
    model: &'m Model<'b>,
    dynamics: Dynamics<N::S>,
    enc_threshold: N::S,
    bounds: Bounds<N::S>,
    kernel: Propagation,
    plans: [N::Plan; MAX_LAYERS],
    intra_plan: N::Plan,
    mem_decay: N::S,
}

/// The f32 reference actor.
pub type F32Actor<'m, 'b> = Actor<'m, 'b, F32Path>;
/// The fixed-point actor that firmware runs.
pub type FixedActor<'m, 'b> = Actor<'m, 'b, FixedPath>;

impl<'m, 'b, N: Numeric> Actor<'m, 'b, N> {
    /// Prepares `model` for this path (constants converted once), with the event-driven kernel.
    pub fn new(model: &'m Model<'b>) -> Result<Self, InferError> {
        N::check_model(model)?;
        let h = &model.header;
        let mut bounds = Bounds {
            centre: [N::S::ZERO; MAX_ACT],
            half: [N::S::ZERO; MAX_ACT],
        };
        for k in 0..h.act_dim as usize {
            let (lo, hi) = (h.action_low[k], h.action_high[k]);
            bounds.centre[k] = N::constant(0.5 * (lo + hi));
            bounds.half[k] = N::constant(0.5 * (hi - lo));
        }
        let mut plans = [N::Plan::default(); MAX_LAYERS];
        for (p, layer) in plans.iter_mut().zip(&model.layers) {
            *p = N::plan(layer);
        }
        Ok(Actor {
            model,
            dynamics: Dynamics::new(&h.neuron),
            enc_threshold: N::constant(h.enc_threshold),
            bounds,
            kernel: Propagation::Event,
            plans,
            intra_plan: model
                .intra
                .as_ref()
                .map_or_else(N::Plan::default, |i| N::plan_intra(i)),
            mem_decay: N::constant(model.arch.mem_decay),
        })
    }

    /// The same actor with another accumulation kernel (results are identical).
    pub fn with_kernel(mut self, kernel: Propagation) -> Self {
        self.kernel = kernel;
        self
    }

    /// The model this actor runs.
    pub fn model(&self) -> &Model<'b> {
        self.model
    }

    /// Maps one observation to an action, recording activity in `counters`.
    pub fn infer<const STATE: usize, const WIDTH: usize>(
        &self,
        ws: &mut Workspace<N, STATE, WIDTH>,
        obs: &[N::S],
        action: &mut [N::S],
        counters: &mut Counters,
    ) -> Result<(), InferError> {
        if self.model.arch.is_popsan() {
            self.infer_with::<false, STATE, WIDTH>(ws, obs, action, counters)
        } else {
            self.infer_with::<true, STATE, WIDTH>(ws, obs, action, counters)
        }
    }

    /// [`Actor::infer`] compiled for the PopSAN architecture only (`GENERAL = false`: spike
    /// encoder, rate decoder, no intra-layer connections; other models are refused with
    /// [`InferError::ArchitectureNotBuilt`]) or for every architecture. A firmware that embeds
    /// one model instantiates only the variant it runs, so it carries none of the others' code.
    pub fn infer_with<const GENERAL: bool, const STATE: usize, const WIDTH: usize>(
        &self,
        ws: &mut Workspace<N, STATE, WIDTH>,
        obs: &[N::S],
        action: &mut [N::S],
        counters: &mut Counters,
    ) -> Result<(), InferError> {
        let m = self.model;
        let h = &m.header;
        if !GENERAL && !m.arch.is_popsan() {
            return Err(InferError::ArchitectureNotBuilt);
        }
        if obs.len() != h.obs_dim as usize {
            return Err(InferError::ObservationLength {
                expected: h.obs_dim as usize,
                got: obs.len(),
            });
        }
        if action.len() != h.act_dim as usize {
            return Err(InferError::ActionLength {
                expected: h.act_dim as usize,
                got: action.len(),
            });
        }
        if m.state_words() > STATE || m.max_width() > WIDTH {
            return Err(InferError::WorkspaceTooSmall {
                state_words: m.state_words(),
                width: m.max_width(),
            });
        }
        N::check_obs(obs)?;

        let n_enc = m.encoder_neurons();
        let n_layers = m.layers.len();
        // Constant false in the PopSAN-only build, which drops every branch they guard.
        let current_encoder = GENERAL && m.arch.encoder == Encoder::Current;
        let intra = if GENERAL { m.intra.as_ref() } else { None };
        let membrane = GENERAL && m.arch.decoder.is_membrane();
        *counters = Counters {
            populations: n_layers + 1,
            timesteps: h.timesteps as u32,
            dense_macs: m.dense_ann_macs(),
            macs: m.actor_macs(),
            ..Counters::default()
        };
        counters.neurons[0] = n_enc as u32;
        for (l, layer) in m.layers.iter().enumerate() {
            counters.neurons[l + 1] = layer.outputs as u32;
        }

        let Workspace {
            state,
            acc,
            spikes,
            flags,
            counts,
        } = ws;
        state[..m.state_words()].fill(N::S::ZERO);
        let n_out = h.output_neurons();
        let pop = h.dec_pop as usize;
        let act = h.act_dim as usize;
        counts[..n_out].fill(0);
        // The layout of `model::state_words`.
        let (enc_v, rest) = state.split_at_mut(n_enc);
        let (enc_a, rest) = rest.split_at_mut(n_enc);
        let first_cache = if current_encoder {
            m.layers[0].outputs
        } else {
            0
        };
        let (first, rest) = rest.split_at_mut(first_cache);
        let words = h.neuron.kind.state_words();
        let neuron_words: usize = m.layers.iter().map(|l| l.outputs).sum::<usize>() * words;
        let (neuron_state, rest) = rest.split_at_mut(neuron_words);
        let (prev, readout) = rest.split_at_mut(if intra.is_some() { n_out } else { 0 });
        let readout = &mut readout[..if membrane { 4 * act } else { 0 }];
        N::stimulate(m, obs, enc_a);
        if current_encoder {
            N::analog_currents(&m.layers[0], &self.plans[0], enc_a, acc, first);
        }
        let spiked = N::constant(1.0);

        let [cur, nxt] = spikes;
        let (mut cur, mut nxt) = (&mut cur[..], &mut nxt[..]);
        let mut n_prev = 0usize;
        for t in 0..h.timesteps {
            let mut n_in = 0usize;
            if !current_encoder {
                for j in 0..n_enc {
                    if encoder_step(&mut enc_v[j], enc_a[j], self.enc_threshold) {
                        cur[n_in] = j as u16;
                        n_in += 1;
                    }
                }
            }
            counters.spikes[0] += n_in as u32;
            let mut base = 0usize;
            for (l, layer) in m.layers.iter().enumerate() {
                let n = layer.outputs;
                let st = &mut neuron_state[base..base + words * n];
                base += words * n;
                let last = l + 1 == n_layers;
                let n_fired = if l == 0 && current_encoder {
                    self.update_layer(n, first.iter().copied(), st, nxt)
                } else {
                    counters.sops += (n_in * n) as u64;
                    let acc = &mut acc[..n];
                    let plan = &self.plans[l];
                    match self.kernel {
                        Propagation::Event => N::sum_rows(layer, plan, &cur[..n_in], acc),
                        Propagation::Dense => {
                            acc.fill(N::ACC_ZERO);
                            let flags = &mut flags[..layer.inputs];
                            flags.fill(0);
                            for &j in &cur[..n_in] {
                                flags[j as usize] = 1;
                            }
                            N::add_dense(layer, flags, acc);
                        }
                    }
                    let input = N::currents(layer, plan, acc);
                    match intra {
                        Some(intra) if last => {
                            counters.sops += (n_prev * pop) as u64;
                            let (ip, prev) = (&self.intra_plan, &*prev);
                            let input = input
                                .enumerate()
                                .map(|(k, i)| i.add(N::intra_current(intra, ip, pop, prev, k)));
                            self.update_layer(n, input, st, nxt)
                        }
                        _ => self.update_layer(n, input, st, nxt),
                    }
                };
                counters.spikes[l + 1] += n_fired as u32;
                if last {
                    let fired = &nxt[..n_fired];
                    for &k in fired {
                        counts[k as usize] += 1;
                    }
                    counters.sops += n_fired as u64;
                    if intra.is_some() {
                        prev.fill(N::S::ZERO);
                        for &k in fired {
                            prev[k as usize] = spiked;
                        }
                        n_prev = n_fired;
                    }
                    if membrane {
                        // `fired` is ascending, so each action's neurons are one run of it.
                        let mut rest = fired;
                        for (k, words) in readout.chunks_exact_mut(4).enumerate() {
                            let end = (k + 1) * pop;
                            let split = rest.iter().position(|&j| j as usize >= end);
                            let (group, tail) = rest.split_at(split.unwrap_or(rest.len()));
                            rest = tail;
                            let mut r = Readout {
                                m: words[0],
                                sum: words[1],
                                max: words[2],
                                min: words[3],
                            };
                            r.step(self.mem_decay, N::drive(m, k, group), t == 0);
                            words.copy_from_slice(&[r.m, r.sum, r.max, r.min]);
                        }
                    }
                }
                core::mem::swap(&mut cur, &mut nxt);
                n_in = n_fired;
            }
        }
        if membrane {
            for (k, (a, w)) in action.iter_mut().zip(readout.chunks_exact(4)).enumerate() {
                let r = Readout {
                    m: w[0],
                    sum: w[1],
                    max: w[2],
                    min: w[3],
                };
                let v = match r.reading(m.arch.decoder) {
                    Reading::Last => r.m,
                    Reading::Mean => N::mean(r.sum, h.timesteps),
                    Reading::Max => r.max,
                    Reading::Min => r.min,
                };
                let (c, half) = (self.bounds.centre[k], self.bounds.half[k]);
                *a = c.add(half.mul(N::tanh(v)));
            }
        } else {
            N::decode(m, &counts[..n_out], &self.bounds, action);
        }
        Ok(())
    }

    /// Steps the `n` neurons of one layer with the given input currents; writes the indices that
    /// fired to `fired`.
    #[inline(always)]
    fn update_layer(
        &self,
        n: usize,
        input: impl Iterator<Item = N::S>,
        st: &mut [N::S],
        fired: &mut [u16],
    ) -> usize {
        let d = &self.dynamics;
        let fired = &mut fired[..n];
        let mut count = 0usize;
        // Branch-free: every index is written, and only kept when the neuron fired.
        let mut emit = |k: usize, spike: bool| {
            fired[count] = k as u16;
            count += spike as usize;
        };
        match d.kind {
            NeuronKind::Lif => {
                for (k, (v, i)) in st[..n].iter_mut().zip(input).enumerate() {
                    emit(k, d.lif(v, i).spike);
                }
            }
            NeuronKind::Clif => {
                let (c, v) = st.split_at_mut(n);
                for (k, ((c, v), i)) in c.iter_mut().zip(&mut v[..n]).zip(input).enumerate() {
                    emit(k, d.clif(c, v, i).spike);
                }
            }
            NeuronKind::Dn => {
                let (c, rest) = st.split_at_mut(n);
                let (v, u) = rest.split_at_mut(n);
                let cvu = c.iter_mut().zip(v.iter_mut()).zip(&mut u[..n]);
                for (k, (((c, v), u), i)) in cvu.zip(input).enumerate() {
                    emit(k, d.dn(c, v, u, i).spike);
                }
            }
        }
        count
    }
}

#[cfg(test)]
mod tests {
    use super::{Rescale, div_round_half_away};
    use crate::scalar::shift_round;

    /// Deterministic values over the whole i32 range (xorshift32).
    fn values(n: usize) -> impl Iterator<Item = i32> {
        let mut x = 0x1234_5678u32;
        (0..n).map(move |_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x as i32
        })
    }

    #[test]
    fn division_equals_the_i64_one() {
        let edges = [
            0i64,
            1,
            -1,
            2,
            -2,
            1 << 47,
            -(1 << 47),
            i64::MAX >> 1,
            i64::MIN >> 1,
        ];
        let sums = edges
            .into_iter()
            .chain(values(2000).map(|v| v as i64 * 65_025));
        for sum in sums {
            for t in 1..=255i64 {
                let want = if sum >= 0 {
                    (sum + t / 2) / t
                } else {
                    (sum - t / 2) / t
                };
                assert_eq!(div_round_half_away(sum, t as u32), want, "{sum} / {t}");
            }
        }
    }

    #[test]
    fn rescale_equals_shift_round() {
        let mut xs = vec![
            0,
            1,
            -1,
            2,
            -2,
            3,
            -3,
            i32::MAX,
            i32::MIN,
            i32::MAX - 1,
            i32::MIN + 1,
        ];
        for b in 0..31 {
            for d in [-1, 0, 1] {
                xs.push((1i32 << b).wrapping_add(d));
                xs.push((-(1i32 << b)).wrapping_add(d));
                xs.push((3i32 << b.min(29)).wrapping_add(d));
            }
        }
        xs.extend(values(2000));
        for r in -16..=8 {
            let rs = Rescale::new(r);
            for &x in &xs {
                assert_eq!(rs.apply(x), shift_round(x, r), "x = {x}, r = {r}");
            }
        }
    }
}
