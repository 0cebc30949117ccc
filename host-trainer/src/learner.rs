//! Building a run's networks and learner from its configuration, freshly initialised from the seed.

use crate::config::{TargetKind, TrainConfig};
use crate::nn::{MlpActor, TanhScale, TwinCritic};
use crate::spiking::{SpikingActor, SpikingConfig, Surrogate};
use crate::td3::{Actor, Proxy, Target, Td3, Td3Config};
use anyhow::{Context, Result};
use mujoco_tasks as env;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use snn_core::neuron::NeuronParams;

/// Seeded generator for one purpose of a run (networks, exploration, …), independent of the others.
pub fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// Generator streams of a run, one per purpose; fixed forever, since they define what a seed means.
mod stream {
    pub const CRITIC: u64 = 1;
    pub const ACTOR: u64 = 2;
    pub const PROXY: u64 = 3;
}

/// The dimensions and action bounds of the run's env.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvShape {
    /// The actors' and critics' observation: the env's plus the command history.
    pub obs_dim: usize,
    /// The env's own observation dimension.
    pub sensor_dim: usize,
    /// Lower action bounds.
    pub low: Vec<f32>,
    /// Upper action bounds.
    pub high: Vec<f32>,
}

/// The shape of `cfg.env`, read off a freshly built env.
pub fn env_shape(cfg: &TrainConfig) -> Result<EnvShape> {
    let probe = env::make(&cfg.env)?;
    Ok(EnvShape {
        obs_dim: probe.obs_dim() + cfg.history() * probe.action_dim(),
        sensor_dim: probe.obs_dim(),
        low: probe.action_low().to_vec(),
        high: probe.action_high().to_vec(),
    })
}

/// The spiking actor a configuration describes (`None` for an ANN actor).
pub fn spiking_config(cfg: &TrainConfig) -> Option<SpikingConfig> {
    let kind = cfg.actor.neuron()?;
    Some(SpikingConfig {
        neuron: NeuronParams {
            dn_theta_u_sign: cfg.dn_theta_u_sign,
            ..NeuronParams::reference(kind)
        },
        timesteps: cfg.timesteps,
        enc_pop: cfg.enc_pop,
        dec_pop: cfg.dec_pop,
        hidden: cfg.snn_hidden.clone(),
        enc_threshold: snn_core::encoder::REFERENCE_THRESHOLD,
        reset_grad: cfg.reset_grad,
        surrogate: Surrogate::REFERENCE,
        encoder: cfg.encoder,
        decoder: cfg.decoder,
        mem_decay: cfg.mem_decay,
        intra: cfg.intra,
        intra_grad: crate::spiking::ResetGrad::Through,
    })
}

/// The run's spiking actor, freshly initialised from the seed.
pub fn spiking_actor(cfg: &TrainConfig, shape: &EnvShape) -> Result<SpikingActor> {
    let sc = spiking_config(cfg).context("not a spiking actor configuration")?;
    let bounds = TanhScale::from_bounds(&shape.low, &shape.high)?;
    Ok(SpikingActor::new(
        shape.obs_dim,
        bounds,
        sc,
        cfg.td3.batch_size,
        &mut rng_for(cfg.seed, stream::ACTOR),
    )?)
}

/// The run's ANN actor, freshly initialised from the seed.
pub fn ann_actor(cfg: &TrainConfig, shape: &EnvShape) -> Result<MlpActor> {
    let bounds = TanhScale::from_bounds(&shape.low, &shape.high)?;
    Ok(MlpActor::new(
        shape.obs_dim,
        &cfg.ann_hidden,
        bounds,
        cfg.td3.batch_size,
        &mut rng_for(cfg.seed, stream::ACTOR),
    )?)
}

/// The learner around `actor`: twin critics, the target strategy, optimisers.
fn learner<A: Actor>(cfg: &TrainConfig, actor: A, shape: &EnvShape) -> Result<Td3<A>> {
    let n = cfg.td3.batch_size;
    let (low, high) = (&shape.low[..], &shape.high[..]);
    let critic = TwinCritic::new(
        shape.obs_dim,
        low.len(),
        &cfg.critic_hidden,
        n,
        &mut rng_for(cfg.seed, stream::CRITIC),
    )?;
    let target = match cfg.target {
        TargetKind::Proxy => {
            let net = MlpActor::new(
                shape.obs_dim,
                &cfg.proxy_hidden,
                TanhScale::from_bounds(low, high)?,
                n,
                &mut rng_for(cfg.seed, stream::PROXY),
            )?;
            Target::Proxy(Box::new(Proxy::new(
                net,
                cfg.proxy_lr,
                cfg.proxy_iters,
                cfg.proxy_loss,
            )))
        }
        TargetKind::Polyak => Target::Polyak(actor.clone()),
    };
    let config = Td3Config {
        hyper: cfg.td3,
        actor_lr: cfg.actor_lr,
        critic_lr: cfg.critic_lr,
        threads: cfg.threads,
    };
    Ok(Td3::new(actor, critic, target, (low, high), &config)?)
}

/// The learner of a spiking-actor configuration, freshly initialised from the seed.
pub fn build_spiking(cfg: &TrainConfig) -> Result<Td3<SpikingActor>> {
    let shape = env_shape(cfg)?;
    learner(cfg, spiking_actor(cfg, &shape)?, &shape)
}

/// The learner of an ANN-actor configuration, freshly initialised from the seed.
pub fn build_ann(cfg: &TrainConfig) -> Result<Td3<MlpActor>> {
    let shape = env_shape(cfg)?;
    learner(cfg, ann_actor(cfg, &shape)?, &shape)
}
