//! TD3 with a pluggable target policy: a Polyak copy of the actor, or the proxy network.
//!
//! One [`Td3::train_step`] is sfujim/TD3's `train()` read top to bottom, with the target action
//! supplied by a [`Target`] strategy. With [`Target::Proxy`] it is Algorithm 3 of the Proxy Target
//! paper as the authors' code runs it: K proxy steps on fresh minibatches, then the critic and
//! (every d-th call) the actor on the last of those minibatches; only the critics keep Polyak targets.

use crate::nn::{Adam, Gemm, GemmEngine, MlpActor, NnError, ParamBuf, TanhScale, TwinCritic};
use crate::replay_buffer::{Batch, ReplayBuffer};
use crate::spiking::SpikingActor;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// An actor network TD3 can train: deterministic forward, backward from ∂L/∂a, flat parameters.
pub trait Actor: Clone + Send {
    /// Whether the actor spreads a batch over threads itself (then its products run single-threaded).
    const SPLITS_BATCH: bool;
    /// Actions (`rows × act_dim`) for observations (`rows × obs_dim`).
    fn forward(&mut self, g: &dyn Gemm, obs: &[f32]) -> &[f32];
    /// Parameter gradients of `Σ d_act · a` for the last forward pass.
    fn backward(&mut self, g: &dyn Gemm, d_act: &[f32]);
    /// Parameters and gradients.
    fn params(&self) -> &ParamBuf;
    /// Mutable parameters and gradients.
    fn params_mut(&mut self) -> &mut ParamBuf;
    /// Mean firing rate per spiking layer in the last forward pass (empty for ANNs).
    fn firing_rates(&self) -> Vec<f32>;
    /// Observation dimension.
    fn obs_dim(&self) -> usize;
    /// Threads for products the actor computes itself (those through a [`Gemm`] follow the engine).
    fn set_threads(&mut self, _threads: usize) {}
    /// Brings parameters an optimiser step left outside what the deployed actor accepts back in.
    fn keep_deployable(&mut self) {}
}

impl Actor for MlpActor {
    const SPLITS_BATCH: bool = true;
    fn forward(&mut self, g: &dyn Gemm, obs: &[f32]) -> &[f32] {
        MlpActor::forward(self, g, obs)
    }
    fn backward(&mut self, g: &dyn Gemm, d_act: &[f32]) {
        MlpActor::backward(self, g, d_act)
    }
    fn params(&self) -> &ParamBuf {
        &self.params
    }
    fn params_mut(&mut self) -> &mut ParamBuf {
        &mut self.params
    }
    fn firing_rates(&self) -> Vec<f32> {
        Vec::new()
    }
    fn obs_dim(&self) -> usize {
        self.mlp().in_dim()
    }
    fn set_threads(&mut self, threads: usize) {
        // Two half-batches on two cores beat splitting each 256-row product (measured in nn_step).
        self.set_data_parallel(threads > 1);
    }
}

impl Actor for SpikingActor {
    const SPLITS_BATCH: bool = false;
    fn forward(&mut self, g: &dyn Gemm, obs: &[f32]) -> &[f32] {
        SpikingActor::forward(self, g, obs)
    }
    fn backward(&mut self, g: &dyn Gemm, d_act: &[f32]) {
        SpikingActor::backward(self, g, d_act)
    }
    fn params(&self) -> &ParamBuf {
        &self.params
    }
    fn params_mut(&mut self) -> &mut ParamBuf {
        &mut self.params
    }
    fn firing_rates(&self) -> Vec<f32> {
        SpikingActor::firing_rates(self)
    }
    fn obs_dim(&self) -> usize {
        SpikingActor::obs_dim(self)
    }
    fn set_threads(&mut self, threads: usize) {
        SpikingActor::set_threads(self, threads)
    }
    fn keep_deployable(&mut self) {
        SpikingActor::keep_encoder_widths_exportable(self)
    }
}

