//! The env as a deployed controller meets it: through the loop conditions of the
//! `loop-conditions` crate (converters, sensor noise, latency, lost and corrupted frames), with
//! the command history of snn-core's [`ActionHistory`] appended to the actor's input.
//!
//! With the ideal loop and no history this is the env itself, value for value, so nominal runs
//! train exactly as before.

use anyhow::Result;
use loop_conditions::{Adc, LoopConditions, PlantLoop, PlantState};
use mujoco_tasks::{self as env, Env, EpisodeState, StepResult};
use serde::{Deserialize, Serialize};
use snn_core::ActionHistory;

/// What a checkpoint taken mid-episode keeps of the loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopEpisode {
    /// The plant's side (`None` for the ideal loop).
    pub plant: Option<PlantState>,
    /// The K commands of the history, oldest first.
    pub history: Vec<f32>,
    /// The last command issued or held.
    pub last: Vec<f32>,
    /// The actor's input of the current period.
    pub input: Vec<f32>,
    /// Whether the current period's frame reaches the controller.
    pub delivered: bool,
}

/// One env behind the loop.
pub struct LoopedEnv {
    env: Box<dyn Env>,
    conditions: LoopConditions,
    plant: Option<PlantLoop>,
    history: ActionHistory<f32>,
    input: Vec<f32>,
    delivered: bool,
}

impl LoopedEnv {
    /// `env_name` behind `conditions`, the actor keeping `history` commands.
    pub fn new(env_name: &str, conditions: &LoopConditions, history: usize) -> Result<Self> {
        let env = env::make(env_name)?;
        let neutral: Vec<f32> = env
            .action_low()
            .iter()
            .zip(env.action_high())
            .map(|(l, h)| 0.5 * (l + h))
            .collect();
        let history = ActionHistory::new(history, &neutral);
        Ok(LoopedEnv {
            input: vec![0.0; env.obs_dim() + history.width()],
            env,
            conditions: conditions.clone(),
            plant: None,
            history,
            delivered: true,
        })
    }

    /// The env.
    pub fn env(&self) -> &dyn Env {
        &*self.env
    }

    /// The actor's input of the current period (sensor values, then the history).
    pub fn input(&self) -> &[f32] {
        &self.input
    }

    /// Whether the current period's sensor frame reaches the controller (else the period has no
    /// new command and the plant holds the last one).
    pub fn delivered(&self) -> bool {
        self.delivered
    }

    /// Starts an episode: `env.reset(env_seed)`; the loop's faults are seeded with `loop_seed`.
    pub fn reset(&mut self, env_seed: Option<u64>, loop_seed: u64) -> Result<&[f32]> {
        let obs = self.env.reset(env_seed);
        self.plant = if self.conditions.is_nominal() {
            None
        } else {
            Some(self.plant_loop(loop_seed)?)
        };
        self.history.reset();
        self.sense(&obs)?;
        Ok(&self.input)
    }

    /// A fresh plant side of an episode seeded `loop_seed`.
    fn plant_loop(&self, loop_seed: u64) -> Result<PlantLoop> {
        let e = &*self.env;
        Ok(PlantLoop::new(
            &self.conditions,
            e.name(),
            e.obs_dim(),
            e.action_low(),
            e.action_high(),
            loop_seed,
        )?)
    }

    fn sense(&mut self, obs: &[f64]) -> Result<()> {
        let sensor: Vec<f32> = match self.plant.as_mut() {
            None => {
                self.delivered = true;
                obs.iter().map(|&x| x as f32).collect()
            }
            Some(p) => {
                let s = p.sense(obs)?;
                self.delivered = s.fate.delivered();
                Adc::reconstructed(&s.frame)?
            }
        };
        self.history.input(&sensor, &mut self.input);
        Ok(())
    }

    /// Ends the period: `command` is the controller's answer (ignored if the frame was not
    /// delivered); steps the env with the command the plant applies and senses the next period.
    pub fn step(&mut self, command: &[f32]) -> Result<StepResult> {
        let held;
        let executed = if self.delivered {
            self.history.push(command);
            command
        } else {
            held = self.history.last().to_vec();
            self.history.hold(1);
            &held
        };
        let applied = match self.plant.as_mut() {
            None => executed.to_vec(),
            Some(p) => {
                let c = self.delivered.then(|| p.pwm().command_f32(command));
                p.actuate(c).to_vec()
            }
        };
        let step = self.env.step(&applied)?;
        // Also after the last step: the replay buffer stores the next input of every transition.
        self.sense(&step.obs)?;
        Ok(step)
    }

    /// The state to continue the current episode from, with the env's own.
    pub fn episode_state(&self) -> Option<(EpisodeState, LoopEpisode)> {
        let (slots, last) = self.history.state();
        Some((
            self.env.episode_state()?,
            LoopEpisode {
                plant: self.plant.as_ref().map(PlantLoop::state),
                history: slots.to_vec(),
                last: last.to_vec(),
                input: self.input.clone(),
                delivered: self.delivered,
            },
        ))
    }

    /// Continues an episode saved by [`LoopedEnv::episode_state`]; `loop_seed` as at its reset.
    pub fn restore_episode(
        &mut self,
        env_state: &EpisodeState,
        saved: &LoopEpisode,
        loop_seed: u64,
    ) -> Result<()> {
        self.env.restore_episode(env_state)?;
        self.plant = match &saved.plant {
            None => None,
            Some(state) => {
                let mut p = self.plant_loop(loop_seed)?;
                p.restore(state)?;
                Some(p)
            }
        };
        self.history.set_state(&saved.history, &saved.last);
        self.input = saved.input.clone();
        self.delivered = saved.delivered;
        Ok(())
    }
}
