//! The five v4 tasks, and the pieces several of them share.

mod ant;
mod half_cheetah;
mod hopper;
mod inverted_double_pendulum;
mod walker2d;

pub use ant::Ant;
pub use half_cheetah::HalfCheetah;
pub use hopper::Hopper;
pub use inverted_double_pendulum::InvertedDoublePendulum;
pub use walker2d::Walker2d;

use super::mujoco_env::Data;

/// `np.clip(x, -10, 10)`, gymnasium's velocity clip.
fn clip10(x: f64) -> f64 {
    x.clamp(-10.0, 10.0)
}

/// The locomotion observation `qpos[skip:] ++ qvel`, with the velocity clipped to ±10 or not.
fn observe_qpos_qvel(data: &Data, skip: usize, clip_qvel: bool, obs: &mut Vec<f64>) {
    obs.extend_from_slice(&data.qpos()[skip..]);
    if clip_qvel {
        obs.extend(data.qvel().iter().map(|&v| clip10(v)));
    } else {
        obs.extend_from_slice(data.qvel());
    }
}

/// v4's healthy reward, `float(is_healthy or terminate_when_unhealthy) * healthy_reward`: paid on
/// the terminating step too, and always paid when unhealthy states do not terminate.
fn healthy_reward(healthy: bool, terminate_when_unhealthy: bool) -> f64 {
    if healthy || terminate_when_unhealthy {
        1.0
    } else {
        0.0
    }
}

/// The planar walkers (Hopper, Walker2d): reward and termination from root x, height and angle.
#[derive(Debug, Clone, Copy)]
struct Walker {
    terminate_when_unhealthy: bool,
    noise_scale: f64,
}

impl Walker {
    fn before_step(data: &Data) -> f64 {
        data.qpos()[0]
    }

    /// `(forward_reward + healthy_reward) - ctrl_cost` with weights 1, 1 and 1e-3 (multiplying by
    /// the weight 1 is exact, so it is left out).
    fn score(&self, data: &Data, input: super::StepInput<'_>, healthy: bool) -> (f64, bool) {
        let x_velocity = (data.qpos()[0] - input.before) / input.dt;
        let ctrl_cost = super::numpy::ctrl_cost(1e-3, input.action);
        let rewards = x_velocity + healthy_reward(healthy, self.terminate_when_unhealthy);
        (
            rewards - f64::from(ctrl_cost),
            self.terminate_when_unhealthy && !healthy,
        )
    }
}
