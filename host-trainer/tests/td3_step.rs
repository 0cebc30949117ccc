//! `Td3::train_step` against a reference assembled here from the networks' forward passes: the
//! target y (clipped double Q, not_done), the clipped smoothing noise, the policy delay d, the K
//! fresh proxy minibatches (critic and actor reuse the last), and no Polyak update of the proxy.

use host_trainer::nn::{GemmEngine, MlpActor, TanhScale, TwinCritic};
use host_trainer::replay_buffer::{Batch, ReplayBuffer};
use host_trainer::td3::{Hyper, Proxy, ProxyLoss, Target, Td3, Td3Config};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const OBS: usize = 3;
const ROWS: usize = 8;
const LOW: [f32; 2] = [-1.0, -2.0];
const HIGH: [f32; 2] = [1.0, 2.0];
const G: GemmEngine = GemmEngine::SEQUENTIAL;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn bounds() -> TanhScale {
    TanhScale::from_bounds(&LOW, &HIGH).unwrap()
}

fn actor(seed: u64) -> MlpActor {
    MlpActor::new(OBS, &[16], bounds(), ROWS, &mut rng(seed)).unwrap()
}

/// A learner on tiny networks; `proxy_iters` = Some(K) uses the proxy target, None a Polyak copy.
fn learner(proxy_iters: Option<usize>, hyper: Hyper) -> Td3<MlpActor> {
    let online = actor(1);
    let critic = TwinCritic::new(OBS, LOW.len(), &[16, 16], ROWS, &mut rng(2)).unwrap();
    let target = match proxy_iters {
        Some(k) => Target::Proxy(Box::new(Proxy::new(actor(3), 1e-2, k, ProxyLoss::Mean))),
        // A target that differs from the online actor, so the test can tell them apart.
        None => Target::Polyak(actor(4)),
    };
    let config = Td3Config {
        hyper,
        actor_lr: 1e-2,
        critic_lr: 1e-2,
        threads: 1,
    };
    let mut td3 = Td3::new(online, critic, target, (&LOW, &HIGH), &config).unwrap();
    // Target critics that differ from the online ones, as after some training.
    let mut r = rng(5);
    for p in &mut td3.critic_target.params.values {
        *p += r.random_range(-0.1..0.1);
    }
    td3
}

/// Transitions with large rewards and every third one terminal.
fn replay() -> ReplayBuffer {
    let mut r = rng(6);
    let mut rb = ReplayBuffer::new(64, OBS, LOW.len());
    for i in 0..40 {
        let o: Vec<f32> = (0..OBS).map(|_| r.random_range(-1.0..1.0)).collect();
        let a: Vec<f32> = (0..LOW.len())
            .map(|d| r.random_range(LOW[d]..HIGH[d]))
            .collect();
        let n: Vec<f32> = (0..OBS).map(|_| r.random_range(-1.0..1.0)).collect();
        rb.push(&o, &a, r.random_range(-5.0..5.0), &n, i % 3 == 0);
    }
    rb
}

/// Ways of getting TD3 wrong, to show the reference tells them apart from the right one.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Variant {
    Correct,
    /// Smoothing noise not clipped to ±c.
    UnclippedNoise,
    /// max(Q1', Q2') instead of the min (no clipped double Q).
    MaxQ,
    /// Bootstrapping through terminal transitions.
    IgnoreNotDone,
    /// Critic on the first of the K proxy minibatches instead of the last.
    FirstBatch,
}

/// Q1 and Q2 of `critic` on (obs, act), through its forward passes.
fn q_pair(critic: &TwinCritic, obs: &[f32], act: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let mut c = critic.clone();
    c.min_q(&G, obs, act);
    let [q1, q2] = c.nets();
    (q1.output().to_vec(), q2.output().to_vec())
}

