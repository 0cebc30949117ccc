//! Replaying a recorded start state and action sequence, for cross-checks against gymnasium.

use serde::Deserialize;

use super::{Env, EnvError, EnvOptions, StepResult};

/// The input of `host-trainer env-replay`: a start state, the actions, and optional env options.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayInput {
    /// Joint positions to start from (length nq).
    pub qpos: Vec<f64>,
    /// Joint velocities to start from (length nv).
    pub qvel: Vec<f64>,
    /// Actions in order; each value is narrowed to float32, as gymnasium's action space holds them.
    pub actions: Vec<Vec<f64>>,
    /// Env options; absent means defaults.
    #[serde(default)]
    pub options: EnvOptions,
}

/// Starts `env` at the input's state and applies its actions, stopping after the first step that
/// is terminated or truncated; returns one result per applied step.
pub fn replay(
    env: &mut dyn Env,
    qpos: &[f64],
    qvel: &[f64],
    actions: &[Vec<f64>],
) -> Result<Vec<StepResult>, EnvError> {
    env.set_state(qpos, qvel)?;
    let mut results = Vec::with_capacity(actions.len());
    let mut action32 = Vec::with_capacity(env.action_dim());
    for action in actions {
        action32.clear();
        action32.extend(action.iter().map(|&a| a as f32));
        let result = env.step(&action32)?;
        let done = result.done();
        results.push(result);
        if done {
            break;
        }
    }
    Ok(results)
}
