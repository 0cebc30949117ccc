//! The deployable spiking actor network.
#![no_std]
