//! The trainable spiking actor: snn-core's network in batched f32, with full BPTT over T.
//!
//! The forward pass steps every neuron through [`snn_core::neuron::Dynamics`] and the encoder
//! through [`snn_core::neuron::encoder_step`], so what is trained is what snn-core deploys. It is
//! computed layer-major: one matrix product gives a layer's input currents for all T timesteps
//! (rows `t·B + b`), then the neuron recurrence runs over t. The backward pass follows the
//! reference code's autograd: rectangular surrogate, gradient through the reset term (1 − S_{t−1}),
//! straight-through encoder spikes (paper Eq. 15-16).
//!
//! - this module: the architecture ([`SpikingConfig`]), the actor, its parameters and workspaces;
//! - `forward`: encoder, layer currents and the neuron recurrence, rate decoder and tanh head;
//! - `bptt`: backpropagation through time of all of it;
//! - `export`: the actor as snn-core's [`snn_core::ModelSpec`].

mod bptt;
mod export;
mod forward;

pub use export::EXPORTED_MIN_ENC_SIGMA;

use crate::nn::params::Init;
use crate::nn::{Linear, NnError, ParamBuf, ParamLayout, TanhScale};
use rand::Rng;
use snn_core::encoder::{REFERENCE_SIGMA, REFERENCE_THRESHOLD, reference_mean};
use snn_core::neuron::{Dynamics, NeuronKind, NeuronParams};
use snn_core::{Decoder, Encoder};
use std::ops::Range;

/// Whether gradients flow through the reset multiplier (1 − S_{t−1}).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum ResetGrad {
    /// Through the reset, as PyTorch autograd does in the reference code (the default).
    Through,
    /// Reset treated as a constant, as hand-written BPTT after PopSAN-supp Eq. 9 does.
    Detached,
}

/// The output population's intra-layer connections (ILC-SAN) and the ablations of its paper:
/// which of self, lateral (same action group) and bias terms are trained; the others stay 0.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum IntraConnections {
    /// No intra-layer connections (every other published SAN).
    None,
    /// Self, lateral and bias (ILC-SAN's default).
    Full,
    /// Self and lateral, no bias.
    NoBias,
    /// Lateral and bias.
    NoSelf,
    /// Self and bias.
    NoLateral,
    /// Self only.
    #[value(name = "self")]
    #[serde(rename = "self")]
    SelfOnly,
    /// Lateral only.
    Lateral,
    /// Bias only.
    Bias,
}

impl IntraConnections {
    /// (self, lateral, bias): which terms are trained.
    pub const fn terms(self) -> (bool, bool, bool) {
        match self {
            IntraConnections::None => (false, false, false),
            IntraConnections::Full => (true, true, true),
            IntraConnections::NoBias => (true, true, false),
            IntraConnections::NoSelf => (false, true, true),
            IntraConnections::NoLateral => (true, false, true),
            IntraConnections::SelfOnly => (true, false, false),
            IntraConnections::Lateral => (false, true, false),
            IntraConnections::Bias => (false, false, true),
        }
    }

    /// Whether the model has the intra-layer term at all.
    pub const fn is_some(self) -> bool {
        !matches!(self, IntraConnections::None)
    }
}

/// How a layer's products with binary spikes (currents and weight gradients) are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpikeProducts {
    /// Sum the weight rows of the active inputs in input order, then add the bias, as snn-core's
    /// event kernel does: the currents equal the deployed f32 actor's bit for bit.
    Event,
    /// The dense GEMM for batches of at least [`DENSE_MIN_ROWS`] rows, [`SpikeProducts::Event`] for
    /// smaller ones. At batch 256 the AVX-512 GEMM beat the row sums at every firing rate measured
    /// (8-25 %; trained actors fire 20-50 %). It may block its sums differently, so currents can
    /// differ from the event order by rounding (for the 110-256-256-30 shapes they came out equal).
    Auto,
    /// Always the dense GEMM (for checks and measurements).
    Dense,
}

/// Smallest batch for which [`SpikeProducts::Auto`] uses the GEMM: single observations
/// (exploration, evaluation) always run in the deployed event order.
pub const DENSE_MIN_ROWS: usize = 16;

