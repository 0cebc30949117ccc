use host_trainer::nn::{MlpActor, PROXY_HIDDEN, TD3_HIDDEN, TanhScale, TwinCritic};
use host_trainer::replay::ReplayBuffer;
use host_trainer::spiking::{SpikingActor, SpikingConfig};
use host_trainer::td3::{Hyper, Proxy, ProxyLoss, Target, Td3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use snn_core::NeuronKind;
fn main() {
    let (obs, act, n) = (11, 3, 256);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut rb = ReplayBuffer::new(5000, obs, act);
    for _ in 0..5000 {
        let o: Vec<f32> = (0..obs).map(|_| rng.random_range(-2.0..2.0)).collect();
        rb.push(&o, &[0.1, 0.2, 0.3], 1.0, &o, false);
    }
    let (low, high) = (vec![-1.0f32; act], vec![1.0f32; act]);
    let bounds = TanhScale::from_bounds(&low, &high).unwrap();
    let critic = TwinCritic::new(obs, act, &TD3_HIDDEN, n, &mut rng).unwrap();
    let snn = SpikingActor::new(
        obs,
        bounds.clone(),
        SpikingConfig::reference(NeuronKind::Lif),
        n,
        &mut rng,
    )
    .unwrap();
    let proxy = MlpActor::new(obs, &PROXY_HIDDEN, bounds, n, &mut rng).unwrap();
    let threads = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let mut td3 = Td3::new(
        snn,
        3e-4,
        critic,
        3e-4,
        Target::Proxy(Box::new(Proxy::new(proxy, 1e-3, 3, ProxyLoss::Mean))),
        Hyper::default(),
        &low,
        &high,
        obs,
        threads,
    );
    let t0 = std::time::Instant::now();
    for _ in 0..10 {
        td3.train_step(&rb, &mut rng);
    }
    println!("{:.2} ms/step", t0.elapsed().as_secs_f64() * 100.0);
}
