//! f32 reference vs fixed-point path on random models and observations.

mod common;

use common::{random_obs, random_spec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use snn_core::neuron::DnThetaUSign;
use snn_core::{
    AlignedBuf, Architecture, Counters, Decoder, Encoder, F32Actor, F32Path, FixedActor, FixedPath,
    NeuronKind, Propagation, Q16, WeightFormat, Workspace, with_architecture,
};

const STATE: usize = 4096;
const WIDTH: usize = 512;

struct Agreement {
    count_agreement: f64,
    mean_err: f64,
    max_err: f64,
    layer_rate: f64,
}

/// Runs `n` observations through the f32 actor of `f32_file` and the fixed actor of `q_file`.
fn compare(f32_file: &[u8], q_file: &[u8], n: usize, seed: u64) -> Agreement {
    let fbuf = AlignedBuf::new(f32_file);
    let qbuf = AlignedBuf::new(q_file);
    let fm = fbuf.model().unwrap();
    let qm = qbuf.model().unwrap();
    let fa = F32Actor::new(&fm).unwrap();
    let qa = FixedActor::new(&qm).unwrap();
    let mut fws = Box::new(Workspace::<F32Path, STATE, WIDTH>::new());
    let mut qws = Box::new(Workspace::<FixedPath, STATE, WIDTH>::new());
    let (obs_dim, act_dim) = (fm.header.obs_dim as usize, fm.header.act_dim as usize);
    let n_out = fm.header.output_neurons();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut same, mut total, mut err_sum, mut err_max, mut rate) =
        (0usize, 0usize, 0f64, 0f64, 0f64);
    let mut c = Counters::default();
    for _ in 0..n {
        let obs = random_obs(&mut rng, obs_dim);
        let obs_q: Vec<Q16> = obs.iter().map(|&x| Q16::from_num(x)).collect();
        let mut af = vec![0f32; act_dim];
        let mut aq = vec![Q16::ZERO; act_dim];
        fa.infer(
            &mut fws,
            &obs_q.iter().map(|q| q.to_num::<f32>()).collect::<Vec<_>>(),
            &mut af,
            &mut c,
        )
        .unwrap();
        rate += c.mean_layer_firing_rate() as f64;
        qa.infer(&mut qws, &obs_q, &mut aq, &mut c).unwrap();
        let fc = &fws.output_counts()[..n_out];
        let qc = &qws.output_counts()[..n_out];
        same += fc.iter().zip(qc).filter(|(a, b)| a == b).count();
        total += n_out;
        for (a, q) in af.iter().zip(&aq) {
            // Bounds are [-1, 1]: the error is already a fraction of the half-range.
            let e = (*a as f64 - q.to_num::<f64>()).abs();
            err_sum += e;
            err_max = err_max.max(e);
        }
    }
    Agreement {
        count_agreement: same as f64 / total as f64,
        mean_err: err_sum / (n * act_dim) as f64,
        max_err: err_max,
        layer_rate: rate / n as f64,
    }
}

#[test]
fn fixed_point_tracks_f32_on_hopper_and_ant_shapes() {
    for (name, obs, act) in [("Hopper", 11, 3), ("Ant", 27, 8)] {
        for kind in [NeuronKind::Lif, NeuronKind::Clif, NeuronKind::Dn] {
            let gain = if kind == NeuronKind::Dn { 1.0 } else { 2.0 };
            let spec = random_spec(11, kind, obs, act, &[256, 256], gain);
            let f32_file = spec.to_bytes(WeightFormat::F32).unwrap();
            for format in [WeightFormat::I16, WeightFormat::I8] {
                let q_file = spec.to_bytes(format).unwrap();
                // Same (dequantised) weights on both paths: only the Q15.16 arithmetic differs.
                let arith = compare(&q_file, &q_file, 100, 5);
                // f32 weights vs quantised weights: adds the weight rounding.
                let total = compare(&f32_file, &q_file, 100, 5);
                println!(
                    "{name:6} {kind:?} {format:?}: firing {:.3}; arithmetic only: counts {:.4}, err mean {:.4} max {:.3}; \
                     with weight rounding: counts {:.4}, err mean {:.4} max {:.3}",
                    arith.layer_rate,
                    arith.count_agreement,
                    arith.mean_err,
                    arith.max_err,
                    total.count_agreement,
                    total.mean_err,
                    total.max_err
                );
                assert!(
                    arith.layer_rate > 0.05 && arith.layer_rate < 0.6,
                    "degenerate firing {}",
                    arith.layer_rate
                );
                // Q15.16 state is ~2^-16 off per operation; only neurons within that distance of
                // the threshold can flip, so nearly every output count agrees and the mean action
                // error stays at the level of one count change in one action out of many.
                assert!(
                    arith.count_agreement > 0.985,
                    "{name} {kind:?} {format:?} arithmetic counts {}",
                    arith.count_agreement
                );
                assert!(
                    arith.mean_err < 0.01,
                    "{name} {kind:?} {format:?} arithmetic mean err {}",
                    arith.mean_err
                );
                // Weight rounding adds half a step of max|w|/32767 (i16) or max|w|/127 (i8) per
                // synapse. For i16 that is below the Q15.16 noise, so the bounds stay as above;
                // i8 moves ~10 % of counts (measured 0.85-0.89), so its bound is looser. A flipped
                // early spike can cascade, so single actions can be off by several counts: the
                // maximum error is reported, not bounded.
                let (counts, mean) = if format == WeightFormat::I16 {
                    (0.985, 0.01)
                } else {
                    (0.80, 0.12)
                };
                assert!(
                    total.count_agreement > counts,
                    "{name} {kind:?} {format:?} counts {}",
                    total.count_agreement
                );
                assert!(
                    total.mean_err < mean,
                    "{name} {kind:?} {format:?} mean err {}",
                    total.mean_err
                );
            }
        }
    }
}