/// The rectangular surrogate `dS/dH = height` where `|H − V_th| < half_width`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surrogate {
    /// Half-width ω of the window.
    pub half_width: f32,
    /// Gradient inside the window (1 in the reference code; the paper's 1/(2ω) with ω = 0.5).
    pub height: f32,
}

impl Surrogate {
    /// The reference code's surrogate: 1 on |H − V_th| < 0.5.
    pub const REFERENCE: Surrogate = Surrogate {
        half_width: 0.5,
        height: 1.0,
    };

    #[inline(always)]
    fn grad(&self, h: f32, v_th: f32) -> f32 {
        if (h - v_th).abs() < self.half_width {
            self.height
        } else {
            0.0
        }
    }
}

/// Architecture and training options of a spiking actor.
#[derive(Clone, Debug, PartialEq)]
pub struct SpikingConfig {
    /// Neuron model and constants.
    pub neuron: NeuronParams,
    /// Timesteps T.
    pub timesteps: usize,
    /// Encoder neurons per observation dimension.
    pub enc_pop: usize,
    /// Output neurons per action dimension.
    pub dec_pop: usize,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Encoder IF threshold.
    pub enc_threshold: f32,
    /// Gradient through the reset term.
    pub reset_grad: ResetGrad,
    /// Surrogate gradient.
    pub surrogate: Surrogate,
    /// What drives the first layer: encoder spikes or (MDC-SAN) the stimulations themselves.
    pub encoder: Encoder,
    /// How actions are read out: firing rates or (ILC-SAN) a membrane integrator.
    pub decoder: Decoder,
    /// Leak of the membrane decoder's integrator.
    pub mem_decay: f32,
    /// Intra-layer connections of the output population.
    pub intra: IntraConnections,
    /// Gradient through the intra-layer recurrence S_{t−1} → I_t (detached only for checks).
    pub intra_grad: ResetGrad,
}

impl SpikingConfig {
    /// The reference SAN (paper Table 6, authors' code): pops 10/10, hidden 256-256, T = 5.
    pub fn reference(kind: NeuronKind) -> Self {
        SpikingConfig {
            neuron: NeuronParams::reference(kind),
            timesteps: 5,
            enc_pop: 10,
            dec_pop: 10,
            hidden: vec![256, 256],
            enc_threshold: REFERENCE_THRESHOLD,
            reset_grad: ResetGrad::Through,
            surrogate: Surrogate::REFERENCE,
            encoder: Encoder::Spike,
            decoder: Decoder::Rate,
            mem_decay: 1.0,
            intra: IntraConnections::None,
            intra_grad: ResetGrad::Through,
        }
    }

    /// The model file's record of this architecture.
    pub fn architecture(&self) -> snn_core::Architecture {
        snn_core::Architecture {
            encoder: self.encoder,
            decoder: self.decoder,
            mem_decay: self.mem_decay,
            intra: self.intra.is_some(),
            intra_shift: 0,
        }
    }
}

/// Everything the forward pass records for the backward pass (all rows `t·B + b`).
#[derive(Clone, Debug, Default)]
pub struct Trace {
    /// Batch rows of the last forward pass.
    pub rows: usize,
    /// tanh(obs), `B × obs_dim`.
    pub x: Vec<f32>,
    /// Encoder stimulations A, `B × n_enc`.
    pub stim: Vec<f32>,
    /// Spikes of each population (encoder first), `T·B × width`, as 0/1.
    pub spikes: Vec<Vec<f32>>,
    /// Per spiking layer: membrane compared with the threshold, H_t (DN: V_t), `T·B × width`.
    pub h: Vec<Vec<f32>>,
    /// Per spiking layer (DN only): V at the start of step t, after the previous reset.
    pub v_start: Vec<Vec<f32>>,
    /// Output firing rates, `B × n_out`.
    pub rate: Vec<f32>,
    /// tanh of the decoder output, `B × act_dim`.
    pub tanh_z: Vec<f32>,
    /// Membrane decoders: the timestep whose integrator value [`Decoder::MaxMem`] read, `B × act_dim`.
    pub mem_pick: Vec<usize>,
}

