//! The Gymnasium MuJoCo v4 tasks, bit-exact against gymnasium 1.4.0 with mujoco 3.17.0.
//!
//! [`make`] builds an environment by its gymnasium id. Every environment is a [`MujocoEnv`] over a
//! small [`Task`] type ([`Hopper`], [`Walker2d`], [`HalfCheetah`], [`Ant`],
//! [`InvertedDoublePendulum`]) that holds only what differs between the tasks: model, observation,
//! reward and termination. Physics, observations and rewards match gymnasium bit for bit given the
//! same state and float32 actions (see `tests/env_conformance.rs`); the reset noise comes from a
//! seeded ChaCha RNG, with gymnasium's distributions but not NumPy's random stream.
//!
//! Creating the first env routes MuJoCo's messages to the `log` crate (target `mujoco`), so that
//! MuJoCo writes no MUJOCO_LOG.TXT into the working directory and nothing into stdout; a program
//! that wants to see them installs a `log` backend.

mod mujoco_env;
mod numpy;
mod tasks;
mod trajectory;

pub use mujoco_env::{MujocoEnv, ResetNoise, StepInput, Task};
pub use tasks::{Ant, HalfCheetah, Hopper, InvertedDoublePendulum, Walker2d};
pub use trajectory::{ReplayInput, replay};

use serde::Deserialize;

/// Gymnasium's `TimeLimit` for all five tasks.
pub const MAX_EPISODE_STEPS: usize = 1000;

/// The gymnasium ids that [`make`] accepts.
pub const ENV_NAMES: [&str; 5] = [
    InvertedDoublePendulum::NAME,
    Hopper::NAME,
    Walker2d::NAME,
    HalfCheetah::NAME,
    Ant::NAME,
];

/// Errors of environment construction and of bad input; nothing invalid is handed to MuJoCo.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// The name is not one of [`ENV_NAMES`].
    #[error("unknown environment {name:?}; valid names: {}", ENV_NAMES.join(", "))]
    UnknownEnv {
        /// The name asked for.
        name: String,
    },
    /// An option was set to a non-default value on an environment that does not have it.
    #[error("{env} has no option {option} (gymnasium would reject the keyword)")]
    UnsupportedOption {
        /// Environment id.
        env: &'static str,
        /// Option name.
        option: &'static str,
    },
    /// `reset_noise_scale` is negative or not finite.
    #[error("reset_noise_scale must be finite and >= 0, got {0}")]
    InvalidNoiseScale(f64),
    /// The action does not have one value per actuator.
    #[error("{env}: action has {got} values, expected {expected}")]
    ActionLength {
        /// Environment id.
        env: &'static str,
        /// Number of actuators.
        expected: usize,
        /// Length of the action given.
        got: usize,
    },
    /// The action holds NaN or an infinity.
    #[error("{env}: action[{index}] = {value} is not finite")]
    NonFiniteAction {
        /// Environment id.
        env: &'static str,
        /// Position of the first bad value.
        index: usize,
        /// The bad value.
        value: f32,
    },
    /// A state vector given to [`Env::set_state`] has the wrong length.
    #[error("{env}: {field} has {got} values, expected {expected}")]
    StateLength {
        /// Environment id.
        env: &'static str,
        /// `qpos` or `qvel`.
        field: &'static str,
        /// nq or nv.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A state vector given to [`Env::set_state`] holds NaN or an infinity.
    #[error("{env}: {field}[{index}] = {value} is not finite")]
    NonFiniteState {
        /// Environment id.
        env: &'static str,
        /// `qpos` or `qvel`.
        field: &'static str,
        /// Position of the first bad value.
        index: usize,
        /// The bad value.
        value: f64,
    },
    /// `step` was called before the first `reset` or `set_state` (gymnasium's `ResetNeeded`).
    #[error("{0}: step called before reset")]
    ResetNeeded(&'static str),
    /// A saved episode does not belong to this env or is damaged.
    #[error("{env}: cannot continue the saved episode: {reason}")]
    EpisodeState {
        /// Environment id.
        env: &'static str,
        /// What does not fit.
        reason: String,
    },
    /// MuJoCo rejected the embedded model; only possible with a wrong libmujoco.
    #[error("{env}: loading the model failed: {message}")]
    Model {
        /// Environment id.
        env: &'static str,
        /// MuJoCo's message.
        message: String,
    },
}

/// The keyword options of the v4 constructors that matter for training and testing.
///
/// Deserialises from the `options` object of the `env-replay` input; absent fields keep their defaults.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvOptions {
    /// End the episode when the state becomes unhealthy (Hopper, Walker2d, Ant; default true).
    pub terminate_when_unhealthy: bool,
    /// Scale of the reset noise; `None` keeps each task's default (5e-3 or 0.1).
    pub reset_noise_scale: Option<f64>,
    /// Ant only: append clipped `cfrc_ext` to the observation and pay the contact cost (default false).
    pub use_contact_forces: bool,
}

impl Default for EnvOptions {
    fn default() -> Self {
        Self {
            terminate_when_unhealthy: true,
            reset_noise_scale: None,
            use_contact_forces: false,
        }
    }
}

impl EnvOptions {
    /// Rejects options the env `env` does not have, unless they hold their default value.
    pub(crate) fn check_supported(
        &self,
        env: &'static str,
        has_termination_option: bool,
        has_contact_forces: bool,
    ) -> Result<(), EnvError> {
        if !has_termination_option && !self.terminate_when_unhealthy {
            return Err(EnvError::UnsupportedOption {
                env,
                option: "terminate_when_unhealthy",
            });
        }
        if !has_contact_forces && self.use_contact_forces {
            return Err(EnvError::UnsupportedOption {
                env,
                option: "use_contact_forces",
            });
        }
        Ok(())
    }

