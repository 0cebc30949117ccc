//! The training configuration: every hyper-parameter, with the paper's defaults per neuron kind.

use crate::method::Method;
use crate::spiking::{IntraConnections, ResetGrad};
use crate::td3::{Hyper, ProxyLoss};
use loop_conditions::LoopConditions;
use serde::{Deserialize, Serialize};
use snn_core::neuron::DnThetaUSign;
use snn_core::{Decoder, Encoder, NeuronKind};
use std::path::PathBuf;

/// The actor network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ActorKind {
    /// Spiking actor with LIF neurons.
    Lif,
    /// Spiking actor with current-based LIF neurons.
    Clif,
    /// Spiking actor with dynamic neurons.
    Dn,
    /// pop-SAN (Tang et al. 2021): CLIF neurons, spike encoder, rate decoder.
    PopSan,
    /// MDC-SAN (Zhang et al. 2022): DN neurons with the published θu sign (minus), the current
    /// encoder, rate decoder.
    MdcSan,
    /// ILC-SAN (Chen et al. 2024): CLIF neurons, spike encoder, intra-layer connections in the
    /// output population, last-membrane decoder.
    IlcSan,
    /// TD3's ANN actor.
    Ann,
}

impl ActorKind {
    /// The neuron kind of a spiking actor, `None` for the ANN.
    pub fn neuron(self) -> Option<NeuronKind> {
        match self {
            ActorKind::Lif => Some(NeuronKind::Lif),
            ActorKind::Clif => Some(NeuronKind::Clif),
            ActorKind::Dn | ActorKind::MdcSan => Some(NeuronKind::Dn),
            ActorKind::PopSan | ActorKind::IlcSan => Some(NeuronKind::Clif),
            ActorKind::Ann => None,
        }
    }

    /// The published architecture of a baseline preset: encoder, decoder, intra-layer
    /// connections and DN θu sign (PopSAN's for the plain neuron kinds).
    pub fn architecture(self) -> (Encoder, Decoder, IntraConnections, DnThetaUSign) {
        match self {
            ActorKind::MdcSan => (
                Encoder::Current,
                Decoder::Rate,
                IntraConnections::None,
                DnThetaUSign::Minus,
            ),
            ActorKind::IlcSan => (
                Encoder::Spike,
                Decoder::LastMem,
                IntraConnections::Full,
                DnThetaUSign::Plus,
            ),
            _ => (
                Encoder::Spike,
                Decoder::Rate,
                IntraConnections::None,
                DnThetaUSign::Plus,
            ),
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            ActorKind::Lif => "lif",
            ActorKind::Clif => "clif",
            ActorKind::Dn => "dn",
            ActorKind::PopSan => "pop-san",
            ActorKind::MdcSan => "mdc-san",
            ActorKind::IlcSan => "ilc-san",
            ActorKind::Ann => "ann",
        }
    }
}

/// Where the critic's target action comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TargetKind {
    /// The proxy network (Proxy Target).
    Proxy,
    /// A Polyak-averaged copy of the actor (TD3 / vanilla SNN).
    Polyak,
}

