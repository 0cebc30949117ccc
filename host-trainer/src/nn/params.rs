//! Flat parameter buffers, their initialisation, Adam, Polyak averaging and copy.
//!
//! Every network keeps all its parameters in one `Vec<f32>` and all gradients in a second one of the
//! same length; layers only hold offsets. Optimisers and target updates are then loops over one slice,
//! independent of the architecture.

use std::ops::Range;

use rand::Rng;

/// How one block of parameters is initialised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// Independent draws from U(-bound, bound), PyTorch's default for Linear and Conv layers.
    Uniform {
        /// Half-width of the interval, `1 / sqrt(fan_in)` for PyTorch's default.
        bound: f32,
    },
    /// Every element set to this value.
    Constant(f32),
}

impl Init {
    /// PyTorch's default for weights and biases of a layer with this fan-in: U(±1/sqrt(fan_in)).
    pub fn torch_default(fan_in: usize) -> Self {
        Self::Uniform {
            bound: 1.0 / (fan_in as f32).sqrt(),
        }
    }
}

/// Allocation of parameter blocks inside one flat buffer, in allocation order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParamLayout {
    blocks: Vec<(Range<usize>, Init)>,
    len: usize,
}

impl ParamLayout {
    /// An empty layout.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reserves `len` parameters initialised by `init` and returns their range in the buffer.
    pub fn alloc(&mut self, len: usize, init: Init) -> Range<usize> {
        let range = self.len..self.len + len;
        self.blocks.push((range.clone(), init));
        self.len += len;
        range
    }

    /// Appends all blocks of `other` after the current ones and returns the range they occupy.
    pub fn append(&mut self, other: &ParamLayout) -> Range<usize> {
        let base = self.len;
        for (range, init) in &other.blocks {
            self.blocks
                .push((range.start + base..range.end + base, *init));
        }
        self.len += other.len;
        base..self.len
    }

    /// Total number of parameters reserved so far.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no parameter has been reserved.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Draws a parameter buffer, block by block in allocation order, so a seed fixes every value.
    pub fn init<R: Rng + ?Sized>(&self, rng: &mut R) -> ParamBuf {
        let mut values = vec![0.0; self.len];
        for (range, init) in &self.blocks {
            let block = &mut values[range.clone()];
            match *init {
                Init::Uniform { bound } => {
                    block
                        .iter_mut()
                        .for_each(|v| *v = rng.random_range(-bound..=bound));
                }
                Init::Constant(c) => block.fill(c),
            }
        }
        ParamBuf {
            grads: vec![0.0; values.len()],
            values,
        }
    }
}

/// A network's parameters and their gradients, two flat buffers of equal length.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamBuf {
    /// Parameter values.
    pub values: Vec<f32>,
    /// Gradient of the last loss with respect to each value.
    pub grads: Vec<f32>,
}

impl ParamBuf {
    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether there are no parameters.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Polyak averaging `self = tau · online + (1 - tau) · self`, the TD3 target update.
    ///
    /// # Panics
    /// If the two buffers differ in length.
    pub fn polyak_from(&mut self, online: &ParamBuf, tau: f32) {
        assert_eq!(self.len(), online.len(), "polyak: parameter counts differ");
        let keep = 1.0 - tau;
        for (t, &o) in self.values.iter_mut().zip(&online.values) {
            *t = tau * o + keep * *t;
        }
    }

    /// Copies the values (not the gradients) of `other`, as `load_state_dict` of a deep copy does.
    ///
    /// # Panics
    /// If the two buffers differ in length.
    pub fn copy_from(&mut self, other: &ParamBuf) {
        self.values.copy_from_slice(&other.values);
    }
}