/// A spiking actor network with its parameters, workspaces and the last forward trace.
#[derive(Clone, Debug)]
pub struct SpikingActor {
    /// All trainable parameters and their gradients.
    pub params: ParamBuf,
    /// The architecture.
    pub config: SpikingConfig,
    obs_dim: usize,
    act_dim: usize,
    max_rows: usize,
    dynamics: Dynamics<f32>,
    enc_mu: Range<usize>,
    enc_sigma: Range<usize>,
    layers: Vec<Linear>,
    dec_w: Range<usize>,
    dec_b: Range<usize>,
    intra_w: Range<usize>,
    intra_b: Range<usize>,
    /// 1 where an intra-layer parameter (weights, then biases) is trained, 0 where it stays 0.
    intra_mask: Vec<f32>,
    head: TanhScale,
    trace: Trace,
    threads: usize,
    spike_products: SpikeProducts,
    w_t: Vec<Vec<f32>>,
    current: Vec<f32>,
    grad_a: Vec<f32>,
    grad_b: Vec<f32>,
    /// BPTT's gradients carried from one timestep to the previous, three per neuron.
    carry: Vec<f32>,
    z: Vec<f32>,
    action: Vec<f32>,
    d_z: Vec<f32>,
}

impl SpikingActor {
    /// A freshly initialised actor (PyTorch defaults; encoder means evenly spaced on [−1, 1]).
    pub fn new<R: Rng + ?Sized>(
        obs_dim: usize,
        bounds: TanhScale,
        config: SpikingConfig,
        max_rows: usize,
        rng: &mut R,
    ) -> Result<Self, NnError> {
        if max_rows == 0 {
            return Err(NnError::ZeroRows);
        }
        let act_dim = bounds.dim();
        let (pe, pd, t) = (config.enc_pop, config.dec_pop, config.timesteps);
        let mut widths = vec![obs_dim * pe];
        widths.extend_from_slice(&config.hidden);
        widths.push(act_dim * pd);
        if let Some(index) = widths.iter().position(|&w| w == 0) {
            return Err(NnError::ZeroWidth { index });
        }
        let mut layout = ParamLayout::new();
        let enc_mu = layout.alloc(obs_dim * pe, Init::Constant(0.0));
        let enc_sigma = layout.alloc(obs_dim * pe, Init::Constant(REFERENCE_SIGMA));
        let layers: Vec<Linear> = widths
            .windows(2)
            .map(|w| Linear::new(&mut layout, w[0], w[1]))
            .collect();
        let dec_w = layout.alloc(act_dim * pd, Init::torch_default(pd));
        let dec_b = layout.alloc(act_dim, Init::torch_default(pd));
        // Allocated last, so the draws of every other parameter are those of a model without.
        let n_out = act_dim * pd;
        let (intra_w, intra_b, intra_mask) = if config.intra.is_some() {
            let (own, lateral, bias) = config.intra.terms();
            let mut mask: Vec<f32> = (0..n_out * pd)
                .map(|e| {
                    let (j, i) = (e / pd % pd, e % pd);
                    f32::from(u8::from(if i == j { own } else { lateral }))
                })
                .collect();
            mask.extend(std::iter::repeat_n(f32::from(u8::from(bias)), n_out));
            (
                layout.alloc(n_out * pd, Init::torch_default(pd)),
                layout.alloc(n_out, Init::torch_default(pd)),
                mask,
            )
        } else {
            let end = layout.len();
            (end..end, end..end, Vec::new())
        };
        let mut params = layout.init(rng);
        for (n, mu) in params.values[enc_mu.clone()].iter_mut().enumerate() {
            *mu = reference_mean(n % pe, pe);
        }
        params.values[intra_w.start..intra_b.end]
            .iter_mut()
            .zip(&intra_mask)
            .for_each(|(p, m)| *p *= m);
        let widest = *widths.iter().max().unwrap_or(&1);
        let trace = Trace {
            rows: 0,
            x: vec![0.0; max_rows * obs_dim],
            stim: vec![0.0; max_rows * obs_dim * pe],
            spikes: widths
                .iter()
                .map(|&w| vec![0.0; t * max_rows * w])
                .collect(),
            h: widths[1..]
                .iter()
                .map(|&w| vec![0.0; t * max_rows * w])
                .collect(),
            v_start: match config.neuron.kind {
                NeuronKind::Dn => widths[1..]
                    .iter()
                    .map(|&w| vec![0.0; t * max_rows * w])
                    .collect(),
                _ => Vec::new(),
            },
            rate: vec![0.0; max_rows * act_dim * pd],
            tanh_z: vec![0.0; max_rows * act_dim],
            mem_pick: vec![0; max_rows * act_dim],
        };
        Ok(SpikingActor {
            params,
            dynamics: Dynamics::new(&config.neuron),
            config,
            obs_dim,
            act_dim,
            max_rows,
            enc_mu,
            enc_sigma,
            layers,
            dec_w,
            dec_b,
            intra_w,
            intra_b,
            intra_mask,
            head: bounds,
            trace,
            threads: 1,
            spike_products: SpikeProducts::Auto,
            w_t: widths.windows(2).map(|w| vec![0.0; w[0] * w[1]]).collect(),
            current: vec![0.0; t * max_rows * widest],
            grad_a: vec![0.0; t * max_rows * widest],
            grad_b: vec![0.0; t * max_rows * widest],
            carry: vec![0.0; 3 * max_rows * widest],
            z: vec![0.0; max_rows * act_dim],
            action: vec![0.0; max_rows * act_dim],
            d_z: vec![0.0; max_rows * act_dim],
        })
    }

