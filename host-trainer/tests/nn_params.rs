//! Adam against hand-computed steps, Polyak averaging and copy, initialisation, determinism and
//! configuration errors.

use host_trainer::nn::{
    Adam, GemmEngine, Head, Init, Mlp, MlpActor, NnError, PROXY_HIDDEN, ParamBuf, ParamLayout,
    TD3_HIDDEN, TanhScale, TwinCritic,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const G: GemmEngine = GemmEngine::SEQUENTIAL;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn buf(values: Vec<f32>) -> ParamBuf {
    ParamBuf {
        grads: vec![0.0; values.len()],
        values,
    }
}

/// Three Adam steps (lr 0.1, β 0.9/0.999, eps 1e-8) on gradients 0.5, -1, 2 (first parameter) and
/// -0.1, 0.2, 0.3 (second), worked out by hand with torch's formulas:
///
/// first parameter, p0 = 1:
/// - t=1: m = 0.1·0.5 = 0.05, v = 0.001·0.25 = 0.00025; m̂ = 0.05/0.1 = 0.5, v̂ = 0.00025/0.001 = 0.25;
///   p = 1 - 0.1·0.5/(0.5 + 1e-8) = 0.900000002
/// - t=2: m = 0.045 - 0.1 = -0.055, v = 0.00024975 + 0.001 = 0.00124975; m̂ = -0.055/0.19,
///   v̂ = 0.00124975/0.001999 = 0.6251876; p = 0.9 + 0.1·0.2894737/0.7906881 = 0.936610354
/// - t=3: m = -0.0495 + 0.2 = 0.1505, v = 0.00124850025 + 0.004 = 0.00524850025; m̂ = 0.1505/0.271 = 0.5553506,
///   v̂ = 0.00524850025/0.002997001 = 1.7512508; p = 0.936610354 - 0.1·0.5553506/1.3233483 = 0.894644793
///
/// second parameter, p0 = -2: the same arithmetic gives -1.90000001, -1.93661036, -2.00474627.
#[test]
fn adam_matches_three_hand_computed_steps() {
    let mut p = buf(vec![1.0, -2.0]);
    let mut adam = Adam::new(2, 0.1);
    let grads = [[0.5, -0.1], [-1.0, 0.2], [2.0, 0.3]];
    let want = [
        [0.900000002, -1.90000001],
        [0.936610354, -1.93661036],
        [0.894644793, -2.00474627],
    ];
    for (g, w) in grads.iter().zip(&want) {
        p.grads.copy_from_slice(g);
        adam.step(&mut p);
        for (got, want) in p.values.iter().zip(w) {
            // f32 holds these values to ~1e-7.
            assert!(
                (f64::from(*got) - want).abs() < 5e-7,
                "step {}: {got} vs {want}",
                adam.steps()
            );
        }
    }
    assert_eq!(adam.steps(), 3);
    assert_eq!(
        p.grads,
        vec![2.0, 0.3],
        "Adam must not modify the gradients"
    );
}

#[test]
fn adam_first_step_is_lr_times_sign_and_zero_gradient_does_not_move() {
    // Bias correction makes the first step lr·g/(|g| + eps) ≈ lr·sign(g), whatever the scale of g;
    // at |g| = 1e-3 the eps shortens it by 1e-5 relative (3e-9), more than f32 rounding (~3e-11).
    let mut p = buf(vec![0.0, 0.0, 0.0]);
    p.grads.copy_from_slice(&[1e-3, -50.0, 0.0]);
    let mut adam = Adam::new(3, 3e-4);
    adam.step(&mut p);
    let want0 = -3e-4 * 1e-3 / (1e-3 + 1e-8);
    let want1 = 3e-4 * 50.0 / (50.0 + 1e-8);
    assert!(
        (f64::from(p.values[0]) - want0).abs() < 5e-10,
        "{:?} vs {want0}",
        p.values
    );
    assert!(
        (f64::from(p.values[1]) - want1).abs() < 5e-10,
        "{:?} vs {want1}",
        p.values
    );
    assert_eq!(p.values[2], 0.0);
}

#[test]
fn adam_on_two_threads_is_bitwise_the_same() {
    let mut r = rng(23);
    let mut a = buf((0..1001).map(|_| r.random_range(-1.0..1.0)).collect());
    let mut b = a.clone();
    let (mut oa, mut ob) = (Adam::new(1001, 1e-3), Adam::new(1001, 1e-3));
    for _ in 0..3 {
        let g: Vec<f32> = (0..1001).map(|_| r.random_range(-1.0..1.0)).collect();
        a.grads.copy_from_slice(&g);
        b.grads.copy_from_slice(&g);
        oa.step(&mut a);
        ob.step_with(&mut b, 2);
    }
    assert_eq!(a, b);
}

#[test]
fn polyak_and_copy() {
    let online = buf(vec![3.0, -4.0, 8.0]);
    let mut target = buf(vec![1.0, 2.0, 0.0]);
    target.grads.copy_from_slice(&[7.0, 7.0, 7.0]);
    target.polyak_from(&online, 0.25);
    // 0.25·3 + 0.75·1, 0.25·(-4) + 0.75·2, 0.25·8 + 0.75·0: exact in binary.
    assert_eq!(target.values, vec![1.5, 0.5, 2.0]);
    target.polyak_from(&online, 0.0);
    assert_eq!(target.values, vec![1.5, 0.5, 2.0]);
    target.polyak_from(&online, 1.0);
    assert_eq!(target.values, online.values);
    let mut fresh = buf(vec![0.0; 3]);
    fresh.copy_from(&target);
    assert_eq!(fresh.values, online.values);
    assert_eq!(fresh.grads, vec![0.0; 3], "copy transfers values only");
    assert_eq!(
        target.grads,
        vec![7.0; 3],
        "Polyak must leave the gradients alone"
    );
}

#[test]
fn polyak_target_critic_converges_to_online() {
    let mut r = rng(21);
    let online = TwinCritic::new(11, 3, &TD3_HIDDEN, 4, &mut r).unwrap();
    let mut target = TwinCritic::new(11, 3, &TD3_HIDDEN, 4, &mut r).unwrap();
    let gap0: f32 = online
        .params
        .values
        .iter()
        .zip(&target.params.values)
        .map(|(a, b)| (a - b).abs())
        .sum();
    for _ in 0..100 {
        target.params.polyak_from(&online.params, 0.005);
    }
    let gap: f32 = online
        .params
        .values
        .iter()
        .zip(&target.params.values)
        .map(|(a, b)| (a - b).abs())
        .sum();
    // 100 steps shrink the distance by 0.995^100 = 0.6058.
    assert!(
        (gap / gap0 - 0.995f32.powi(100)).abs() < 1e-3,
        "{}",
        gap / gap0
    );
}

#[test]
fn init_is_torch_default_uniform_per_layer() {
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, &[14, 256, 256, 1], Head::Linear, 1).unwrap();
    let params = layout.init(&mut rng(22)).values;
    for l in mlp.layers() {
        let bound = 1.0 / (l.in_dim as f32).sqrt();
        for range in [l.weight.clone(), l.bias.clone()] {
            let block = &params[range];
            let max = block.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(max <= bound, "value {max} outside ±{bound}");
            if block.len() >= 256 {
                // The largest of n uniform draws is within bound·(1 - 5/n) with probability 1 - e^-10.
                assert!(
                    max > bound * (1.0 - 5.0 / block.len() as f32),
                    "{max} vs {bound}: not spread over the interval"
                );
                let mean = block.iter().sum::<f32>() / block.len() as f32;
                assert!(
                    mean.abs() < 5.0 * bound / (3.0 * block.len() as f32).sqrt(),
                    "mean {mean} off zero"
                );
            }
        }
    }
    let mut l = ParamLayout::new();
    l.alloc(3, Init::Constant(0.5));
    assert_eq!(l.init(&mut rng(0)).values, vec![0.5; 3]);
}