    /// The reset noise scale to use, validated.
    pub(crate) fn noise_scale(&self, default: f64) -> Result<f64, EnvError> {
        match self.reset_noise_scale {
            Some(s) if !(s.is_finite() && s >= 0.0) => Err(EnvError::InvalidNoiseScale(s)),
            Some(s) => Ok(s),
            None => Ok(default),
        }
    }
}

/// What one [`Env::step`] returns (gymnasium's tuple without `info`).
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// Observation after the step, float64 as in gymnasium.
    pub obs: Vec<f64>,
    /// Reward of the step.
    pub reward: f64,
    /// The task ended (unhealthy state or fallen pendulum).
    pub terminated: bool,
    /// The 1000-step time limit was reached; can be true together with `terminated`.
    pub truncated: bool,
}

impl StepResult {
    /// The observation narrowed to f32, for networks.
    pub fn obs_f32(&self) -> Vec<f32> {
        self.obs.iter().map(|&x| x as f32).collect()
    }

    /// True when the episode is over for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// An episode in progress, enough to continue it exactly: MuJoCo's full integration state (time,
/// qpos, qvel, actuator state, the solver's warm start, …), the steps taken and the observation.
/// The reset-noise generator is not part of it: the next reset after a restore must be seeded.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeState {
    /// Gymnasium id of the env it came from.
    pub env: String,
    /// `mj_getState(mjSTATE_INTEGRATION)`.
    pub physics: Vec<f64>,
    /// Steps since the episode's reset.
    pub elapsed_steps: usize,
    /// The latest observation.
    pub obs: Vec<f64>,
    /// What the next step reads before stepping from MuJoCo's derived quantities, which the
    /// physics state does not hold (Ant's torso x, one substep old as in gymnasium).
    pub step_start: f64,
}

/// A Gymnasium-style environment; one per thread.
pub trait Env: Send {
    /// Gymnasium id, e.g. `"Hopper-v4"`.
    fn name(&self) -> &'static str;
    /// Length of the observation.
    fn obs_dim(&self) -> usize;
    /// Length of the action (number of actuators).
    fn action_dim(&self) -> usize;
    /// Lower observation bounds (all `-inf`, as gymnasium declares).
    fn obs_low(&self) -> &[f64];
    /// Upper observation bounds (all `+inf`).
    fn obs_high(&self) -> &[f64];
    /// Lower action bounds (the actuator ctrlrange, float32 as gymnasium's `Box`).
    fn action_low(&self) -> &[f32];
    /// Upper action bounds.
    fn action_high(&self) -> &[f32];
    /// Seconds of simulated time per step (`timestep * frame_skip`).
    fn dt(&self) -> f64;
    /// Steps after which `truncated` is set.
    fn max_episode_steps(&self) -> usize;
    /// Steps since the last reset.
    fn elapsed_steps(&self) -> usize;
    /// Starts an episode: `Some(seed)` reseeds the reset-noise RNG, `None` continues its stream
    /// (seeded from the OS on first use, as gymnasium does).
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64>;
    /// Applies one action; it must hold `action_dim` finite values. Out-of-range values are
    /// clamped by MuJoCo, while the control cost uses them unclamped, as in gymnasium.
    fn step(&mut self, action: &[f32]) -> Result<StepResult, EnvError>;
    /// Starts an episode from a given state (mj_resetData, write qpos/qvel, mj_forward) and returns
    /// its observation; used to replay recorded trajectories.
    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError>;
    /// Current joint positions.
    fn qpos(&self) -> &[f64];
    /// Current joint velocities.
    fn qvel(&self) -> &[f64];
    /// The latest observation (of the last reset or step).
    fn obs(&self) -> &[f64];
    /// The episode in progress (`None` before the first reset), e.g. for a checkpoint mid-episode.
    fn episode_state(&self) -> Option<EpisodeState>;
    /// Continues a saved episode: the next [`Env::step`] returns what it would have returned
    /// had the episode never been interrupted.
    fn restore_episode(&mut self, state: &EpisodeState) -> Result<(), EnvError>;
    /// Writes the latest observation narrowed to f32 into `out` (length `obs_dim`), without allocating.
    fn write_obs_f32(&self, out: &mut [f32]) {
        for (o, &x) in out.iter_mut().zip(self.obs()) {
            *o = x as f32;
        }
    }
}

/// Builds the environment `name` with default options.
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    make_with(name, &EnvOptions::default())
}

/// Builds the environment `name` with `options`.
pub fn make_with(name: &str, options: &EnvOptions) -> Result<Box<dyn Env>, EnvError> {
    Ok(match name {
        InvertedDoublePendulum::NAME => {
            Box::new(MujocoEnv::<InvertedDoublePendulum>::new(options)?)
        }
        Hopper::NAME => Box::new(MujocoEnv::<Hopper>::new(options)?),
        Walker2d::NAME => Box::new(MujocoEnv::<Walker2d>::new(options)?),
        HalfCheetah::NAME => Box::new(MujocoEnv::<HalfCheetah>::new(options)?),
        Ant::NAME => Box::new(MujocoEnv::<Ant>::new(options)?),
        _ => {
            return Err(EnvError::UnknownEnv {
                name: name.to_owned(),
            });
        }
    })
}
