//! Random models and observations for snn-core's tests (fixed seeds).
#![allow(dead_code)]

use rand::Rng;
use rand_chacha::ChaCha8Rng;

pub use snn_core::random_spec;

/// Observations in the range MuJoCo tasks produce (mostly |s| < 3).
pub fn random_obs(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| rng.random_range(-1.0f32..1.0) * rng.random_range(0.0f32..3.0))
        .collect()
}