#[test]
fn same_seed_same_weights_and_outputs() {
    let bounds = TanhScale::symmetric(1.0, 3).unwrap();
    let obs: Vec<f32> = (0..8 * 11)
        .map(|i| ((i * 37 % 19) as f32 - 9.0) / 5.0)
        .collect();
    let mut a = MlpActor::new(11, &PROXY_HIDDEN, bounds.clone(), 8, &mut rng(5)).unwrap();
    let mut b = MlpActor::new(11, &PROXY_HIDDEN, bounds.clone(), 8, &mut rng(5)).unwrap();
    let c = MlpActor::new(11, &PROXY_HIDDEN, bounds, 8, &mut rng(6)).unwrap();
    assert_eq!(a.params.values, b.params.values);
    assert_ne!(a.params.values, c.params.values);
    assert_eq!(a.forward(&G, &obs), b.forward(&G, &obs));
}

/// What a short run produces: actor and critic parameters, and every loss.
type Run = (Vec<f32>, Vec<f32>, Vec<f32>);

/// A few TD3-shaped steps: critic loss + Adam, actor step through the critic, Polyak of the target.
/// `concurrent` runs the critics on two threads, `split` the actor's batch halves.
fn train(seed: u64, concurrent: bool, split: bool, kernel: GemmEngine) -> Run {
    let (obs_dim, act_dim, rows) = (11, 3, 32);
    let mut r = rng(seed);
    let mut actor = MlpActor::new(
        obs_dim,
        &TD3_HIDDEN,
        TanhScale::symmetric(1.0, act_dim).unwrap(),
        rows,
        &mut r,
    )
    .unwrap();
    let mut critic = TwinCritic::new(obs_dim, act_dim, &TD3_HIDDEN, rows, &mut r).unwrap();
    critic.set_concurrent(concurrent);
    actor.set_data_parallel(split);
    let mut target = critic.clone();
    let mut actor_opt = Adam::new(actor.params.len(), 3e-4);
    let mut critic_opt = Adam::new(critic.params.len(), 3e-4);
    let mut losses = Vec::new();
    for _ in 0..4 {
        let obs: Vec<f32> = (0..rows * obs_dim)
            .map(|_| r.random_range(-2.0..2.0))
            .collect();
        let act: Vec<f32> = (0..rows * act_dim)
            .map(|_| r.random_range(-1.0..1.0))
            .collect();
        let y: Vec<f32> = target
            .min_q(&kernel, &obs, &act)
            .iter()
            .map(|q| 1.0 + 0.99 * q)
            .collect();
        losses.push(critic.loss_backward(&kernel, &obs, &act, &y));
        critic_opt.step(&mut critic.params);
        let a = actor.forward(&kernel, &obs);
        let (loss, d_act) = critic.actor_loss_grad(&kernel, &obs, a);
        losses.push(loss);
        actor.backward(&kernel, d_act);
        actor_opt.step_with(&mut actor.params, if split { 2 } else { 1 });
        target.params.polyak_from(&critic.params, 0.005);
    }
    (actor.params.values, critic.params.values, losses)
}

