//! Walker2d-v4.

use mujoco_rs::prelude::MjModel;

use super::Walker;
use crate::mujoco_env::Data;
use crate::{EnvError, EnvOptions, ResetNoise, StepInput, Task};

/// Walker2d-v4: a two-legged planar walker (obs 17, action 6).
#[derive(Debug, Clone, Copy)]
pub struct Walker2d(Walker);

impl Walker2d {
    /// `healthy_z_range` (0.8, 2.0) and `healthy_angle_range` (-1, 1), both strict.
    fn is_healthy(data: &Data) -> bool {
        let (z, angle) = (data.qpos()[1], data.qpos()[2]);
        0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0
    }
}

impl Task for Walker2d {
    const NAME: &'static str = "Walker2d-v4";
    const XML: &'static str = include_str!("../../assets/mujoco/walker2d.xml");
    const FRAME_SKIP: usize = 4;

    fn new(options: &EnvOptions, _model: &MjModel) -> Result<Self, EnvError> {
        options.check_supported(Self::NAME, true, false)?;
        Ok(Self(Walker {
            terminate_when_unhealthy: options.terminate_when_unhealthy,
            noise_scale: options.noise_scale(5e-3)?,
        }))
    }

    fn obs_dim(&self) -> usize {
        17
    }

    fn reset_noise(&self) -> ResetNoise {
        ResetNoise::Uniform(self.0.noise_scale)
    }

    fn before_step(&self, data: &Data) -> f64 {
        Walker::before_step(data)
    }

    fn score(&self, data: &Data, input: StepInput<'_>) -> (f64, bool) {
        self.0.score(data, input, Self::is_healthy(data))
    }

    fn observe(&self, data: &Data, obs: &mut Vec<f64>) {
        super::observe_qpos_qvel(data, 1, true, obs);
    }
}
