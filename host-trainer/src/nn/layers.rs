//! Batched layers with explicit forward and backward passes on row-major `rows x features` buffers.
//!
//! Shapes are taken from slice lengths: a batch of `rows` inputs to a layer with `in_dim` inputs is a
//! slice of exactly `rows · in_dim` values. Backward passes overwrite their outputs (no accumulation),
//! so gradient buffers never need zeroing.

use std::ops::Range;

use super::NnError;
use super::gemm::{Dims, Gemm, MatRef};
use super::params::{Init, ParamLayout};

/// A fully connected layer `y = x · Wᵀ + b` whose parameters live in a flat buffer.
///
/// `W` is stored row-major `out_dim x in_dim` (PyTorch's `weight` layout), `b` has `out_dim` values.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Linear {
    /// Number of input features.
    pub in_dim: usize,
    /// Number of output features.
    pub out_dim: usize,
    /// Position of `W` in the parameter buffer.
    pub weight: Range<usize>,
    /// Position of `b` in the parameter buffer.
    pub bias: Range<usize>,
}

impl Linear {
    /// Reserves `W` then `b` in `layout`, both with PyTorch's default init U(±1/sqrt(in_dim)).
    pub fn new(layout: &mut ParamLayout, in_dim: usize, out_dim: usize) -> Self {
        let init = Init::torch_default(in_dim);
        let weight = layout.alloc(in_dim * out_dim, init);
        let bias = layout.alloc(out_dim, init);
        Self {
            in_dim,
            out_dim,
            weight,
            bias,
        }
    }

    /// Number of rows in a batch `x` of inputs.
    fn rows(&self, x: &[f32]) -> usize {
        assert_eq!(
            x.len() % self.in_dim,
            0,
            "linear: input length is not a multiple of in_dim"
        );
        x.len() / self.in_dim
    }

    /// FLOPs of one forward product over `rows` rows (also the cost of each backward product).
    pub fn flops(&self, rows: usize) -> u64 {
        2 * (rows * self.in_dim * self.out_dim) as u64
    }

    /// `y = x · Wᵀ + b` for `x` of `rows x in_dim` and `y` of `rows x out_dim`.
    pub fn forward(&self, g: &dyn Gemm, params: &[f32], x: &[f32], y: &mut [f32]) {
        let rows = self.rows(x);
        assert_eq!(
            y.len(),
            rows * self.out_dim,
            "linear: output length mismatch"
        );
        // Seeding C with the bias lets the product accumulate onto it: one pass fewer than adding after.
        let b = &params[self.bias.clone()];
        y.chunks_exact_mut(self.out_dim)
            .for_each(|row| row.copy_from_slice(b));
        let dims = Dims {
            m: rows,
            n: self.out_dim,
            k: self.in_dim,
        };
        g.gemm(
            dims,
            MatRef::n(x),
            MatRef::t(&params[self.weight.clone()]),
            y,
            1.0,
            1.0,
        );
    }

    /// Writes `dW = dyᵀ · x` and `db = Σ_rows dy` into the layer's slots of `grads`.
    pub fn backward_params(&self, g: &dyn Gemm, x: &[f32], dy: &[f32], grads: &mut [f32]) {
        let rows = self.rows(x);
        assert_eq!(
            dy.len(),
            rows * self.out_dim,
            "linear: output-gradient length mismatch"
        );
        let dims = Dims {
            m: self.out_dim,
            n: self.in_dim,
            k: rows,
        };
        g.gemm(
            dims,
            MatRef::t(dy),
            MatRef::n(x),
            &mut grads[self.weight.clone()],
            1.0,
            0.0,
        );
        let db = &mut grads[self.bias.clone()];
        db.fill(0.0);
        for row in dy.chunks_exact(self.out_dim) {
            db.iter_mut().zip(row).for_each(|(d, &r)| *d += r);
        }
    }

    /// Writes `dx = dy · W` for `dy` of `rows x out_dim` into `dx` of `rows x in_dim`.
    pub fn backward_input(&self, g: &dyn Gemm, params: &[f32], dy: &[f32], dx: &mut [f32]) {
        assert_eq!(
            dy.len() % self.out_dim,
            0,
            "linear: output-gradient length is not a multiple of out_dim"
        );
        let rows = dy.len() / self.out_dim;
        assert_eq!(
            dx.len(),
            rows * self.in_dim,
            "linear: input-gradient length mismatch"
        );
        let dims = Dims {
            m: rows,
            n: self.in_dim,
            k: self.out_dim,
        };
        g.gemm(
            dims,
            MatRef::n(dy),
            MatRef::n(&params[self.weight.clone()]),
            dx,
            1.0,
            0.0,
        );
    }
}

/// ReLU in place: `x = max(x, 0)`.
pub fn relu_forward(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = v.max(0.0));
}

/// ReLU backward in place from the layer's output `y`: `dy = dy · [y > 0]` (gradient 0 at the kink, as torch).
pub fn relu_backward(y: &[f32], dy: &mut [f32]) {
    assert_eq!(y.len(), dy.len(), "relu: length mismatch");
    dy.iter_mut()
        .zip(y)
        .for_each(|(d, &v)| *d = if v > 0.0 { *d } else { 0.0 });
}

