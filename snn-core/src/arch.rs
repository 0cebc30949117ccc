//! The parts of a spiking actor that the published baselines vary around the neurons: what
//! drives the first layer, whether the output population has intra-layer connections, and how
//! actions are read out (format version 3).
//!
//! - PopSAN / the PT paper's SANs: [`Encoder::Spike`], no intra-layer connections,
//!   [`Decoder::Rate`] ([`Architecture::POPSAN`], what versions 1 and 2 describe).
//! - MDC-SAN: [`Encoder::Current`] (the Gaussian population's analog activation is the first
//!   layer's input at every timestep), rate decoder.
//! - ILC-SAN: spike encoder, intra-layer connections in the output population, the non-spiking
//!   membrane decoder [`Decoder::LastMem`].
//!
//! The membrane decoder's arithmetic ([`membrane_step`], [`Readout`]) is defined here once and
//! used by snn-core's two numeric paths and by the trainer.

use crate::scalar::Scalar;
use serde::{Deserialize, Serialize};

/// What the first spiking layer receives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Encoder {
    /// Spikes of the deterministic soft-reset IF population (PopSAN, PT, ILC-SAN).
    Spike,
    /// The population's stimulation A itself, as input current at every timestep (MDC-SAN's
    /// "Cpop"): the first layer is a dense product, counted as MACs, not SOPs.
    Current,
}

/// How actions are read from the output population.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Decoder {
    /// `a = tanh(Σ_j w_kj · count_kj / T + b_k)` (PopSAN, the PT code).
    Rate,
    /// A non-spiking integrator per action, `m_t = decay·m_{t−1} + Σ_j w_kj·S_kj,t + b_k`, read at
    /// the last timestep: `a = tanh(m_T)` (ILC-SAN's default, the PT paper's Algorithm 2).
    LastMem,
    /// The same integrator read as its mean over the T timesteps.
    MeanMem,
    /// The same integrator read as whichever of its maximum and minimum over T is larger in
    /// magnitude (the maximum on a tie).
    MaxMem,
}

impl Decoder {
    /// Whether this decoder integrates a membrane (every kind but [`Decoder::Rate`]).
    pub const fn is_membrane(self) -> bool {
        !matches!(self, Decoder::Rate)
    }
}

/// Encoder, decoder and connections of one model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Architecture {
    /// First-layer input.
    pub encoder: Encoder,
    /// Action readout.
    pub decoder: Decoder,
    /// Leak of the membrane decoder's integrator (1.0: no leak, ILC-SAN's default).
    pub mem_decay: f32,
    /// Whether the output population feeds its own spikes of the previous timestep back, grouped
    /// per action: each output neuron takes all `dec_pop` neurons of its group, with a bias.
    pub intra: bool,
    /// Power-of-two scale of quantised intra-layer weights (0 for f32 weights or no intra).
    pub intra_shift: u8,
}

impl Architecture {
    /// Spike encoder, rate decoder, no intra-layer connections: every version-1 and -2 model.
    pub const POPSAN: Architecture = Architecture {
        encoder: Encoder::Spike,
        decoder: Decoder::Rate,
        mem_decay: 1.0,
        intra: false,
        intra_shift: 0,
    };

    /// Whether this is [`Architecture::POPSAN`] (such a model is written as version 2).
    pub fn is_popsan(&self) -> bool {
        self.encoder == Encoder::Spike && self.decoder == Decoder::Rate && !self.intra
    }
}

impl Default for Architecture {
    fn default() -> Self {
        Architecture::POPSAN
    }
}

/// One step of the membrane decoder's integrator: `m_t = decay·m_{t−1} + z_t`, where
/// `z_t = Σ_j w_kj·S_kj,t + b_k` is the action's drive at timestep t.
#[inline(always)]
pub fn membrane_step<S: Scalar>(decay: S, m: S, z: S) -> S {
    decay.decay(m).add(z)
}

/// What the membrane decoder keeps of one action's integrator over the timesteps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Readout<S> {
    /// The integrator, m_t.
    pub m: S,
    /// Σ_t m_t (for [`Decoder::MeanMem`]).
    pub sum: S,
    /// max_t m_t.
    pub max: S,
    /// min_t m_t.
    pub min: S,
}

impl<S: Scalar> Readout<S> {
    /// The integrator at rest, before the first timestep.
    pub const fn new() -> Self {
        Readout {
            m: S::ZERO,
            sum: S::ZERO,
            max: S::ZERO,
            min: S::ZERO,
        }
    }

    /// Advances the integrator by one timestep with drive `z`; `first` marks timestep 0, which
    /// starts the maximum and minimum.
    #[inline(always)]
    pub fn step(&mut self, decay: S, z: S, first: bool) {
        self.m = membrane_step(decay, self.m, z);
        self.sum = self.sum.add(self.m);
        if first || self.m > self.max {
            self.max = self.m;
        }
        if first || self.m < self.min {
            self.min = self.m;
        }
    }

    /// Which value `decoder` reads: for [`Decoder::MaxMem`] the extreme of larger magnitude,
    /// the maximum on a tie.
    #[inline(always)]
    pub fn reading(&self, decoder: Decoder) -> Reading {
        match decoder {
            Decoder::Rate | Decoder::LastMem => Reading::Last,
            Decoder::MeanMem => Reading::Mean,
            Decoder::MaxMem if self.max >= S::ZERO.sub(self.min) => Reading::Max,
            Decoder::MaxMem => Reading::Min,
        }
    }
}

/// The integrator value a membrane decoder reads (the mean's division is the numeric path's).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reading {
    /// m_T.
    Last,
    /// Σ_t m_t / T.
    Mean,
    /// max_t m_t.
    Max,
    /// min_t m_t.
    Min,
}

impl<S: Scalar> Default for Readout<S> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn readout_tracks_last_mean_and_extreme() {
        let mut r = Readout::<f32>::new();
        for (t, z) in [0.5f32, -2.0, 0.25].into_iter().enumerate() {
            r.step(1.0, z, t == 0);
        }
        // m = 0.5, −1.5, −1.25
        assert_eq!(r.m, -1.25);
        assert_eq!(r.sum, -2.25);
        assert_eq!((r.max, r.min), (0.5, -1.5));
        assert_eq!(r.reading(Decoder::MaxMem), Reading::Min);
        let mut leaky = Readout::<f32>::new();
        leaky.step(0.5, 1.0, true);
        leaky.step(0.5, 1.0, false);
        assert_eq!(leaky.m, 1.5);
        assert_eq!(leaky.reading(Decoder::MaxMem), Reading::Max);
    }
}
