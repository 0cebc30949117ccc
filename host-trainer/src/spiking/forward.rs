//! The forward pass: encoder, layer currents over all T timesteps at once, the neuron
//! recurrence through snn-core's [`Dynamics`] (with the output population's intra-layer term),
//! the rate or membrane decoder and the tanh head, in snn-core's summation orders.

use super::SpikingActor;
use crate::nn::Gemm;
use crate::nn::parallel::{on_halves, par_rows, split_rows, split_rows_mut};
use crate::nn::spike_products::{spike_forward, transpose};
use snn_core::arch::{Reading, Readout};
use snn_core::encoder::{squash_f32, stimulation_f32};
use snn_core::neuron::{Dynamics, NeuronKind, encoder_step};
use snn_core::{Decoder, Encoder};

impl SpikingActor {
    /// Actions (`rows × act_dim`) for a batch of observations (`rows × obs_dim`); `g` serves
    /// the dense spike products of [`SpikeProducts::Auto`].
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
        let stim = &tr.stim[..rows * n_enc];
        let current_encoder = self.config.encoder == Encoder::Current;
        if current_encoder {
            // The first layer's input is the stimulation itself, the same at every timestep.
            for t in 0..t_steps {
                tr.spikes[0][t * rows * n_enc..(t + 1) * rows * n_enc].copy_from_slice(stim);
            }
        } else {
            // Encoder potentials are only needed here: gradient scratch holds them.
            let v = &mut self.grad_a[..rows * n_enc];
            v.fill(0.0);
            for t in 0..t_steps {
                let out = &mut tr.spikes[0][t * rows * n_enc..(t + 1) * rows * n_enc];
                for ((o, v), &a) in out.iter_mut().zip(v.iter_mut()).zip(stim) {
                    *o = encoder_step(v, a, self.config.enc_threshold) as u8 as f32;
                }
            }
        }

        let n_layers = self.layers.len();
        for (l, layer) in self.layers.iter().enumerate() {
            let (n_in, n) = (layer.in_dim, layer.out_dim);
            let cur = &mut self.current[..t_steps * rows * n];
            let s_in = &tr.spikes[l][..t_steps * rows * n_in];
            if l == 0 && current_encoder {
                let (first, rest) = cur.split_at_mut(rows * n);
                if gemm {
                    layer.forward(g, p, &s_in[..rows * n_in], first);
                } else {
                    let w_t = &mut self.w_t[l];
                    transpose(&p[layer.weight.clone()], n, n_in, w_t);
                    analog_forward(
                        &s_in[..rows * n_in],
                        n_in,
                        w_t,
                        &p[layer.bias.clone()],
                        first,
                    );
                }
                for t in 1..t_steps {
                    rest[(t - 1) * rows * n..t * rows * n].copy_from_slice(first);
                }
            } else if gemm {
                layer.forward(g, p, s_in, cur);
            } else {
                let w_t = &mut self.w_t[l];
                transpose(&p[layer.weight.clone()], n, n_in, w_t);
                spike_forward(s_in, n_in, w_t, &p[layer.bias.clone()], cur, self.threads);
            }
            let intra = (l + 1 == n_layers && self.config.intra.is_some()).then(|| IntraIn {
                w: &p[self.intra_w.clone()],
                b: &p[self.intra_b.clone()],
                pop: self.config.dec_pop,
                n,
            });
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
                intra,
            };
            // The intra-layer term couples the neurons of an action group: no split.
            let threads = if work.intra.is_some() {
                1
            } else {
                self.threads
            };
            on_halves(work, width, threads, NeuronRange::split, NeuronRange::run);
        }
        match self.config.decoder {
            Decoder::Rate => self.decode(rows),
            _ => self.decode_membrane(rows),
        }
    }

    /// Membrane decoder and tanh head: per action `m_t = decay·m_{t−1} + (Σ_j w_kj·S_kj,t + b_k)`
    /// through snn-core's [`Readout`], read as the last, mean or extreme value.
    fn decode_membrane(&mut self, rows: usize) -> &[f32] {
        let (t_steps, pd, act) = (self.config.timesteps, self.config.dec_pop, self.act_dim);
        let n_out = act * pd;
        let p = &self.params.values;
        let tr = &mut self.trace;
        let out = tr.spikes.last().expect("at least one layer");
        let (w, bias) = (&p[self.dec_w.clone()], &p[self.dec_b.clone()]);
        let decay = self.config.mem_decay;
        for b in 0..rows {
            for k in 0..act {
                let mut r = Readout::<f32>::new();
                let (mut t_max, mut t_min) = (0, 0);
                for t in 0..t_steps {
                    let s = &out[(t * rows + b) * n_out + k * pd..][..pd];
                    let mut z = 0.0f32;
                    for (&wj, &sj) in w[k * pd..(k + 1) * pd].iter().zip(s) {
                        if sj != 0.0 {
                            // Spikes are 0/1 here; the gradient check's clamp spikes weight by S.
                            z += if sj == 1.0 { wj } else { wj * sj };
                        }
                    }
                    let (max, min) = (r.max, r.min);
                    r.step(decay, bias[k] + z, t == 0);
                    if t == 0 || r.max != max {
                        t_max = t;
                    }
                    if t == 0 || r.min != min {
                        t_min = t;
                    }
                }
                let (v, pick) = match r.reading(self.config.decoder) {
                    Reading::Last => (r.m, t_steps - 1),
                    Reading::Mean => (r.sum / t_steps as f32, 0),
                    Reading::Max => (r.max, t_max),
                    Reading::Min => (r.min, t_min),
                };
                self.z[b * act + k] = v;
                tr.mem_pick[b * act + k] = pick;
            }
        }
        self.head_forward(rows)
    }

    /// The tanh head on the decoder outputs `z`, recording tanh(z) in the trace.
    fn head_forward(&mut self, rows: usize) -> &[f32] {
        let act = self.act_dim;
        let (z, tz, a) = (
            &self.z[..rows * act],
            &mut self.trace.tanh_z[..rows * act],
            &mut self.action[..rows * act],
        );
        self.head.forward(z, tz, a);
        &self.action[..rows * act]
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
        self.head_forward(rows)
    }
}

