//! The trained actor as snn-core's model description, the input of the model-file writer.

use super::SpikingActor;
use snn_core::{LayerSpec, MIN_ENC_SIGMA, ModelSpec};

/// The width an encoder neuron whose trained width collapsed is exported with: twice the
/// smallest the loader accepts. Such a neuron fires only where the observation equals its mean,
/// at either width (its window grows from under 3·σ to 6e-4 in tanh units), so the actor is the
/// same in effect; the export's f32 and fixed-point returns are measured on the clamped file.
/// Training keeps widths at or above it ([`SpikingActor::keep_encoder_widths_exportable`]); the
/// export's clamp is for checkpoints trained before it did.
pub const EXPORTED_MIN_ENC_SIGMA: f32 = 2.0 * MIN_ENC_SIGMA;

/// `s`, or [`EXPORTED_MIN_ENC_SIGMA`] with its sign where it is narrower.
fn exportable_width(s: f32) -> f32 {
    if s.abs() < EXPORTED_MIN_ENC_SIGMA {
        EXPORTED_MIN_ENC_SIGMA.copysign(s)
    } else {
        s
    }
}

impl SpikingActor {
    /// Raises encoder widths below [`EXPORTED_MIN_ENC_SIGMA`] to it, sign kept: Adam can drive a
    /// width toward zero, where the stimulation's gradient in σ explodes and the loader refuses
    /// the file, so training keeps every width exportable.
    pub fn keep_encoder_widths_exportable(&mut self) {
        for s in &mut self.params.values[self.enc_sigma.clone()] {
            *s = exportable_width(*s);
        }
    }

    /// The actor as snn-core's model description (weights transposed to per-presynaptic rows;
    /// encoder widths below [`EXPORTED_MIN_ENC_SIGMA`] raised to it, sign kept).
    pub fn to_model_spec(&self, action_low: &[f32], action_high: &[f32]) -> ModelSpec {
        let p = &self.params.values;
        let layers = self
            .layers
            .iter()
            .map(|l| {
                let w = &p[l.weight.clone()];
                let mut rows = vec![0.0f32; l.in_dim * l.out_dim];
                for k in 0..l.out_dim {
                    for j in 0..l.in_dim {
                        rows[j * l.out_dim + k] = w[k * l.in_dim + j];
                    }
                }
                LayerSpec {
                    weights: rows,
                    bias: p[l.bias.clone()].to_vec(),
                }
            })
            .collect();
        ModelSpec {
            neuron: self.config.neuron,
            timesteps: self.config.timesteps as u8,
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            enc_pop: self.config.enc_pop,
            dec_pop: self.config.dec_pop,
            enc_threshold: self.config.enc_threshold,
            enc_mu: p[self.enc_mu.clone()].to_vec(),
            enc_sigma: p[self.enc_sigma.clone()]
                .iter()
                .map(|&s| exportable_width(s))
                .collect(),
            layers,
            dec_w: p[self.dec_w.clone()].to_vec(),
            dec_b: p[self.dec_b.clone()].to_vec(),
            action_low: action_low.to_vec(),
            action_high: action_high.to_vec(),
            arch: self.config.architecture(),
            intra: self.config.intra.is_some().then(|| LayerSpec {
                weights: p[self.intra_w.clone()].to_vec(),
                bias: p[self.intra_b.clone()].to_vec(),
            }),
            control: snn_core::LoopRecord::NOMINAL,
        }
    }

    /// Encoder neurons whose trained width is below [`EXPORTED_MIN_ENC_SIGMA`] (exported at it).
    pub fn collapsed_encoder_widths(&self) -> usize {
        self.params.values[self.enc_sigma.clone()]
            .iter()
            .filter(|s| s.abs() < EXPORTED_MIN_ENC_SIGMA)
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::TanhScale;
    use crate::spiking::SpikingConfig;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use snn_core::{AlignedBuf, NeuronKind, WeightFormat};

    #[test]
    fn collapsed_encoder_widths_are_exported_at_the_smallest_deployable_one() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let bounds = TanhScale::symmetric(1.0, 2).unwrap();
        let cfg = SpikingConfig::reference(NeuronKind::Lif);
        let mut a = SpikingActor::new(4, bounds, cfg, 1, &mut rng).unwrap();
        let sigma = a.enc_sigma.clone();
        let trained: Vec<f32> = a.params.values[sigma.clone()].to_vec();
        a.params.values[sigma.start] = 3e-6;
        a.params.values[sigma.start + 1] = -0.0;
        a.params.values[sigma.start + 2] = -1.5e-4;
        assert_eq!(a.collapsed_encoder_widths(), 3);
        let spec = a.to_model_spec(&[-1.0; 2], &[1.0; 2]);
        let floor = EXPORTED_MIN_ENC_SIGMA;
        assert_eq!(&spec.enc_sigma[..3], &[floor, -floor, -floor]);
        assert_eq!(
            &spec.enc_sigma[3..],
            &trained[3..],
            "other widths are kept as trained"
        );
        let bytes = spec.to_bytes(WeightFormat::I16).unwrap();
        AlignedBuf::new(&bytes)
            .model()
            .expect("the loader accepts the exported widths");
    }
}