/// Adam with the semantics and defaults of `torch.optim.Adam` (no weight decay, no AMSGrad).
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// Decay of the first-moment average.
    pub beta1: f32,
    /// Decay of the second-moment average.
    pub beta2: f32,
    /// Added to the bias-corrected root of the second moment.
    pub eps: f32,
    step: u64,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    /// Adam for `len` parameters with PyTorch's defaults β = (0.9, 0.999), eps = 1e-8.
    pub fn new(len: usize, lr: f32) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            step: 0,
            m: vec![0.0; len],
            v: vec![0.0; len],
        }
    }

    /// Steps taken and the first and second moment estimates, for checkpoints.
    pub fn state(&self) -> (u64, &[f32], &[f32]) {
        (self.step, &self.m, &self.v)
    }

    /// Restores a [`Adam::state`]; false (and nothing changed) if the lengths differ.
    pub fn set_state(&mut self, step: u64, m: &[f32], v: &[f32]) -> bool {
        if m.len() != self.m.len() || v.len() != self.v.len() {
            return false;
        }
        self.step = step;
        self.m.copy_from_slice(m);
        self.v.copy_from_slice(v);
        true
    }

    /// Number of steps taken so far (PyTorch's `state['step']`).
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One update of `params.values` from `params.grads`.
    ///
    /// Follows torch's op order: `m += (1-β1)(g-m)`, `v = β2 v + (1-β2) g²`,
    /// `p -= (lr / (1-β1^t)) · m / (sqrt(v) / sqrt(1-β2^t) + eps)`, bias corrections in f64;
    /// subnormal moments are stored as zero (see `AdamStep::update_scalar`).
    ///
    /// # Panics
    /// If the buffer length differs from the one the optimiser was created for.
    pub fn step(&mut self, params: &mut ParamBuf) {
        self.step_with(params, 1);
    }

    /// [`Adam::step`] on `threads` cores: with two or more the buffer is split between two Rayon
    /// threads; bitwise the same result either way, so this is the one place that decides.
    ///
    /// # Panics
    /// As [`Adam::step`].
    pub fn step_with(&mut self, params: &mut ParamBuf, threads: usize) {
        let c = self.advance(params);
        if threads <= 1 {
            c.update(&mut params.values, &params.grads, &mut self.m, &mut self.v);
            return;
        }
        let half = params.len() / 2;
        let (p1, p2) = params.values.split_at_mut(half);
        let (g1, g2) = params.grads.split_at(half);
        let (m1, m2) = self.m.split_at_mut(half);
        let (v1, v2) = self.v.split_at_mut(half);
        rayon::join(|| c.update(p1, g1, m1, v1), || c.update(p2, g2, m2, v2));
    }

    /// Counts a step and returns its constants.
    fn advance(&mut self, params: &ParamBuf) -> AdamStep {
        assert_eq!(
            params.len(),
            self.m.len(),
            "adam: parameter count differs from the optimiser's"
        );
        self.step += 1;
        let t = self.step as f64;
        let bc1 = 1.0 - f64::from(self.beta1).powf(t);
        let bc2_sqrt = (1.0 - f64::from(self.beta2).powf(t)).sqrt();
        AdamStep {
            step_size: (f64::from(self.lr) / bc1) as f32,
            bc2_sqrt: bc2_sqrt as f32,
            b1c: 1.0 - self.beta1,
            b2: self.beta2,
            b2c: 1.0 - self.beta2,
            eps: self.eps,
        }
    }
}

/// The constants of one Adam step, shared by every element.
#[derive(Clone, Copy)]
struct AdamStep {
    step_size: f32,
    bc2_sqrt: f32,
    b1c: f32,
    b2: f32,
    b2c: f32,
    eps: f32,
}

impl AdamStep {
    fn update(self, values: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.update_avx2(values, grads, m, v) };
            }
        }
        self.update_scalar(values, grads, m, v);
    }

    /// The same element loop compiled for AVX2 (the build targets baseline x86-64); sqrt and
    /// division are correctly rounded at any width, so the results are bitwise the same.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn update_avx2(self, values: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32]) {
        self.update_scalar(values, grads, m, v);
    }

    /// Torch's element update, except that subnormal moments are stored as zero.
    ///
    /// Parameters that get zero gradients for a while (inputs of silent neurons) decay their
    /// moments geometrically into the subnormal range, where every multiply takes a microcode
    /// assist: that made Adam a third of a spiking actor's training time. A subnormal `m` moves
    /// its parameter by less than 1e-30 and a subnormal `v` only matters when `m` is as small,
    /// so flushing them changes no parameter above 1e-30 in magnitude.
    #[inline(always)]
    fn update_scalar(self, values: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32]) {
        let flush = |x: f32| if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x };
        for (((p, &g), m), v) in values.iter_mut().zip(grads).zip(m).zip(v) {
            *m = flush(*m + self.b1c * (g - *m));
            *v = flush(*v * self.b2 + self.b2c * g * g);
            let denom = v.sqrt() / self.bc2_sqrt + self.eps;
            *p -= self.step_size * (*m / denom);
        }
    }
}
