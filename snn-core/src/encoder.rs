//! The Gaussian population encoder: tanh squashing, receptive fields, deterministic spikes.
//!
//! Each observation dimension i feeds `pop` neurons j with stimulation
//! `A_ij = exp(−½·(tanh(s_i) − µ_ij)² / σ_ij²)`, which drives a soft-reset IF neuron
//! ([`crate::neuron::encoder_step`]) at every timestep.

use crate::fixmath::{exp_neg_q16, tanh_q16};
use crate::scalar::{Q16, Scalar};

/// Encoder threshold of the reference code (the paper's V_E; 1 − ε).
pub const REFERENCE_THRESHOLD: f32 = 0.999;

/// Reference initial means: `pop` values evenly spaced over [−1, 1].
pub fn reference_mean(j: usize, pop: usize) -> f32 {
    if pop <= 1 {
        return 0.0;
    }
    -1.0 + j as f32 * (2.0 / (pop - 1) as f32)
}

/// Reference initial width: σ = sqrt(0.05).
pub const REFERENCE_SIGMA: f32 = 0.223_606_8;

/// f32 stimulation of one encoder neuron for an already squashed input `x = tanh(s)`.
#[inline]
pub fn stimulation_f32(x: f32, mu: f32, sigma: f32) -> f32 {
    let d = x - mu;
    libm::expf(-0.5 * (d * d) / (sigma * sigma))
}

/// Fixed-point stimulation: `exp(−½·((x − µ)·σ⁻¹)²)` with integer tanh/exp only.
#[inline]
pub fn stimulation_q16(x: Q16, mu: Q16, inv_sigma: Q16) -> Q16 {
    let d = x.sub(mu).mul(inv_sigma);
    let q = Q16::from_bits(d.mul(d).to_bits() >> 1);
    exp_neg_q16(q)
}

/// Squashes a raw observation into (−1, 1) for the f32 path.
#[inline]
pub fn squash_f32(s: f32) -> f32 {
    libm::tanhf(s)
}

/// Squashes a raw observation into (−1, 1) for the fixed-point path.
#[inline]
pub fn squash_q16(s: Q16) -> Q16 {
    tanh_q16(s)
}
