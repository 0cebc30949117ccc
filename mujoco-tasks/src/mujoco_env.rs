//! The part every task shares: gymnasium's `MujocoEnv` plus its `TimeLimit` and order checks.

use std::sync::Once;

use mujoco_rs::prelude::{
    MjData, MjModel, MjtState, install_logging_hook, log_config, set_log_config,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, Uniform};

use super::{Env, EnvError, EnvOptions, EpisodeState, MAX_EPISODE_STEPS, StepResult};

/// MuJoCo data owning its model.
pub(crate) type Data = MjData<Box<MjModel>>;

/// The distribution of the noise added to `init_qpos`/`init_qvel` on reset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResetNoise {
    /// qpos and qvel both get U(-s, s) (Hopper, Walker2d).
    Uniform(f64),
    /// qpos gets U(-s, s), qvel gets s·N(0, 1) (HalfCheetah, Ant, InvertedDoublePendulum).
    UniformNormal(f64),
}

/// What a task needs to score a step.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    /// The task's [`Task::before_step`] value from before the physics step.
    pub before: f64,
    /// `timestep * frame_skip`.
    pub dt: f64,
    /// The action as given (not clamped).
    pub action: &'a [f32],
}

/// One v4 task: what differs between the environments.
pub trait Task: Send + Sized {
    /// Gymnasium id.
    const NAME: &'static str;
    /// Model XML (from the gymnasium wheel).
    const XML: &'static str;
    /// MuJoCo steps per env step.
    const FRAME_SKIP: usize;

    /// Checks `options` against the model and keeps what the task needs.
    fn new(options: &EnvOptions, model: &MjModel) -> Result<Self, EnvError>;
    /// Length of the observation.
    fn obs_dim(&self) -> usize;
    /// The reset noise of this task.
    fn reset_noise(&self) -> ResetNoise;
    /// Position read before the physics step for the forward velocity (0 when unused).
    fn before_step(&self, data: &Data) -> f64;
    /// Reward and `terminated` after the physics step.
    fn score(&self, data: &Data, input: StepInput<'_>) -> (f64, bool);
    /// Writes the observation of the current state into `obs` (cleared first by the caller).
    fn observe(&self, data: &Data, obs: &mut Vec<f64>);
}

/// A gymnasium MuJoCo environment running task `T`.
pub struct MujocoEnv<T: Task> {
    task: T,
    data: Data,
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
    noise: ResetNoise,
    dt: f64,
    obs_low: Vec<f64>,
    obs_high: Vec<f64>,
    action_low: Vec<f32>,
    action_high: Vec<f32>,
    obs: Vec<f64>,
    rng: Option<ChaCha8Rng>,
    elapsed_steps: usize,
    started: bool,
    /// The next step's start value from a restored episode, in place of reading it off `data`.
    restored_start: Option<f64>,
}

/// Sends MuJoCo's messages to the `log` crate, so that no MUJOCO_LOG.TXT lands in the working
/// directory and nothing is printed into stdout (which `env-replay` uses for data).
fn route_mujoco_log() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // SAFETY: Once makes this run before any env of this module exists, and every use of MuJoCo
        // in this crate goes through an env, so no other thread is inside MuJoCo yet.
        unsafe {
            install_logging_hook();
            // The hook enables every info topic; the per-step timing topics would cost time for nothing.
            set_log_config(log_config().with_topics(0));
        }
    });
}

impl<T: Task> MujocoEnv<T> {
    /// Loads the task's model and builds the environment; call [`Env::reset`] before stepping.
    pub fn new(options: &EnvOptions) -> Result<Self, EnvError> {
        route_mujoco_log();
        let model = MjModel::from_xml_string(T::XML).map_err(|e| EnvError::Model {
            env: T::NAME,
            message: e.to_string(),
        })?;
        let task = T::new(options, &model)?;
        let dt = model.ffi().opt.timestep * T::FRAME_SKIP as f64;
        // Gymnasium's Box(ctrlrange, float32).
        let (action_low, action_high) = model
            .actuator_ctrlrange()
            .iter()
            .map(|r| (r[0] as f32, r[1] as f32))
            .unzip();
        let init_qpos = model.qpos0().to_vec();
        let init_qvel = vec![0.0; model.ffi().nv as usize];
        let obs_dim = task.obs_dim();
        Ok(Self {
            noise: task.reset_noise(),
            task,
            data: MjData::new(Box::new(model)),
            init_qpos,
            init_qvel,
            dt,
            obs_low: vec![f64::NEG_INFINITY; obs_dim],
            obs_high: vec![f64::INFINITY; obs_dim],
            action_low,
            action_high,
            obs: Vec::with_capacity(obs_dim),
            rng: None,
            elapsed_steps: 0,
            restored_start: None,
            started: false,
        })
    }

    /// The MuJoCo data, for reading quantities the observation leaves out.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// Starts an episode at `qpos`/`qvel` the way gymnasium's reset does after drawing noise.
    fn start_episode(&mut self, qpos: &[f64], qvel: &[f64]) -> Vec<f64> {
        // mj_resetData also clears ctrl, time and the solver warmstart, which the next step reads.
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.elapsed_steps = 0;
        self.started = true;
        self.restored_start = None;
        self.refresh_obs();
        self.obs.clone()
    }

    fn refresh_obs(&mut self) {
        self.obs.clear();
        self.task.observe(&self.data, &mut self.obs);
    }

    fn check_state(
        &self,
        field: &'static str,
        values: &[f64],
        expected: usize,
    ) -> Result<(), EnvError> {
        if values.len() != expected {
            return Err(EnvError::StateLength {
                env: T::NAME,
                field,
                expected,
                got: values.len(),
            });
        }
        match values.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(EnvError::NonFiniteState {
                env: T::NAME,
                field,
                index,
                value: values[index],
            }),
            None => Ok(()),
        }
    }
}

