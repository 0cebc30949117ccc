//! Finite-difference check of the spiking actor's BPTT.
//!
//! Spikes are not differentiable, so the check differentiates a reference network in which every
//! Heaviside is replaced by the function whose derivative is the rectangular surrogate,
//! `S = clamp(H − V_th + ½, 0, 1)`, and every encoder spike by its stimulation (`S_t = A`, whose
//! derivative is the straight-through 1; the current encoder feeds exactly that). The production
//! backward pass, fed with that network's trace, must match central differences of it in f64, for
//! every neuron kind and for the baselines' intra-layer connections and membrane decoders. The
//! same check must fail when the reset path or the intra-layer recurrence is detached, or the
//! surrogate's sign is flipped.

use host_trainer::nn::{GemmEngine, TanhScale};
use host_trainer::spiking::{
    IntraConnections, ResetGrad, SpikeProducts, SpikingActor, SpikingConfig, Surrogate, Trace,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use snn_core::neuron::{DnThetaUSign, NeuronParams};
use snn_core::{Decoder, Encoder, NeuronKind};

const OBS: usize = 3;
const ACT: usize = 2;
const ROWS: usize = 3;

fn config(kind: NeuronKind) -> SpikingConfig {
    SpikingConfig {
        enc_pop: 4,
        dec_pop: 3,
        hidden: vec![7, 5],
        timesteps: 4,
        ..SpikingConfig::reference(kind)
    }
}

struct Net<'a> {
    actor: &'a SpikingActor,
    cfg: &'a SpikingConfig,
    bounds: (Vec<f64>, Vec<f64>),
}