/// Everything that determines a training run; written resolved into the run folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Gymnasium task id.
    pub env: String,
    /// Actor network.
    pub actor: ActorKind,
    /// Target strategy.
    pub target: TargetKind,
    /// Seed of everything random in the run.
    pub seed: u64,
    /// Training steps after the random start steps (one update per env step).
    pub steps: u64,
    /// Env steps with uniformly random actions before training starts.
    pub start_steps: u64,
    /// Evaluate every this many env steps (and at step 0).
    pub eval_every: u64,
    /// Episodes per evaluation.
    pub eval_episodes: usize,
    /// Exploration noise σ as a fraction of the action half-range.
    pub expl_noise: f32,
    /// Replay buffer capacity.
    pub replay_size: usize,
    /// TD3 hyper-parameters.
    pub td3: Hyper,
    /// Actor learning rate.
    pub actor_lr: f32,
    /// Critic learning rate.
    pub critic_lr: f32,
    /// Critic hidden widths.
    pub critic_hidden: Vec<usize>,
    /// ANN actor hidden widths.
    pub ann_hidden: Vec<usize>,
    /// Proxy learning rate.
    pub proxy_lr: f32,
    /// Proxy Adam steps per training step (K).
    pub proxy_iters: usize,
    /// Proxy hidden widths.
    pub proxy_hidden: Vec<usize>,
    /// Proxy loss reduction.
    pub proxy_loss: ProxyLoss,
    /// Spiking actor hidden widths.
    pub snn_hidden: Vec<usize>,
    /// Spiking timesteps T.
    pub timesteps: usize,
    /// Encoder neurons per observation dimension.
    pub enc_pop: usize,
    /// Output neurons per action dimension.
    pub dec_pop: usize,
    /// DN θu sign convention.
    pub dn_theta_u_sign: DnThetaUSign,
    /// What drives the first spiking layer (absent in files from before the baselines: spikes).
    #[serde(default = "spike_encoder", skip_serializing_if = "is_spike_encoder")]
    pub encoder: Encoder,
    /// How actions are read from the output population (absent: the rate decoder).
    #[serde(default = "rate_decoder", skip_serializing_if = "is_rate_decoder")]
    pub decoder: Decoder,
    /// Leak of the membrane decoder's integrator (absent: 1, no leak).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub mem_decay: f32,
    /// Intra-layer connections of the output population (absent: none).
    #[serde(default = "no_intra", skip_serializing_if = "is_no_intra")]
    pub intra: IntraConnections,
    /// The control loop trained in: converters, latency (the actor then keeps that many past
    /// commands as input), noise, lost and corrupted frames (absent: the ideal loop).
    #[serde(default, skip_serializing_if = "LoopConditions::is_nominal")]
    pub conditions: LoopConditions,
    /// Gradient through the reset term.
    pub reset_grad: ResetGrad,
    /// Threads for the updates.
    pub threads: usize,
    /// Write metrics every this many env steps.
    pub log_every: u64,
    /// Checkpoint at the first episode end after every this many env steps.
    pub checkpoint_every: u64,
    /// Run folder.
    pub out: PathBuf,
}

impl TrainConfig {
    /// The paper's settings (Tables 5-7, authors' code) for an env, actor and target.
    pub fn paper(env: &str, actor: ActorKind, target: TargetKind) -> Self {
        // Table 5: proxy (512,512) with lr 1e-3 for LIF; CLIF (800,600) except on IDP, lr 3e-3; DN
        // lr 3e-3. The baselines' presets take their neuron's row.
        let (proxy_hidden, proxy_lr) = match actor.neuron() {
            Some(NeuronKind::Clif) if !env.starts_with("InvertedDoublePendulum") => {
                (vec![800, 600], 3e-3)
            }
            Some(NeuronKind::Clif | NeuronKind::Dn) => (vec![512, 512], 3e-3),
            Some(NeuronKind::Lif) | None => (vec![512, 512], 1e-3),
        };
        let (encoder, decoder, intra, dn_theta_u_sign) = actor.architecture();
        // sfujim's run_experiments.sh starts the pendulums after 1000 random steps; the paper shows
        // IDP over 5e4 steps, so its default budget is short (the others train for 1e6).
        let idp = env.starts_with("InvertedDoublePendulum");
        let (start_steps, steps) = if idp {
            (1_000, 30_000)
        } else {
            (25_000, 1_000_000)
        };
        let mut cfg = TrainConfig {
            env: env.to_string(),
            actor,
            target,
            seed: 0,
            steps,
            start_steps,
            eval_every: 5_000,
            eval_episodes: 10,
            expl_noise: 0.1,
            replay_size: 1_000_000,
            td3: Hyper::default(),
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            critic_hidden: vec![256, 256],
            ann_hidden: vec![256, 256],
            proxy_lr,
            proxy_iters: 3,
            proxy_hidden,
            proxy_loss: ProxyLoss::Mean,
            snn_hidden: vec![256, 256],
            timesteps: 5,
            enc_pop: 10,
            dec_pop: 10,
            dn_theta_u_sign,
            encoder,
            decoder,
            mem_decay: 1.0,
            intra,
            conditions: LoopConditions::default(),
            reset_grad: ResetGrad::Through,
            threads: 2,
            log_every: 1_000,
            checkpoint_every: 50_000,
            out: PathBuf::new(),
        };
        cfg.out = cfg.default_out();
        cfg
    }