/// The critic loss of one train step as TD3 / PT-TD3 define it, from the learner's state before
/// the step and a copy of the generator; also returns the proxy after its K regression steps.
fn reference(
    td3: &Td3<MlpActor>,
    rb: &ReplayBuffer,
    rng: &mut ChaCha8Rng,
    variant: Variant,
) -> (f32, Option<MlpActor>) {
    let h = td3.hyper;
    let act = LOW.len();
    let mut batches = Vec::new();
    let sample = |rng: &mut ChaCha8Rng| {
        let mut b = Batch::new(ROWS, OBS, act);
        rb.sample(rng, &mut b);
        b
    };
    let mut online = td3.actor.clone();
    let (mut b, proxy) = match &td3.target {
        Target::Proxy(p) => {
            let mut proxy = p.clone();
            for _ in 0..p.iters {
                let b = sample(rng);
                let want = online.forward(&G, &b.obs).to_vec();
                let mut adam = proxy.adam.clone();
                proxy
                    .net
                    .regression_step(&G, &b.obs, &want, want.len(), &mut adam);
                proxy.adam = adam;
                batches.push(b);
            }
            (batches.pop().unwrap(), Some(proxy.net))
        }
        Target::Polyak(_) => (sample(rng), None),
    };
    if variant == Variant::FirstBatch {
        assert!(!batches.is_empty(), "FirstBatch needs K > 1");
        b = batches.swap_remove(0);
    }
    let mut next = match (&td3.target, &proxy) {
        (Target::Proxy(_), Some(net)) => net.clone().forward(&G, &b.next_obs).to_vec(),
        (Target::Polyak(t), _) => t.clone().forward(&G, &b.next_obs).to_vec(),
        _ => unreachable!(),
    };
    for (i, a) in next.iter_mut().enumerate() {
        let d = i % act;
        let m = (HIGH[d] - LOW[d]) / 2.0;
        let eps: f32 = StandardNormal.sample(rng);
        let raw = eps * h.policy_noise * m;
        let noise = match variant {
            Variant::UnclippedNoise => raw,
            _ => raw.clamp(-h.noise_clip * m, h.noise_clip * m),
        };
        *a = (*a + noise).clamp(LOW[d], HIGH[d]);
    }
    let (q1n, q2n) = q_pair(&td3.critic_target, &b.next_obs, &next);
    let y: Vec<f32> = (0..ROWS)
        .map(|i| {
            let q = match variant {
                Variant::MaxQ => q1n[i].max(q2n[i]),
                _ => q1n[i].min(q2n[i]),
            };
            let nd = match variant {
                Variant::IgnoreNotDone => 1.0,
                _ => b.not_done[i],
            };
            b.reward[i] + nd * h.gamma * q
        })
        .collect();
    let (q1, q2) = q_pair(&td3.critic, &b.obs, &b.action);
    let mse = |q: &[f32]| {
        q.iter()
            .zip(&y)
            .map(|(q, y)| (q - y) * (q - y))
            .sum::<f32>()
            / ROWS as f32
    };
    (mse(&q1) + mse(&q2), proxy)
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-5 * (1.0 + a.abs().max(b.abs()))
}

fn check_target(proxy_iters: Option<usize>, variants: &[Variant]) {
    // Large smoothing noise, so that the clip matters in nearly every entry.
    let hyper = Hyper {
        policy_noise: 2.0,
        noise_clip: 0.5,
        batch_size: ROWS,
        ..Hyper::default()
    };
    let rb = replay();
    let mut td3 = learner(proxy_iters, hyper);
    let mut r = rng(7);
    let (want, _) = reference(&td3, &rb, &mut r.clone(), Variant::Correct);
    let got = td3.train_step(&rb, &mut r).critic_loss;
    assert!(close(got, want), "critic loss {got} vs reference {want}");
    let fresh = learner(proxy_iters, hyper);
    for &v in variants {
        let (wrong, _) = reference(&fresh, &rb, &mut rng(7), v);
        assert!(
            !close(wrong, want),
            "{v:?} gives the same loss {wrong}: the check could not see that mistake"
        );
    }
}

#[test]
fn critic_target_is_clipped_double_q_with_not_done_and_clipped_noise() {
    check_target(
        None,
        &[
            Variant::UnclippedNoise,
            Variant::MaxQ,
            Variant::IgnoreNotDone,
        ],
    );
}

#[test]
fn proxy_target_takes_k_fresh_batches_and_the_critic_the_last() {
    check_target(
        Some(3),
        &[
            Variant::UnclippedNoise,
            Variant::MaxQ,
            Variant::IgnoreNotDone,
            Variant::FirstBatch,
        ],
    );
    // The proxy took K Adam steps, one per fresh batch, and nothing else moved it.
    let hyper = Hyper {
        batch_size: ROWS,
        policy_freq: 1,
        ..Hyper::default()
    };
    let rb = replay();
    let mut td3 = learner(Some(3), hyper);
    let mut r = rng(8);
    let (_, want) = reference(&td3, &rb, &mut r.clone(), Variant::Correct);
    let stats = td3.train_step(&rb, &mut r);
    assert!(
        stats.actor_loss.is_some(),
        "d = 1 updates the actor every step"
    );
    let Target::Proxy(p) = &td3.target else {
        unreachable!()
    };
    assert_eq!(p.adam.steps(), 3, "K = 3 proxy steps");
    assert_eq!(
        p.net.params.values,
        want.unwrap().params.values,
        "the proxy is the K-step regression, with no Polyak update toward the actor"
    );
}

