//! Same actor, two implementations: the trainer's batched spiking actor against snn-core, for
//! every neuron kind and the baselines' architectures (current encoder, intra-layer connections,
//! membrane decoders).

use host_trainer::nn::{GemmEngine, TanhScale};
use host_trainer::spiking::{IntraConnections, SpikeProducts, SpikingActor, SpikingConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use snn_core::neuron::{DnThetaUSign, NeuronParams};
use snn_core::{
    AlignedBuf, Counters, Decoder, Encoder, F32Actor, F32Path, FixedActor, FixedPath, NeuronKind,
    Q16, WeightFormat, Workspace,
};

const OBS: usize = 11;
const ACT: usize = 3;
const ROWS: usize = 64;

/// The architectures compared: the three neurons with PopSAN's encoder and decoder, MDC-SAN's,
/// ILC-SAN's, and the other membrane readouts with an intra-layer ablation.
fn cases() -> Vec<(&'static str, SpikingConfig)> {
    let r = SpikingConfig::reference;
    vec![
        ("LIF", r(NeuronKind::Lif)),
        ("CLIF (pop-SAN)", r(NeuronKind::Clif)),
        ("DN", r(NeuronKind::Dn)),
        (
            "MDC-SAN",
            SpikingConfig {
                neuron: NeuronParams {
                    dn_theta_u_sign: DnThetaUSign::Minus,
                    ..NeuronParams::reference(NeuronKind::Dn)
                },
                encoder: Encoder::Current,
                ..r(NeuronKind::Dn)
            },
        ),
        (
            "ILC-SAN",
            SpikingConfig {
                decoder: Decoder::LastMem,
                intra: IntraConnections::Full,
                ..r(NeuronKind::Clif)
            },
        ),
        (
            "LIF, max-mem, no-self",
            SpikingConfig {
                decoder: Decoder::MaxMem,
                intra: IntraConnections::NoSelf,
                ..r(NeuronKind::Lif)
            },
        ),
        (
            "LIF, current encoder, mean-mem with leak",
            SpikingConfig {
                decoder: Decoder::MeanMem,
                mem_decay: 0.75,
                encoder: Encoder::Current,
                ..r(NeuronKind::Lif)
            },
        ),
    ]
}

/// A Hopper-shaped actor whose weights are scaled so layers fire at 15-40 %, as trained ones do.
fn actor(cfg: &SpikingConfig, seed: u64) -> SpikingActor {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let bounds = TanhScale::symmetric(1.0, ACT).unwrap();
    let kind = cfg.neuron.kind;
    let mut a = SpikingActor::new(OBS, bounds, cfg.clone(), ROWS, &mut rng).unwrap();
    let gain = if kind == NeuronKind::Dn { 1.0 } else { 2.0 };
    for l in a.layers().to_vec() {
        a.params.values[l.weight.clone()]
            .iter_mut()
            .for_each(|w| *w *= gain);
        a.params.values[l.bias.clone()]
            .iter_mut()
            .for_each(|b| *b += 0.15);
    }
    // Decoder outputs mostly inside tanh's slope, so actions show every difference: a membrane
    // integrator sums T timesteps' drive where the rate decoder averages them.
    let dec_gain = match cfg.decoder {
        Decoder::Rate => 3.0,
        _ => 3.0 / cfg.timesteps as f32,
    };
    let (dw, _) = a.decoder_ranges();
    a.params.values[dw].iter_mut().for_each(|w| *w *= dec_gain);
    // Deployment comparisons need the deployed summation order.
    a.set_spike_products(SpikeProducts::Event);
    a
}

fn observations(seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Quantised to Q15.16 so the fixed path sees exactly the same inputs.
    (0..ROWS * OBS)
        .map(|_| Q16::from_num(rng.random_range(-3.0f32..3.0)).to_num::<f32>())
        .collect()
}

/// Output-population spike counts per row from the trainer's trace.
fn trainer_counts(a: &SpikingActor) -> Vec<u8> {
    let tr = a.trace();
    let out = tr.spikes.last().unwrap();
    let n_out = ACT * a.config.dec_pop;
    let mut counts = vec![0u8; ROWS * n_out];
    for t in 0..a.config.timesteps {
        for (c, &s) in counts
            .iter_mut()
            .zip(&out[t * ROWS * n_out..(t + 1) * ROWS * n_out])
        {
            *c += s as u8;
        }
    }
    counts
}

#[test]
fn exported_actor_runs_identically_in_snn_core_f32() {
    for (kind, cfg) in cases() {
        let mut a = actor(&cfg, 5);
        let obs = observations(6);
        let actions = a.forward(&GemmEngine::SEQUENTIAL, &obs).to_vec();
        let rates = a.firing_rates();
        assert!(
            rates.iter().all(|&r| r > 0.05 && r < 0.6),
            "{kind:?}: degenerate firing {rates:?}"
        );
        let counts = trainer_counts(&a);
        let bytes = a
            .to_model_spec(&[-1.0; ACT], &[1.0; ACT])
            .to_bytes(WeightFormat::F32)
            .unwrap();
        let buf = AlignedBuf::new(&bytes);
        let model = buf.model().unwrap();
        let core = F32Actor::new(&model).unwrap();
        let mut ws = Box::new(Workspace::<F32Path, 4096, 256>::new());
        let n_out = ACT * a.config.dec_pop;
        let mut worst = 0f32;
        for b in 0..ROWS {
            let mut act = [0f32; ACT];
            core.infer(
                &mut ws,
                &obs[b * OBS..(b + 1) * OBS],
                &mut act,
                &mut Counters::default(),
            )
            .unwrap();
            assert_eq!(
                &ws.output_counts()[..n_out],
                &counts[b * n_out..(b + 1) * n_out],
                "{kind:?} row {b}: spikes differ"
            );
            for (x, y) in act.iter().zip(&actions[b * ACT..(b + 1) * ACT]) {
                worst = worst.max((x - y).abs());
            }
        }
        println!("{kind:?}: firing {rates:?}, max action difference {worst:.2e}");
        assert!(worst <= 1e-5, "{kind:?}: actions differ by {worst}");
    }
}

#[test]
fn exported_actor_runs_in_fixed_point_within_the_agreement_bounds() {
    for (kind, cfg) in cases() {
        let mut a = actor(&cfg, 8);
        let obs = observations(9);
        let actions = a.forward(&GemmEngine::SEQUENTIAL, &obs).to_vec();
        let counts = trainer_counts(&a);
        let bytes = a
            .to_model_spec(&[-1.0; ACT], &[1.0; ACT])
            .to_bytes(WeightFormat::I16)
            .unwrap();
        let buf = AlignedBuf::new(&bytes);
        let model = buf.model().unwrap();
        let core = FixedActor::new(&model).unwrap();
        let mut ws = Box::new(Workspace::<FixedPath, 4096, 256>::new());
        let n_out = ACT * a.config.dec_pop;
        let (mut same, mut err) = (0usize, 0f64);
        for b in 0..ROWS {
            let o: Vec<Q16> = obs[b * OBS..(b + 1) * OBS]
                .iter()
                .map(|&x| Q16::from_num(x))
                .collect();
            let mut act = [Q16::ZERO; ACT];
            core.infer(&mut ws, &o, &mut act, &mut Counters::default())
                .unwrap();
            same += ws.output_counts()[..n_out]
                .iter()
                .zip(&counts[b * n_out..(b + 1) * n_out])
                .filter(|(x, y)| x == y)
                .count();
            err += act
                .iter()
                .zip(&actions[b * ACT..(b + 1) * ACT])
                .map(|(q, f)| (q.to_num::<f64>() - *f as f64).abs())
                .sum::<f64>();
        }
        let agreement = same as f64 / (ROWS * n_out) as f64;
        let mean_err = err / (ROWS * ACT) as f64;
        println!("{kind:?}: i16 count agreement {agreement:.4}, mean action error {mean_err:.2e}");
        // The bounds snn-core's agreement test justifies for i16 weights. A flipped output spike
        // moves the rate decoder's sum by w/T and a membrane integrator's by w: T times the
        // action error for the same count agreement.
        let bound = match cfg.decoder {
            Decoder::Rate => 0.01,
            _ => 0.01 * cfg.timesteps as f64,
        };
        assert!(
            agreement > 0.985 && mean_err < bound,
            "{kind:?}: {agreement} {mean_err}"
        );
    }
}

#[test]
fn dense_spike_products_agree_with_the_event_order() {
    // The GEMM only reorders sums, so currents differ by rounding and a membrane within an ulp
    // or so of the threshold may flip; nearly every output count and action must still match.
    let g = GemmEngine::rayon(2);
    for (kind, cfg) in cases() {
        let mut a = actor(&cfg, 21);
        let obs = observations(22);
        let event = a.forward(&g, &obs).to_vec();
        let event_counts = trainer_counts(&a);
        assert!(!a.uses_gemm(ROWS));
        let event_h = a.trace().h.clone();
        a.set_spike_products(SpikeProducts::Dense);
        let dense = a.forward(&g, &obs).to_vec();
        let dense_counts = trainer_counts(&a);
        let h_diff = event_h
            .iter()
            .flatten()
            .zip(a.trace().h.iter().flatten())
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        assert!(a.uses_gemm(ROWS), "{kind:?}: the GEMM did not run");
        assert!(h_diff < 1e-4, "{kind:?}: membranes differ by {h_diff}");
        let same = event_counts
            .iter()
            .zip(&dense_counts)
            .filter(|(x, y)| x == y)
            .count() as f64
            / event_counts.len() as f64;
        let mean_err = event
            .iter()
            .zip(&dense)
            .map(|(x, y)| f64::from((x - y).abs()))
            .sum::<f64>()
            / event.len() as f64;
        println!(
            "{kind:?}: dense vs event: membranes within {h_diff:.1e}, count agreement {same:.5}, \
             mean action error {mean_err:.2e}"
        );
        assert!(
            same > 0.995 && mean_err < 1e-3,
            "{kind:?}: {same} {mean_err}"
        );
    }
}
