//! One definition of the loop: an actor with a command history, evaluated by the trainer in a
//! faulty loop (latency, lost and corrupted frames, noise, 12-bit converters), gives exactly the
//! returns of the same model on the HIL's controllers in the same loop, host and QEMU firmware.

use firmware_sim::hil::{Hil, HilConfig, InProcessLink};
use firmware_sim::{Controller, HostMcu, QemuConfig, QemuMcu};
use hil_link::ControllerWorkspace;
use host_trainer::evaluate::{EvalLoop, evaluate};
use loop_conditions::{Adc, FaultConfig, LoopConditions, Profile, Pwm};
use mujoco_tasks::{self as env, Env};
use snn_core::{AlignedBuf, Counters, FixedActor, LoopRecord, NeuronKind, Q16, WeightFormat};

const ENV: &str = "InvertedDoublePendulum-v4";

fn conditions() -> LoopConditions {
    LoopConditions {
        latency: 2,
        faults: FaultConfig {
            noise: 0.01,
            drop_rate: 0.25,
            corrupt_rate: 0.15,
        },
        ..Profile::Mcu.conditions()
    }
}

/// A random IDP actor keeping two commands (11 sensor values + 2 commands of 1 action).
fn model() -> Vec<u8> {
    let mut spec = snn_core::random_spec(5, NeuronKind::Lif, 11 + 2, 1, &[64, 64], 2.0);
    spec.control = LoopRecord {
        history: 2,
        ..conditions().record()
    };
    spec.to_bytes(WeightFormat::I16).expect("valid spec")
}

/// The trainer's evaluation of the fixed-point actor: one episode from `env.reset(Some(seed))`.
fn trainer_return(bytes: &[u8], seed: u64) -> (f64, usize) {
    let buf = AlignedBuf::new(bytes);
    let model = hil_link::load_model(buf.bytes()).expect("a controller accepts it");
    let actor = FixedActor::new(&model).expect("quantised");
    let mut ws = Box::new(ControllerWorkspace::new());
    let (mut q, mut a) = (vec![Q16::ZERO; 13], [Q16::ZERO; 1]);
    let c = conditions();
    let at = EvalLoop {
        env: ENV,
        conditions: &c,
        history: 2,
    };
    let (r, l) = evaluate(at, seed, 1, &mut |o, act| {
        for (q, &x) in q.iter_mut().zip(o) {
            *q = Q16::saturating_from_num(x);
        }
        actor
            .infer(&mut ws, &q, &mut a, &mut Counters::default())
            .expect("input sizes match");
        act[0] = a[0].to_num();
    })
    .expect("evaluation");
    (r[0], l[0])
}

fn hil_config(env: &dyn Env) -> HilConfig {
    let c = conditions();
    HilConfig {
        adc: Adc::new(c.obs_bits, &c.obs_ranges(ENV, env.obs_dim()).unwrap()).unwrap(),
        pwm: Pwm::new(c.act_bits, env.action_low(), env.action_high()).unwrap(),
        latency: c.latency,
        faults: c.faults,
    }
}

fn check(hil: &mut Hil, bytes: &[u8], seeds: std::ops::Range<u64>) {
    let mut env = env::make(ENV).expect("env");
    let (mut dropped, mut rejected) = (0, 0);
    for seed in seeds {
        let ep = hil.episode(&mut *env, seed, false).expect("episode");
        assert_eq!(
            (ep.ret, ep.steps),
            trainer_return(bytes, seed),
            "seed {seed}: the trainer's loop and the HIL's differ"
        );
        dropped += ep.dropped;
        rejected += ep.rejected;
    }
    assert!(dropped > 0 && rejected > 0, "both faults occurred");
}

#[test]
fn the_trainers_loop_is_the_hils_loop_on_the_host_controller() {
    let bytes = model();
    let env = env::make(ENV).expect("env");
    let link = InProcessLink::new(HostMcu::new(&bytes));
    let mut hil = Hil::new(Box::new(link), hil_config(&*env)).expect("HIL");
    check(&mut hil, &bytes, 0..12);
}

#[test]
fn the_trainers_loop_is_the_hils_loop_on_the_qemu_firmware() {
    let bytes = model();
    let env = env::make(ENV).expect("env");
    let qc = QemuConfig::locate().unwrap_or_else(|e| panic!("{e}"));
    let mut mcu = QemuMcu::start(&qc).unwrap_or_else(|e| panic!("starting QEMU: {e}"));
    mcu.load_model(&bytes).expect("upload");
    let mut hil = Hil::new(Box::new(mcu), hil_config(&*env)).expect("HIL");
    check(&mut hil, &bytes, 0..6);
}
