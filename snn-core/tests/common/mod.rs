//! Random models and observations for snn-core's tests (fixed seeds).
#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use snn_core::encoder::{REFERENCE_SIGMA, REFERENCE_THRESHOLD, reference_mean};
use snn_core::{LayerSpec, ModelSpec, NeuronKind, NeuronParams};

/// A model of the given shape with PyTorch-default initialisation scaled by `gain`.
///
/// `gain` > 1 raises firing toward what trained actors show (15-35 %); biases get a positive
/// offset so deep layers do not fall silent.
pub fn random_spec(
    seed: u64,
    kind: NeuronKind,
    obs: usize,
    act: usize,
    hidden: &[usize],
    gain: f32,
) -> ModelSpec {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pop = 10;
    let mut widths = vec![obs * pop];
    widths.extend_from_slice(hidden);
    widths.push(act * pop);
    let layers = widths
        .windows(2)
        .map(|w| {
            let (i, o) = (w[0], w[1]);
            let bound = gain / (i as f32).sqrt();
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
    let dec_bound = 1.0 / (pop as f32).sqrt();
    ModelSpec {
        neuron: NeuronParams::reference(kind),
        timesteps: 5,
        obs_dim: obs,
        act_dim: act,
        enc_pop: pop,
        dec_pop: pop,
        enc_threshold: REFERENCE_THRESHOLD,
        enc_mu: (0..obs * pop)
            .map(|k| reference_mean(k % pop, pop) + rng.random_range(-0.05..0.05))
            .collect(),
        enc_sigma: (0..obs * pop)
            .map(|_| REFERENCE_SIGMA * rng.random_range(0.8..1.2))
            .collect(),
        layers,
        dec_w: (0..act * pop)
            .map(|_| rng.random_range(-dec_bound..dec_bound) * 3.0)
            .collect(),
        dec_b: (0..act)
            .map(|_| rng.random_range(-dec_bound..dec_bound))
            .collect(),
        action_low: vec![-1.0; act],
        action_high: vec![1.0; act],
    }
}

/// Observations in the range MuJoCo tasks produce (mostly |s| < 3).
pub fn random_obs(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| rng.random_range(-1.0f32..1.0) * rng.random_range(0.0f32..3.0))
        .collect()
}
