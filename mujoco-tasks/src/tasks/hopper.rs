//! Hopper-v4.

use mujoco_rs::prelude::MjModel;

use super::Walker;
use crate::mujoco_env::Data;
use crate::{EnvError, EnvOptions, ResetNoise, StepInput, Task};

/// Hopper-v4: a one-legged planar hopper (obs 11, action 3).
#[derive(Debug, Clone, Copy)]
pub struct Hopper(Walker);

impl Hopper {
    /// `healthy_state_range`, `healthy_z_range` and `healthy_angle_range` at their v4 defaults.
    fn is_healthy(data: &Data) -> bool {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let state_ok = qpos[2..]
            .iter()
            .chain(qvel)
            .all(|&s| -100.0 < s && s < 100.0);
        let (z, angle) = (qpos[1], qpos[2]);
        state_ok && 0.7 < z && z < f64::INFINITY && -0.2 < angle && angle < 0.2
    }
}

impl Task for Hopper {
    const NAME: &'static str = "Hopper-v4";
    const XML: &'static str = include_str!("../../assets/mujoco/hopper.xml");
    const FRAME_SKIP: usize = 4;

    fn new(options: &EnvOptions, _model: &MjModel) -> Result<Self, EnvError> {
        options.check_supported(Self::NAME, true, false)?;
        Ok(Self(Walker {
            terminate_when_unhealthy: options.terminate_when_unhealthy,
            noise_scale: options.noise_scale(5e-3)?,
        }))
    }

    fn obs_dim(&self) -> usize {
        11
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
