//! Batched f32 layers with explicit forward and backward passes, optimisers and the trainer's networks.
//!
//! - [`gemm`]: the one matrix-product trait ([`Gemm`]) and its `gemm`-crate kernel.
//! - [`params`]: flat parameter/gradient buffers ([`ParamBuf`]), their layout and init, [`Adam`],
//!   Polyak averaging and copy.
//! - [`layers`]: [`Linear`], ReLU, [`TanhScale`], MSE.
//! - [`mlp`]: [`Mlp`] and the MLP actors (TD3's ANN actor, PT's proxy); [`critic`]: [`TwinCritic`].
//! - [`spike_products`]: products with binary spike matrices in the deployed event order (AVX2/AVX-512);
//!   [`parallel`]: splitting rows or neurons over two cores without changing a result.
//!
//! All batches are row-major `rows x features` contiguous buffers; workspaces are allocated once for a
//! maximum batch, so training steps do not allocate.

pub mod critic;
pub mod gemm;
pub mod layers;
pub mod mlp;
pub mod parallel;
pub mod params;
pub mod spike_products;

pub use critic::TwinCritic;
pub use gemm::{Dims, Gemm, GemmEngine, MatRef, Op, Parallelism};
pub use layers::{
    Linear, TanhScale, mse_backward, mse_loss, relu_backward, relu_forward, squared_error_backward,
    squared_error_loss,
};
pub use mlp::{Head, Mlp, MlpActor, PROXY_HIDDEN, TD3_HIDDEN};
pub use params::{Adam, Init, ParamBuf, ParamLayout};

/// Invalid network configurations.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NnError {
    /// An MLP needs at least an input and an output size.
    #[error("an MLP needs at least 2 layer sizes, got {0}")]
    TooFewLayers(usize),
    /// Every layer needs at least one unit.
    #[error("layer size {index} is zero")]
    ZeroWidth {
        /// Position in the size list.
        index: usize,
    },
    /// Workspaces need room for at least one row.
    #[error("the maximum batch size must be at least 1")]
    ZeroRows,
    /// The tanh head's dimension must equal the last layer's width.
    #[error("tanh head has {head} dimensions but the network outputs {output}")]
    HeadWidth {
        /// Dimensions of the head.
        head: usize,
        /// Width of the last layer.
        output: usize,
    },
    /// Action bounds must be non-empty and of equal length.
    #[error("action bounds have {low} lower and {high} upper values")]
    BoundsLength {
        /// Number of lower bounds.
        low: usize,
        /// Number of upper bounds.
        high: usize,
    },
    /// Each action dimension needs finite bounds with `low < high`.
    #[error("action bounds of dimension {index} are not finite with low < high: [{low}, {high}]")]
    BadBounds {
        /// The offending dimension.
        index: usize,
        /// Its lower bound.
        low: f32,
        /// Its upper bound.
        high: f32,
    },
}