/// How the proxy's regression loss is reduced.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum ProxyLoss {
    /// Mean over batch × action dimensions, PyTorch's `F.mse_loss` in the authors' code (default).
    Mean,
    /// The paper's Eq. 8: per-sample squared norm, averaged over the batch (× act_dim vs `Mean`).
    SumOverActions,
}

/// The proxy actor of Proxy Target with its optimiser.
#[derive(Clone, Debug)]
pub struct Proxy {
    /// The continuous ReLU network that imitates the spiking actor.
    pub net: MlpActor,
    /// Its Adam state.
    pub adam: Adam,
    /// Adam steps per training step (K), each on a fresh minibatch.
    pub iters: usize,
    /// Loss reduction.
    pub loss: ProxyLoss,
}

impl Proxy {
    /// A proxy with its own Adam at learning rate `lr`.
    pub fn new(net: MlpActor, lr: f32, iters: usize, loss: ProxyLoss) -> Self {
        let adam = Adam::new(net.params.len(), lr);
        Proxy {
            net,
            adam,
            iters,
            loss,
        }
    }

    /// One Adam step of the proxy toward `target` actions on `obs`; returns the loss before the step.
    fn step(&mut self, g: &dyn Gemm, obs: &[f32], target: &[f32]) -> f32 {
        let denom = match self.loss {
            ProxyLoss::Mean => target.len(),
            ProxyLoss::SumOverActions => obs.len() / self.net.mlp().in_dim(),
        };
        self.net
            .regression_step(g, obs, target, denom, &mut self.adam)
    }
}

/// Where the critic's target action a' comes from.
#[derive(Clone, Debug)]
pub enum Target<A> {
    /// A Polyak-averaged copy of the actor (TD3; the vanilla spiking baseline).
    Polyak(A),
    /// The proxy network (Proxy Target); it gets no Polyak update.
    Proxy(Box<Proxy>),
}

impl<A: Actor> Target<A> {
    /// The target policy's actions π'(obs) (before smoothing noise), with the products of `plan`.
    pub fn action(&mut self, plan: &GemmPlan, obs: &[f32]) -> &[f32] {
        match self {
            Target::Proxy(proxy) => proxy.net.forward(&plan.narrow, obs),
            Target::Polyak(actor) => actor.forward(&plan.actor::<A>(), obs),
        }
    }

    /// Spreads the target network's work over `threads` cores.
    fn set_threads(&mut self, threads: usize) {
        match self {
            Target::Polyak(actor) => actor.set_threads(threads),
            // Data-parallel halves also split the proxy's Adam step between the threads.
            Target::Proxy(proxy) => proxy.net.set_data_parallel(threads > 1),
        }
    }

    /// The Polyak copy's update toward the online actor; the proxy has none (it regresses instead).
    fn polyak_from(&mut self, actor: &A, tau: f32) {
        if let Target::Polyak(target) = self {
            target.params_mut().polyak_from(actor.params(), tau);
        }
    }
}

/// TD3 hyper-parameters (sfujim/TD3 defaults).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Hyper {
    /// Discount γ.
    pub gamma: f32,
    /// Polyak rate τ.
    pub tau: f32,
    /// Target policy smoothing noise σ̃, as a fraction of the action half-range.
    pub policy_noise: f32,
    /// Clip c of that noise, as a fraction of the half-range.
    pub noise_clip: f32,
    /// Actor and target update every `policy_freq` critic updates (d).
    pub policy_freq: u64,
    /// Minibatch size N.
    pub batch_size: usize,
}

impl Default for Hyper {
    fn default() -> Self {
        Hyper {
            gamma: 0.99,
            tau: 0.005,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_freq: 2,
            batch_size: 256,
        }
    }
}

/// Losses of one training step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepStats {
    /// MSE(Q1, y) + MSE(Q2, y).
    pub critic_loss: f32,
    /// −mean Q1(s, π(s)) when the actor was updated.
    pub actor_loss: Option<f32>,
    /// Proxy loss of the last proxy iteration, before its step (= MSE(proxy, actor) on that batch).
    pub proxy_loss: Option<f32>,
}

