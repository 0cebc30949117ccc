//! The trainable spiking actor: snn-core's network in batched f32, with full BPTT over T.
//!
//! The forward pass steps every neuron through [`snn_core::neuron::Dynamics`] and the encoder
//! through [`snn_core::neuron::encoder_step`], so what is trained is what snn-core deploys. It is
//! computed layer-major: one matrix product gives a layer's input currents for all T timesteps
//! (rows `t·B + b`), then the neuron recurrence runs over t. The backward pass follows the
//! reference code's autograd: rectangular surrogate, gradient through the reset term (1 − S_{t−1}),
//! straight-through encoder spikes (paper Eq. 15-16).

use crate::nn::params::Init;
use crate::nn::{Dims, Gemm, Linear, MatRef, NnError, ParamBuf, ParamLayout, TanhScale};
use rand::Rng;
use snn_core::encoder::{
    REFERENCE_SIGMA, REFERENCE_THRESHOLD, reference_mean, squash_f32, stimulation_f32,
};
use snn_core::neuron::{Dynamics, NeuronKind, NeuronParams, encoder_step};
use snn_core::{LayerSpec, ModelSpec};
use std::ops::Range;

/// Whether gradients flow through the reset multiplier (1 − S_{t−1}).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ResetGrad {
    /// Through the reset, as PyTorch autograd does in the reference code (the default).
    Through,
    /// Reset treated as a constant, as hand-written BPTT after PopSAN-supp Eq. 9 does.
    Detached,
}

/// How a layer's products with binary spikes (currents and weight gradients) are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpikeKernel {
    /// Sum the weight rows of the active inputs in input order, then add the bias, as snn-core's
    /// event kernel does: the currents equal the deployed f32 actor's bit for bit.
    Event,
    /// The dense GEMM for batches of at least [`DENSE_MIN_ROWS`] rows, [`SpikeKernel::Event`] for
    /// smaller ones. At batch 256 the AVX-512 GEMM beat the row sums at every firing rate measured
    /// (8-25 %; trained actors fire 20-50 %). It may block its sums differently, so currents can
    /// differ from the event order by rounding (for the 110-256-256-30 shapes they came out equal).
    Auto,
    /// Always the dense GEMM (for checks and measurements).
    Dense,
}

