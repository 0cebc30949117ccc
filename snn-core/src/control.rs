//! What a deployed controller keeps between inferences, and the loop conditions a model was
//! trained for (format version 4).
//!
//! A loop with an actuation delay of K control periods applies the command computed from
//! observation k at step k + K, so the observation alone is no longer a Markov state. The
//! standard remedy for a known constant delay is to append the last K commands issued to the
//! actor's input: [`ActionHistory`] keeps them, on the controller itself (nothing the plant
//! sends), with one rule for a step that produced no command (a lost or rejected sensor frame):
//! the plant holds its last command, so the history records that command again
//! ([`ActionHistory::hold`]). The trainer steps the same type, so the input an actor was trained
//! on is the input it gets on the MCU.

use crate::model::{MAX_ACT, Model};
use crate::scalar::Scalar;
use serde::{Deserialize, Serialize};

/// Most commands a controller's history holds (actuation delays of up to this many periods).
pub const MAX_HISTORY: usize = 4;

/// The loop a model was trained for: its command history (which changes the actor's input) and
/// the conditions it was trained under (a record for its users; the plant decides the real ones).
///
/// Rates and noise are as the trainer's `--drop-rate`, `--corrupt-rate` and `--obs-noise`;
/// bits are 0 for an unquantised converter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopRecord {
    /// Commands appended to the sensor values at the actor's input (oldest first).
    pub history: u8,
    /// Actuation latency trained under, control periods (the largest, if randomised).
    pub latency: u8,
    /// Smallest latency of a per-episode randomised range (equal to `latency` if fixed).
    pub latency_min: u8,
    /// ADC resolution trained under.
    pub obs_bits: u8,
    /// PWM resolution trained under.
    pub act_bits: u8,
    /// Gaussian sensor noise trained under (observation units).
    pub noise: f32,
    /// Probability of a lost sensor frame trained under.
    pub drop_rate: f32,
    /// Probability of a corrupted sensor frame trained under.
    pub corrupt_rate: f32,
}

impl LoopRecord {
    /// No history, trained without converters or faults: what every version 1 to 3 file means.
    pub const NOMINAL: LoopRecord = LoopRecord {
        history: 0,
        latency: 0,
        latency_min: 0,
        obs_bits: 0,
        act_bits: 0,
        noise: 0.0,
        drop_rate: 0.0,
        corrupt_rate: 0.0,
    };

    /// Whether this is [`LoopRecord::NOMINAL`] (such a model is written as version 3 or older).
    pub fn is_nominal(&self) -> bool {
        *self == LoopRecord::NOMINAL
    }
}

/// Values of the largest history, [`MAX_HISTORY`] commands of [`MAX_ACT`] actions.
pub const MAX_HISTORY_VALUES: usize = MAX_HISTORY * MAX_ACT;

/// The last K commands a controller issued, initialised to the neutral command (the centre of
/// the action bounds, which the plant applies before the first command arrives).
///
/// Capacities are `SLOTS` values of history and `ACT` actions, the largest by default; a
/// firmware embedding one model sizes them to it, so a model without history costs no RAM.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionHistory<
    S: Scalar,
    const SLOTS: usize = MAX_HISTORY_VALUES,
    const ACT: usize = MAX_ACT,
> {
    slots: [S; SLOTS],
    last: [S; ACT],
    neutral: [S; ACT],
    k: usize,
    act: usize,
}

impl<S: Scalar, const SLOTS: usize, const ACT: usize> ActionHistory<S, SLOTS, ACT> {
    /// A history of `k` commands of `neutral.len()` actions, capped at the capacities (a model
    /// a controller accepts never exceeds them).
    pub fn new(k: usize, neutral: &[S]) -> Self {
        let act = neutral.len().min(ACT);
        let mut h = ActionHistory {
            slots: [S::ZERO; SLOTS],
            last: [S::ZERO; ACT],
            neutral: [S::ZERO; ACT],
            k: k.min(MAX_HISTORY).min(SLOTS.checked_div(act).unwrap_or(0)),
            act,
        };
        h.neutral[..act].copy_from_slice(&neutral[..act]);
        h.reset();
        h
    }

    /// The history `model` asks for, with its action bounds' centre as the neutral command.
    pub fn for_model(model: &Model<'_>) -> Self {
        let h = &model.header;
        let mut neutral = [S::ZERO; ACT];
        let act = (h.act_dim as usize).min(ACT);
        for (n, (lo, hi)) in neutral
            .iter_mut()
            .zip(h.action_low.iter().zip(&h.action_high))
        {
            *n = S::from_f32(0.5 * (lo + hi));
        }
        Self::new(model.control.history as usize, &neutral[..act])
    }

    /// Forgets every command (a new episode): all slots and the last command are neutral.
    pub fn reset(&mut self) {
        for slot in self.slots[..self.k * self.act].chunks_exact_mut(self.act.max(1)) {
            slot.copy_from_slice(&self.neutral[..slot.len()]);
        }
        self.last = self.neutral;
    }

