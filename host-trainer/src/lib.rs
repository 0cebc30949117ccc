//! Training of spiking actors with TD3 and the proxy target on the Gymnasium MuJoCo v4 tasks.

pub mod checkpoint;
pub mod config;
pub mod export;
pub mod nn;
pub mod plot;
pub mod replay_buffer;
pub mod spiking;
pub mod td3;
pub mod train;
