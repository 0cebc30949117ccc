//! Milliseconds per dense training step (twin critics, ANN actor, proxy, a whole ANN TD3 update) at
//! batch 256 on one core versus both, with FLOP counts and the share of the measured FMA peak.
//! Run: `cargo bench -p host-trainer --bench nn_step`.
//!
//! The machine is shared with builds, so each figure is the best of several rounds of medians, with the
//! one-core and two-core variants interleaved so both see the same background load.

#[path = "../../tools/bench/machine.rs"]
mod machine;

use std::hint::black_box;
use std::time::Instant;

use host_trainer::nn::{
    Adam, Dims, Gemm, GemmEngine, MatRef, MlpActor, PROXY_HIDDEN, TD3_HIDDEN, TanhScale, TwinCritic,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const BATCH: usize = 256;
const ROUNDS: usize = 5;
const RUNS: usize = 20;

/// Median wall time of `runs` calls of `f`, in ms, after two warm-up calls.
fn median_ms(f: &mut dyn FnMut(), runs: usize) -> f64 {
    f();
    f();
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

/// FP32 FMA throughput of one core in GFLOP/s with 256-bit (`wide = false`) or 512-bit vectors.
#[cfg(target_arch = "x86_64")]
fn fma_peak_one_core(wide: bool) -> Option<f64> {
    use std::arch::x86_64::*;
    /// Twelve independent accumulators cover FMA latency × ports on current x86 cores.
    #[target_feature(enable = "avx2,fma")]
    fn fma256(n: usize) -> f32 {
        let (a, b) = (
            _mm256_set1_ps(black_box(0.999_999)),
            _mm256_set1_ps(black_box(1e-7)),
        );
        let mut acc = [_mm256_setzero_ps(); 12];
        for _ in 0..n {
            acc.iter_mut().for_each(|x| *x = _mm256_fmadd_ps(*x, a, b));
        }
        let mut out = [0.0f32; 8];
        let s = acc
            .iter()
            .fold(_mm256_setzero_ps(), |s, &x| _mm256_add_ps(s, x));
        // SAFETY: `out` holds 8 f32, the width of one unaligned store.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), s) };
        out.iter().sum()
    }
    #[target_feature(enable = "avx512f")]
    fn fma512(n: usize) -> f32 {
        let (a, b) = (
            _mm512_set1_ps(black_box(0.999_999)),
            _mm512_set1_ps(black_box(1e-7)),
        );
        let mut acc = [_mm512_setzero_ps(); 12];
        for _ in 0..n {
            acc.iter_mut().for_each(|x| *x = _mm512_fmadd_ps(*x, a, b));
        }
        _mm512_reduce_add_ps(
            acc.iter()
                .fold(_mm512_setzero_ps(), |s, &x| _mm512_add_ps(s, x)),
        )
    }
    let n = 20_000_000;
    let (supported, lanes) = if wide {
        (is_x86_feature_detected!("avx512f"), 16.0)
    } else {
        (
            is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            8.0,
        )
    };
    if !supported {
        return None;
    }
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let start = Instant::now();
        // SAFETY: the required CPU features were detected above.
        black_box(unsafe { if wide { fma512(n) } else { fma256(n) } });
        best = best.min(start.elapsed().as_secs_f64());
    }
    Some(12.0 * lanes * 2.0 * n as f64 / best / 1e9)
}

#[cfg(not(target_arch = "x86_64"))]
fn fma_peak_one_core(_wide: bool) -> Option<f64> {
    None
}

fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

/// A batch of transitions with random contents; the arithmetic does not depend on the values.
struct Batch {
    obs: Vec<f32>,
    act: Vec<f32>,
    next_obs: Vec<f32>,
    noise: Vec<f32>,
    reward: Vec<f32>,
}

impl Batch {
    fn new(obs_dim: usize, act_dim: usize, rng: &mut ChaCha8Rng) -> Self {
        Self {
            obs: uniform(rng, BATCH * obs_dim, 2.0),
            act: uniform(rng, BATCH * act_dim, 1.0),
            next_obs: uniform(rng, BATCH * obs_dim, 2.0),
            noise: uniform(rng, BATCH * act_dim, 0.5),
            reward: uniform(rng, BATCH, 1.0),
        }
    }
}

/// ANN TD3 with sfujim's shapes: actor, twin critics, their targets and optimisers.
struct Td3 {
    actor: MlpActor,
    actor_target: MlpActor,
    critic: TwinCritic,
    critic_target: TwinCritic,
    actor_opt: Adam,
    critic_opt: Adam,
    batch: Batch,
    next_act: Vec<f32>,
    y: Vec<f32>,
    threads: usize,
}

impl Td3 {
    /// `two_cores` runs the critics concurrently and the actors data-parallel (one half-batch per core).
    fn new(obs_dim: usize, act_dim: usize, two_cores: bool) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let bounds = TanhScale::symmetric(1.0, act_dim).unwrap();
        let mut actor = MlpActor::new(obs_dim, &TD3_HIDDEN, bounds, BATCH, &mut rng).unwrap();
        let mut critic = TwinCritic::new(obs_dim, act_dim, &TD3_HIDDEN, BATCH, &mut rng).unwrap();
        critic.set_concurrent(two_cores);
        actor.set_data_parallel(two_cores);
        Self {
            actor_target: actor.clone(),
            critic_target: critic.clone(),
            actor_opt: Adam::new(actor.params.len(), 3e-4),
            critic_opt: Adam::new(critic.params.len(), 3e-4),
            actor,
            critic,
            batch: Batch::new(obs_dim, act_dim, &mut rng),
            next_act: vec![0.0; BATCH * act_dim],
            y: vec![0.0; BATCH],
            threads: if two_cores { 2 } else { 1 },
        }
    }

    /// Clipped double-Q target (target actor plus clipped noise, min of the target critics), then the
    /// critic step.
    fn critic_update(&mut self, g: &dyn Gemm, with_target: bool) {
        if with_target {
            let a = self.actor_target.forward(g, &self.batch.next_obs);
            for ((n, &a), &e) in self.next_act.iter_mut().zip(a).zip(&self.batch.noise) {
                *n = (a + e).clamp(-1.0, 1.0);
            }
            let q = self
                .critic_target
                .min_q(g, &self.batch.next_obs, &self.next_act);
            for ((y, &q), &r) in self.y.iter_mut().zip(q).zip(&self.batch.reward) {
                *y = r + 0.99 * q;
            }
        }
        black_box(
            self.critic
                .loss_backward(g, &self.batch.obs, &self.batch.act, &self.y),
        );
        self.critic_opt.step(&mut self.critic.params);
    }

    fn actor_update(&mut self, g: &dyn Gemm) {
        let a = self.actor.forward(g, &self.batch.obs);
        let (loss, d_act) = self.critic.actor_loss_grad(g, &self.batch.obs, a);
        black_box(loss);
        self.actor.backward(g, d_act);
        self.actor_opt
            .step_with(&mut self.actor.params, self.threads);
    }

    fn polyak(&mut self) {
        self.actor_target
            .params
            .polyak_from(&self.actor.params, 0.005);
        self.critic_target
            .params
            .polyak_from(&self.critic.params, 0.005);
    }

    /// Two full TD3 updates: two critic updates, one delayed actor update and one target update.
    fn two_updates(&mut self, g_critic: &dyn Gemm, g_actor: &dyn Gemm) {
        self.critic_update(g_critic, true);
        self.critic_update(g_critic, true);
        self.actor_update(g_actor);
        self.polyak();
    }

    fn critic_flops(&self, with_target: bool) -> u64 {
        let nets = self.critic.nets();
        let fwd: u64 = nets.iter().map(|q| q.forward_flops(BATCH)).sum();
        let bwd: u64 = nets
            .iter()
            .map(|q| q.backward_flops(BATCH, true, false))
            .sum();
        let target = if with_target {
            fwd + self.actor.mlp().forward_flops(BATCH)
        } else {
            0
        };
        fwd + bwd + target
    }

    fn actor_flops(&self) -> u64 {
        let (a, q1) = (self.actor.mlp(), &self.critic.nets()[0]);
        a.forward_flops(BATCH)
            + q1.forward_flops(BATCH)
            + q1.backward_flops(BATCH, false, true)
            + a.backward_flops(BATCH, true, false)
    }
}