#[test]
fn fixed_point_tracks_f32_on_the_baselines_architectures() {
    let popsan = Architecture::POPSAN;
    let mdc = Architecture {
        encoder: Encoder::Current,
        ..popsan
    };
    let ilc = Architecture {
        decoder: Decoder::LastMem,
        intra: true,
        ..popsan
    };
    let max_mem = Architecture {
        decoder: Decoder::MaxMem,
        encoder: Encoder::Current,
        intra: true,
        ..popsan
    };
    let mean_mem = Architecture {
        decoder: Decoder::MeanMem,
        mem_decay: 0.75,
        ..popsan
    };
    let cases = [
        ("MDC-SAN", NeuronKind::Dn, mdc),
        ("ILC-SAN", NeuronKind::Clif, ilc),
        ("LIF current+intra+max-mem", NeuronKind::Lif, max_mem),
        ("LIF mean-mem", NeuronKind::Lif, mean_mem),
    ];
    for (shape, obs, act) in [("Hopper", 11, 3), ("Ant", 27, 8)] {
        for (name, kind, arch) in cases {
            let gain = if kind == NeuronKind::Dn { 1.0 } else { 2.0 };
            let mut spec = random_spec(11, kind, obs, act, &[256, 256], gain);
            if kind == NeuronKind::Dn {
                spec.neuron.dn_theta_u_sign = DnThetaUSign::Minus;
            }
            // A membrane integrator sums T timesteps' drive where the rate decoder averages:
            // scale its weights so actions stay inside tanh's slope, where errors show.
            let t = spec.timesteps as f32;
            if arch.decoder.is_membrane() {
                spec.dec_w.iter_mut().for_each(|w| *w /= t);
                spec.dec_b.iter_mut().for_each(|b| *b /= t);
            }
            let spec = with_architecture(spec, arch, 12);
            let f32_file = spec.to_bytes(WeightFormat::F32).unwrap();
            for format in [WeightFormat::I16, WeightFormat::I8] {
                let q_file = spec.to_bytes(format).unwrap();
                let arith = compare(&q_file, &q_file, 100, 5);
                let total = compare(&f32_file, &q_file, 100, 5);
                println!(
                    "{shape:6} {name} {format:?}: firing {:.3}; arithmetic only: counts {:.4}, err mean {:.4} max {:.3}; \
                     with weight rounding: counts {:.4}, err mean {:.4} max {:.3}",
                    arith.layer_rate,
                    arith.count_agreement,
                    arith.mean_err,
                    arith.max_err,
                    total.count_agreement,
                    total.mean_err,
                    total.max_err
                );
                assert!(
                    arith.layer_rate > 0.05 && arith.layer_rate < 0.6,
                    "{name}: degenerate firing {}",
                    arith.layer_rate
                );
                // The bounds of the PopSAN architecture above; a flipped output spike moves a
                // membrane integrator by w instead of w/T, so its action bound is T times larger.
                let scale = if arch.decoder.is_membrane() {
                    t as f64
                } else {
                    1.0
                };
                assert!(
                    arith.count_agreement > 0.985 && arith.mean_err < 0.01 * scale,
                    "{shape} {name} {format:?} arithmetic: counts {} mean err {}",
                    arith.count_agreement,
                    arith.mean_err
                );
                // The current encoder's dense first layer adds the rounding of every input's
                // weights, not only the spiking ones': with i8 weights more counts move (measured
                // 0.77-0.88 against 0.85-0.89 for spike encoders).
                let (counts, mean) = match (format, arch.encoder) {
                    (WeightFormat::I16, _) => (0.985, 0.01),
                    (_, Encoder::Spike) => (0.80, 0.12),
                    (_, Encoder::Current) => (0.70, 0.12),
                };
                assert!(
                    total.count_agreement > counts && total.mean_err < mean * scale,
                    "{shape} {name} {format:?}: counts {} mean err {}",
                    total.count_agreement,
                    total.mean_err
                );
            }
        }
    }
}

