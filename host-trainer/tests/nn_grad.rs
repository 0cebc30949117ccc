//! Finite-difference gradient checks of every dense layer, whole MLPs, the twin critics and the
//! critic's action gradient.
//!
//! Method: each analytic gradient (f32, from the library) is compared with central differences of an
//! independent f64 reference implementation of the same function, evaluated at the same f32 parameters
//! and inputs. With h = 1e-5 the f64 differences are accurate to ~1e-9 relative (truncation h²·f''',
//! rounding 1e-16/h), so the comparison measures the f32 analytic gradient, whose rounding error is
//! ~1e-6 relative for sums of ≤ 256 terms. The tolerance (1e-3 relative + 1e-4 of the largest
//! component) leaves a 100x margin over that, yet a flipped sign (200 % error), a missing term or a 10 %
//! error in one component fails it, which `checker_detects_wrong_gradients` demonstrates.
//! ReLU networks are checked only at points whose pre-activations are at least 1e-3 away from the kink,
//! further than any perturbation can move them.

use host_trainer::nn::{
    Adam, GemmEngine, Head, Linear, Mlp, MlpActor, ParamLayout, TanhScale, TwinCritic,
    mse_backward, mse_loss, relu_backward, relu_forward,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const H: f64 = 1e-5;
const RTOL: f64 = 1e-3;
const ATOL: f64 = 1e-4;
/// Minimum distance of every ReLU pre-activation from 0 at a checked point.
const KINK_MARGIN: f64 = 1e-3;
const G: GemmEngine = GemmEngine::SEQUENTIAL;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

fn to64(x: &[f32]) -> Vec<f64> {
    x.iter().map(|&v| f64::from(v)).collect()
}

/// Central differences of `f` at `x`.
fn numeric_grad(f: impl Fn(&[f64]) -> f64, x: &[f64]) -> Vec<f64> {
    let mut p = x.to_vec();
    (0..x.len())
        .map(|i| {
            p[i] = x[i] + H;
            let up = f(&p);
            p[i] = x[i] - H;
            let down = f(&p);
            p[i] = x[i];
            (up - down) / (2.0 * H)
        })
        .collect()
}

/// Ok when every component satisfies `|a - n| <= RTOL·|n| + ATOL·max|n|`.
fn check_grad(name: &str, analytic: &[f32], numeric: &[f64]) -> Result<(), String> {
    assert_eq!(analytic.len(), numeric.len(), "{name}: lengths differ");
    let scale = numeric.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if scale == 0.0 {
        return Err(format!(
            "{name}: numeric gradient is identically zero, the check would be vacuous"
        ));
    }
    for (i, (&a, &n)) in analytic.iter().zip(numeric).enumerate() {
        let err = (f64::from(a) - n).abs();
        if err > RTOL * n.abs() + ATOL * scale {
            return Err(format!(
                "{name}[{i}]: analytic {a:e}, numeric {n:e}, |err| {err:e}, max |grad| {scale:e}"
            ));
        }
    }
    Ok(())
}

fn assert_grad(name: &str, analytic: &[f32], numeric: &[f64]) {
    if let Err(e) = check_grad(name, analytic, numeric) {
        panic!("{e}");
    }
}

/// f64 `y = x Wᵀ + b` for a library [`Linear`] reading its slots of `params`.
fn ref_linear(l: &Linear, params: &[f64], x: &[f64]) -> Vec<f64> {
    let rows = x.len() / l.in_dim;
    let (w, b) = (&params[l.weight.clone()], &params[l.bias.clone()]);
    let mut y = vec![0.0; rows * l.out_dim];
    for r in 0..rows {
        for o in 0..l.out_dim {
            y[r * l.out_dim + o] = b[o]
                + (0..l.in_dim)
                    .map(|i| x[r * l.in_dim + i] * w[o * l.in_dim + i])
                    .sum::<f64>();
        }
    }
    y
}

/// f64 `low/high` tanh scaling.
fn ref_tanh_scale(low: &[f64], high: &[f64], z: &[f64]) -> Vec<f64> {
    let d = low.len();
    z.iter()
        .enumerate()
        .map(|(i, &v)| {
            0.5 * (high[i % d] + low[i % d]) + 0.5 * (high[i % d] - low[i % d]) * v.tanh()
        })
        .collect()
}

/// f64 forward of an MLP (ReLU hidden layers, optional tanh head); also returns the smallest
/// |pre-activation| of any ReLU.
fn ref_mlp(
    layers: &[Linear],
    bounds: Option<(&[f64], &[f64])>,
    params: &[f64],
    x: &[f64],
) -> (Vec<f64>, f64) {
    let mut h = x.to_vec();
    let mut margin = f64::INFINITY;
    for (l, layer) in layers.iter().enumerate() {
        h = ref_linear(layer, params, &h);
        if l + 1 < layers.len() {
            margin = h.iter().fold(margin, |m, v| m.min(v.abs()));
            h.iter_mut().for_each(|v| *v = v.max(0.0));
        }
    }
    if let Some((low, high)) = bounds {
        h = ref_tanh_scale(low, high, &h);
    }
    (h, margin)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn ref_mse(pred: &[f64], target: &[f64]) -> f64 {
    pred.iter()
        .zip(target)
        .map(|(p, t)| (p - t).powi(2))
        .sum::<f64>()
        / pred.len() as f64
}

fn assert_close(name: &str, got: &[f32], want: &[f64], tol: f64) {
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!(
            (f64::from(g) - w).abs() <= tol * (1.0 + w.abs()),
            "{name}[{i}]: {g} vs reference {w}"
        );
    }
}

#[test]
fn linear_forward_and_all_gradients() {
    let mut r = rng(1);
    let mut layout = ParamLayout::new();
    let layer = Linear::new(&mut layout, 5, 4);
    let params = layout.init(&mut r).values;
    let rows = 3;
    let x = uniform(&mut r, rows * 5, 1.0);
    let gy = uniform(&mut r, rows * 4, 1.0);
    let mut y = vec![f32::NAN; rows * 4];
    layer.forward(&G, &params, &x, &mut y);
    let (p64, x64, g64) = (to64(&params), to64(&x), to64(&gy));
    assert_close("y", &y, &ref_linear(&layer, &p64, &x64), 1e-6);

    // L = Σ G ⊙ y, so dL/dy = G.
    let mut grads = vec![f32::NAN; params.len()];
    layer.backward_params(&G, &x, &gy, &mut grads);
    let mut dx = vec![f32::NAN; x.len()];
    layer.backward_input(&G, &params, &gy, &mut dx);
    let num_p = numeric_grad(|p| dot(&g64, &ref_linear(&layer, p, &x64)), &p64);
    let num_x = numeric_grad(|x| dot(&g64, &ref_linear(&layer, &p64, x)), &x64);
    assert_grad(
        "dW",
        &grads[layer.weight.clone()],
        &num_p[layer.weight.clone()],
    );
    assert_grad("db", &grads[layer.bias.clone()], &num_p[layer.bias.clone()]);
    assert_grad("dx", &dx, &num_x);
}

#[test]
fn relu_gradient_away_from_the_kink() {
    let mut r = rng(2);
    let x: Vec<f32> = uniform(&mut r, 40, 1.0)
        .into_iter()
        .filter(|v| f64::from(v.abs()) > KINK_MARGIN)
        .collect();
    assert!(x.iter().any(|&v| v < 0.0) && x.iter().any(|&v| v > 0.0));
    let gy = uniform(&mut r, x.len(), 1.0);
    let mut y = x.clone();
    relu_forward(&mut y);
    let mut dx = gy.clone();
    relu_backward(&y, &mut dx);
    let g64 = to64(&gy);
    let num = numeric_grad(
        |x| x.iter().zip(&g64).map(|(v, g)| v.max(0.0) * g).sum(),
        &to64(&x),
    );
    assert_grad("relu", &dx, &num);
}

#[test]
fn tanh_scaling_gradient_with_asymmetric_bounds() {
    let (low, high) = ([-1.0f32, -2.0, 0.0], [1.0f32, 0.5, 3.0]);
    let ts = TanhScale::from_bounds(&low, &high).unwrap();
    let mut r = rng(3);
    let z = uniform(&mut r, 4 * 3, 2.0);
    let ga = uniform(&mut r, z.len(), 1.0);
    let (mut t, mut a) = (vec![0.0; z.len()], vec![0.0; z.len()]);
    ts.forward(&z, &mut t, &mut a);
    let (l64, h64) = (to64(&low), to64(&high));
    assert_close("a", &a, &ref_tanh_scale(&l64, &h64, &to64(&z)), 1e-6);
    let mut dz = vec![0.0; z.len()];
    ts.backward(&t, &ga, &mut dz);
    let g64 = to64(&ga);
    let num = numeric_grad(|z| dot(&g64, &ref_tanh_scale(&l64, &h64, z)), &to64(&z));
    assert_grad("tanh-scale", &dz, &num);
}

#[test]
fn mse_loss_and_gradient_are_torch_mean_semantics() {
    let mut r = rng(4);
    let pred = uniform(&mut r, 12, 1.0);
    let target = uniform(&mut r, 12, 1.0);
    let (p64, t64) = (to64(&pred), to64(&target));
    assert!((f64::from(mse_loss(&pred, &target)) - ref_mse(&p64, &t64)).abs() < 1e-7);
    let mut d = vec![0.0; 12];
    mse_backward(&pred, &target, &mut d);
    assert_grad("mse", &d, &numeric_grad(|p| ref_mse(p, &t64), &p64));
}

/// Builds an MLP 5 -> 7 -> 6 -> 3 and checks all parameter and input gradients of `Σ G ⊙ out`.
fn check_mlp(bounds: Option<([f32; 3], [f32; 3])>, seed: u64) {
    let mut r = rng(seed);
    let head = match bounds {
        Some((l, h)) => Head::Tanh(TanhScale::from_bounds(&l, &h).unwrap()),
        None => Head::Linear,
    };
    let mut layout = ParamLayout::new();
    let mut mlp = Mlp::new(&mut layout, &[5, 7, 6, 3], head, 8).unwrap();
    let params = layout.init(&mut r).values;
    let rows = 4;
    let x = uniform(&mut r, rows * 5, 1.5);
    let gy = uniform(&mut r, rows * 3, 1.0);
    let b64 = bounds.map(|(l, h)| (to64(&l), to64(&h)));
    let bref = b64.as_ref().map(|(l, h)| (l.as_slice(), h.as_slice()));
    let (p64, x64, g64) = (to64(&params), to64(&x), to64(&gy));
    let layers = mlp.layers().to_vec();
    let (want, margin) = ref_mlp(&layers, bref, &p64, &x64);
    assert!(
        margin > KINK_MARGIN,
        "seed {seed} puts a pre-activation {margin:e} from a ReLU kink; pick another"
    );
    assert_close("mlp out", mlp.forward(&G, &params, &x), &want, 1e-5);

    let mut grads = vec![f32::NAN; params.len()];
    mlp.backward(&G, &params, Some(&mut grads), &gy, true);
    let num_p = numeric_grad(|p| dot(&g64, &ref_mlp(&layers, bref, p, &x64).0), &p64);
    let num_x = numeric_grad(|x| dot(&g64, &ref_mlp(&layers, bref, &p64, x).0), &x64);
    assert_grad("mlp params", &grads, &num_p);
    assert_grad("mlp input", mlp.input_grad(), &num_x);
}

#[test]
fn mlp_with_linear_head_gradients() {
    check_mlp(None, 5);
}

#[test]
fn mlp_with_tanh_head_gradients() {
    check_mlp(Some(([-1.0, -2.0, 0.0], [1.0, 0.5, 3.0])), 6);
}

#[test]
fn twin_critic_loss_gradients_for_both_heads() {
    let (obs_dim, act_dim, rows) = (4, 2, 5);
    let mut r = rng(7);
    let mut critic = TwinCritic::new(obs_dim, act_dim, &[6, 5], 8, &mut r).unwrap();
    let obs = uniform(&mut r, rows * obs_dim, 1.5);
    let act = uniform(&mut r, rows * act_dim, 1.0);
    let y = uniform(&mut r, rows, 1.0);
    let x64: Vec<f64> = (0..rows)
        .flat_map(|i| {
            to64(&obs[i * obs_dim..][..obs_dim])
                .into_iter()
                .chain(to64(&act[i * act_dim..][..act_dim]))
        })
        .collect();
    let nets: Vec<(Vec<Linear>, std::ops::Range<usize>)> = critic
        .nets()
        .iter()
        .map(|q| (q.layers().to_vec(), q.region()))
        .collect();
    let y64 = to64(&y);
    let loss_of = |p: &[f64]| -> (f64, f64) {
        let mut total = 0.0;
        let mut margin = f64::INFINITY;
        for (layers, region) in &nets {
            let (q, m) = ref_mlp(layers, None, &p[region.clone()], &x64);
            total += ref_mse(&q, &y64);
            margin = margin.min(m);
        }
        (total, margin)
    };
    let p64 = to64(&critic.params.values);
    let (want, margin) = loss_of(&p64);
    assert!(
        margin > KINK_MARGIN,
        "pre-activation {margin:e} from a kink; pick another seed"
    );
    critic.params.grads.fill(f32::NAN);
    let loss = critic.loss_backward(&G, &obs, &act, &y);
    assert!(
        (f64::from(loss) - want).abs() < 1e-5 * (1.0 + want),
        "loss {loss} vs reference {want}"
    );
    let num = numeric_grad(|p| loss_of(p).0, &p64);
    let half = critic.nets()[0].region().end;
    assert_grad("Q1 params", &critic.params.grads[..half], &num[..half]);
    assert_grad("Q2 params", &critic.params.grads[half..], &num[half..]);
}

#[test]
fn critic_action_gradient_at_full_size() {
    let (obs_dim, act_dim, rows) = (11, 3, 4);
    let mut r = rng(8);
    let mut critic = TwinCritic::new(obs_dim, act_dim, &[256, 256], 256, &mut r).unwrap();
    let obs = uniform(&mut r, rows * obs_dim, 2.0);
    let act = uniform(&mut r, rows * act_dim, 1.0);
    let q1 = &critic.nets()[0];
    let (layers, region) = (q1.layers().to_vec(), q1.region());
    let p64 = to64(&critic.params.values[region]);
    let obs64 = to64(&obs);
    let actor_loss = |a: &[f64]| -> (f64, f64) {
        let x: Vec<f64> = (0..rows)
            .flat_map(|i| {
                obs64[i * obs_dim..][..obs_dim]
                    .iter()
                    .chain(&a[i * act_dim..][..act_dim])
                    .copied()
            })
            .collect();
        let (q, m) = ref_mlp(&layers, None, &p64, &x);
        (-q.iter().sum::<f64>() / rows as f64, m)
    };
    let a64 = to64(&act);
    let (want, margin) = actor_loss(&a64);
    assert!(
        margin > 1e-5,
        "pre-activation {margin:e} from a kink; pick another seed"
    );
    let grads_before = critic.params.grads.clone();
    let (loss, d_act) = critic.actor_loss_grad(&G, &obs, &act);
    assert!(
        (f64::from(loss) - want).abs() < 1e-5 * (1.0 + want.abs()),
        "actor loss {loss} vs reference {want}"
    );
    let num = numeric_grad(|a| actor_loss(a).0, &a64);
    assert_grad("dQ1/da", d_act, &num);
    assert_eq!(
        critic.params.grads, grads_before,
        "the actor loss must not touch the critic's gradients"
    );
}

/// `-mean Q1(s, actor(s))` with respect to the actor's parameters; `parallel` splits the batch
/// (5 rows: 3 + 2) over two threads in both the actor and the critic.
fn check_actor_through_critic(parallel: bool) {
    let (obs_dim, act_dim, rows) = (4, 2, 5);
    let mut r = rng(9);
    let (low, high) = ([-1.0f32, -0.5], [1.0f32, 0.5]);
    let mut actor = MlpActor::new(
        obs_dim,
        &[6, 5],
        TanhScale::from_bounds(&low, &high).unwrap(),
        8,
        &mut r,
    )
    .unwrap();
    let mut critic = TwinCritic::new(obs_dim, act_dim, &[7, 6], 8, &mut r).unwrap();
    actor.set_data_parallel(parallel);
    critic.set_concurrent(parallel);
    let obs = uniform(&mut r, rows * obs_dim, 1.5);
    let (alayers, clayers) = (
        actor.mlp().layers().to_vec(),
        critic.nets()[0].layers().to_vec(),
    );
    let c64 = to64(&critic.params.values[critic.nets()[0].region()]);
    let (obs64, l64, h64) = (to64(&obs), to64(&low), to64(&high));
    let loss_of = |p: &[f64]| -> (f64, f64) {
        let (a, m1) = ref_mlp(&alayers, Some((&l64, &h64)), p, &obs64);
        let x: Vec<f64> = (0..rows)
            .flat_map(|i| {
                obs64[i * obs_dim..][..obs_dim]
                    .iter()
                    .chain(&a[i * act_dim..][..act_dim])
                    .copied()
            })
            .collect();
        let (q, m2) = ref_mlp(&clayers, None, &c64, &x);
        (-q.iter().sum::<f64>() / rows as f64, m1.min(m2))
    };
    let p64 = to64(&actor.params.values);
    let (want, margin) = loss_of(&p64);
    assert!(
        margin > KINK_MARGIN,
        "pre-activation {margin:e} from a kink; pick another seed"
    );
    let a = actor.forward(&G, &obs);
    let (loss, d_act) = critic.actor_loss_grad(&G, &obs, a);
    actor.backward(&G, d_act);
    assert!(
        (f64::from(loss) - want).abs() < 1e-5 * (1.0 + want.abs()),
        "loss {loss} vs reference {want}"
    );
    assert_grad(
        "actor params",
        &actor.params.grads,
        &numeric_grad(|p| loss_of(p).0, &p64),
    );
}

#[test]
fn actor_gradient_through_the_critic() {
    check_actor_through_critic(false);
}

#[test]
fn actor_gradient_through_the_critic_data_parallel() {
    check_actor_through_critic(true);
}

/// The proxy's MSE regression; `parallel` splits the batch (5 rows: 3 + 2) over two threads.
fn check_proxy_regression(parallel: bool) {
    let (obs_dim, act_dim, rows) = (4, 3, 5);
    let mut r = rng(10);
    let mut proxy = MlpActor::new(
        obs_dim,
        &[7, 6],
        TanhScale::symmetric(1.0, act_dim).unwrap(),
        8,
        &mut r,
    )
    .unwrap();
    proxy.set_data_parallel(parallel);
    let obs = uniform(&mut r, rows * obs_dim, 1.5);
    let target = uniform(&mut r, rows * act_dim, 0.9);
    let layers = proxy.mlp().layers().to_vec();
    let (obs64, t64) = (to64(&obs), to64(&target));
    let (l64, h64) = (vec![-1.0; act_dim], vec![1.0; act_dim]);
    let loss_of = |p: &[f64]| {
        let (a, m) = ref_mlp(&layers, Some((&l64, &h64)), p, &obs64);
        (ref_mse(&a, &t64), m)
    };
    let p64 = to64(&proxy.params.values);
    let (want, margin) = loss_of(&p64);
    assert!(
        margin > KINK_MARGIN,
        "pre-activation {margin:e} from a kink; pick another seed"
    );
    let mut adam = Adam::new(proxy.params.len(), 1e-3);
    let loss = proxy.regression_step(&G, &obs, &target, target.len(), &mut adam);
    assert!(
        (f64::from(loss) - want).abs() < 1e-6,
        "loss {loss} vs reference {want}"
    );
    assert_grad(
        "proxy params",
        &proxy.params.grads,
        &numeric_grad(|p| loss_of(p).0, &p64),
    );
    assert_eq!(adam.steps(), 1);
    assert_ne!(
        proxy.params.values,
        p64.iter().map(|&v| v as f32).collect::<Vec<_>>(),
        "the Adam step must move the proxy"
    );
}

#[test]
fn proxy_regression_gradient() {
    check_proxy_regression(false);
}

#[test]
fn proxy_regression_gradient_data_parallel() {
    check_proxy_regression(true);
}

/// The checker must reject the kinds of bugs it exists to catch.
#[test]
fn checker_detects_wrong_gradients() {
    let mut r = rng(5);
    let mut layout = ParamLayout::new();
    let mut mlp = Mlp::new(&mut layout, &[5, 7, 6, 3], Head::Linear, 8).unwrap();
    let params = layout.init(&mut r).values;
    let x = uniform(&mut r, 4 * 5, 1.5);
    let gy = uniform(&mut r, 4 * 3, 1.0);
    let layers = mlp.layers().to_vec();
    let (p64, x64, g64) = (to64(&params), to64(&x), to64(&gy));
    mlp.forward(&G, &params, &x);
    let mut grads = vec![0.0; params.len()];
    mlp.backward(&G, &params, Some(&mut grads), &gy, false);
    let num = numeric_grad(|p| dot(&g64, &ref_mlp(&layers, None, p, &x64).0), &p64);
    check_grad("correct", &grads, &num).unwrap();

    let big = (0..grads.len())
        .max_by(|&i, &j| grads[i].abs().total_cmp(&grads[j].abs()))
        .unwrap();
    let mut flipped_one = grads.clone();
    flipped_one[big] = -flipped_one[big];
    assert!(check_grad("one sign flipped", &flipped_one, &num).is_err());
    let flipped_all: Vec<f32> = grads.iter().map(|g| -g).collect();
    assert!(check_grad("all signs flipped", &flipped_all, &num).is_err());
    let mut ten_percent = grads.clone();
    ten_percent[big] *= 1.1;
    assert!(check_grad("10 % error in one component", &ten_percent, &num).is_err());
    let mut no_bias = grads.clone();
    no_bias[layers[1].bias.clone()].fill(0.0);
    assert!(check_grad("hidden bias gradient dropped", &no_bias, &num).is_err());

    // A backward pass that forgets the ReLU mask of the first hidden layer.
    let mut unmasked = vec![0.0f32; params.len()];
    {
        let h1 = ref_linear(&layers[0], &p64, &x64);
        let a1: Vec<f64> = h1.iter().map(|v| v.max(0.0)).collect();
        let h2 = ref_linear(&layers[1], &p64, &a1);
        let d2: Vec<f64> = g64
            .chunks(3)
            .zip(h2.chunks(6))
            .flat_map(|(g, h)| {
                (0..6)
                    .map(|j| {
                        if h[j] > 0.0 {
                            (0..3)
                                .map(|o| g[o] * p64[layers[2].weight.start + o * 6 + j])
                                .sum()
                        } else {
                            0.0
                        }
                    })
                    .collect::<Vec<f64>>()
            })
            .collect();
        // dL/da1 without multiplying by [h1 > 0], then dW1 = dᵀ x.
        let d1: Vec<f64> = d2
            .chunks(6)
            .flat_map(|d| {
                (0..7)
                    .map(|i| {
                        (0..6)
                            .map(|o| d[o] * p64[layers[1].weight.start + o * 7 + i])
                            .sum::<f64>()
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        for o in 0..7 {
            for i in 0..5 {
                unmasked[layers[0].weight.start + o * 5 + i] =
                    (0..4).map(|r| d1[r * 7 + o] * x64[r * 5 + i]).sum::<f64>() as f32;
            }
        }
    }
    let w0 = layers[0].weight.clone();
    check_grad(
        "dW1, reference masked",
        &grads[w0.clone()],
        &num[w0.clone()],
    )
    .unwrap();
    assert!(check_grad("dW1 without the ReLU mask", &unmasked[w0.clone()], &num[w0]).is_err());
}