/// Which GEMM engine serves which products of one step on a given number of cores: the one
/// place where TD3's threading is decided.
#[derive(Clone, Copy, Debug)]
pub struct GemmPlan {
    /// Large products (spiking actor over T·B rows): split over the cores.
    pub wide: GemmEngine,
    /// Products inside `rayon::join` branches and small ones.
    pub narrow: GemmEngine,
    /// Cores for the optimiser steps.
    pub threads: usize,
}

impl GemmPlan {
    /// The plan for `threads` cores (the twin critics then run one per core).
    pub fn for_threads(threads: usize) -> Self {
        let wide = if threads > 1 {
            GemmEngine::rayon(threads)
        } else {
            GemmEngine::SEQUENTIAL
        };
        GemmPlan {
            wide,
            narrow: GemmEngine::SEQUENTIAL,
            threads: threads.max(1),
        }
    }

    /// The engine for an actor's products: single-threaded when the actor splits batches itself.
    pub fn actor<A: Actor>(&self) -> GemmEngine {
        if A::SPLITS_BATCH {
            self.narrow
        } else {
            self.wide
        }
    }
}

/// The learning rates and threading of a learner (the networks come built).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Td3Config {
    /// TD3 hyper-parameters.
    pub hyper: Hyper,
    /// Actor learning rate.
    pub actor_lr: f32,
    /// Critic learning rate.
    pub critic_lr: f32,
    /// Cores for the updates.
    pub threads: usize,
}

/// The learner: actor, twin critics with Polyak targets, optimisers and the target strategy.
#[derive(Clone, Debug)]
pub struct Td3<A: Actor> {
    /// The online actor.
    pub actor: A,
    /// The actor's optimiser.
    pub actor_adam: Adam,
    /// Online critics.
    pub critic: TwinCritic,
    /// Polyak-averaged critics.
    pub critic_target: TwinCritic,
    /// The critics' optimiser.
    pub critic_adam: Adam,
    /// Target action strategy.
    pub target: Target<A>,
    /// Hyper-parameters.
    pub hyper: Hyper,
    /// Training steps taken (sfujim's `total_it`).
    pub total_it: u64,
    bounds: TanhScale,
    low: Vec<f32>,
    high: Vec<f32>,
    plan: GemmPlan,
    batch: Batch,
    next_action: Vec<f32>,
    y: Vec<f32>,
    snn_out: Vec<f32>,
}

impl<A: Actor> Td3<A> {
    /// A learner around freshly built networks; `target` is built by the caller from the actor.
    /// `low`/`high` are the env's action bounds.
    pub fn new(
        mut actor: A,
        mut critic: TwinCritic,
        mut target: Target<A>,
        bounds: (&[f32], &[f32]),
        config: &Td3Config,
    ) -> Result<Self, NnError> {
        let (low, high) = bounds;
        let threads = config.threads;
        critic.set_concurrent(threads > 1);
        actor.set_threads(threads);
        target.set_threads(threads);
        let actor_adam = Adam::new(actor.params().len(), config.actor_lr);
        let critic_adam = Adam::new(critic.params.len(), config.critic_lr);
        let (obs_dim, act_dim) = (actor.obs_dim(), low.len());
        let n = config.hyper.batch_size;
        Ok(Td3 {
            actor,
            actor_adam,
            critic_target: critic.clone(),
            critic,
            critic_adam,
            target,
            hyper: config.hyper,
            total_it: 0,
            bounds: TanhScale::from_bounds(low, high)?,
            low: low.to_vec(),
            high: high.to_vec(),
            plan: GemmPlan::for_threads(threads),
            batch: Batch::new(n, obs_dim, act_dim),
            next_action: vec![0.0; n * act_dim],
            y: vec![0.0; n],
            snn_out: vec![0.0; n * act_dim],
        })
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.batch.obs.len() / self.batch.rows.max(1)
    }