/// `out[b][k] = bias[k] + Σ_j x[b][j]·w_t[j][k]`, summed over j in ascending order from zero, as
/// snn-core's current encoder computes its first layer.
fn analog_forward(x: &[f32], n_in: usize, w_t: &[f32], bias: &[f32], out: &mut [f32]) {
    let n = bias.len();
    for (xr, orow) in x.chunks_exact(n_in).zip(out.chunks_exact_mut(n)) {
        orow.fill(0.0);
        for (j, &xj) in xr.iter().enumerate() {
            orow.iter_mut()
                .zip(&w_t[j * n..(j + 1) * n])
                .for_each(|(o, &w)| *o += xj * w);
        }
        orow.iter_mut().zip(bias).for_each(|(o, &b)| *o += b);
    }
}

/// The intra-layer term's parameters: weights `w[J·pop + i]`, biases, group size, layer width.
#[derive(Clone, Copy)]
struct IntraIn<'a> {
    w: &'a [f32],
    b: &'a [f32],
    pop: usize,
    n: usize,
}

impl IntraIn<'_> {
    /// `input[e] = cur[e] + (b_k + Σ_j w_jk)` over the neurons j of k's group that spiked in
    /// `prev` (rows of `n` neurons; none before the first timestep), in snn-core's order.
    fn add(&self, cur: &[f32], prev: Option<&[f32]>, input: &mut [f32]) {
        let pop = self.pop;
        for (e, (o, &c)) in input.iter_mut().zip(cur).enumerate() {
            let (row, k) = (e / self.n * self.n, e % self.n);
            let (g, i) = (k / pop, k % pop);
            let mut a = 0.0f32;
            if let Some(prev) = prev {
                for j in g * pop..(g + 1) * pop {
                    if prev[row + j] != 0.0 {
                        a += self.w[j * pop + i];
                    }
                }
            }
            *o = c + (self.b[k] + a);
        }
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
    /// The output population's intra-layer term; such a range is never split.
    intra: Option<IntraIn<'a>>,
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
                intra: None,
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
                intra: None,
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
            intra,
        } = self;
        c.fill(0.0);
        v.fill(0.0);
        u.fill(0.0);
        let mut with_intra = vec![0.0f32; if intra.is_some() { c.len() } else { 0 }];
        // Zipped slices, not indices: without bounds checks the LIF and CLIF loops vectorise.
        for (t, &cur) in cur.iter().enumerate() {
            let cur: &[f32] = match &intra {
                // At t = 0 no output neuron has spiked yet: only the bias acts.
                Some(ic) => {
                    ic.add(cur, (t > 0).then(|| &s[t - 1][..]), &mut with_intra);
                    &with_intra
                }
                None => cur,
            };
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
