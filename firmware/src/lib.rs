//! The hil-link firmware's parts that do not depend on the board: the request loop, the byte
//! transports, the inference clock and the stack meter. The mps2-an386 image (`src/main.rs`)
//! and the board crates under `boards/` each add a `main`, their pins and their memory map.
#![no_std]

pub mod clock;
pub mod server;
pub mod stack;
pub mod transport;
pub mod uart;
