//! The embedded model, the workspace it runs in and the one call that runs it.
//!
//! A crate of its own because generic code is compiled where it is instantiated: the actor's
//! inference (generic over the workspace capacities) instantiated here is compiled with this
//! crate's opt-level 3, while the firmware around it (link, messages, start-up) can be
//! optimised for size. The firmware's `embedded` profile relies on this split.
#![no_std]

use snn_core::{Counters, FixedActor, FixedPath, InferError, Q16, Workspace};

#[cfg(feature = "embedded-only")]
mod dims {
    include!(concat!(env!("OUT_DIR"), "/model_dims.rs"));
}

/// The embedded model, parsed and validated by build.rs and written out as a constant, so the
/// firmware carries no model parser and spends no stack on one.
#[cfg(feature = "embedded-only")]
mod compiled {
    use super::blob;
    include!(concat!(env!("OUT_DIR"), "/model_static.rs"));
}
#[cfg(feature = "embedded-only")]
pub use compiled::MODEL;

/// The model file, in flash with the alignment [`snn_core::Model`] needs.
static FILE: snn_core::Aligned<{ include_bytes!(concat!(env!("OUT_DIR"), "/model.snn")).len() }> =
    snn_core::Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/model.snn")));

/// `n` values of `T` at byte `offset` of the embedded file.
#[cfg(feature = "embedded-only")]
const fn blob<T>(offset: usize, n: usize) -> &'static [T] {
    assert!(
        offset.is_multiple_of(core::mem::align_of::<T>())
            && offset + n * core::mem::size_of::<T>() <= FILE.0.len()
    );
    // SAFETY: in bounds and aligned (checked above, at compile time); build.rs took both from
    // the slices Model::from_bytes returned for this file, so the bytes are valid values of T
    // (plain integers or floats).
    unsafe { core::slice::from_raw_parts(FILE.0.as_ptr().add(offset).cast::<T>(), n) }
}

/// State words of the workspace: what the embedded model needs.
#[cfg(feature = "embedded-only")]
pub const STATE: usize = dims::STATE;
/// Widest population the workspace holds: that of the embedded model.
#[cfg(feature = "embedded-only")]
pub const WIDTH: usize = dims::WIDTH;
/// Observation values a request may carry: the embedded model's.
#[cfg(feature = "embedded-only")]
pub const OBS: usize = dims::OBS;
/// Action values: the embedded model's.
#[cfg(feature = "embedded-only")]
pub const ACT: usize = dims::ACT;
/// Command-history values: the embedded model's.
#[cfg(feature = "embedded-only")]
pub const HISTORY: usize = dims::HISTORY;
/// Populations with spike counts: the embedded model's.
#[cfg(feature = "embedded-only")]
pub const POPULATIONS: usize = dims::POPULATIONS;
/// Output neurons: the embedded model's.
#[cfg(feature = "embedded-only")]
pub const OUTPUTS: usize = dims::OUTPUTS;

/// State words of the workspace: every model a controller accepts.
#[cfg(not(feature = "embedded-only"))]
pub const STATE: usize = hil_link::WORKSPACE_STATE;
/// Widest population of the workspace: every model a controller accepts.
#[cfg(not(feature = "embedded-only"))]
pub const WIDTH: usize = hil_link::WORKSPACE_WIDTH;
/// Observation values a request may carry: the protocol's limit.
#[cfg(not(feature = "embedded-only"))]
pub const OBS: usize = hil_link::MAX_OBS;
/// Action values: the protocol's limit.
#[cfg(not(feature = "embedded-only"))]
pub const ACT: usize = hil_link::MAX_ACTIONS;
/// Command-history values: the largest history.
#[cfg(not(feature = "embedded-only"))]
pub const HISTORY: usize = snn_core::MAX_HISTORY_VALUES;
/// Populations with spike counts: the protocol's limit.
#[cfg(not(feature = "embedded-only"))]
pub const POPULATIONS: usize = hil_link::MAX_POPULATIONS;
/// Output neurons: the protocol's limit.
#[cfg(not(feature = "embedded-only"))]
pub const OUTPUTS: usize = hil_link::MAX_OUTPUT_COUNTS;

/// The firmware's workspace.
pub type Ws = Workspace<FixedPath, STATE, WIDTH>;

/// The model file embedded at build time (`SNN_MODEL`, see build.rs).
pub fn builtin() -> &'static [u8] {
    &FILE.0
}

/// One inference of `actor` in `ws` (see [`FixedActor::infer`]).
///
/// Never inlined, so that a size-optimised caller does not pull the loops into its own frame
/// and optimisation level.
#[inline(never)]
pub fn infer(
    actor: &FixedActor<'_, '_>,
    ws: &mut Ws,
    obs: &[Q16],
    action: &mut [Q16],
    counters: &mut Counters,
) -> Result<(), InferError> {
    #[cfg(feature = "embedded-only")]
    return actor.infer_with::<{ dims::GENERAL }, STATE, WIDTH>(ws, obs, action, counters);
    #[cfg(not(feature = "embedded-only"))]
    actor.infer(ws, obs, action, counters)
}
