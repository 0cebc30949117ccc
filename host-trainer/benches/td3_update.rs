//! ms per TD3 update for PT-LIF (K = 3 and 1), vanilla LIF and ANN TD3, with FLOP counts.
//!
//! `cargo bench -p host-trainer --bench td3_update [-- THREADS [event|dense|auto]]` (defaults: 2
//! threads, the trainer's `auto` spike products). Each update runs on a replay buffer of random
//! transitions; times are medians over repeated updates.

#[path = "../../tools/bench/machine.rs"]
mod machine;

use host_trainer::nn::{GemmEngine, MlpActor, PROXY_HIDDEN, TD3_HIDDEN, TanhScale, TwinCritic};
use host_trainer::replay_buffer::ReplayBuffer;
use host_trainer::spiking::{IntraConnections, SpikeProducts, SpikingActor, SpikingConfig};
use host_trainer::td3::{Actor, Hyper, Proxy, ProxyLoss, Target, Td3, Td3Config};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use snn_core::neuron::DnThetaUSign;
use snn_core::{Decoder, Encoder, NeuronKind};
use std::time::Instant;

const N: usize = 256;

fn replay(obs: usize, act: usize, rng: &mut ChaCha8Rng) -> ReplayBuffer {
    let mut rb = ReplayBuffer::new(10_000, obs, act);
    for _ in 0..10_000 {
        let o: Vec<f32> = (0..obs).map(|_| rng.random_range(-2.0..2.0)).collect();
        let a: Vec<f32> = (0..act).map(|_| rng.random_range(-1.0..1.0)).collect();
        let o2: Vec<f32> = o.iter().map(|x| x + rng.random_range(-0.1..0.1)).collect();
        rb.push(
            &o,
            &a,
            rng.random_range(-1.0..1.0),
            &o2,
            rng.random_range(0.0..1.0) < 0.01,
        );
    }
    rb
}