/// The clamp-spike reference network in f64; returns Σ G·a and fills `trace` (as f32).
fn soft_forward(
    net: &Net<'_>,
    p: &[f64],
    obs: &[f64],
    gw: &[f64],
    mut trace: Option<&mut Trace>,
) -> f64 {
    let a = net.actor;
    let cfg = net.cfg;
    let n = cfg.neuron;
    let (t_steps, pe, pd) = (cfg.timesteps, cfg.enc_pop, cfg.dec_pop);
    let n_enc = OBS * pe;
    let (mu_r, sig_r) = a.encoder_ranges();
    let (dw_r, db_r) = a.decoder_ranges();
    let clamp = |h: f64| (h - n.v_th as f64 + 0.5).clamp(0.0, 1.0);
    let theta_u = match n.dn_theta_u_sign {
        DnThetaUSign::Plus => n.dn_theta_u as f64,
        DnThetaUSign::Minus => -(n.dn_theta_u as f64),
    };
    let mut loss = 0.0;
    if let Some(tr) = trace.as_deref_mut() {
        tr.rows = ROWS;
    }
    // Per population: rows t·B + b, like the production trace.
    let mut spikes: Vec<Vec<f64>> = vec![vec![0.0; t_steps * ROWS * n_enc]];
    let mut hs: Vec<Vec<f64>> = Vec::new();
    let mut vss: Vec<Vec<f64>> = Vec::new();
    for b in 0..ROWS {
        for i in 0..OBS {
            let x = obs[b * OBS + i].tanh();
            if let Some(tr) = trace.as_deref_mut() {
                tr.x[b * OBS + i] = x as f32;
            }
            for j in i * pe..(i + 1) * pe {
                let (mu, sg) = (p[mu_r.start + j], p[sig_r.start + j]);
                let stim = (-0.5 * (x - mu) * (x - mu) / (sg * sg)).exp();
                if let Some(tr) = trace.as_deref_mut() {
                    tr.stim[b * n_enc + j] = stim as f32;
                }
                for t in 0..t_steps {
                    spikes[0][t * ROWS * n_enc + b * n_enc + j] = stim;
                }
            }
        }
    }
    let n_layers = a.layers().len();
    let (iw_r, ib_r) = a.intra_ranges();
    for (l, layer) in a.layers().iter().enumerate() {
        let (ni, no) = (layer.in_dim, layer.out_dim);
        let w = &p[layer.weight.clone()];
        let bias = &p[layer.bias.clone()];
        let intra = l + 1 == n_layers && cfg.intra.is_some();
        let mut s_out = vec![0.0; t_steps * ROWS * no];
        let mut h_out = vec![0.0; t_steps * ROWS * no];
        let mut vs_out = vec![0.0; t_steps * ROWS * no];
        for b in 0..ROWS {
            // Timestep-major, so the intra-layer term can read the whole group's last spikes.
            let (mut c, mut h, mut u, mut s) = (
                vec![0.0f64; no],
                vec![0.0f64; no],
                vec![0.0f64; no],
                vec![0.0f64; no],
            );
            for t in 0..t_steps {
                let row = t * ROWS + b;
                let s_prev = s.clone();
                for k in 0..no {
                    let mut i_in = bias[k];
                    for j in 0..ni {
                        i_in += w[k * ni + j] * spikes[l][row * ni + j];
                    }
                    if intra {
                        let (g, i) = (k / pd, k % pd);
                        let mut it = p[ib_r.start + k];
                        for jj in g * pd..(g + 1) * pd {
                            it += p[iw_r.start + jj * pd + i] * s_prev[jj];
                        }
                        i_in += it;
                    }
                    let (lam, alpha) = (n.v_decay as f64, n.i_decay as f64);
                    let (c, h, u, s) = (&mut c[k], &mut h[k], &mut u[k], &mut s[k]);
                    match n.kind {
                        NeuronKind::Lif => *h = lam * *h * (1.0 - *s) + i_in,
                        NeuronKind::Clif => {
                            *c = alpha * *c + i_in;
                            *h = lam * *h * (1.0 - *s) + *c;
                        }
                        NeuronKind::Dn => {
                            *c = alpha * *c + i_in;
                            let vp = *h * (1.0 - *s) + n.dn_v_reset as f64 * *s;
                            let up = *u + n.dn_theta_s as f64 * *s;
                            vs_out[row * no + k] = vp;
                            let dv = vp * vp - vp - up + *c;
                            let du = n.dn_theta_v as f64 * vp + theta_u * up;
                            *h = vp + dv;
                            *u = up + du;
                        }
                    }
                    *s = clamp(*h);
                    h_out[row * no + k] = *h;
                    s_out[row * no + k] = *s;
                }
            }
        }
        spikes.push(s_out);
        hs.push(h_out);
        vss.push(vs_out);
    }
    let out = spikes.last().unwrap();
    let n_out = ACT * pd;
    for b in 0..ROWS {
        for k in 0..ACT {
            let mut z = p[db_r.start + k];
            if cfg.decoder != Decoder::Rate {
                // m_t = decay·m_{t−1} + Σ_j w_kj·S_kj,t + b_k, read at T, as the mean or extreme.
                let mut m = 0.0f64;
                let mut ms = Vec::new();
                for t in 0..t_steps {
                    let mut drive = p[db_r.start + k];
                    for j in k * pd..(k + 1) * pd {
                        drive += p[dw_r.start + j] * out[(t * ROWS + b) * n_out + j];
                    }
                    m = cfg.mem_decay as f64 * m + drive;
                    ms.push(m);
                }
                let (t_max, t_min) = (0..t_steps).fold((0, 0), |(a, i), t| {
                    (
                        if ms[t] > ms[a] { t } else { a },
                        if ms[t] < ms[i] { t } else { i },
                    )
                });
                let (v, pick) = match cfg.decoder {
                    Decoder::MeanMem => (ms.iter().sum::<f64>() / t_steps as f64, 0),
                    Decoder::MaxMem if ms[t_max] >= -ms[t_min] => (ms[t_max], t_max),
                    Decoder::MaxMem => (ms[t_min], t_min),
                    _ => (m, t_steps - 1),
                };
                if let Some(tr) = trace.as_deref_mut() {
                    tr.mem_pick[b * ACT + k] = pick;
                }
                z = v;
            }
            for j in k * pd..(k + 1) * pd {
                let rate: f64 = (0..t_steps)
                    .map(|t| out[(t * ROWS + b) * n_out + j])
                    .sum::<f64>()
                    / t_steps as f64;
                if let Some(tr) = trace.as_deref_mut() {
                    tr.rate[b * n_out + j] = rate as f32;
                }
                if cfg.decoder == Decoder::Rate {
                    z += p[dw_r.start + j] * rate;
                }
            }
            let tz = z.tanh();
            if let Some(tr) = trace.as_deref_mut() {
                tr.tanh_z[b * ACT + k] = tz as f32;
            }
            let (lo, hi) = (net.bounds.0[k], net.bounds.1[k]);
            let act = 0.5 * (lo + hi) + 0.5 * (hi - lo) * tz;
            loss += gw[b * ACT + k] * act;
        }
    }
    if let Some(tr) = trace {
        for (dst, src) in tr.spikes.iter_mut().zip(&spikes) {
            dst.iter_mut().zip(src).for_each(|(d, &s)| *d = s as f32);
        }
        for (dst, src) in tr.h.iter_mut().zip(&hs) {
            dst.iter_mut().zip(src).for_each(|(d, &s)| *d = s as f32);
        }
        for (dst, src) in tr.v_start.iter_mut().zip(&vss) {
            dst.iter_mut().zip(src).for_each(|(d, &s)| *d = s as f32);
        }
    }
    loss
}