    /// Commands kept, K.
    pub fn len(&self) -> usize {
        self.k
    }

    /// Whether no command is kept (K = 0).
    pub fn is_empty(&self) -> bool {
        self.k == 0
    }

    /// Values the history adds to the actor's input, K · act_dim.
    pub fn width(&self) -> usize {
        self.k * self.act
    }

    /// The last command issued (or held), neutral before the first.
    pub fn last(&self) -> &[S] {
        &self.last[..self.act]
    }

    /// The K commands (oldest first) and the last command, to save an episode mid-way.
    pub fn state(&self) -> (&[S], &[S]) {
        (&self.slots[..self.width()], self.last())
    }

    /// Restores what [`ActionHistory::state`] returned (extra values are ignored).
    pub fn set_state(&mut self, slots: &[S], last: &[S]) {
        let w = self.width().min(slots.len());
        self.slots[..w].copy_from_slice(&slots[..w]);
        let a = self.act.min(last.len());
        self.last[..a].copy_from_slice(&last[..a]);
    }

    /// Records a command the controller issued (the first `act_dim` values of `action`).
    pub fn push(&mut self, action: &[S]) {
        let (k, a) = (self.k, self.act);
        let n = a.min(action.len());
        self.last[..n].copy_from_slice(&action[..n]);
        if k > 0 {
            self.slots.copy_within(a..k * a, 0);
            self.slots[(k - 1) * a..k * a].copy_from_slice(&self.last[..a]);
        }
    }

    /// Records `steps` control periods without a command (frames lost or rejected): the plant
    /// held the last command in each, so each slot gets that command again. After K such steps
    /// the history is full of it, so longer gaps change nothing more.
    pub fn hold(&mut self, steps: usize) {
        let last = self.last;
        for _ in 0..steps.min(self.k) {
            self.push(&last[..self.act]);
        }
    }

    /// Writes the actor's input: the sensor values, then the K commands, oldest first. Returns
    /// its length, or `None` if `out` is too short.
    pub fn input(&self, sensor: &[S], out: &mut [S]) -> Option<usize> {
        out.get_mut(..sensor.len())?.copy_from_slice(sensor);
        self.append(out, sensor.len())
    }

    /// Completes the actor's input in place: the K commands after the `n` sensor values already
    /// at the start of `buf`. Returns the input's length, or `None` if `buf` is too short.
    pub fn append(&self, buf: &mut [S], n: usize) -> Option<usize> {
        let end = n + self.width();
        buf.get_mut(n..end)?
            .copy_from_slice(&self.slots[..self.width()]);
        Some(end)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_input_is_the_last_k_commands_oldest_first_and_holds_repeat_the_last() {
        let mut h = ActionHistory::<f32>::new(2, &[0.5, -0.5]);
        assert_eq!(h.len(), 2);
        let mut out = [0.0f32; 8];
        assert_eq!(h.input(&[9.0], &mut out), Some(5));
        assert_eq!(out[..5], [9.0, 0.5, -0.5, 0.5, -0.5]);
        h.push(&[1.0, 2.0]);
        h.push(&[3.0, 4.0]);
        h.push(&[5.0, 6.0]);
        h.input(&[9.0], &mut out);
        assert_eq!(out[..5], [9.0, 3.0, 4.0, 5.0, 6.0]);
        h.hold(1);
        h.input(&[9.0], &mut out);
        assert_eq!(out[..5], [9.0, 5.0, 6.0, 5.0, 6.0]);
        h.hold(100);
        assert_eq!(h.last(), [5.0, 6.0]);
        assert_eq!(h.input(&[9.0], &mut out[..4]), None);
        h.reset();
        h.input(&[9.0], &mut out);
        assert_eq!(out[..5], [9.0, 0.5, -0.5, 0.5, -0.5]);
        assert_eq!(h.last(), [0.5, -0.5]);
    }

    #[test]
    fn capacities_cap_the_history() {
        let h = ActionHistory::<f32, 3, 2>::new(4, &[0.0, 0.0]);
        assert_eq!((h.len(), h.width()), (1, 2));
        let h = ActionHistory::<f32, 0, 1>::new(2, &[0.0, 0.0]);
        assert_eq!((h.len(), h.last().len()), (0, 1));
    }

    #[test]
    fn without_history_the_input_is_the_sensor_and_the_last_command_is_still_kept() {
        let mut h = ActionHistory::<f32>::new(0, &[0.0]);
        let mut out = [0.0f32; 3];
        h.push(&[0.7]);
        h.hold(3);
        assert_eq!(h.input(&[1.0, 2.0], &mut out), Some(2));
        assert_eq!(h.last(), [0.7]);
        assert_eq!(h.width(), 0);
    }
}
