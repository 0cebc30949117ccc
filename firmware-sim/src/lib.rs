//! Hardware-in-the-loop simulation of an exported spiking actor.
//!
//! A [`Controller`] is what the plant talks to: [`HostMcu`] runs snn-core's fixed-point path in
//! this process, [`QemuMcu`] runs the real Cortex-M4F firmware (`firmware/`) under QEMU and talks
//! to it over the hil-link protocol on two FIFOs. Both answer the same requests with the same
//! bits; only the cost they report differs (host nanoseconds vs guest instructions).
//!
//! [`hil`] closes the loop with the MuJoCo task under the loop conditions of the
//! `loop-conditions` crate (ADC and PWM quantisation, latency, seeded link and sensor faults,
//! the same the trainer trains under), and [`report`] makes the `firmware-sim run` report.

pub mod bench;
pub mod controller;
pub mod footprint;
pub mod heatmap;
pub mod hil;
pub mod host;
pub mod link;
pub mod qemu;
pub mod report;
pub mod robustness;
pub mod serial;

pub use controller::{Controller, ControllerError, Cost, Inference};
pub use hil::{Hil, HilConfig, HilError, InProcessLink, Link};
pub use host::HostMcu;
pub use link::{FrameLink, LinkStats};
pub use qemu::{QemuConfig, QemuLink, QemuMcu, QemuProcess};
pub use report::{Backend, RunOptions, RunReport};
pub use serial::SerialPort;