/// The proxy actor's regression step onto fixed targets.
struct Proxy {
    proxy: MlpActor,
    opt: Adam,
    obs: Vec<f32>,
    target: Vec<f32>,
}

impl Proxy {
    fn new(obs_dim: usize, act_dim: usize, split: bool) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut proxy = MlpActor::new(
            obs_dim,
            &PROXY_HIDDEN,
            TanhScale::symmetric(1.0, act_dim).unwrap(),
            BATCH,
            &mut rng,
        )
        .unwrap();
        proxy.set_data_parallel(split);
        Self {
            opt: Adam::new(proxy.params.len(), 1e-3),
            proxy,
            obs: uniform(&mut rng, BATCH * obs_dim, 2.0),
            target: uniform(&mut rng, BATCH * act_dim, 0.9),
        }
    }

    fn step(&mut self, g: &dyn Gemm) {
        black_box(self.proxy.regression_step(
            g,
            &self.obs,
            &self.target,
            self.target.len(),
            &mut self.opt,
        ));
    }

    fn flops(&self) -> u64 {
        let p = self.proxy.mlp();
        p.forward_flops(BATCH) + p.backward_flops(BATCH, true, false)
    }
}

/// A labelled way of running one step (core count, threading strategy), owning its state.
type Variant = (&'static str, Box<dyn FnMut()>);

/// A step measured in several variants (core counts, threading strategies), each owning its state.
struct Case {
    name: String,
    flops: u64,
    variants: Vec<Variant>,
}

const SEQ: GemmEngine = GemmEngine::SEQUENTIAL;

/// A variant running `f` on its own freshly built TD3 state.
fn td3(o: usize, a: usize, two_cores: bool, f: impl Fn(&mut Td3) + 'static) -> Box<dyn FnMut()> {
    let mut t = Td3::new(o, a, two_cores);
    Box::new(move || f(&mut t))
}

fn proxy(o: usize, a: usize, split: bool, g: GemmEngine) -> Box<dyn FnMut()> {
    let mut p = Proxy::new(o, a, split);
    Box::new(move || p.step(&g))
}

/// Labels of the three ways to run a step: one core; one critic or half-batch per core with
/// single-threaded products; every product split over two threads.
const ONE: &str = "1 core";
const SPLIT: &str = "2 cores: join / half-batches";
const WIDE: &str = "2 cores: Rayon(2) products";

fn cases(env: &str, o: usize, a: usize) -> Vec<Case> {
    let w = GemmEngine::rayon(2);
    let probe = Td3::new(o, a, false);
    let td3_case = |name: &str, flops: u64, f: fn(&mut Td3, &dyn Gemm)| Case {
        name: format!("{env}: {name}"),
        flops,
        variants: vec![
            (ONE, td3(o, a, false, move |t| f(t, &SEQ))),
            (SPLIT, td3(o, a, true, move |t| f(t, &SEQ))),
            (WIDE, td3(o, a, false, move |t| f(t, &w))),
        ],
    };
    vec![
        td3_case("critic step, fixed y", probe.critic_flops(false), |t, g| {
            t.critic_update(g, false)
        }),
        td3_case(
            "critic update (target actor + target Q + step)",
            probe.critic_flops(true),
            |t, g| t.critic_update(g, true),
        ),
        td3_case("ANN actor step", probe.actor_flops(), |t, g| {
            t.actor_update(g)
        }),
        td3_case(
            "2 ANN TD3 updates (2 critic, 1 actor, 1 Polyak)",
            2 * probe.critic_flops(true) + probe.actor_flops(),
            |t, g| t.two_updates(g, g),
        ),
        Case {
            name: format!("{env}: proxy step 512x512 (K = 1)"),
            flops: Proxy::new(o, a, false).flops(),
            variants: vec![
                (ONE, proxy(o, a, false, SEQ)),
                (SPLIT, proxy(o, a, true, SEQ)),
                (WIDE, proxy(o, a, false, w)),
            ],
        },
    ]
}

/// GFLOP/s of the sequential kernel on a 1024³ product, the best case for any kernel.
fn large_gemm_rate() -> f64 {
    let n = 1024;
    let (x, mut c) = (vec![0.5f32; n * n], vec![0.0f32; n * n]);
    let dims = Dims { m: n, n, k: n };
    let mut f = || SEQ.gemm(dims, MatRef::n(&x), MatRef::n(&x), &mut c, 1.0, 0.0);
    let ms = (0..3)
        .map(|_| median_ms(&mut f, 5))
        .fold(f64::INFINITY, f64::min);
    2.0 * (n * n * n) as f64 / (ms * 1e6)
}

/// The 1-minute load average, to show how busy the shared machine was.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg").map_or("n/a".into(), |l| {
        l.split(' ').next().unwrap_or("n/a").to_string()
    })
}

