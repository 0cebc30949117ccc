//! The byte link between a hardware-in-the-loop host and the actor firmware.
//!
//! Every message is one frame: `COBS(body) ‖ COBS(crc32_le(COBS(body))) ‖ 0x00`, where
//! `body = seq (u16 LE) ‖ postcard(message)`. The CRC-32 covers the exact bytes on the wire, so
//! a frame with any one byte changed, or with an error burst of up to 32 bits in its body, is
//! rejected deterministically, not just with probability 1 − 2⁻³². The host sends [`Request`]s, the firmware answers each with exactly one
//! [`Response`] carrying the same sequence number. See [`frame`] for the layout and [`msg`] for the
//! messages; [`adc`] holds the integer ADC mapping both sides share.
#![no_std]

// clap's derived code (feature `clap`, hosts only) names `std` paths.
#[cfg(feature = "clap")]
extern crate std;

pub mod adc;
pub mod control;
pub mod deploy;
pub mod frame;
pub mod msg;
pub mod wire;

pub use control::{ControlState, missed_frames};
pub use deploy::{
    ActorShape, ControllerWorkspace, F32Workspace, LimitError, Quant, WORKSPACE_STATE,
    WORKSPACE_WIDTH, check_shape, load_model, model_crc,
};
pub use frame::{
    FrameError, FrameReader, MAX_FRAME, MAX_RAW, Scanned, decode, encode, frame_capacity,
    frame_raw, unframe,
};
pub use msg::*;
