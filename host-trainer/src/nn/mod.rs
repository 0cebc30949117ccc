//! Batched f32 layers with explicit forward and backward passes, optimisers and the trainer's networks.
