//! Training of spiking actors with TD3 and the proxy target on the Gymnasium MuJoCo v4 tasks.

pub mod env;
pub mod nn;
pub mod spiking;
