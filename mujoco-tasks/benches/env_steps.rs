//! Env steps per second on one thread: random uniform actions in the action bounds, reset on
//! terminated or truncated, the same protocol as `tools/conformance/run.sh --timing`.
//!
//! `cargo bench -p mujoco-tasks --bench env_steps [-- --steps N] [--env NAME]` (default 20000
//! steps, best of 3, all five envs).
//! Rates are given per wall second and per CPU second of this process; on a shared machine the
//! CPU-time figure is the steadier one.

#[path = "../../tools/bench/machine.rs"]
mod machine;

use std::time::Instant;

use mujoco_tasks::{self as env, Env};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// CPU seconds used by this process so far.
fn cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec for clock_gettime to fill.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_PROCESS_CPUTIME_ID) failed");
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// (steps per wall second, steps per CPU second) of one run.
fn rate(env: &mut dyn Env, steps: usize, seed: u64) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let mut action = vec![0.0f32; env.action_dim()];
    env.reset(Some(seed));
    let (wall, cpu) = (Instant::now(), cpu_seconds());
    for _ in 0..steps {
        for ((a, &l), &h) in action.iter_mut().zip(&low).zip(&high) {
            *a = rng.random_range(l..h);
        }
        if env
            .step(&action)
            .expect("actions are finite and of the right length")
            .done()
        {
            env.reset(None);
        }
    }
    let n = steps as f64;
    (n / wall.elapsed().as_secs_f64(), n / (cpu_seconds() - cpu))
}

fn main() {
    println!("{}", machine::describe());
    // `cargo bench` appends `--bench`; only `--steps N` and `--env NAME` are ours.
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
    };
    let steps = value("--steps").map_or(20_000, |s| s.parse().expect("--steps takes a number"));
    let only = value("--env");
    println!("host-trainer env: steps per second, one thread, random actions, resets included,");
    println!("{steps} steps, best of 3");
    println!("| env | steps/s (wall) | steps/s (CPU time) |");
    println!("|---|---|---|");
    for name in env::ENV_NAMES
        .into_iter()
        .filter(|n| only.is_none_or(|o| o == n))
    {
        let mut env = env::make(name).expect("every listed name exists");
        let (mut wall, mut cpu) = (0.0f64, 0.0f64);
        for rep in 0..3 {
            let (w, c) = rate(env.as_mut(), steps, rep);
            (wall, cpu) = (wall.max(w), cpu.max(c));
        }
        println!("| {name} | {wall:.0} | {cpu:.0} |");
    }
}