#[test]
fn actor_and_targets_move_every_d_steps_and_targets_by_tau() {
    let hyper = Hyper {
        batch_size: ROWS,
        policy_freq: 3,
        tau: 0.25,
        ..Hyper::default()
    };
    let rb = replay();
    let mut td3 = learner(None, hyper);
    let mut r = rng(9);
    for it in 1..=6u64 {
        let (actor0, critic_t0) = (
            td3.actor.params.values.clone(),
            td3.critic_target.params.values.clone(),
        );
        let Target::Polyak(t) = &td3.target else {
            unreachable!()
        };
        let actor_t0 = t.params.values.clone();
        let critic0 = td3.critic.params.values.clone();
        let stats = td3.train_step(&rb, &mut r);
        assert_ne!(
            td3.critic.params.values, critic0,
            "step {it}: critic updates every step"
        );
        let Target::Polyak(t) = &td3.target else {
            unreachable!()
        };
        if it % 3 != 0 {
            assert!(stats.actor_loss.is_none(), "step {it}: no actor update");
            assert_eq!(td3.actor.params.values, actor0, "step {it}: actor moved");
            assert_eq!(td3.critic_target.params.values, critic_t0);
            assert_eq!(t.params.values, actor_t0);
            continue;
        }
        assert!(stats.actor_loss.is_some(), "step {it}: actor update");
        assert_ne!(td3.actor.params.values, actor0);
        let polyak = |old: &[f32], new: &[f32]| -> Vec<f32> {
            old.iter()
                .zip(new)
                .map(|(&o, &n)| 0.25 * n + 0.75 * o)
                .collect()
        };
        assert_eq!(
            td3.critic_target.params.values,
            polyak(&critic_t0, &td3.critic.params.values),
            "step {it}: target critics = τ·online + (1 − τ)·target"
        );
        assert_eq!(
            t.params.values,
            polyak(&actor_t0, &td3.actor.params.values),
            "step {it}: target actor = τ·online + (1 − τ)·target"
        );
    }
}

#[test]
fn an_actor_update_keeps_every_encoder_width_exportable() {
    use host_trainer::spiking::{EXPORTED_MIN_ENC_SIGMA, SpikingActor, SpikingConfig};
    use snn_core::NeuronKind;
    let hyper = Hyper {
        batch_size: ROWS,
        policy_freq: 1,
        ..Hyper::default()
    };
    let spiking = |seed| {
        let cfg = SpikingConfig::reference(NeuronKind::Lif);
        SpikingActor::new(OBS, bounds(), cfg, ROWS, &mut rng(seed)).unwrap()
    };
    let mut online = spiking(1);
    let (_, sigma) = online.encoder_ranges();
    // Widths an optimiser step drove to the edge of (or through) zero.
    online.params.values[sigma.start] = 1e-6;
    online.params.values[sigma.start + 1] = -3e-5;
    let critic = TwinCritic::new(OBS, LOW.len(), &[16, 16], ROWS, &mut rng(2)).unwrap();
    let config = Td3Config {
        hyper,
        actor_lr: 1e-3,
        critic_lr: 1e-3,
        threads: 1,
    };
    let mut td3 = Td3::new(
        online,
        critic,
        Target::Polyak(spiking(4)),
        (&LOW, &HIGH),
        &config,
    )
    .unwrap();
    let before = td3.actor.params.values[sigma.clone()].to_vec();
    td3.train_step(&replay(), &mut rng(9));
    let after = &td3.actor.params.values[sigma.clone()];
    assert!(
        after.iter().all(|s| s.abs() >= EXPORTED_MIN_ENC_SIGMA),
        "a width below the floor after the step: {after:?}"
    );
    assert_eq!(after[0], EXPORTED_MIN_ENC_SIGMA);
    assert_eq!(after[1], -EXPORTED_MIN_ENC_SIGMA, "the sign is kept");
    assert_ne!(&after[2..], &before[2..], "the other widths train freely");
    assert!(
        after[2..]
            .iter()
            .zip(&before[2..])
            .all(|(a, b)| (a - b).abs() < 1e-2),
        "one Adam step moves a width by about the learning rate"
    );
}
