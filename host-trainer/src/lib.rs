//! Training of spiking actors with TD3 and the proxy target on the Gymnasium MuJoCo v4 tasks.
//!
//! Configuration ([`config`]) → networks ([`nn`], [`spiking`]) → learner ([`learner`], [`td3`],
//! [`replay_buffer`]) → the loop ([`train`]) writing its folder ([`run_dir`], [`logs`],
//! [`checkpoint`]) → [`evaluate`], [`export`] to snn-core's model file, [`plot`].

pub mod checkpoint;
pub mod config;
pub mod control_loop;
pub mod evaluate;
pub mod export;
pub mod learner;
pub mod logs;
pub mod method;
pub mod nn;
pub mod plot;
pub mod replay_buffer;
pub mod run_dir;
pub mod smoothness;
pub mod spiking;
pub mod stats;
pub mod sweep;
pub mod table;
pub mod td3;
pub mod train;
pub mod version;