    /// Threads the spike-driven products may use (1 by default).
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    /// Chooses how spike products are computed ([`SpikeProducts::Auto`] by default).
    pub fn set_spike_products(&mut self, kernel: SpikeProducts) {
        self.spike_products = kernel;
    }

    /// Whether spike products over `rows` observations use the GEMM (else the event order).
    pub fn uses_gemm(&self, rows: usize) -> bool {
        match self.spike_products {
            SpikeProducts::Event => false,
            SpikeProducts::Dense => true,
            SpikeProducts::Auto => rows >= DENSE_MIN_ROWS,
        }
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Largest batch the workspaces hold.
    pub fn max_rows(&self) -> usize {
        self.max_rows
    }

    /// The spiking layers (hidden, then the output population).
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// Parameter ranges of the encoder means and widths.
    pub fn encoder_ranges(&self) -> (Range<usize>, Range<usize>) {
        (self.enc_mu.clone(), self.enc_sigma.clone())
    }

    /// Parameter ranges of the decoder weights and biases.
    pub fn decoder_ranges(&self) -> (Range<usize>, Range<usize>) {
        (self.dec_w.clone(), self.dec_b.clone())
    }

    /// Parameter ranges of the intra-layer weights (`w[J·dec_pop + i]`, J the presynaptic output
    /// neuron) and biases; empty without intra-layer connections.
    pub fn intra_ranges(&self) -> (Range<usize>, Range<usize>) {
        (self.intra_w.clone(), self.intra_b.clone())
    }

    /// Indices of the parameters an intra-layer ablation holds at zero (no gradient ever).
    pub fn frozen_params(&self) -> Vec<usize> {
        (self.intra_w.start..self.intra_b.end)
            .zip(&self.intra_mask)
            .filter(|&(_, &m)| m == 0.0)
            .map(|(i, _)| i)
            .collect()
    }

    /// The record of the last forward pass.
    pub fn trace(&self) -> &Trace {
        &self.trace
    }

    /// Mutable access to the record, for checks that replay the backward pass on a known trace.
    pub fn trace_mut(&mut self) -> &mut Trace {
        &mut self.trace
    }

    /// Mean firing rate of each spiking layer in the last forward pass.
    pub fn firing_rates(&self) -> Vec<f32> {
        let rows = self.trace.rows;
        let t = self.config.timesteps;
        self.layers
            .iter()
            .enumerate()
            .map(|(l, layer)| {
                let s = &self.trace.spikes[l + 1][..t * rows * layer.out_dim];
                if s.is_empty() {
                    0.0
                } else {
                    s.iter().sum::<f32>() / s.len() as f32
                }
            })
            .collect()
    }

    /// FLOPs of the matrix products of one forward pass over `rows` rows.
    pub fn forward_flops(&self, rows: usize) -> u64 {
        self.layers
            .iter()
            .map(|l| l.flops(rows * self.config.timesteps))
            .sum()
    }

    /// FLOPs of the matrix products of one backward pass (weight and input gradients).
    pub fn backward_flops(&self, rows: usize) -> u64 {
        2 * self.forward_flops(rows)
    }
}
