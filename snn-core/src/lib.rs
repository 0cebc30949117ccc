//! The deployable spiking actor network (SAN) of the Proxy Target method, for microcontrollers.
//!
//! An observation is squashed by tanh, encoded by a Gaussian population of deterministic
//! soft-reset IF neurons, propagated through LIF / CLIF / DN layers for T timesteps and decoded
//! from the output population's firing rates into an action. Two numeric paths share one
//! definition of the dynamics ([`neuron`]): an f32 reference and an integer Q15.16 path with
//! i16/i8 weights that firmware runs. Models are read in place from a versioned file ([`model`]).
//!
//! - [`Model::from_bytes`]: validate and borrow a model file (format versions 1 to 4; version
//!   2 may record where the model came from, [`Model::provenance`], version 3 the architecture,
//!   version 4 the loop it was trained for and the command history it keeps, [`control`]).
//! - [`F32Actor`] / [`FixedActor`] with a caller-owned [`Workspace`]: one call per inference.
//! - [`Counters`] and [`EnergyModel`]: spikes, synaptic operations and the energy estimate.
#![cfg_attr(not(feature = "std"), no_std)]

#[cfg(target_endian = "big")]
compile_error!(
    "snn-core reads little-endian model blobs in place; big-endian targets are not supported"
);

pub mod arch;
pub mod control;
mod crc;
pub mod encoder;
pub mod energy;
pub mod fixmath;
pub mod model;
pub mod network;
pub mod neuron;
#[cfg(any(feature = "dsp", test))]
mod packed;
pub mod scalar;
mod tables;
#[cfg(feature = "std")]
pub mod write;

pub use arch::{Architecture, Decoder, Encoder};
pub use control::{ActionHistory, LoopRecord, MAX_HISTORY, MAX_HISTORY_VALUES};
pub use crc::crc32;
pub use energy::{Energy, EnergyModel};
pub use model::{Aligned, MIN_ENC_SIGMA, Model, ModelError, Provenance, WeightFormat};
pub use network::{
    Actor, Counters, F32Actor, F32Path, FixedActor, FixedPath, InferError, Propagation, Workspace,
};
pub use neuron::{Dynamics, NeuronKind, NeuronParams};
pub use scalar::{Q16, Scalar};
#[cfg(feature = "std")]
pub use write::{
    AlignedBuf, LayerSpec, ModelSpec, random_spec, random_spec_pop, with_architecture,
};