/// Worst |BPTT − FD| relative to the largest gradient, over every parameter, with the weight
/// gradients from the event-driven sums.
fn check(cfg: SpikingConfig) -> f64 {
    check_with(cfg, SpikeProducts::Event)
}

/// [`check`] with the spike products computed by `kernel`.
fn check_with(cfg: SpikingConfig, kernel: SpikeProducts) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let low = vec![-1.0f32, -0.5];
    let high = vec![1.0f32, 2.0];
    let mut actor = SpikingActor::new(
        OBS,
        TanhScale::from_bounds(&low, &high).unwrap(),
        cfg.clone(),
        ROWS,
        &mut rng,
    )
    .unwrap();
    // Larger weights and positive biases put many membranes inside the surrogate window; CLIF's
    // accumulated current needs less of both.
    let (gain, offset) = if cfg.neuron.kind == NeuronKind::Clif {
        (1.5, 0.05)
    } else {
        (2.5, 0.3)
    };
    for l in actor.layers().to_vec() {
        actor.params.values[l.weight.clone()]
            .iter_mut()
            .for_each(|w| *w *= gain);
        actor.params.values[l.bias.clone()]
            .iter_mut()
            .for_each(|b| *b = *b * 2.0 + offset);
    }
    let obs: Vec<f64> = (0..ROWS * OBS)
        .map(|_| rng.random_range(-1.5..1.5))
        .collect();
    let gw: Vec<f64> = (0..ROWS * ACT)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let g = GemmEngine::SEQUENTIAL;
    let obs32: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
    actor.set_spike_products(kernel);
    actor.forward(&g, &obs32);
    let p64: Vec<f64> = actor.params.values.iter().map(|&x| x as f64).collect();
    let net = Net {
        actor: &actor,
        cfg: &cfg,
        bounds: (
            low.iter().map(|&x| x as f64).collect(),
            high.iter().map(|&x| x as f64).collect(),
        ),
    };
    let mut trace = actor.trace().clone();
    soft_forward(&net, &p64, &obs, &gw, Some(&mut trace));
    // Enough of the network must sit inside the window for the check to mean something.
    let in_window = trace
        .h
        .iter()
        .flatten()
        .filter(|h| (**h - 0.5).abs() < 0.5)
        .count();
    let total: usize = trace.h.iter().map(|h| h.len()).sum();
    println!(
        "{:?}: {in_window} of {total} membranes in the surrogate window",
        cfg.neuron.kind
    );
    assert!(
        in_window * 4 > total,
        "only {in_window} of {total} membranes in the surrogate window"
    );

    let mut fd = vec![0.0f64; p64.len()];
    let eps = 1e-6;
    for (i, d) in fd.iter_mut().enumerate() {
        let mut pp = p64.clone();
        pp[i] += eps;
        let up = soft_forward(&net, &pp, &obs, &gw, None);
        pp[i] -= 2.0 * eps;
        let down = soft_forward(&net, &pp, &obs, &gw, None);
        *d = (up - down) / (2.0 * eps);
    }
    *actor.trace_mut() = trace;
    let gw32: Vec<f32> = gw.iter().map(|&x| x as f32).collect();
    actor.backward(&g, &gw32);
    // An ablation's absent intra-layer terms stay at zero: no gradient, whatever FD says.
    let frozen = actor.frozen_params();
    for &i in &frozen {
        assert_eq!(
            actor.params.grads[i], 0.0,
            "frozen parameter {i} has a gradient"
        );
        fd[i] = 0.0;
    }
    let scale = fd.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let worst = actor
        .params
        .grads
        .iter()
        .zip(&fd)
        .map(|(&a, &b)| (a as f64 - b).abs())
        .fold(0.0, f64::max);
    worst / scale
}