fn median_ms<A: Actor>(
    td3: &mut Td3<A>,
    rb: &ReplayBuffer,
    rng: &mut ChaCha8Rng,
    reps: usize,
) -> f64 {
    for _ in 0..4 {
        td3.train_step(rb, rng);
    }
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            td3.train_step(rb, rng);
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// A TD3 learner with the reference learning rates and hyper-parameters.
fn learner<A: Actor>(
    actor: A,
    critic: TwinCritic,
    target: Target<A>,
    bounds: (&[f32], &[f32]),
    threads: usize,
) -> Td3<A> {
    let config = Td3Config {
        hyper: Hyper::default(),
        actor_lr: 3e-4,
        critic_lr: 3e-4,
        threads,
    };
    Td3::new(actor, critic, target, bounds, &config).expect("valid action bounds")
}

/// One table row: time, dense-equivalent GFLOP and the rate they imply.
/// One table row; `flops` NaN (not counted, e.g. for the baselines' presets) prints as –.
fn report(shape: &str, method: &str, ms: f64, flops: f64) {
    if flops.is_nan() {
        println!("| {shape} | {method} | {ms:.2} | – | – |");
        return;
    }
    println!(
        "| {shape} | {method} | {ms:.2} | {:.3} | {:.1} |",
        flops / 1e9,
        flops / ms / 1e6
    );
}

fn mlp_flops(sizes: &[usize], rows: usize) -> f64 {
    sizes
        .windows(2)
        .map(|w| 2.0 * (rows * w[0] * w[1]) as f64)
        .sum()
}

fn main() {
    println!("{}", machine::describe());
    // cargo bench appends `--bench`; only the positional arguments count.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let threads: usize = args.first().and_then(|s| s.parse().ok()).unwrap_or(2);
    let kernel = match args.get(1).map(String::as_str) {
        None | Some("auto") => SpikeProducts::Auto,
        Some("event") => SpikeProducts::Event,
        Some("dense") => SpikeProducts::Dense,
        Some(other) => panic!("unknown spike kernel {other:?}: event, dense or auto"),
    };
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .ok();
    println!("threads: {threads}; batch {N}; spike products {kernel:?}");
    println!("| shape | method | ms / update | GFLOP / update | GFLOP/s |");
    println!("|---|---|---|---|---|");
    for (name, obs, act) in [("Hopper", 11usize, 3usize), ("Ant", 27, 8)] {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let rb = replay(obs, act, &mut rng);
        let (low, high) = (vec![-1.0f32; act], vec![1.0f32; act]);
        let bounds = TanhScale::from_bounds(&low, &high).unwrap();
        let critic = || {
            TwinCritic::new(obs, act, &TD3_HIDDEN, N, &mut ChaCha8Rng::seed_from_u64(1)).unwrap()
        };
        let snn_of = |config: SpikingConfig| {
            let mut a = SpikingActor::new(
                obs,
                bounds.clone(),
                config,
                N,
                &mut ChaCha8Rng::seed_from_u64(2),
            )
            .unwrap();
            // Freshly initialised layers barely fire; trained actors fire 20-50 % (IDP: 0.22,
            // 0.25, 0.50). Scaled weights and biases give the products a trained actor's load.
            for l in a.layers().to_vec() {
                a.params.values[l.weight.clone()]
                    .iter_mut()
                    .for_each(|w| *w *= 2.0);
                a.params.values[l.bias.clone()]
                    .iter_mut()
                    .for_each(|b| *b += 0.15);
            }
            a.set_spike_products(kernel);
            a
        };
        let snn = || snn_of(SpikingConfig::reference(NeuronKind::Lif));
        let proxy = |lr: f32, k: usize| {
            let net = MlpActor::new(
                obs,
                &PROXY_HIDDEN,
                bounds.clone(),
                N,
                &mut ChaCha8Rng::seed_from_u64(3),
            )
            .unwrap();
            Target::Proxy(Box::new(Proxy::new(net, lr, k, ProxyLoss::Mean)))
        };
        // FLOPs per update (matrix products only): critic fwd+bwd for two nets and the target
        // critic forward; actor and proxy as below; the actor step counts half (d = 2).
        let critic_sizes = [obs + act, 256, 256, 1];
        let critic_f = 2.0 * 3.0 * mlp_flops(&critic_sizes, N) + 2.0 * mlp_flops(&critic_sizes, N);
        let mut s = snn();
        let probe: Vec<f32> = (0..N * obs).map(|_| rng.random_range(-2.0..2.0)).collect();
        s.forward(&GemmEngine::rayon(threads), &probe);
        println!("{name}: LIF firing per layer {:.2?}", s.firing_rates());
        let snn_fwd = s.forward_flops(N) as f64;
        let snn_step = snn_fwd + s.backward_flops(N) as f64 + 3.0 * mlp_flops(&critic_sizes, N);
        let proxy_sizes = [obs, PROXY_HIDDEN[0], PROXY_HIDDEN[1], act];
        let proxy_step = 3.0 * mlp_flops(&proxy_sizes, N);
        let ann_sizes = [obs, 256, 256, act];
        for k in [3usize, 1] {
            let target = proxy(1e-3, k);
            let mut td3 = learner(snn(), critic(), target, (&low, &high), threads);
            let ms = median_ms(&mut td3, &rb, &mut rng, 20);
            let flops = k as f64 * (snn_fwd + proxy_step)
                + mlp_flops(&proxy_sizes, N)
                + critic_f
                + 0.5 * snn_step;
            report(name, &format!("PT-LIF K={k}"), ms, flops);
        }
        {
            let target = Target::Polyak(snn());
            let mut td3 = learner(snn(), critic(), target, (&low, &high), threads);
            let ms = median_ms(&mut td3, &rb, &mut rng, 20);
            let flops = snn_fwd + critic_f + 0.5 * snn_step;
            report(name, "vanilla LIF", ms, flops);
        }
        {
            let ann = || {
                MlpActor::new(
                    obs,
                    &TD3_HIDDEN,
                    bounds.clone(),
                    N,
                    &mut ChaCha8Rng::seed_from_u64(4),
                )
                .unwrap()
            };
            let mut td3 = learner(
                ann(),
                critic(),
                Target::Polyak(ann()),
                (&low, &high),
                threads,
            );
            let ms = median_ms(&mut td3, &rb, &mut rng, 40);
            let flops = mlp_flops(&ann_sizes, N)
                + critic_f
                + 0.5 * (3.0 * mlp_flops(&ann_sizes, N) + 3.0 * mlp_flops(&critic_sizes, N));
            report(name, "ANN TD3", ms, flops);
        }
        // The published baselines' presets, Polyak (their own) and proxy target (K = 3).
        let mdc = SpikingConfig {
            neuron: snn_core::NeuronParams {
                dn_theta_u_sign: DnThetaUSign::Minus,
                ..snn_core::NeuronParams::reference(NeuronKind::Dn)
            },
            encoder: Encoder::Current,
            ..SpikingConfig::reference(NeuronKind::Dn)
        };
        let ilc = SpikingConfig {
            decoder: Decoder::LastMem,
            intra: IntraConnections::Full,
            ..SpikingConfig::reference(NeuronKind::Clif)
        };
        for (preset, config) in [("MDC-SAN", mdc), ("ILC-SAN", ilc)] {
            let target = Target::Polyak(snn_of(config.clone()));
            let mut td3 = learner(
                snn_of(config.clone()),
                critic(),
                target,
                (&low, &high),
                threads,
            );
            let ms = median_ms(&mut td3, &rb, &mut rng, 20);
            report(name, &format!("{preset}, Polyak"), ms, f64::NAN);
            let target = proxy(3e-3, 3);
            let mut td3 = learner(snn_of(config), critic(), target, (&low, &high), threads);
            let ms = median_ms(&mut td3, &rb, &mut rng, 20);
            report(name, &format!("PT-{preset} K=3"), ms, f64::NAN);
        }
    }
}