fn main() {
    println!("{}", machine::describe());
    let rounds: usize = std::env::var("NN_BENCH_ROUNDS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(ROUNDS);
    let load_before = load_average();
    let mut all: Vec<Case> = [("Hopper", 11, 3), ("Ant", 27, 8)]
        .into_iter()
        .flat_map(|(e, o, a)| cases(e, o, a))
        .collect();
    let mut best: Vec<Vec<f64>> = all
        .iter()
        .map(|c| vec![f64::INFINITY; c.variants.len()])
        .collect();
    let (mut avx2, mut avx512, mut large) = (None::<f64>, None::<f64>, 0.0f64);
    // Background load only ever slows a run down, so the best over rounds spread through the whole
    // run estimates the unloaded figure; interleaving lets every variant meet the same load.
    for _ in 0..rounds {
        let best_of = |a: Option<f64>, b: Option<f64>| a.into_iter().chain(b).reduce(f64::max);
        avx2 = best_of(avx2, fma_peak_one_core(false));
        avx512 = best_of(avx512, fma_peak_one_core(true));
        large = large.max(large_gemm_rate());
        for (case, b) in all.iter_mut().zip(&mut best) {
            for (b, (_, f)) in b.iter_mut().zip(case.variants.iter_mut()) {
                *b = b.min(median_ms(f.as_mut(), RUNS));
            }
        }
    }
    // The `gemm` crate uses 512-bit kernels only with its `x86-v4` feature: judge by its speed which
    // peak applies.
    let peak = match (avx2, avx512) {
        (Some(p2), Some(p5)) if large > 1.05 * p2 => p5,
        (Some(p2), _) => p2,
        _ => f64::NAN,
    };
    let show = |p: Option<f64>| p.map_or("n/a".to_string(), |p| format!("{p:.1}"));
    println!(
        "Batch {BATCH}; best of {rounds} rounds of the median of {RUNS} runs; FLOPs count matrix products only."
    );
    println!(
        "Load average {load_before} before, {} after.",
        load_average()
    );
    println!(
        "Measured FP32 FMA peak of one core: {} GFLOP/s with AVX2, {} with AVX-512.",
        show(avx2),
        show(avx512)
    );
    println!(
        "Sequential kernel on 1024^3: {large:.1} GFLOP/s; share of peak is against {peak:.1} GFLOP/s per core."
    );
    println!("Cells: ms (GFLOP/s, % of the peak of the cores used).\n");
    println!("| step | MFLOP | {ONE} | {SPLIT} | {WIDE} |");
    println!("|---|---|---|---|---|");
    for (case, b) in all.iter().zip(&best) {
        let cells: Vec<String> = case
            .variants
            .iter()
            .zip(b)
            .map(|((label, _), &ms)| {
                let gflops = case.flops as f64 / (ms * 1e6);
                let cores = if *label == ONE { 1.0 } else { 2.0 };
                format!(
                    "{ms:.2} ({gflops:.0}, {:.0} %)",
                    100.0 * gflops / (cores * peak)
                )
            })
            .collect();
        println!(
            "| {} | {:.1} | {} |",
            case.name,
            case.flops as f64 / 1e6,
            cells.join(" | ")
        );
    }
}