/// Smallest batch for which [`SpikeKernel::Auto`] uses the GEMM: single observations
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
    head: TanhScale,
    trace: Trace,
    threads: usize,
    spike_kernel: SpikeKernel,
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
        let mut params = layout.init(rng);
        for (n, mu) in params.values[enc_mu.clone()].iter_mut().enumerate() {
            *mu = reference_mean(n % pe, pe);
        }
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
            head: bounds,
            trace,
            threads: 1,
            spike_kernel: SpikeKernel::Auto,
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

    /// Chooses how spike products are computed ([`SpikeKernel::Auto`] by default).
    pub fn set_spike_kernel(&mut self, kernel: SpikeKernel) {
        self.spike_kernel = kernel;
    }

    /// Whether spike products over `rows` observations use the GEMM (else the event order).
    pub fn uses_gemm(&self, rows: usize) -> bool {
        match self.spike_kernel {
            SpikeKernel::Event => false,
            SpikeKernel::Dense => true,
            SpikeKernel::Auto => rows >= DENSE_MIN_ROWS,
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

    /// The record of the last forward pass.
    pub fn trace(&self) -> &Trace {
        &self.trace
    }

    /// Mutable access to the record, for checks that replay the backward pass on a known trace.
    pub fn trace_mut(&mut self) -> &mut Trace {
        &mut self.trace
    }

    /// Actions (`rows × act_dim`) for a batch of observations (`rows × obs_dim`); `g` serves
    /// the dense spike products of [`SpikeKernel::Auto`].
    pub fn forward(&mut self, g: &dyn Gemm, obs: &[f32]) -> &[f32] {
        assert_eq!(
            obs.len() % self.obs_dim,
            0,
            "spiking actor: observation length is not a multiple of obs_dim"
        );
        let rows = obs.len() / self.obs_dim;
        assert!(
            rows <= self.max_rows,
            "spiking actor: batch of {rows} exceeds max_rows {}",
            self.max_rows
        );
        let (t_steps, pe) = (self.config.timesteps, self.config.enc_pop);
        let n_enc = self.obs_dim * pe;
        let gemm = self.uses_gemm(rows);
        let p = &self.params.values;
        let tr = &mut self.trace;
        tr.rows = rows;

        let (mu, sigma) = (&p[self.enc_mu.clone()], &p[self.enc_sigma.clone()]);
        let x = &mut tr.x[..rows * self.obs_dim];
        x.iter_mut().zip(obs).for_each(|(x, &s)| *x = squash_f32(s));
        // One exp per encoder neuron and row: worth both cores at batch size.
        let od = self.obs_dim;
        par_rows(
            x,
            od,
            &mut tr.stim[..rows * n_enc],
            n_enc,
            self.threads,
            &|x, stim| {
                for (xr, sr) in x.chunks_exact(od).zip(stim.chunks_exact_mut(n_enc)) {
                    for (n, a) in sr.iter_mut().enumerate() {
                        *a = stimulation_f32(xr[n / pe], mu[n], sigma[n]);
                    }
                }
            },
        );
        // Encoder potentials are only needed during the forward pass: gradient scratch holds them.
        let v = &mut self.grad_a[..rows * n_enc];
        v.fill(0.0);
        let stim = &tr.stim[..rows * n_enc];
        for t in 0..t_steps {
            let out = &mut tr.spikes[0][t * rows * n_enc..(t + 1) * rows * n_enc];
            for ((o, v), &a) in out.iter_mut().zip(v.iter_mut()).zip(stim) {
                *o = encoder_step(v, a, self.config.enc_threshold) as u8 as f32;
            }
        }

        for (l, layer) in self.layers.iter().enumerate() {
            let (n_in, n) = (layer.in_dim, layer.out_dim);
            let cur = &mut self.current[..t_steps * rows * n];
            let s_in = &tr.spikes[l][..t_steps * rows * n_in];
            if gemm {
                layer.forward(g, p, s_in, cur);
            } else {
                let w_t = &mut self.w_t[l];
                transpose(&p[layer.weight.clone()], n, n_in, w_t);
                spike_forward(s_in, n_in, w_t, &p[layer.bias.clone()], cur, self.threads);
            }
            let width = rows * n;
            let (c, rest) = self.grad_b[..3 * width].split_at_mut(width);
            let (v, u) = rest.split_at_mut(width);
            let is_dn = self.dynamics.kind == NeuronKind::Dn;
            let work = NeuronRange {
                dynamics: &self.dynamics,
                cur: cur.chunks_exact(width).collect(),
                h: tr.h[l][..t_steps * width].chunks_exact_mut(width).collect(),
                s: tr.spikes[l + 1][..t_steps * width]
                    .chunks_exact_mut(width)
                    .collect(),
                v_start: match is_dn {
                    true => tr.v_start[l][..t_steps * width]
                        .chunks_exact_mut(width)
                        .collect(),
                    false => Vec::new(),
                },
                c,
                v,
                u,
            };
            on_halves(
                work,
                width,
                self.threads,
                NeuronRange::split,
                NeuronRange::run,
            );
        }
        self.decode(rows)
    }

    /// Rate decoder and tanh head on the output population's spikes of the trace.
    fn decode(&mut self, rows: usize) -> &[f32] {
        let (t_steps, pd, act) = (self.config.timesteps, self.config.dec_pop, self.act_dim);
        let n_out = act * pd;
        let p = &self.params.values;
        let tr = &mut self.trace;
        let out = tr.spikes.last().expect("at least one layer");
        let rate = &mut tr.rate[..rows * n_out];
        rate.copy_from_slice(&out[..rows * n_out]);
        for t in 1..t_steps {
            rate.iter_mut()
                .zip(&out[t * rows * n_out..(t + 1) * rows * n_out])
                .for_each(|(r, &s)| *r += s);
        }
        // count / T exactly as snn-core divides, not count · (1/T).
        let t_f = t_steps as f32;
        rate.iter_mut().for_each(|r| *r /= t_f);
        let (w, bias) = (&p[self.dec_w.clone()], &p[self.dec_b.clone()]);
        for (zrow, rrow) in self.z[..rows * act]
            .chunks_exact_mut(act)
            .zip(rate.chunks_exact(n_out))
        {
            for (k, (zk, &bk)) in zrow.iter_mut().zip(bias).enumerate() {
                let mut z = 0.0f32;
                for (&wj, &rj) in w[k * pd..(k + 1) * pd]
                    .iter()
                    .zip(&rrow[k * pd..(k + 1) * pd])
                {
                    z += wj * rj;
                }
                *zk = z + bk;
            }
        }
        let (z, tz, a) = (
            &self.z[..rows * act],
            &mut tr.tanh_z[..rows * act],
            &mut self.action[..rows * act],
        );
        self.head.forward(z, tz, a);
        &self.action[..rows * act]
    }

    /// Writes (not accumulates) the gradients of `Σ d_act · action` of the last forward pass into
    /// `params.grads`; the weight gradients use the same product kind as the forward pass.
    pub fn backward(&mut self, g: &dyn Gemm, d_act: &[f32]) {
        let tr = &self.trace;
        let rows = tr.rows;
        let gemm = self.uses_gemm(rows);
        let (t_steps, pe, pd, act) = (
            self.config.timesteps,
            self.config.enc_pop,
            self.config.dec_pop,
            self.act_dim,
        );
        assert_eq!(
            d_act.len(),
            rows * act,
            "spiking actor: action-gradient length mismatch"
        );
        let n_out = act * pd;
        let ParamBuf { values: p, grads } = &mut self.params;

        let dz = &mut self.d_z[..rows * act];
        self.head.backward(&tr.tanh_z[..rows * act], d_act, dz);
        let w = &p[self.dec_w.clone()];
        {
            let gw = &mut grads[self.dec_w.clone()];
            gw.fill(0.0);
            for b in 0..rows {
                for j in 0..n_out {
                    gw[j] += dz[b * act + j / pd] * tr.rate[b * n_out + j];
                }
            }
        }
        {
            let gb = &mut grads[self.dec_b.clone()];
            gb.fill(0.0);
            for b in 0..rows {
                gb.iter_mut()
                    .zip(&dz[b * act..(b + 1) * act])
                    .for_each(|(g, &d)| *g += d);
            }
        }
        // rate = Σ_t S_t / T, so every timestep's spike gets the same gradient.
        let t_f = t_steps as f32;
        let d_spk = &mut self.grad_a[..t_steps * rows * n_out];
        for b in 0..rows {
            for j in 0..n_out {
                d_spk[b * n_out + j] = dz[b * act + j / pd] * w[j] / t_f;
            }
        }
        for t in 1..t_steps {
            let (first, rest) = d_spk.split_at_mut(rows * n_out);
            rest[(t - 1) * rows * n_out..t * rows * n_out].copy_from_slice(first);
        }

        let (mut d_out, mut d_in) = (&mut self.grad_a, &mut self.grad_b);
        for l in (0..self.layers.len()).rev() {
            let layer = &self.layers[l];
            let (n_in, n) = (layer.in_dim, layer.out_dim);
            let width = rows * n;
            let d_cur = &mut self.current[..t_steps * width];
            let len = t_steps * width;
            fn rows_of(b: &[f32], len: usize, width: usize) -> Vec<&[f32]> {
                b[..len].chunks_exact(width).collect()
            }
            let (g0, rest) = self.carry[..3 * width].split_at_mut(width);
            let (g1, g2) = rest.split_at_mut(width);
            let work = BpttRange {
                dynamics: &self.dynamics,
                cfg: &self.config,
                h: rows_of(&tr.h[l], len, width),
                s: rows_of(&tr.spikes[l + 1], len, width),
                v_start: tr
                    .v_start
                    .get(l)
                    .map(|v| rows_of(v, len, width))
                    .unwrap_or_default(),
                d_s: rows_of(d_out, len, width),
                d_i: d_cur.chunks_exact_mut(width).collect(),
                carry: [g0, g1, g2],
            };
            on_halves(work, width, self.threads, BpttRange::split, BpttRange::run);
            let s_in = &tr.spikes[l][..t_steps * rows * n_in];
            if gemm {
                // dW (n × n_in) = dIᵀ · S over all T·B rows.
                let dims = Dims {
                    m: n,
                    n: n_in,
                    k: t_steps * rows,
                };
                let gw = &mut grads[layer.weight.clone()];
                g.gemm(dims, MatRef::t(d_cur), MatRef::n(s_in), gw, 1.0, 0.0);
            } else {
                let gw_t = &mut self.w_t[l];
                spike_weight_grad(s_in, n_in, d_cur, gw_t, self.threads);
                transpose(gw_t, n_in, n, &mut grads[layer.weight.clone()]);
            }
            let gb = &mut grads[layer.bias.clone()];
            gb.fill(0.0);
            for row in d_cur.chunks_exact(n) {
                gb.iter_mut().zip(row).for_each(|(g, &d)| *g += d);
            }
            layer.backward_input(g, p, d_cur, &mut d_in[..t_steps * rows * n_in]);
            std::mem::swap(&mut d_out, &mut d_in);
        }

        // Straight-through encoder spikes: ∂L/∂A = Σ_t ∂L/∂S_t (paper Eq. 15), then Eq. 16.
        let n_enc = self.obs_dim * pe;
        let d_s0 = &d_out[..t_steps * rows * n_enc];
        let (mu, sigma) = (&p[self.enc_mu.clone()], &p[self.enc_sigma.clone()]);
        // The layout allocates σ right after µ.
        let (g_mu, g_sigma) = grads[self.enc_mu.start..self.enc_sigma.end].split_at_mut(n_enc);
        g_mu.fill(0.0);
        g_sigma.fill(0.0);
        for b in 0..rows {
            for n in 0..n_enc {
                let mut d_a = 0.0f32;
                for t in 0..t_steps {
                    d_a += d_s0[t * rows * n_enc + b * n_enc + n];
                }
                let a = tr.stim[b * n_enc + n];
                let dx = tr.x[b * self.obs_dim + n / pe] - mu[n];
                let s2 = sigma[n] * sigma[n];
                g_mu[n] += d_a * a * dx / s2;
                g_sigma[n] += d_a * a * dx * dx / (s2 * sigma[n]);
            }
        }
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
        }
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

/// `dst (cols × rows) = srcᵀ` for a row-major `src (rows × cols)`.
fn transpose(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    const B: usize = 32;
    for r0 in (0..rows).step_by(B) {
        for c0 in (0..cols).step_by(B) {
            for r in r0..(r0 + B).min(rows) {
                for c in c0..(c0 + B).min(cols) {
                    dst[c * rows + r] = src[r * cols + c];
                }
            }
        }
    }
}

/// Splits `rows` rows of two row-major buffers into `threads` contiguous parts run in parallel.
fn par_rows<F>(a: &[f32], a_width: usize, b: &mut [f32], b_width: usize, threads: usize, f: &F)
where
    F: Fn(&[f32], &mut [f32]) + Sync,
{
    let rows = b.len() / b_width.max(1);
    if threads <= 1 || rows < 2 {
        return f(a, b);
    }
    let half = rows / 2;
    let (a1, a2) = a.split_at(half * a_width);
    let (b1, b2) = b.split_at_mut(half * b_width);
    rayon::join(
        || par_rows(a1, a_width, b1, b_width, threads / 2, f),
        || par_rows(a2, a_width, b2, b_width, threads - threads / 2, f),
    );
}

/// `I = b + S·Wᵀ` for binary spikes S: each row adds the rows of `Wᵀ` of its active inputs.
///
/// The sum runs from zero in input order and the bias is added last, as snn-core's event kernel
/// does, so the trainer's currents equal the deployed f32 actor's bit for bit.
fn spike_forward(
    s: &[f32],
    n_in: usize,
    w_t: &[f32],
    bias: &[f32],
    out: &mut [f32],
    threads: usize,
) {
    let n_out = bias.len();
    par_rows(s, n_in, out, n_out, threads, &|s, out| {
        let mut active = vec![0usize; n_in];
        for (srow, orow) in s.chunks_exact(n_in).zip(out.chunks_exact_mut(n_out)) {
            // Branch-free: at 20-50 % firing a branch per input mispredicts a quarter of the time.
            let mut count = 0;
            for (j, &x) in srow.iter().enumerate() {
                debug_assert!(x == 0.0 || x == 1.0, "spike_forward needs binary spikes");
                active[count] = j * n_out;
                count += usize::from(x != 0.0);
            }
            sum_rows(w_t, &active[..count], bias, orow);
        }
    });
}

/// Columns one register-held accumulator block covers (four AVX-512 or eight AVX2 registers).
const BLOCK: usize = 64;

/// `out[c] = Σ_i m[offsets[i] + c] + add[c]`, summed from zero in the order of `offsets`.
///
/// Each block of [`BLOCK`] columns stays in registers while the rows stream past, so a row costs
/// one load and one add per vector instead of a load, an add and a store of the output.
#[inline]
fn sum_rows(m: &[f32], offsets: &[usize], add: &[f32], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            return unsafe { sum_rows_avx512(m, offsets, add, out) };
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { sum_rows_avx2(m, offsets, add, out) };
        }
    }
    sum_rows_generic(m, offsets, add, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn sum_rows_avx512(m: &[f32], offsets: &[usize], add: &[f32], out: &mut [f32]) {
    sum_rows_generic(m, offsets, add, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn sum_rows_avx2(m: &[f32], offsets: &[usize], add: &[f32], out: &mut [f32]) {
    sum_rows_generic(m, offsets, add, out);
}

#[inline(always)]
fn sum_rows_generic(m: &[f32], offsets: &[usize], add: &[f32], out: &mut [f32]) {
    let n = out.len();
    let mut c0 = 0;
    while c0 + BLOCK <= n {
        let mut acc = [0.0f32; BLOCK];
        for &o in offsets {
            let row: &[f32; BLOCK] = m[o + c0..o + c0 + BLOCK].try_into().expect("block");
            for (a, &x) in acc.iter_mut().zip(row) {
                *a += x;
            }
        }
        for ((y, a), &b) in out[c0..c0 + BLOCK].iter_mut().zip(acc).zip(&add[c0..]) {
            *y = a + b;
        }
        c0 += BLOCK;
    }
    if c0 < n {
        let w = n - c0;
        let mut acc = [0.0f32; BLOCK];
        for &o in offsets {
            for (a, &x) in acc[..w].iter_mut().zip(&m[o + c0..o + n]) {
                *a += x;
            }
        }
        for ((y, a), &b) in out[c0..].iter_mut().zip(acc).zip(&add[c0..]) {
            *y = a + b;
        }
    }
}

/// `acc += alpha · x` elementwise, with AVX2 where the CPU has it.
#[inline]
fn axpy(acc: &mut [f32], alpha: f32, x: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { axpy_avx2(acc, alpha, x) };
        }
    }
    acc.iter_mut().zip(x).for_each(|(a, &b)| *a += alpha * b);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn axpy_avx2(acc: &mut [f32], alpha: f32, x: &[f32]) {
    acc.iter_mut().zip(x).for_each(|(a, &b)| *a += alpha * b);
}

/// `dWᵀ = Sᵀ·dI` for sparse S (rows × n_in) and dI (rows × n_out), into `g_t` (n_in × n_out).
///
/// Only nonzero spikes cost work: each input's gradient row sums the `dI` rows in which it
/// fired, in row order. Threads split the inputs j, so each owns a block of rows of `g_t`.
fn spike_weight_grad(s: &[f32], n_in: usize, d_i: &[f32], g_t: &mut [f32], threads: usize) {
    let n_out = g_t.len() / n_in;
    // The rows each input fired in, as offsets into dI.
    let mut fired: Vec<Vec<usize>> = vec![Vec::new(); n_in];
    let mut binary = true;
    for (b, srow) in s.chunks_exact(n_in).enumerate() {
        for (j, &x) in srow.iter().enumerate() {
            if x != 0.0 {
                binary &= x == 1.0;
                fired[j].push(b * n_out);
            }
        }
    }
    let zero = vec![0.0f32; n_out];
    let block = |j0: usize, g: &mut [f32]| {
        for (j, grow) in g.chunks_exact_mut(n_out).enumerate() {
            if binary {
                sum_rows(d_i, &fired[j0 + j], &zero, grow);
            } else {
                // The gradient check feeds clamp spikes in [0, 1]: weight each row by its spike.
                grow.fill(0.0);
                for &o in &fired[j0 + j] {
                    axpy(grow, s[o / n_out * n_in + j0 + j], &d_i[o..o + n_out]);
                }
            }
        }
    };
    if threads <= 1 || n_in < 2 {
        block(0, g_t);
    } else {
        let half = n_in / 2;
        let (lo, hi) = g_t.split_at_mut(half * n_out);
        rayon::join(|| block(0, lo), || block(half, hi));
    }
}

/// Splits every per-timestep row at column `at`.
fn split_rows(rows: Vec<&[f32]>, at: usize) -> (Vec<&[f32]>, Vec<&[f32]>) {
    rows.into_iter().map(|r| r.split_at(at)).unzip()
}

/// Splits every per-timestep mutable row at column `at`.
fn split_rows_mut(rows: Vec<&mut [f32]>, at: usize) -> (Vec<&mut [f32]>, Vec<&mut [f32]>) {
    rows.into_iter().map(|r| r.split_at_mut(at)).unzip()
}

/// Runs `f` on `work`, or on its two halves on two threads; neurons are independent of each
/// other, so the split changes no result.
fn on_halves<W: Send>(
    work: W,
    width: usize,
    threads: usize,
    split: fn(W, usize) -> (W, W),
    f: fn(W),
) {
    if threads > 1 && width >= 64 {
        let (a, b) = split(work, width / 2);
        rayon::join(|| f(a), || f(b));
    } else {
        f(work);
    }
}

/// One range of a layer's neurons for the forward recurrence: per-timestep rows of the input
/// currents and of the recorded H (DN: V), spikes and DN start-of-step V; the running state.
struct NeuronRange<'a> {
    dynamics: &'a Dynamics<f32>,
    cur: Vec<&'a [f32]>,
    h: Vec<&'a mut [f32]>,
    s: Vec<&'a mut [f32]>,
    v_start: Vec<&'a mut [f32]>,
    c: &'a mut [f32],
    v: &'a mut [f32],
    u: &'a mut [f32],
}

impl NeuronRange<'_> {
    fn split(self, at: usize) -> (Self, Self) {
        let (cur_a, cur_b) = split_rows(self.cur, at);
        let (h_a, h_b) = split_rows_mut(self.h, at);
        let (s_a, s_b) = split_rows_mut(self.s, at);
        let (vs_a, vs_b) = split_rows_mut(self.v_start, at);
        let (c_a, c_b) = self.c.split_at_mut(at);
        let (v_a, v_b) = self.v.split_at_mut(at);
        let (u_a, u_b) = self.u.split_at_mut(at);
        let d = self.dynamics;
        (
            NeuronRange {
                dynamics: d,
                cur: cur_a,
                h: h_a,
                s: s_a,
                v_start: vs_a,
                c: c_a,
                v: v_a,
                u: u_a,
            },
            NeuronRange {
                dynamics: d,
                cur: cur_b,
                h: h_b,
                s: s_b,
                v_start: vs_b,
                c: c_b,
                v: v_b,
                u: u_b,
            },
        )
    }

    /// Steps every neuron of the range through all timesteps from zero state.
    fn run(self) {
        let NeuronRange {
            dynamics: d,
            cur,
            mut h,
            mut s,
            mut v_start,
            c,
            v,
            u,
        } = self;
        c.fill(0.0);
        v.fill(0.0);
        u.fill(0.0);
        // Zipped slices, not indices: without bounds checks the LIF and CLIF loops vectorise.
        for (t, cur) in cur.iter().enumerate() {
            let (h, s) = (&mut *h[t], &mut *s[t]);
            let out = h.iter_mut().zip(s.iter_mut());
            match d.kind {
                NeuronKind::Lif => {
                    for ((h, s), (v, &i)) in out.zip(v.iter_mut().zip(cur.iter())) {
                        let f = d.lif(v, i);
                        *h = f.h;
                        *s = f.spike as u8 as f32;
                    }
                }
                NeuronKind::Clif => {
                    let state = c.iter_mut().zip(v.iter_mut());
                    for ((h, s), ((c, v), &i)) in out.zip(state.zip(cur.iter())) {
                        let f = d.clif(c, v, i);
                        *h = f.h;
                        *s = f.spike as u8 as f32;
                    }
                }
                NeuronKind::Dn => {
                    let state = c.iter_mut().zip(v.iter_mut()).zip(u.iter_mut());
                    let inputs = v_start[t].iter_mut().zip(cur.iter());
                    for ((h, s), (((c, v), u), (vs, &i))) in out.zip(state.zip(inputs)) {
                        *vs = *v;
                        let f = d.dn(c, v, u, i);
                        *h = f.h;
                        *s = f.spike as u8 as f32;
                    }
                }
            }
        }
    }
}

/// One range of a layer's neurons for BPTT: per-timestep rows of the recorded H (DN: V), spikes,
/// DN start-of-step V and ∂L/∂S; the ∂L/∂I output rows; the gradients carried from t+1 to t.
struct BpttRange<'a> {
    dynamics: &'a Dynamics<f32>,
    cfg: &'a SpikingConfig,
    h: Vec<&'a [f32]>,
    s: Vec<&'a [f32]>,
    v_start: Vec<&'a [f32]>,
    d_s: Vec<&'a [f32]>,
    d_i: Vec<&'a mut [f32]>,
    carry: [&'a mut [f32]; 3],
}

impl BpttRange<'_> {
    fn split(self, at: usize) -> (Self, Self) {
        let (h_a, h_b) = split_rows(self.h, at);
        let (s_a, s_b) = split_rows(self.s, at);
        let (vs_a, vs_b) = split_rows(self.v_start, at);
        let (ds_a, ds_b) = split_rows(self.d_s, at);
        let (di_a, di_b) = split_rows_mut(self.d_i, at);
        let [g0, g1, g2] = self.carry;
        let ((g0a, g0b), (g1a, g1b), (g2a, g2b)) = (
            g0.split_at_mut(at),
            g1.split_at_mut(at),
            g2.split_at_mut(at),
        );
        let (d, cfg) = (self.dynamics, self.cfg);
        (
            BpttRange {
                dynamics: d,
                cfg,
                h: h_a,
                s: s_a,
                v_start: vs_a,
                d_s: ds_a,
                d_i: di_a,
                carry: [g0a, g1a, g2a],
            },
            BpttRange {
                dynamics: d,
                cfg,
                h: h_b,
                s: s_b,
                v_start: vs_b,
                d_s: ds_b,
                d_i: di_b,
                carry: [g0b, g1b, g2b],
            },
        )
    }

    /// BPTT through one layer's neuron recurrence: from ∂L/∂S_t to ∂L/∂I_t for every t.
    ///
    /// Derivatives of the reference formulation (state kept before reset):
    /// LIF `H_t = λ·H_{t−1}·(1 − S_{t−1}) + I_t`; CLIF adds `C_t = α·C_{t−1} + I_t`;
    /// DN `V'_t = V_{t−1}(1 − S_{t−1}) + r·S_{t−1}`, `U'_t = U_{t−1} + θs·S_{t−1}`,
    /// `V_t = V'_t² − U'_t + C_t`, `U_t = (1 + θu)·U'_t + θv·V'_t`. S need not be binary, so the
    /// same code differentiates a network whose Heaviside is replaced by a clamp (the gradient
    /// check). Timesteps run outermost so each pass streams contiguous rows.
    fn run(self) {
        let BpttRange {
            dynamics: d,
            cfg,
            h,
            s,
            v_start,
            d_s,
            mut d_i,
            carry,
        } = self;
        let through = cfg.reset_grad == ResetGrad::Through;
        let sg = cfg.surrogate;
        let vth = d.v_th;
        let [g0, g1, g2] = carry;
        g0.fill(0.0);
        g1.fill(0.0);
        g2.fill(0.0);
        match d.kind {
            NeuronKind::Lif | NeuronKind::Clif => {
                let (lam, alpha) = (d.v_decay, d.i_decay);
                let clif = d.kind == NeuronKind::Clif;
                let (gh_next, gc_next) = (g0, g1);
                for t in (0..h.len()).rev() {
                    // Every slice cut to one length, so the indexing below needs no bounds checks.
                    let n = h[t].len();
                    let (h, s, d_s, d_i) = (h[t], &s[t][..n], &d_s[t][..n], &mut d_i[t][..n]);
                    let (gh_next, gc_next) = (&mut gh_next[..n], &mut gc_next[..n]);
                    for k in 0..n {
                        let gs = d_s[k]
                            + if through {
                                -lam * h[k] * gh_next[k]
                            } else {
                                0.0
                            };
                        let gh = gs * sg.grad(h[k], vth) + gh_next[k] * lam * (1.0 - s[k]);
                        gh_next[k] = gh;
                        if clif {
                            let gc = gh + alpha * gc_next[k];
                            gc_next[k] = gc;
                            d_i[k] = gc;
                        } else {
                            d_i[k] = gh;
                        }
                    }
                }
            }
            NeuronKind::Dn => {
                let (alpha, r, th_s, th_v, th_u) =
                    (d.i_decay, d.v_reset, d.theta_s, d.theta_v, d.theta_u);
                let (gvp_next, gup_next, gc_next) = (g0, g1, g2);
                for t in (0..h.len()).rev() {
                    let n = h[t].len();
                    let (v, s, vs) = (h[t], &s[t][..n], &v_start[t][..n]);
                    let (d_s, d_i) = (&d_s[t][..n], &mut d_i[t][..n]);
                    let (gvp_next, gup_next, gc_next) =
                        (&mut gvp_next[..n], &mut gup_next[..n], &mut gc_next[..n]);
                    for k in 0..n {
                        let gs = d_s[k]
                            + if through {
                                gvp_next[k] * (r - v[k]) + gup_next[k] * th_s
                            } else {
                                0.0
                            };
                        let gv = gs * sg.grad(v[k], vth) + gvp_next[k] * (1.0 - s[k]);
                        let gu = gup_next[k];
                        let gc = gv + alpha * gc_next[k];
                        d_i[k] = gc;
                        gvp_next[k] = gv * 2.0 * vs[k] + gu * th_v;
                        gup_next[k] = -gv + gu * (1.0 + th_u);
                        gc_next[k] = gc;
                    }
                }
            }
        }
    }
}
