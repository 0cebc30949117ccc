//! Ant-v4.

use mujoco_rs::prelude::{MjModel, MjtObjBase};

use super::healthy_reward;
use crate::mujoco_env::Data;
use crate::numpy::{ctrl_cost, np_sum};
use crate::{EnvError, EnvOptions, ResetNoise, StepInput, Task};

/// Ant-v4: a four-legged 3D walker (obs 27, or 111 with contact forces; action 8).
#[derive(Debug, Clone, Copy)]
pub struct Ant {
    terminate_when_unhealthy: bool,
    use_contact_forces: bool,
    noise_scale: f64,
    torso: usize,
    nbody: usize,
}

impl Ant {
    /// `np.clip(cfrc_ext, -1, 1)` (`contact_force_range`), flattened row-major, world body included.
    fn contact_force(data: &Data, i: usize) -> f64 {
        data.cfrc_ext()[i / 6][i % 6].clamp(-1.0, 1.0)
    }

    /// Finite state and `0.2 <= z <= 1.0` (`healthy_z_range`, inclusive).
    fn is_healthy(data: &Data) -> bool {
        let z = data.qpos()[2];
        data.qpos().iter().chain(data.qvel()).all(|s| s.is_finite()) && (0.2..=1.0).contains(&z)
    }
}

impl Task for Ant {
    const NAME: &'static str = "Ant-v4";
    const XML: &'static str = include_str!("../../assets/mujoco/ant.xml");
    const FRAME_SKIP: usize = 5;

    fn new(options: &EnvOptions, model: &MjModel) -> Result<Self, EnvError> {
        options.check_supported(Self::NAME, true, true)?;
        let torso = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, "torso")
            .ok_or_else(|| EnvError::Model {
                env: Self::NAME,
                message: "no body named torso".into(),
            })?;
        Ok(Self {
            terminate_when_unhealthy: options.terminate_when_unhealthy,
            use_contact_forces: options.use_contact_forces,
            noise_scale: options.noise_scale(0.1)?,
            torso,
            nbody: model.ffi().nbody as usize,
        })
    }

    fn obs_dim(&self) -> usize {
        27 + if self.use_contact_forces {
            6 * self.nbody
        } else {
            0
        }
    }

    fn reset_noise(&self) -> ResetNoise {
        ResetNoise::UniformNormal(self.noise_scale)
    }

    /// The torso's body-frame x (`get_body_com` reads `xpos`, which lags qpos by one substep).
    fn before_step(&self, data: &Data) -> f64 {
        data.xpos()[self.torso][0]
    }

    /// `(forward_reward + healthy_reward) - costs`; costs are the float32 ctrl cost (weight 0.5),
    /// plus, with contact forces, `5e-4 * sum(clipped cfrc_ext²)` in float64.
    fn score(&self, data: &Data, input: StepInput<'_>) -> (f64, bool) {
        let x_velocity = (data.xpos()[self.torso][0] - input.before) / input.dt;
        let healthy = Self::is_healthy(data);
        let rewards = x_velocity + healthy_reward(healthy, self.terminate_when_unhealthy);
        let mut costs = f64::from(ctrl_cost(0.5, input.action));
        if self.use_contact_forces {
            costs += 5e-4
                * np_sum(6 * self.nbody, &|i| {
                    let f = Self::contact_force(data, i);
                    f * f
                });
        }
        (rewards - costs, self.terminate_when_unhealthy && !healthy)
    }

    fn observe(&self, data: &Data, obs: &mut Vec<f64>) {
        super::observe_qpos_qvel(data, 2, false, obs);
        if self.use_contact_forces {
            obs.extend((0..6 * self.nbody).map(|i| Self::contact_force(data, i)));
        }
    }
}
