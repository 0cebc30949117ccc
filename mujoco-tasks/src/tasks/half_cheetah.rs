//! HalfCheetah-v4.

use mujoco_rs::prelude::MjModel;

use crate::mujoco_env::Data;
use crate::numpy::ctrl_cost;
use crate::{EnvError, EnvOptions, ResetNoise, StepInput, Task};

/// HalfCheetah-v4: a planar cheetah that never terminates (obs 17, action 6).
#[derive(Debug, Clone, Copy)]
pub struct HalfCheetah {
    noise_scale: f64,
}

impl Task for HalfCheetah {
    const NAME: &'static str = "HalfCheetah-v4";
    const XML: &'static str = include_str!("../../assets/mujoco/half_cheetah.xml");
    const FRAME_SKIP: usize = 5;

    fn new(options: &EnvOptions, _model: &MjModel) -> Result<Self, EnvError> {
        options.check_supported(Self::NAME, false, false)?;
        Ok(Self {
            noise_scale: options.noise_scale(0.1)?,
        })
    }

    fn obs_dim(&self) -> usize {
        17
    }

    fn reset_noise(&self) -> ResetNoise {
        ResetNoise::UniformNormal(self.noise_scale)
    }

    fn before_step(&self, data: &Data) -> f64 {
        data.qpos()[0]
    }

    /// `forward_reward - ctrl_cost` with weights 1 (exact, left out) and 0.1.
    fn score(&self, data: &Data, input: StepInput<'_>) -> (f64, bool) {
        let x_velocity = (data.qpos()[0] - input.before) / input.dt;
        (x_velocity - f64::from(ctrl_cost(0.1, input.action)), false)
    }

    fn observe(&self, data: &Data, obs: &mut Vec<f64>) {
        super::observe_qpos_qvel(data, 1, false, obs);
    }
}
