//! The interface every controller backend implements, and what it reports.

use hil_link::{FirmwareError, FrameError, Observation, Propagation, Status};
use std::path::PathBuf;
use std::time::Duration;

/// What one inference cost on the backend that ran it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cost {
    /// Guest instructions measured by the firmware (SysTick under QEMU `-icount shift=0`).
    Instructions(u64),
    /// Wall-clock nanoseconds of the in-process inference.
    HostNanos(u64),
    /// Core-clock ticks a board measured (its DWT cycle counter, or SysTick; see
    /// [`Status::tick_source`] and [`Status::core_hz`]).
    CoreTicks(u64),
}

/// The result of one inference, whichever backend ran it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Inference {
    /// Q15.16 action bits.
    pub action_bits: Vec<i32>,
    /// Spikes per population over all timesteps (encoder first).
    pub spikes: Vec<u32>,
    /// Synaptic operations.
    pub sops: u64,
    /// Output-population spike counts (benchmark requests only; empty for control steps).
    pub output_counts: Vec<u8>,
    /// What it cost.
    pub cost: Cost,
}

/// Why a controller could not answer.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The link's other end hung up (the firmware closed it, or a serial device went away).
    #[error("the link was closed by the other end")]
    LinkClosed,
    /// A serial port could not be used.
    #[error("serial port {path}: {reason}")]
    Serial {
        /// The device.
        path: PathBuf,
        /// What is wrong with it, and what to do.
        reason: String,
    },
    /// A tool or file the QEMU backend needs is not there.
    #[error("{what} not found at {path}: run ./scripts/setup.sh")]
    Missing {
        /// What is missing.
        what: &'static str,
        /// Where it was looked for.
        path: PathBuf,
    },
    /// An operating-system call failed.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: &'static str,
        /// The error.
        source: std::io::Error,
    },
    /// The firmware did not open its end of the link in time.
    #[error("firmware did not open the link within {after:?}; QEMU log: {log}")]
    Startup {
        /// How long was waited.
        after: Duration,
        /// QEMU's output so far.
        log: String,
    },
    /// The firmware stopped answering.
    #[error("no reply within {after:?} (firmware hung or stopped)")]
    Timeout {
        /// How long was waited.
        after: Duration,
    },
    /// QEMU exited or closed the link.
    #[error("QEMU exited ({status}); log: {log}")]
    Exited {
        /// Exit status, or "running" if only the link was closed.
        status: String,
        /// QEMU's output.
        log: String,
    },
    /// A reply frame failed the checks (counted in the link statistics).
    #[error("corrupt reply frame: {0}")]
    Frame(FrameError),
    /// The firmware rejected the request frame.
    #[error("firmware rejected the request frame ({error}); {rejected_frames} rejected so far")]
    Rejected {
        /// Why.
        error: FrameError,
        /// Frames the firmware has rejected since boot.
        rejected_frames: u32,
    },
    /// The controller understood the request but refused it.
    #[error("controller error: {0:?}")]
    Firmware(FirmwareError),
    /// A reply of the wrong kind.
    #[error("unexpected reply to {0}")]
    Unexpected(&'static str),
    /// A request does not fit the protocol's fixed capacities.
    #[error("request too large for the protocol: {0}")]
    TooLarge(&'static str),
}

/// A microcontroller running the actor: sensor frames in, actuator commands out.
pub trait Controller {
    /// The controller's state and loaded model.
    fn status(&mut self) -> Result<Status, ControllerError>;
    /// Replaces the model; a model the controller refuses leaves it faulted (firmware semantics).
    fn load_model(&mut self, bytes: &[u8]) -> Result<Status, ControllerError>;
    /// Starts an episode at the plant's sequence number `seq` (a command history starts neutral).
    fn reset(&mut self, seq: u16) -> Result<Status, ControllerError>;
    /// One control step with the event-driven kernel on sensor frame `seq` (the plant numbers
    /// its periods consecutively, so a gap tells the controller how many frames never came).
    fn sense(&mut self, seq: u16, obs: &Observation) -> Result<Inference, ControllerError>;
    /// One measured inference with a chosen kernel, including the output spike counts.
    fn bench(
        &mut self,
        obs_bits: &[i32],
        kernel: Propagation,
    ) -> Result<Inference, ControllerError>;
}
