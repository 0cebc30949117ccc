//! Hardware-in-the-loop simulation of an exported spiking actor.