#[test]
fn training_is_deterministic_and_independent_of_threading() {
    let reference = train(3, false, false, G);
    assert_eq!(
        reference,
        train(3, false, false, G),
        "same seed must give bitwise the same run"
    );
    assert_ne!(reference.0, train(4, false, false, G).0);
    // Threads split rows or columns of a product, never its contraction, so every sum keeps its order.
    assert_eq!(
        reference,
        train(3, true, false, G),
        "one critic per core must not change the arithmetic"
    );
    assert_eq!(
        reference,
        train(3, false, false, GemmEngine::rayon(2)),
        "Rayon(2) products must match"
    );
    // A data-parallel actor sums its weight gradients per half: deterministic, equal up to rounding.
    let split = train(3, true, true, G);
    assert_eq!(
        split,
        train(3, true, true, G),
        "data-parallel runs must repeat bitwise"
    );
    for (a, b) in reference
        .0
        .iter()
        .zip(&split.0)
        .chain(reference.2.iter().zip(&split.2))
    {
        assert!(
            (a - b).abs() <= 1e-5 * (1.0 + a.abs()),
            "split run drifted: {a} vs {b}"
        );
    }
}

#[test]
fn configuration_errors_are_reported() {
    let mut l = ParamLayout::new();
    assert_eq!(
        Mlp::new(&mut l, &[3], Head::Linear, 1).unwrap_err(),
        NnError::TooFewLayers(1)
    );
    assert_eq!(
        Mlp::new(&mut l, &[3, 0, 2], Head::Linear, 1).unwrap_err(),
        NnError::ZeroWidth { index: 1 }
    );
    assert_eq!(
        Mlp::new(&mut l, &[3, 2], Head::Linear, 0).unwrap_err(),
        NnError::ZeroRows
    );
    let head = Head::Tanh(TanhScale::symmetric(1.0, 3).unwrap());
    assert_eq!(
        Mlp::new(&mut l, &[3, 2], head, 1).unwrap_err(),
        NnError::HeadWidth { head: 3, output: 2 }
    );
    assert!(
        l.is_empty(),
        "failed constructions must not reserve parameters"
    );
    assert!(matches!(
        TanhScale::from_bounds(&[0.0], &[0.0]),
        Err(NnError::BadBounds { index: 0, .. })
    ));
    assert!(matches!(
        TanhScale::from_bounds(&[0.0], &[1.0, 2.0]),
        Err(NnError::BoundsLength { low: 1, high: 2 })
    ));
    assert!(matches!(
        TanhScale::symmetric(f32::NAN, 2),
        Err(NnError::BadBounds { .. })
    ));
    assert!(TanhScale::symmetric(1.0, 0).is_err());
}