impl<T: Task> Env for MujocoEnv<T> {
    fn name(&self) -> &'static str {
        T::NAME
    }

    fn obs_dim(&self) -> usize {
        self.obs_low.len()
    }

    fn action_dim(&self) -> usize {
        self.action_low.len()
    }

    fn obs_low(&self) -> &[f64] {
        &self.obs_low
    }

    fn obs_high(&self) -> &[f64] {
        &self.obs_high
    }

    fn action_low(&self) -> &[f32] {
        &self.action_low
    }

    fn action_high(&self) -> &[f32] {
        &self.action_high
    }

    fn dt(&self) -> f64 {
        self.dt
    }

    fn max_episode_steps(&self) -> usize {
        MAX_EPISODE_STEPS
    }

    fn elapsed_steps(&self) -> usize {
        self.elapsed_steps
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        let rng = match (seed, self.rng.take()) {
            (Some(seed), _) => ChaCha8Rng::seed_from_u64(seed),
            (None, Some(rng)) => rng,
            (None, None) => ChaCha8Rng::seed_from_u64(rand::rng().random()),
        };
        let rng = self.rng.insert(rng);
        // Same draw order as gymnasium: all of qpos, then all of qvel.
        let (scale, normal_qvel) = match self.noise {
            ResetNoise::Uniform(s) => (s, false),
            ResetNoise::UniformNormal(s) => (s, true),
        };
        let mut qpos = self.init_qpos.clone();
        let mut qvel = self.init_qvel.clone();
        // rand's Uniform needs low < high; a zero scale means no noise at all.
        if scale > 0.0 {
            let uniform = Uniform::new(-scale, scale).expect("scale is finite and positive");
            for q in &mut qpos {
                *q += uniform.sample(rng);
            }
            for v in &mut qvel {
                *v += if normal_qvel {
                    let n: f64 = StandardNormal.sample(rng);
                    scale * n
                } else {
                    uniform.sample(rng)
                };
            }
        }
        self.start_episode(&qpos, &qvel)
    }

    fn step(&mut self, action: &[f32]) -> Result<StepResult, EnvError> {
        if !self.started {
            return Err(EnvError::ResetNeeded(T::NAME));
        }
        let expected = self.action_dim();
        if action.len() != expected {
            return Err(EnvError::ActionLength {
                env: T::NAME,
                expected,
                got: action.len(),
            });
        }
        if let Some(index) = action.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::NonFiniteAction {
                env: T::NAME,
                index,
                value: action[index],
            });
        }
        let before = match self.restored_start.take() {
            Some(b) => b,
            None => self.task.before_step(&self.data),
        };
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = f64::from(a);
        }
        for _ in 0..T::FRAME_SKIP {
            self.data.step();
        }
        // Gymnasium calls this after every step; it fills cfrc_ext (Ant's contact forces).
        self.data.rne_post_constraint();
        let (reward, terminated) = self.task.score(
            &self.data,
            StepInput {
                before,
                dt: self.dt,
                action,
            },
        );
        self.refresh_obs();
        self.elapsed_steps += 1;
        Ok(StepResult {
            obs: self.obs.clone(),
            reward,
            terminated,
            truncated: self.elapsed_steps >= MAX_EPISODE_STEPS,
        })
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.check_state("qpos", qpos, self.init_qpos.len())?;
        self.check_state("qvel", qvel, self.init_qvel.len())?;
        Ok(self.start_episode(qpos, qvel))
    }

    fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    fn obs(&self) -> &[f64] {
        &self.obs
    }

    fn episode_state(&self) -> Option<EpisodeState> {
        self.started.then(|| EpisodeState {
            env: T::NAME.to_string(),
            physics: self.data.state(INTEGRATION).into_vec(),
            elapsed_steps: self.elapsed_steps,
            obs: self.obs.clone(),
            step_start: self
                .restored_start
                .unwrap_or_else(|| self.task.before_step(&self.data)),
        })
    }

    fn restore_episode(&mut self, state: &EpisodeState) -> Result<(), EnvError> {
        let bad = |reason: String| EnvError::EpisodeState {
            env: T::NAME,
            reason,
        };
        if state.env != T::NAME {
            return Err(bad(format!("it was saved from {}", state.env)));
        }
        let size = self.data.model().state_size(INTEGRATION);
        if state.physics.len() != size || state.obs.len() != self.obs_low.len() {
            return Err(bad(format!(
                "{} physics and {} observation values, expected {size} and {}",
                state.physics.len(),
                state.obs.len(),
                self.obs_low.len()
            )));
        }
        let values = state.physics.iter().chain(&state.obs);
        if values.chain([&state.step_start]).any(|x| !x.is_finite()) {
            return Err(bad("it holds a value that is not finite".into()));
        }
        if state.elapsed_steps >= MAX_EPISODE_STEPS {
            return Err(bad(format!(
                "{} steps taken, the episode was over",
                state.elapsed_steps
            )));
        }
        self.data
            .set_state(&state.physics, INTEGRATION)
            .map_err(|e| bad(e.to_string()))?;
        self.elapsed_steps = state.elapsed_steps;
        self.obs.clone_from(&state.obs);
        self.started = true;
        self.restored_start = Some(state.step_start);
        Ok(())
    }
}

/// Everything `mj_step` reads: time, qpos, qvel, act, warm start, controls, mocap, user data.
const INTEGRATION: u32 = MjtState::mjSTATE_INTEGRATION as u32;
