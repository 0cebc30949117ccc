//! One inference's host time, dense vs event-driven, for Hopper- and Ant-shaped actors.
//!
//! `cargo bench -p snn-core --bench inference` prints µs per inference, the event/dense ratio
//! measured in the same process, firing rates and the model sizes.

#[path = "../../tools/bench/machine.rs"]
mod machine;

#[path = "../tests/common/mod.rs"]
mod common;

use common::{random_obs, random_spec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use snn_core::network::Numeric;
use snn_core::{
    Actor, AlignedBuf, Counters, F32Path, FixedPath, NeuronKind, Propagation, Q16, WeightFormat,
    Workspace,
};
use std::hint::black_box;
use std::time::Instant;

const STATE: usize = 4096;
const WIDTH: usize = 512;

/// Median µs per inference over `reps` rounds of all `obs`.
fn time<N: Numeric>(actor: &Actor<'_, '_, N>, obs: &[Vec<N::S>], act: usize) -> (f64, Counters) {
    let mut ws = Box::new(Workspace::<N, STATE, WIDTH>::new());
    let mut a = vec![N::S::default(); act];
    let mut c = Counters::default();
    let mut samples = Vec::new();
    for _ in 0..15 {
        let t0 = Instant::now();
        for o in obs {
            actor.infer(&mut ws, black_box(o), &mut a, &mut c).unwrap();
            black_box(&a);
        }
        samples.push(t0.elapsed().as_secs_f64() * 1e6 / obs.len() as f64);
    }
    samples.sort_by(f64::total_cmp);
    (samples[samples.len() / 2], c)
}

fn main() {
    println!("{}", machine::describe());
    println!(
        "| shape | neuron | path | weights | firing enc/h1/h2/out | dense µs | event µs | dense/event | file bytes |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, obs_dim, act) in [("Hopper 11-256-256-3", 11, 3), ("Ant 27-256-256-8", 27, 8)] {
        for kind in [NeuronKind::Lif, NeuronKind::Dn] {
            let spec = random_spec(
                1,
                kind,
                obs_dim,
                act,
                &[256, 256],
                if kind == NeuronKind::Dn { 1.0 } else { 1.4 },
            );
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            let obs: Vec<Vec<f32>> = (0..64).map(|_| random_obs(&mut rng, obs_dim)).collect();
            let obs_q: Vec<Vec<Q16>> = obs
                .iter()
                .map(|o| o.iter().map(|&x| Q16::from_num(x)).collect())
                .collect();
            for format in [WeightFormat::F32, WeightFormat::I16, WeightFormat::I8] {
                let bytes = spec.to_bytes(format).unwrap();
                let buf = AlignedBuf::new(&bytes);
                let m = buf.model().unwrap();
                let rows: Vec<(&str, f64, f64, Counters)> = if format == WeightFormat::F32 {
                    let ev = Actor::<F32Path>::new(&m).unwrap();
                    let (te, c) = time(&ev, &obs, act);
                    let (td, _) = time(&ev.clone().with_kernel(Propagation::Dense), &obs, act);
                    vec![("f32", td, te, c)]
                } else {
                    let ev = Actor::<FixedPath>::new(&m).unwrap();
                    let (te, c) = time(&ev, &obs_q, act);
                    let (td, _) = time(&ev.clone().with_kernel(Propagation::Dense), &obs_q, act);
                    vec![("fixed", td, te, c)]
                };
                for (path, td, te, c) in rows {
                    let rates: Vec<String> = (0..c.populations)
                        .map(|p| format!("{:.2}", c.firing_rate(p)))
                        .collect();
                    println!(
                        "| {name} | {kind:?} | {path} | {format:?} | {} | {td:.1} | {te:.1} | {:.2}x | {} |",
                        rates.join("/"),
                        td / te,
                        bytes.len()
                    );
                }
            }
        }
    }
}
