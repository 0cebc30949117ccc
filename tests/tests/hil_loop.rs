//! The hardware-in-the-loop loop on InvertedDoublePendulum-v4: backends agree, quantisation off
//! reproduces the in-process fixed-point actor, faults are counted and held, latency shifts.

use firmware_sim::hil::{Episode, Hil, HilConfig, InProcessLink};
use firmware_sim::report::{DEFAULT_ACT_BITS, DEFAULT_OBS_BITS};
use firmware_sim::{Controller, HostMcu, QemuConfig, QemuMcu};
use loop_conditions::FaultConfig;
use loop_conditions::{Adc, Pwm, default_obs_range};
use mujoco_tasks::{self as env, Env};
use snn_core::{
    AlignedBuf, Counters, FixedActor, FixedPath, LayerSpec, ModelSpec, NeuronKind, NeuronParams,
    Q16, WeightFormat, Workspace,
};

const ENV: &str = "InvertedDoublePendulum-v4";

/// A small deterministic IDP-shaped LIF actor (11 → 10·11 → 64 → 64 → 10 → 1), so QEMU episodes
/// stay fast; weights from a fixed xorshift stream.
fn model() -> Vec<u8> {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = move |lo: f32, hi: f32| {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        lo + (hi - lo) * ((s >> 40) as f32 / (1u64 << 24) as f32)
    };
    let (obs, act, pop) = (11, 1, 10);
    let widths = [obs * pop, 64, 64, act * pop];
    let layers = widths
        .windows(2)
        .map(|w| {
            let b = 2.0 / (w[0] as f32).sqrt();
            LayerSpec {
                weights: (0..w[0] * w[1]).map(|_| rnd(-b, b)).collect(),
                bias: (0..w[1]).map(|_| rnd(-b, b) + 0.15).collect(),
            }
        })
        .collect();
    let spec = ModelSpec {
        neuron: NeuronParams::reference(NeuronKind::Lif),
        timesteps: 5,
        obs_dim: obs,
        act_dim: act,
        enc_pop: pop,
        dec_pop: pop,
        enc_threshold: snn_core::encoder::REFERENCE_THRESHOLD,
        enc_mu: (0..obs * pop)
            .map(|k| snn_core::encoder::reference_mean(k % pop, pop))
            .collect(),
        enc_sigma: vec![snn_core::encoder::REFERENCE_SIGMA; obs * pop],
        layers,
        dec_w: (0..act * pop).map(|_| rnd(-1.0, 1.0)).collect(),
        dec_b: vec![0.0; act],
        action_low: vec![-1.0; act],
        action_high: vec![1.0; act],
        arch: snn_core::Architecture::POPSAN,
        intra: None,
        control: snn_core::LoopRecord::NOMINAL,
    };
    spec.to_bytes(WeightFormat::I16).expect("valid spec")
}

fn config(
    env: &dyn Env,
    obs_bits: Option<u8>,
    act_bits: Option<u8>,
    latency: usize,
    faults: FaultConfig,
) -> HilConfig {
    HilConfig {
        adc: Adc::new(obs_bits, &default_obs_range(ENV, env.obs_dim())).expect("ADC"),
        pwm: Pwm::new(act_bits, env.action_low(), env.action_high()).expect("PWM"),
        latency,
        faults,
    }
}

fn default_config(env: &dyn Env, latency: usize, faults: FaultConfig) -> HilConfig {
    config(
        env,
        Some(DEFAULT_OBS_BITS),
        Some(DEFAULT_ACT_BITS),
        latency,
        faults,
    )
}

fn host(bytes: &[u8], config: HilConfig) -> Hil {
    Hil::new(Box::new(InProcessLink::new(HostMcu::new(bytes))), config).expect("HIL loop")
}

fn qemu(bytes: &[u8], config: HilConfig) -> Hil {
    let qc = QemuConfig::locate().unwrap_or_else(|e| panic!("{e}"));
    let mut mcu = QemuMcu::start(&qc).unwrap_or_else(|e| panic!("starting QEMU: {e}"));
    mcu.load_model(bytes)
        .unwrap_or_else(|e| panic!("uploading the model: {e}"));
    Hil::new(Box::new(mcu), config).expect("HIL loop")
}

fn episodes(hil: &mut Hil, seeds: std::ops::Range<u64>) -> Vec<Episode> {
    let mut env = env::make(ENV).expect("env");
    seeds
        .map(|s| hil.episode(&mut *env, s, true).expect("episode"))
        .collect()
}

fn same_trajectory(a: &Episode, b: &Episode) {
    assert_eq!(a.record, b.record);
    assert_eq!(a.ret, b.ret);
    assert_eq!(
        (a.spikes.clone(), a.sops, a.dropped, a.rejected),
        (b.spikes.clone(), b.sops, b.dropped, b.rejected)
    );
    // Replies differ in length only by the tick count, which the in-process controller leaves 0.
    assert_eq!(a.tx_bytes, b.tx_bytes);
}

