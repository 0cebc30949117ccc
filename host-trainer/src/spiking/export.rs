//! The trained actor as snn-core's model description, the input of the model-file writer.

use super::SpikingActor;
use snn_core::{LayerSpec, ModelSpec};

impl SpikingActor {
    /// The actor as snn-core's model description (weights transposed to per-presynaptic rows).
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
            enc_sigma: p[self.enc_sigma.clone()].to_vec(),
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
}
