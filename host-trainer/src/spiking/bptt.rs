//! Backpropagation through time: tanh head, rate or membrane decoder, every layer's neuron
//! recurrence (reference autograd: rectangular surrogate, gradient through the reset term; in the
//! output population also through the intra-layer term S_{t−1} → I_t), the weight gradients in
//! the forward pass's product kind, and the straight-through encoder (the current encoder's
//! input gradient is the same sum over timesteps).

use super::{ResetGrad, SpikingActor, SpikingConfig};
use crate::nn::parallel::{on_halves, split_rows, split_rows_mut};
use crate::nn::spike_products::{spike_weight_grad, transpose};
use crate::nn::{Dims, Gemm, MatRef, ParamBuf};
use snn_core::Decoder;
use snn_core::neuron::{Dynamics, NeuronKind};

impl SpikingActor {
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
        let d_spk = &mut self.grad_a[..t_steps * rows * n_out];
        let (gw, gb) = grads[self.dec_w.start..self.dec_b.end].split_at_mut(n_out);
        gw.fill(0.0);
        gb.fill(0.0);
        if self.config.decoder == Decoder::Rate {
            for b in 0..rows {
                for j in 0..n_out {
                    gw[j] += dz[b * act + j / pd] * tr.rate[b * n_out + j];
                }
                gb.iter_mut()
                    .zip(&dz[b * act..(b + 1) * act])
                    .for_each(|(g, &d)| *g += d);
            }
            // rate = Σ_t S_t / T, so every timestep's spike gets the same gradient.
            let t_f = t_steps as f32;
            for b in 0..rows {
                for j in 0..n_out {
                    d_spk[b * n_out + j] = dz[b * act + j / pd] * w[j] / t_f;
                }
            }
            for t in 1..t_steps {
                let (first, rest) = d_spk.split_at_mut(rows * n_out);
                rest[(t - 1) * rows * n_out..t * rows * n_out].copy_from_slice(first);
            }
        } else {
            // m_t = decay·m_{t−1} + z_t and the readout takes m_T, the mean or one m_t:
            // ∂L/∂z_t = ∂L/∂m_t = readout weight of t · ∂L/∂v + decay · ∂L/∂m_{t+1}.
            let out = tr.spikes.last().expect("at least one layer");
            let decay = self.config.mem_decay;
            let t_f = t_steps as f32;
            for b in 0..rows {
                for k in 0..act {
                    let d_v = dz[b * act + k];
                    let pick = tr.mem_pick[b * act + k];
                    let mut d_m = 0.0f32;
                    for t in (0..t_steps).rev() {
                        let direct = match self.config.decoder {
                            Decoder::MeanMem => d_v / t_f,
                            _ if t == pick => d_v,
                            _ => 0.0,
                        };
                        d_m = direct + decay * d_m;
                        gb[k] += d_m;
                        let at = (t * rows + b) * n_out + k * pd;
                        for j in 0..pd {
                            gw[k * pd + j] += d_m * out[at + j];
                            d_spk[at + j] = d_m * w[k * pd + j];
                        }
                    }
                }
            }
        }

        let (mut d_out, mut d_in) = (&mut self.grad_a, &mut self.grad_b);
        let n_layers = self.layers.len();
        for l in (0..n_layers).rev() {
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
            let intra = (l + 1 == n_layers && self.config.intra.is_some()).then(|| IntraBack {
                w: &p[self.intra_w.clone()],
                pop: pd,
                n,
                through: self.config.intra_grad == ResetGrad::Through,
            });
            let threads = if intra.is_some() { 1 } else { self.threads };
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
                intra,
            };
            on_halves(work, width, threads, BpttRange::split, BpttRange::run);
            if l + 1 == n_layers && self.config.intra.is_some() {
                // I_t gains b_k + Σ_j w_jk·S_j,t−1 within k's group, at every timestep.
                let (gw, gb) = grads[self.intra_w.start..self.intra_b.end].split_at_mut(n * pd);
                gw.fill(0.0);
                gb.fill(0.0);
                let s_out = &tr.spikes[l + 1];
                for t in 0..t_steps {
                    for b in 0..rows {
                        let d = &d_cur[(t * rows + b) * n..][..n];
                        gb.iter_mut().zip(d).for_each(|(g, &d)| *g += d);
                        if t == 0 {
                            continue;
                        }
                        let prev = &s_out[((t - 1) * rows + b) * n..][..n];
                        for (jj, &sj) in prev.iter().enumerate() {
                            let g0 = jj / pd * pd;
                            for i in 0..pd {
                                gw[jj * pd + i] += sj * d[g0 + i];
                            }
                        }
                    }
                }
                gw.iter_mut()
                    .chain(gb.iter_mut())
                    .zip(&self.intra_mask)
                    .for_each(|(g, m)| *g *= m);
            }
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
    /// The output population's intra-layer term; such a range is never split.
    intra: Option<IntraBack<'a>>,
}

/// What BPTT needs of the intra-layer term: weights `w[J·pop + i]`, group size, layer width.
struct IntraBack<'a> {
    w: &'a [f32],
    pop: usize,
    n: usize,
    through: bool,
}

impl IntraBack<'_> {
    /// `d_s[e] += Σ_i w_Ji · ∂L/∂I_{t+1}[g·pop + i]`: output neuron J's spike at t feeds its
    /// group's currents at t + 1.
    fn add(&self, d_s: &[f32], d_i_next: &[f32], out: &mut [f32]) {
        let pop = self.pop;
        for (e, (o, &d)) in out.iter_mut().zip(d_s).enumerate() {
            let (row, jj) = (e / self.n * self.n, e % self.n);
            let g0 = row + jj / pop * pop;
            let mut a = 0.0f32;
            for i in 0..pop {
                a += self.w[jj * pop + i] * d_i_next[g0 + i];
            }
            *o = d + a;
        }
    }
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
                intra: None,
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
                intra: None,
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
            intra,
        } = self;
        let intra = intra.filter(|i| i.through);
        let mut d_s_intra = vec![0.0f32; if intra.is_some() { carry[0].len() } else { 0 }];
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
                    let d_s_t = with_intra(&intra, t, &d_s, &d_i, &mut d_s_intra);
                    let (h, s, d_s, d_i) = (h[t], &s[t][..n], &d_s_t[..n], &mut d_i[t][..n]);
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
                    let d_s_t = with_intra(&intra, t, &d_s, &d_i, &mut d_s_intra);
                    let (d_s, d_i) = (&d_s_t[..n], &mut d_i[t][..n]);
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

/// ∂L/∂S_t of the row at `t`: the incoming one, plus the intra-layer term from ∂L/∂I_{t+1}.
fn with_intra<'a>(
    intra: &Option<IntraBack<'_>>,
    t: usize,
    d_s: &[&'a [f32]],
    d_i: &[&mut [f32]],
    buf: &'a mut [f32],
) -> &'a [f32] {
    match intra {
        Some(ib) if t + 1 < d_s.len() => {
            ib.add(d_s[t], &d_i[t + 1][..], buf);
            buf
        }
        _ => d_s[t],
    }
}