#[test]
fn hil_host_and_qemu_backends_agree_bit_for_bit() {
    let bytes = model();
    let env = env::make(ENV).expect("env");
    let cfg = default_config(&*env, 0, FaultConfig::default());
    let h = episodes(&mut host(&bytes, cfg.clone()), 0..2);
    let q = episodes(&mut qemu(&bytes, cfg), 0..2);
    for (h, q) in h.iter().zip(&q) {
        assert!(h.steps > 1, "episode of {} steps", h.steps);
        same_trajectory(h, q);
        assert!(q.ticks > 0 && h.ticks == 0);
        assert!(h.host_nanos > 0);
    }
}

#[test]
fn hil_unquantised_loop_equals_the_in_process_fixed_point_actor() {
    let bytes = model();
    let mut env = env::make(ENV).expect("env");
    let cfg = config(&*env, None, None, 0, FaultConfig::default());
    let mut hil = host(&bytes, cfg);
    let buf = AlignedBuf::new(&bytes);
    let m = buf.model().expect("model");
    let actor = FixedActor::new(&m).expect("actor");
    let mut ws = Box::new(Workspace::<FixedPath, 4096, 1024>::new());
    let mut c = Counters::default();
    for seed in 0..3 {
        let ep = hil.episode(&mut *env, seed, true).expect("episode");
        // The in-process fixed-point evaluation, as host-trainer's export runs it.
        let mut obs = env.reset(Some(seed));
        let (mut ret, mut applied) = (0.0, Vec::new());
        loop {
            let q: Vec<Q16> = obs
                .iter()
                .map(|&x| Q16::saturating_from_num(x as f32))
                .collect();
            let mut a = [Q16::ZERO];
            actor.infer(&mut ws, &q, &mut a, &mut c).expect("infer");
            let a = [a[0].to_num::<f32>()];
            applied.push(a.to_vec());
            let r = env.step(&a).expect("step");
            ret += r.reward;
            if r.done() {
                break;
            }
            obs = r.obs;
        }
        let hil_applied: Vec<_> = ep.record.iter().map(|s| s.applied.clone()).collect();
        assert_eq!(hil_applied, applied, "seed {seed}");
        assert_eq!(ep.ret, ret, "seed {seed}");
    }
}

#[test]
fn hil_drops_and_corruptions_are_counted_and_the_command_held() {
    let bytes = model();
    let env = env::make(ENV).expect("env");
    let faults = FaultConfig {
        noise: 0.01,
        drop_rate: 0.25,
        corrupt_rate: 0.25,
    };
    let cfg = default_config(&*env, 0, faults);
    let h = episodes(&mut host(&bytes, cfg.clone()), 0..4);
    let q = episodes(&mut qemu(&bytes, cfg.clone()), 0..4);
    let neutral = cfg.pwm.neutral();
    let (mut dropped, mut rejected) = (0, 0);
    for (h, q) in h.iter().zip(&q) {
        // Same seeds, same faults: the firmware rejects exactly the frames the host model does.
        same_trajectory(h, q);
        assert_eq!(h.inferences + h.dropped + h.rejected, h.steps as u64);
        dropped += h.dropped;
        rejected += h.rejected;
        let mut last = neutral.clone();
        for s in &h.record {
            match &s.computed {
                Some(c) => assert_eq!(&s.applied, c),
                None => assert_eq!(s.applied, last, "a missing reply holds the command"),
            }
            last = s.applied.clone();
        }
    }
    assert!(
        dropped > 0 && rejected > 0,
        "{dropped} dropped, {rejected} rejected"
    );
    // Every frame lost: the plant holds the neutral command throughout, and nothing panics.
    let all_lost = FaultConfig {
        drop_rate: 1.0,
        ..FaultConfig::default()
    };
    let ep = &episodes(&mut host(&bytes, default_config(&*env, 0, all_lost)), 0..1)[0];
    assert_eq!(ep.dropped, ep.steps as u64);
    assert!(ep.record.iter().all(|s| s.applied == neutral));
    let all_bad = FaultConfig {
        corrupt_rate: 1.0,
        ..FaultConfig::default()
    };
    let ep = &episodes(&mut qemu(&bytes, default_config(&*env, 0, all_bad)), 0..1)[0];
    assert_eq!(ep.rejected, ep.steps as u64);
    assert!(ep.record.iter().all(|s| s.applied == neutral));
}

#[test]
fn hil_latency_one_applies_each_command_one_step_later() {
    let bytes = model();
    let env = env::make(ENV).expect("env");
    let now = episodes(
        &mut host(&bytes, default_config(&*env, 0, FaultConfig::default())),
        0..1,
    );
    let late = episodes(
        &mut host(&bytes, default_config(&*env, 1, FaultConfig::default())),
        0..1,
    );
    let (now, late) = (&now[0].record, &late[0].record);
    assert!(late.len() > 2);
    let neutral = Pwm::new(Some(DEFAULT_ACT_BITS), env.action_low(), env.action_high())
        .expect("PWM")
        .neutral();
    assert_eq!(
        late[0].applied, neutral,
        "the first step applies the neutral command"
    );
    // The first observation is the same, so is the first command; it lands one step later.
    assert_eq!(late[0].computed, now[0].computed);
    assert_eq!(Some(late[1].applied.clone()), now[0].computed);
    for k in 1..late.len() {
        assert_eq!(
            Some(late[k].applied.clone()),
            late[k - 1].computed,
            "step {k}"
        );
    }
    for s in now {
        assert_eq!(Some(s.applied.clone()), s.computed);
    }
}