    /// Half-ranges of the action bounds (sfujim's `max_action` for symmetric bounds).
    pub fn max_action(&self) -> &[f32] {
        self.bounds.scale()
    }

    /// One gradient iteration of TD3 (or PT-TD3) on minibatches drawn from `replay`.
    pub fn train_step<R: Rng + ?Sized>(&mut self, replay: &ReplayBuffer, rng: &mut R) -> StepStats {
        self.total_it += 1;
        let plan = self.plan;
        let ka = plan.actor::<A>();
        let act_dim = self.low.len();
        let mut stats = StepStats::default();

        // PT step 1: K proxy iterations toward the online actor, each on a fresh minibatch.
        // The critic and actor then reuse the last of those minibatches.
        match &mut self.target {
            Target::Proxy(proxy) => {
                for _ in 0..proxy.iters.max(1) {
                    replay.sample(rng, &mut self.batch);
                    let out = self.actor.forward(&ka, &self.batch.obs);
                    self.snn_out.copy_from_slice(out);
                    stats.proxy_loss =
                        Some(proxy.step(&plan.narrow, &self.batch.obs, &self.snn_out));
                }
            }
            Target::Polyak(_) => replay.sample(rng, &mut self.batch),
        }

        // Target action with clipped smoothing noise: a' = clip(π'(s') + clip(ε, −c, c), bounds).
        let next = self.target.action(&plan, &self.batch.next_obs);
        self.next_action.copy_from_slice(next);
        let (sigma, clip) = (self.hyper.policy_noise, self.hyper.noise_clip);
        for (i, a) in self.next_action.iter_mut().enumerate() {
            let d = i % act_dim;
            let m = self.bounds.scale()[d];
            let eps: f32 = StandardNormal.sample(rng);
            let noise = (eps * sigma * m).clamp(-clip * m, clip * m);
            *a = (*a + noise).clamp(self.low[d], self.high[d]);
        }

        // y = r + not_done · γ · min(Q1', Q2')(s', a').
        let q_next =
            self.critic_target
                .min_q(&plan.narrow, &self.batch.next_obs, &self.next_action);
        for (((y, &r), &nd), &q) in self
            .y
            .iter_mut()
            .zip(&self.batch.reward)
            .zip(&self.batch.not_done)
            .zip(q_next)
        {
            *y = r + nd * self.hyper.gamma * q;
        }
        stats.critic_loss =
            self.critic
                .loss_backward(&plan.narrow, &self.batch.obs, &self.batch.action, &self.y);
        self.critic_adam
            .step_with(&mut self.critic.params, plan.threads);

        // Delayed actor update and Polyak targets.
        if self.total_it.is_multiple_of(self.hyper.policy_freq) {
            let a = self.actor.forward(&ka, &self.batch.obs);
            let (loss, d_act) = self
                .critic
                .actor_loss_grad(&plan.narrow, &self.batch.obs, a);
            stats.actor_loss = Some(loss);
            self.actor.backward(&ka, d_act);
            self.actor_adam
                .step_with(self.actor.params_mut(), plan.threads);
            self.actor.keep_deployable();
            let tau = self.hyper.tau;
            self.critic_target
                .params
                .polyak_from(&self.critic.params, tau);
            self.target.polyak_from(&self.actor, tau);
        }
        stats
    }

    /// MSE between the target policy's and the online actor's actions on the last batch (Fig. 2(d)).
    pub fn target_gap(&mut self) -> f32 {
        let plan = self.plan;
        let online = self
            .actor
            .forward(&plan.actor::<A>(), &self.batch.obs)
            .to_vec();
        crate::nn::mse_loss(self.target.action(&plan, &self.batch.obs), &online)
    }

    /// Deterministic action for one observation (evaluation, and exploration before noise).
    pub fn act(&mut self, obs: &[f32]) -> &[f32] {
        self.actor.forward(&self.plan.narrow, obs)
    }
}