/// Largest relative error the exact backward pass may show against f64 central differences.
const TOLERANCE: f64 = 1e-5;

#[test]
fn bptt_matches_finite_differences_for_every_neuron_kind() {
    let dn_paper = SpikingConfig {
        neuron: NeuronParams {
            dn_theta_u_sign: DnThetaUSign::Minus,
            ..config(NeuronKind::Dn).neuron
        },
        ..config(NeuronKind::Dn)
    };
    let cases = [
        ("LIF", config(NeuronKind::Lif)),
        ("CLIF", config(NeuronKind::Clif)),
        ("DN", config(NeuronKind::Dn)),
        ("DN, paper's θu sign", dn_paper.clone()),
        (
            "MDC-SAN (DN, minus, current encoder)",
            SpikingConfig {
                encoder: Encoder::Current,
                ..dn_paper
            },
        ),
        ("ILC-SAN (CLIF, intra, last-mem)", ilc(NeuronKind::Clif)),
        ("LIF, intra, last-mem", ilc(NeuronKind::Lif)),
        ("DN, intra, last-mem", ilc(NeuronKind::Dn)),
        (
            "LIF, mean-mem with leak",
            SpikingConfig {
                decoder: Decoder::MeanMem,
                mem_decay: 0.8,
                ..config(NeuronKind::Lif)
            },
        ),
        (
            "CLIF, max-mem, no-self intra",
            SpikingConfig {
                decoder: Decoder::MaxMem,
                intra: IntraConnections::NoSelf,
                ..config(NeuronKind::Clif)
            },
        ),
    ];
    for (name, cfg) in cases {
        for kernel in [SpikeProducts::Event, SpikeProducts::Dense] {
            let err = check_with(cfg.clone(), kernel);
            println!("{name}, {kernel:?} products: worst relative error {err:.2e}");
            // f32 backward against f64 differences: ~1e-7 relative rounding per operation over a
            // few hundred operations per gradient (measured: at most 1.6e-7 of the largest gradient).
            assert!(
                err < TOLERANCE,
                "{name}, {kernel:?}: BPTT disagrees with finite differences ({err:.2e})"
            );
        }
    }
}

/// ILC-SAN's architecture on a neuron kind: intra-layer connections, last-membrane decoder.
fn ilc(kind: NeuronKind) -> SpikingConfig {
    SpikingConfig {
        decoder: Decoder::LastMem,
        intra: IntraConnections::Full,
        ..config(kind)
    }
}

#[test]
fn the_check_catches_a_detached_intra_layer_recurrence() {
    for kind in [NeuronKind::Lif, NeuronKind::Clif, NeuronKind::Dn] {
        let err = check(SpikingConfig {
            intra_grad: ResetGrad::Detached,
            ..ilc(kind)
        });
        println!("{kind:?} with the intra-layer recurrence detached: {err:.2e}");
        // The term is one of several paths into the output population's gradient, so the error
        // is smaller than a dropped reset's, but ten times the tolerance the exact check passes.
        assert!(
            err > 10.0 * TOLERANCE,
            "{kind:?}: detaching S_t-1 -> I_t went unnoticed ({err:.2e})"
        );
    }
}

#[test]
fn the_check_catches_a_dropped_reset_path() {
    for kind in [NeuronKind::Lif, NeuronKind::Clif, NeuronKind::Dn] {
        let err = check(SpikingConfig {
            reset_grad: ResetGrad::Detached,
            ..config(kind)
        });
        println!("{kind:?} with the reset path detached: {err:.2e}");
        assert!(
            err > 1e-2,
            "{kind:?}: dropping the reset path went unnoticed ({err:.2e})"
        );
    }
}

#[test]
fn the_check_catches_a_flipped_surrogate_sign() {
    for kind in [NeuronKind::Lif, NeuronKind::Clif, NeuronKind::Dn] {
        let surrogate = Surrogate {
            height: -1.0,
            ..Surrogate::REFERENCE
        };
        let err = check(SpikingConfig {
            surrogate,
            ..config(kind)
        });
        println!("{kind:?} with the surrogate sign flipped: {err:.2e}");
        assert!(
            err > 1e-1,
            "{kind:?}: a flipped sign went unnoticed ({err:.2e})"
        );
    }
}
