//! The controller's side of the loop between inferences, defined once for the firmware and the
//! host backend: the command history a model asks for ([`snn_core::ActionHistory`]) and the
//! sequence numbers that tell the controller how many sensor frames never reached it.
//!
//! The plant numbers its sensor frames consecutively (skipping [`REJECTED_SEQ`]) and starts every
//! episode with [`crate::Request::Reset`]. A frame that is lost or rejected leaves a gap in the
//! numbers the controller answers; the plant held its last command in each of those periods, so
//! the history records that command once per missing number before the next inference: the
//! controller's input then equals the trainer's, which applies the same rule step by step.

use crate::msg::{InferFault, REJECTED_SEQ};
use snn_core::control::MAX_HISTORY_VALUES;
use snn_core::model::MAX_ACT;
use snn_core::{ActionHistory, Model, Q16};

/// Sensor frames the plant sent between frames `last` and `seq` (both answered), in its
/// numbering, which wraps at `u16::MAX` without using [`REJECTED_SEQ`].
pub fn missed_frames(last: u16, seq: u16) -> u16 {
    let gap = seq.wrapping_sub(last);
    if gap == 0 {
        return 0;
    }
    let crossed = seq < last && last != REJECTED_SEQ;
    gap - 1 - u16::from(crossed)
}

/// The command history of one loaded model and the last sensor frame answered; capacities as
/// [`ActionHistory`]'s (a firmware embedding one model sizes them to it).
#[derive(Clone, Debug)]
pub struct ControlState<const SLOTS: usize = MAX_HISTORY_VALUES, const ACT: usize = MAX_ACT> {
    history: ActionHistory<Q16, SLOTS, ACT>,
    sensor_dim: usize,
    last_seq: Option<u16>,
}

impl<const SLOTS: usize, const ACT: usize> ControlState<SLOTS, ACT> {
    /// A fresh state for `model` (neutral history, no frame answered yet).
    pub fn new(model: &Model<'_>) -> Self {
        ControlState {
            history: ActionHistory::for_model(model),
            sensor_dim: model.sensor_dim(),
            last_seq: None,
        }
    }

    /// Starts an episode at request `seq`: the history is neutral again.
    pub fn reset(&mut self, seq: u16) {
        self.history.reset();
        self.last_seq = Some(seq);
    }

    /// Before the inference on sensor frame `seq` whose `n` values are at the start of `buf`:
    /// records the periods without a frame since the last one, appends the history and returns
    /// the actor's input length.
    pub fn input(&mut self, seq: u16, buf: &mut [Q16], n: usize) -> Result<usize, InferFault> {
        let wrong = || InferFault::ObservationLength {
            expected: self.sensor_dim as u16,
            got: n as u16,
        };
        if n != self.sensor_dim {
            return Err(wrong());
        }
        if let Some(last) = self.last_seq {
            self.history.hold(missed_frames(last, seq) as usize);
        }
        self.last_seq = Some(seq);
        self.history.append(buf, n).ok_or_else(wrong)
    }

    /// Records the command the controller issued for the frame it last took as input.
    pub fn issued(&mut self, action: &[Q16]) {
        self.history.push(action);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missed_frames_follow_the_plants_numbering() {
        assert_eq!(missed_frames(4, 5), 0);
        assert_eq!(missed_frames(4, 7), 2);
        assert_eq!(missed_frames(4, 4), 0);
        // The plant goes 0xFFFE → 0 (0xFFFF is reserved for rejections).
        assert_eq!(missed_frames(0xFFFE, 0), 0);
        assert_eq!(missed_frames(0xFFFD, 1), 2);
        assert_eq!(missed_frames(0xFFFF, 0), 0);
    }
}
