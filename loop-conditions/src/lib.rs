//! The conditions of a real control loop, defined once and seeded, so that what an actor is
//! trained under (host-trainer) is exactly what the hardware-in-the-loop applies (firmware-sim).
//!
//! - [`converters`]: the sensor ADC and the actuator PWM stage (integer mappings shared with the
//!   wire protocol and the firmware).
//! - [`faults`]: Gaussian sensor noise, lost and corrupted sensor frames, drawn per episode from
//!   their own ChaCha stream.
//! - [`LoopConditions`]: one loop's settings (with a named [`Profile`] for the common sets) and
//!   [`PlantLoop`]: one episode's plant side, which samples, decides each frame's fate, delays
//!   commands by the latency and holds the last one when none arrives.

pub mod converters;
pub mod faults;
mod plant_loop;

pub use converters::{Adc, Pwm, default_obs_range, q16_bits};
pub use faults::{FAULT_STREAM, FaultConfig, Faults, WireFate, corrupt};
pub use plant_loop::{LoopConditions, PlantLoop, PlantState, Profile, Sensed};

/// A loop setting that cannot be honoured, with the limit it breaks.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ConditionsError(pub String);
