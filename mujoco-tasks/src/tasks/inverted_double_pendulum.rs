//! InvertedDoublePendulum-v4.

use mujoco_rs::prelude::MjModel;

use super::clip10;
use crate::mujoco_env::Data;
use crate::{EnvError, EnvOptions, ResetNoise, StepInput, Task};

/// InvertedDoublePendulum-v4: a cart balancing a two-link pole (obs 11, action 1).
#[derive(Debug, Clone, Copy)]
pub struct InvertedDoublePendulum {
    noise_scale: f64,
}

impl Task for InvertedDoublePendulum {
    const NAME: &'static str = "InvertedDoublePendulum-v4";
    const XML: &'static str = include_str!("../../assets/mujoco/inverted_double_pendulum.xml");
    const FRAME_SKIP: usize = 5;

    fn new(options: &EnvOptions, _model: &MjModel) -> Result<Self, EnvError> {
        options.check_supported(Self::NAME, false, false)?;
        // v4 hard-codes 0.1; the option is honoured anyway, for noise tests.
        Ok(Self {
            noise_scale: options.noise_scale(0.1)?,
        })
    }

    fn obs_dim(&self) -> usize {
        11
    }

    fn reset_noise(&self) -> ResetNoise {
        ResetNoise::UniformNormal(self.noise_scale)
    }

    fn before_step(&self, _data: &Data) -> f64 {
        0.0
    }

    /// `10 - dist_penalty - vel_penalty` from the tip site; ends when the tip is at y <= 1.
    fn score(&self, data: &Data, _input: StepInput<'_>) -> (f64, bool) {
        let [x, _, y] = data.site_xpos()[0];
        let (v1, v2) = (data.qvel()[1], data.qvel()[2]);
        // Python's `0.01 * x**2` is 0.01 * (x * x); the other order is off by an ulp.
        let dist_penalty = 0.01 * (x * x) + (y - 2.0) * (y - 2.0);
        let vel_penalty = 1e-3 * (v1 * v1) + 5e-3 * (v2 * v2);
        (10.0 - dist_penalty - vel_penalty, y <= 1.0)
    }

    fn observe(&self, data: &Data, obs: &mut Vec<f64>) {
        let q = data.qpos();
        obs.extend_from_slice(&[q[0], q[1].sin(), q[2].sin(), q[1].cos(), q[2].cos()]);
        obs.extend(data.qvel().iter().map(|&v| clip10(v)));
        obs.extend(data.qfrc_constraint().iter().map(|&f| clip10(f)));
    }
}