    /// `runs/METHOD-ENV-sSEED-HASH`, HASH an 8-digit CRC-32 of the configuration without its
    /// folder: runs that differ in any key get different folders, the same run the same one.
    pub fn default_out(&self) -> PathBuf {
        let keyed = TrainConfig {
            out: PathBuf::new(),
            ..self.clone()
        };
        let text = toml::to_string(&keyed).expect("a configuration serialises");
        PathBuf::from(format!(
            "runs/{}-{}-s{}-{:08x}",
            self.method(),
            short_env(&self.env),
            self.seed,
            snn_core::crc32(text.as_bytes())
        ))
    }

    /// Resolves a configuration: the paper's defaults for the env/actor/target named by the
    /// overrides, the file, or the defaults (IDP, PT-LIF); then the file's keys; then `overrides`.
    pub fn resolve(
        file: Option<&str>,
        overrides: &toml::Table,
    ) -> Result<TrainConfig, ConfigError> {
        let file: toml::Table = match file {
            Some(text) => toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?,
            None => toml::Table::new(),
        };
        let pick = |key: &str| overrides.get(key).or_else(|| file.get(key)).cloned();
        let env = match pick("env") {
            Some(v) => v.as_str().ok_or(ConfigError::Type("env"))?.to_string(),
            None => "InvertedDoublePendulum-v4".to_string(),
        };
        let actor: ActorKind = match pick("actor") {
            Some(v) => v.try_into().map_err(|_| ConfigError::Type("actor"))?,
            None => ActorKind::Lif,
        };
        let target: TargetKind = match pick("target") {
            Some(v) => v.try_into().map_err(|_| ConfigError::Type("target"))?,
            None => TargetKind::Proxy,
        };
        let base = TrainConfig::paper(&env, actor, target);
        let mut table =
            toml::Table::try_from(&base).map_err(|e| ConfigError::Parse(e.to_string()))?;
        let explicit_out = overrides.contains_key("out") || file.contains_key("out");
        for (k, v) in file.into_iter().chain(overrides.clone()) {
            merge(&mut table, k, v);
        }
        let mut cfg: TrainConfig = table
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse(e.to_string()))?;
        if !explicit_out {
            cfg.out = cfg.default_out();
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// Rejects values no run can use.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("td3.batch_size", self.td3.batch_size as u64),
            ("td3.policy_freq", self.td3.policy_freq),
            ("eval_every", self.eval_every),
            ("log_every", self.log_every),
            ("checkpoint_every", self.checkpoint_every),
            ("replay_size", self.replay_size as u64),
            ("timesteps", self.timesteps as u64),
            ("threads", self.threads as u64),
            ("proxy_iters", self.proxy_iters as u64),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(ConfigError::Invalid(format!("{name} must be at least 1")));
        }
        for (name, x) in [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("proxy_lr", self.proxy_lr),
        ] {
            if !(x.is_finite() && x > 0.0) {
                return Err(ConfigError::Invalid(format!(
                    "{name} must be a positive number, got {x}"
                )));
            }
        }
        if !(0.0..=1.0).contains(&self.mem_decay) {
            return Err(ConfigError::Invalid(format!(
                "mem_decay must lie in [0, 1], got {}",
                self.mem_decay
            )));
        }
        if self.decoder == Decoder::Rate && self.mem_decay != 1.0 {
            return Err(ConfigError::Invalid(
                "mem_decay applies to the membrane decoders (last-mem, mean-mem, max-mem), not rate"
                    .into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.td3.tau) || !(0.0..=1.0).contains(&self.td3.gamma) {
            return Err(ConfigError::Invalid(
                "tau and gamma must lie in [0, 1]".into(),
            ));
        }
        self.check_conditions()?;
        self.check_deployable()
    }

    /// Refuses loop conditions no controller could honour, and converter ranges that do not fit
    /// the task, before the run starts.
    fn check_conditions(&self) -> Result<(), ConfigError> {
        let bad =
            |e: loop_conditions::ConditionsError| ConfigError::Invalid(format!("conditions: {e}"));
        self.conditions.validate_for_training().map_err(bad)?;
        if self.conditions.is_nominal() {
            return Ok(());
        }
        let env = mujoco_tasks::make(&self.env).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        let ranges = self
            .conditions
            .obs_ranges(env.name(), env.obs_dim())
            .map_err(bad)?;
        loop_conditions::Adc::new(self.conditions.obs_bits, &ranges).map_err(bad)?;
        Ok(())
    }

    /// Commands of history the actor keeps as input (the loop's latency).
    pub fn history(&self) -> usize {
        self.conditions.history()
    }

    /// Refuses a spiking actor that no controller could run, before hours are spent training it:
    /// the same limits that `export` and the firmware apply ([`hil_link::check_shape`]).
    fn check_deployable(&self) -> Result<(), ConfigError> {
        let Some(neuron) = self.actor.neuron() else {
            return Ok(());
        };
        let env = mujoco_tasks::make(&self.env).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        let shape = hil_link::ActorShape {
            neuron,
            arch: snn_core::Architecture {
                encoder: self.encoder,
                decoder: self.decoder,
                mem_decay: self.mem_decay,
                intra: self.intra.is_some(),
                intra_shift: 0,
            },
            obs_dim: env.obs_dim() + self.history() * env.action_dim(),
            act_dim: env.action_dim(),
            enc_pop: self.enc_pop,
            dec_pop: self.dec_pop,
            hidden: &self.snn_hidden,
            timesteps: self.timesteps,
        };
        hil_link::check_shape(&shape).map_err(|e| ConfigError::Undeployable {
            env: self.env.clone(),
            reason: e.to_string(),
        })
    }

    /// The method's name, e.g. `pt-lif`, `lif`, `td3`, `pn-ann` ([`Method::name`]).
    pub fn method(&self) -> String {
        Method::of(self.actor, self.target).name().to_string()
    }
}

fn spike_encoder() -> Encoder {
    Encoder::Spike
}

fn is_spike_encoder(e: &Encoder) -> bool {
    *e == Encoder::Spike
}

fn rate_decoder() -> Decoder {
    Decoder::Rate
}

fn is_rate_decoder(d: &Decoder) -> bool {
    *d == Decoder::Rate
}

fn one() -> f32 {
    1.0
}

fn is_one(x: &f32) -> bool {
    *x == 1.0
}

fn no_intra() -> IntraConnections {
    IntraConnections::None
}

fn is_no_intra(i: &IntraConnections) -> bool {
    *i == IntraConnections::None
}

fn short_env(env: &str) -> String {
    env.trim_end_matches("-v4").to_lowercase()
}

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// TOML syntax or a key/value that does not fit the configuration.
    #[error("configuration: {0}")]
    Parse(String),
    /// A value of the wrong type.
    #[error("configuration: `{0}` has the wrong type")]
    Type(&'static str),
    /// A value out of range.
    #[error("configuration: {0}")]
    Invalid(String),
    /// The spiking actor would exceed what a controller can run.
    #[error("configuration: this spiking actor for {env} could not be deployed: {reason}")]
    Undeployable {
        /// The task.
        env: String,
        /// The limit it exceeds.
        reason: String,
    },
}

/// Merges `v` into `table[k]`, recursing into sub-tables so `[td3] tau = …` keeps the other keys.
fn merge(table: &mut toml::Table, k: String, v: toml::Value) {
    match (table.get_mut(&k), v) {
        (Some(toml::Value::Table(dst)), toml::Value::Table(src)) => {
            for (k2, v2) in src {
                merge(dst, k2, v2);
            }
        }
        (_, v) => {
            table.insert(k, v);
        }
    }
}