/// `a = offset + scale · tanh(z)` per action dimension, mapping onto the bounds `[low, high]`.
///
/// With symmetric bounds `±max_action` this is the reference code's `max_action · tanh(z)`.
#[derive(Clone, Debug, PartialEq)]
pub struct TanhScale {
    scale: Vec<f32>,
    offset: Vec<f32>,
}

impl TanhScale {
    /// Scaling onto `[low[i], high[i]]` per dimension.
    ///
    /// # Errors
    /// If the bound vectors are empty, differ in length, or some `low[i] >= high[i]` or is not finite.
    pub fn from_bounds(low: &[f32], high: &[f32]) -> Result<Self, NnError> {
        if low.is_empty() || low.len() != high.len() {
            return Err(NnError::BoundsLength {
                low: low.len(),
                high: high.len(),
            });
        }
        if let Some(i) = (0..low.len())
            .find(|&i| !(low[i].is_finite() && high[i].is_finite() && low[i] < high[i]))
        {
            return Err(NnError::BadBounds {
                index: i,
                low: low[i],
                high: high[i],
            });
        }
        let scale = low.iter().zip(high).map(|(&l, &h)| 0.5 * (h - l)).collect();
        let offset = low.iter().zip(high).map(|(&l, &h)| 0.5 * (h + l)).collect();
        Ok(Self { scale, offset })
    }

    /// Symmetric bounds `±max_action` on `dim` dimensions.
    ///
    /// # Errors
    /// If `dim == 0` or `max_action` is not positive and finite.
    pub fn symmetric(max_action: f32, dim: usize) -> Result<Self, NnError> {
        Self::from_bounds(&vec![-max_action; dim], &vec![max_action; dim])
    }

    /// Number of action dimensions.
    pub fn dim(&self) -> usize {
        self.scale.len()
    }

    /// Half-widths of the bounds (`max_action` for symmetric bounds).
    pub fn scale(&self) -> &[f32] {
        &self.scale
    }

    /// Writes `t = tanh(z)` (kept for backward) and `a = offset + scale · t`.
    pub fn forward(&self, z: &[f32], t: &mut [f32], a: &mut [f32]) {
        assert!(
            z.len() == t.len() && z.len() == a.len(),
            "tanh-scale: length mismatch"
        );
        assert_eq!(
            z.len() % self.dim(),
            0,
            "tanh-scale: length is not a multiple of the action dim"
        );
        for ((zr, tr), ar) in z
            .chunks_exact(self.dim())
            .zip(t.chunks_exact_mut(self.dim()))
            .zip(a.chunks_exact_mut(self.dim()))
        {
            for i in 0..zr.len() {
                tr[i] = zr[i].tanh();
                ar[i] = self.offset[i] + self.scale[i] * tr[i];
            }
        }
    }

    /// Writes `dz = da · scale · (1 - t²)` from the `t` kept by [`TanhScale::forward`].
    pub fn backward(&self, t: &[f32], da: &[f32], dz: &mut [f32]) {
        assert!(
            t.len() == da.len() && t.len() == dz.len(),
            "tanh-scale: length mismatch"
        );
        for ((tr, dar), dzr) in t
            .chunks_exact(self.dim())
            .zip(da.chunks_exact(self.dim()))
            .zip(dz.chunks_exact_mut(self.dim()))
        {
            for i in 0..tr.len() {
                dzr[i] = dar[i] * self.scale[i] * (1.0 - tr[i] * tr[i]);
            }
        }
    }
}

/// Mean squared error over all elements, as `torch.nn.functional.mse_loss` with `reduction='mean'`.
pub fn mse_loss(pred: &[f32], target: &[f32]) -> f32 {
    squared_error_loss(pred, target, pred.len())
}

/// `Σ (pred − target)² / denom`: the MSE for `denom` = the element count, a per-sample sum for
/// `denom` = the number of rows.
pub fn squared_error_loss(pred: &[f32], target: &[f32], denom: usize) -> f32 {
    assert_eq!(pred.len(), target.len(), "mse: length mismatch");
    // f64 accumulation keeps the reported loss independent of summation order at the 1e-7 level.
    let sum: f64 = pred
        .iter()
        .zip(target)
        .map(|(&p, &t)| f64::from(p - t).powi(2))
        .sum();
    (sum / denom as f64) as f32
}

/// Gradient of [`mse_loss`] with respect to `pred`: `d = 2 (pred - target) / n`.
pub fn mse_backward(pred: &[f32], target: &[f32], dpred: &mut [f32]) {
    squared_error_backward(pred, target, pred.len(), dpred);
}

/// Gradient of [`squared_error_loss`] with respect to `pred`: `d = 2 (pred - target) / denom`.
pub fn squared_error_backward(pred: &[f32], target: &[f32], denom: usize, dpred: &mut [f32]) {
    assert!(
        pred.len() == target.len() && pred.len() == dpred.len(),
        "mse: length mismatch"
    );
    let k = 2.0 / denom as f32;
    for ((d, &p), &t) in dpred.iter_mut().zip(pred).zip(target) {
        *d = k * (p - t);
    }
}