#[test]
fn event_and_dense_kernels_give_identical_results() {
    let spec = random_spec(3, NeuronKind::Clif, 11, 3, &[64, 64], 2.0);
    for format in [WeightFormat::F32, WeightFormat::I16, WeightFormat::I8] {
        let buf = AlignedBuf::new(&spec.to_bytes(format).unwrap());
        let m = buf.model().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut ws = Box::new(Workspace::<F32Path, STATE, WIDTH>::new());
        let ev = F32Actor::new(&m).unwrap();
        let de = F32Actor::new(&m).unwrap().with_kernel(Propagation::Dense);
        for _ in 0..20 {
            let obs = random_obs(&mut rng, 11);
            let (mut a, mut b) = ([0f32; 3], [0f32; 3]);
            let (mut ca, mut cb) = (Counters::default(), Counters::default());
            ev.infer(&mut ws, &obs, &mut a, &mut ca).unwrap();
            de.infer(&mut ws, &obs, &mut b, &mut cb).unwrap();
            assert_eq!(a, b);
            assert_eq!(ca, cb);
        }
        if format != WeightFormat::F32 {
            let mut ws = Box::new(Workspace::<FixedPath, STATE, WIDTH>::new());
            let ev = FixedActor::new(&m).unwrap();
            let de = FixedActor::new(&m).unwrap().with_kernel(Propagation::Dense);
            for _ in 0..20 {
                let obs: Vec<Q16> = random_obs(&mut rng, 11)
                    .iter()
                    .map(|&x| Q16::from_num(x))
                    .collect();
                let (mut a, mut b) = ([Q16::ZERO; 3], [Q16::ZERO; 3]);
                let (mut ca, mut cb) = (Counters::default(), Counters::default());
                ev.infer(&mut ws, &obs, &mut a, &mut ca).unwrap();
                de.infer(&mut ws, &obs, &mut b, &mut cb).unwrap();
                assert_eq!(a, b);
                assert_eq!(ca, cb);
            }
        }
    }
}

#[test]
fn the_popsan_only_build_refuses_other_architectures_and_the_general_one_agrees() {
    let spec = random_spec(4, NeuronKind::Lif, 11, 3, &[64, 64], 2.0);
    let ilc = with_architecture(
        spec.clone(),
        Architecture {
            decoder: Decoder::LastMem,
            intra: true,
            ..Architecture::POPSAN
        },
        5,
    );
    let mut ws = Box::new(Workspace::<FixedPath, STATE, WIDTH>::new());
    let obs = vec![Q16::from_num(0.3); 11];
    let (mut a, mut b) = ([Q16::ZERO; 3], [Q16::ZERO; 3]);
    let (mut ca, mut cb) = (Counters::default(), Counters::default());
    let buf = AlignedBuf::new(&ilc.to_bytes(WeightFormat::I16).unwrap());
    let m = buf.model().unwrap();
    let actor = FixedActor::new(&m).unwrap();
    assert_eq!(
        actor.infer_with::<false, STATE, WIDTH>(&mut ws, &obs, &mut a, &mut ca),
        Err(snn_core::InferError::ArchitectureNotBuilt)
    );
    let buf = AlignedBuf::new(&spec.to_bytes(WeightFormat::I16).unwrap());
    let m = buf.model().unwrap();
    let actor = FixedActor::new(&m).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..20 {
        let obs: Vec<Q16> = random_obs(&mut rng, 11)
            .iter()
            .map(|&x| Q16::from_num(x))
            .collect();
        actor
            .infer_with::<false, STATE, WIDTH>(&mut ws, &obs, &mut a, &mut ca)
            .unwrap();
        actor
            .infer_with::<true, STATE, WIDTH>(&mut ws, &obs, &mut b, &mut cb)
            .unwrap();
        assert_eq!((a, ca), (b, cb));
    }
}
