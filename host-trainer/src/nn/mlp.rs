//! Multi-layer perceptrons with ReLU hidden layers, and the MLP actors (TD3's ANN actor, PT's proxy).

use std::ops::Range;

use rand::Rng;

use super::NnError;
use super::gemm::Gemm;
use super::layers::{
    Linear, TanhScale, relu_backward, relu_forward, squared_error_backward, squared_error_loss,
};
use super::params::{Adam, ParamBuf, ParamLayout};

/// Hidden sizes of TD3's ANN actor and of the critics (sfujim/TD3).
pub const TD3_HIDDEN: [usize; 2] = [256, 256];
/// Default hidden sizes of the proxy actor (the PT code's `--proxy_hidden_sizes`).
pub const PROXY_HIDDEN: [usize; 2] = [512, 512];

/// What follows the last linear layer.
#[derive(Clone, Debug, PartialEq)]
pub enum Head {
    /// The linear output itself (critics).
    Linear,
    /// `tanh` scaled onto action bounds (actors).
    Tanh(TanhScale),
}

/// Structure and preallocated workspace of an MLP whose parameters live in a caller's flat buffer.
///
/// The MLP occupies [`Mlp::region`] of the owner's buffer; every method takes the slices of the
/// parameter (and gradient) buffers restricted to that region, so several MLPs can share one buffer
/// and still run on different threads.
#[derive(Clone, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    head: Head,
    region: Range<usize>,
    max_rows: usize,
    rows: usize,
    /// `acts[0]` is the input, `acts[l + 1]` the output of layer `l` (after ReLU for hidden
    /// layers, before the head for the last one).
    acts: Vec<Vec<f32>>,
    /// `tanh` of the last layer's output, kept for the head's backward pass.
    tanh: Vec<f32>,
    /// Output of the tanh head.
    out: Vec<f32>,
    /// `deltas[l]` is the loss gradient with respect to `acts[l]` (before ReLU, i.e. already masked).
    deltas: Vec<Vec<f32>>,
}

impl Mlp {
    /// An MLP with layer widths `sizes = [input, hidden.., output]`, reserved in `layout`, with
    /// workspaces for batches of up to `max_rows` rows.
    ///
    /// # Errors
    /// If there are fewer than two sizes, a size or `max_rows` is zero, or a tanh head's dimension
    /// differs from the output size.
    pub fn new(
        layout: &mut ParamLayout,
        sizes: &[usize],
        head: Head,
        max_rows: usize,
    ) -> Result<Self, NnError> {
        if sizes.len() < 2 {
            return Err(NnError::TooFewLayers(sizes.len()));
        }
        if let Some(index) = sizes.iter().position(|&s| s == 0) {
            return Err(NnError::ZeroWidth { index });
        }
        if max_rows == 0 {
            return Err(NnError::ZeroRows);
        }
        let out_dim = sizes[sizes.len() - 1];
        if let Head::Tanh(t) = &head
            && t.dim() != out_dim
        {
            return Err(NnError::HeadWidth {
                head: t.dim(),
                output: out_dim,
            });
        }
        let mut local = ParamLayout::new();
        let layers: Vec<Linear> = sizes
            .windows(2)
            .map(|w| Linear::new(&mut local, w[0], w[1]))
            .collect();
        let region = layout.append(&local);
        let acts = sizes.iter().map(|&s| vec![0.0; s * max_rows]).collect();
        let deltas = sizes.iter().map(|&s| vec![0.0; s * max_rows]).collect();
        let head_buf = match head {
            Head::Linear => 0,
            Head::Tanh(_) => out_dim * max_rows,
        };
        Ok(Self {
            layers,
            head,
            region,
            max_rows,
            rows: 0,
            acts,
            tanh: vec![0.0; head_buf],
            out: vec![0.0; head_buf],
            deltas,
        })
    }

    /// The range of the owner's parameter buffer this MLP occupies.
    pub fn region(&self) -> Range<usize> {
        self.region.clone()
    }

    /// The linear layers, with parameter offsets relative to [`Mlp::region`].
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// Number of input features.
    pub fn in_dim(&self) -> usize {
        self.layers[0].in_dim
    }

    /// Number of output features.
    pub fn out_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out_dim
    }

    /// Largest batch the workspaces hold.
    pub fn max_rows(&self) -> usize {
        self.max_rows
    }

    /// Sets the batch size of the next forward pass and returns its input buffer to fill
    /// (`rows x in_dim`), so callers can assemble inputs such as `cat(s, a)` without a copy.
    ///
    /// # Panics
    /// If `rows` exceeds [`Mlp::max_rows`].
    pub fn input_mut(&mut self, rows: usize) -> &mut [f32] {
        assert!(
            rows <= self.max_rows,
            "mlp: batch of {rows} rows exceeds the workspace's {}",
            self.max_rows
        );
        self.rows = rows;
        let n = rows * self.in_dim();
        &mut self.acts[0][..n]
    }

    /// Forward pass on the input written through [`Mlp::input_mut`]; returns the `rows x out_dim` output.
    pub fn forward_input(&mut self, g: &dyn Gemm, params: &[f32]) -> &[f32] {
        let rows = self.rows;
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let (lo, hi) = self.acts.split_at_mut(l + 1);
            let x = &lo[l][..rows * layer.in_dim];
            let y = &mut hi[0][..rows * layer.out_dim];
            layer.forward(g, params, x, y);
            if l < last {
                relu_forward(y);
            }
        }
        let n = rows * self.out_dim();
        match &self.head {
            Head::Linear => &self.acts[last + 1][..n],
            Head::Tanh(t) => {
                t.forward(
                    &self.acts[last + 1][..n],
                    &mut self.tanh[..n],
                    &mut self.out[..n],
                );
                &self.out[..n]
            }
        }
    }

    /// Forward pass on `x` (`rows x in_dim`); returns the `rows x out_dim` output.
    ///
    /// # Panics
    /// If `x` is not a whole number of rows or has more than [`Mlp::max_rows`] rows.
    pub fn forward(&mut self, g: &dyn Gemm, params: &[f32], x: &[f32]) -> &[f32] {
        assert_eq!(
            x.len() % self.in_dim(),
            0,
            "mlp: input length is not a multiple of in_dim"
        );
        self.input_mut(x.len() / self.in_dim()).copy_from_slice(x);
        self.forward_input(g, params)
    }

    /// The output of the last forward pass.
    pub fn output(&self) -> &[f32] {
        let n = self.rows * self.out_dim();
        match self.head {
            Head::Linear => &self.acts[self.layers.len()][..n],
            Head::Tanh(_) => &self.out[..n],
        }
    }

    /// Backward pass of the last forward pass for the output gradient `d_out` (`rows x out_dim`).
    ///
    /// Writes parameter gradients into `grads` (this MLP's region) when given, and the input
    /// gradient (read it with [`Mlp::input_grad`]) when `input_grad` is set; products for
    /// gradients nobody asked for are skipped.
    pub fn backward(
        &mut self,
        g: &dyn Gemm,
        params: &[f32],
        mut grads: Option<&mut [f32]>,
        d_out: &[f32],
        input_grad: bool,
    ) {
        let rows = self.rows;
        let last = self.layers.len();
        let n = rows * self.out_dim();
        assert_eq!(d_out.len(), n, "mlp: output-gradient length mismatch");
        match &self.head {
            Head::Linear => self.deltas[last][..n].copy_from_slice(d_out),
            Head::Tanh(t) => t.backward(&self.tanh[..n], d_out, &mut self.deltas[last][..n]),
        }
        for (l, layer) in self.layers.iter().enumerate().rev() {
            let x = &self.acts[l][..rows * layer.in_dim];
            let (lo, hi) = self.deltas.split_at_mut(l + 1);
            let dy = &hi[0][..rows * layer.out_dim];
            if let Some(grads) = grads.as_deref_mut() {
                layer.backward_params(g, x, dy, grads);
            }
            if l > 0 || input_grad {
                let dx = &mut lo[l][..rows * layer.in_dim];
                layer.backward_input(g, params, dy, dx);
                if l > 0 {
                    relu_backward(x, dx);
                }
            }
        }
    }

    /// Input gradient (`rows x in_dim`) of the last backward pass that asked for it.
    pub fn input_grad(&self) -> &[f32] {
        &self.deltas[0][..self.rows * self.in_dim()]
    }

    /// Matrix-product FLOPs of a forward pass over `rows` rows.
    pub fn forward_flops(&self, rows: usize) -> u64 {
        self.layers.iter().map(|l| l.flops(rows)).sum()
    }

    /// Matrix-product FLOPs of a backward pass with the given gradients requested.
    pub fn backward_flops(&self, rows: usize, param_grads: bool, input_grad: bool) -> u64 {
        let dw = if param_grads {
            self.forward_flops(rows)
        } else {
            0
        };
        let first_dx = if input_grad {
            self.layers[0].flops(rows)
        } else {
            0
        };
        dw + self.forward_flops(rows) - self.layers[0].flops(rows) + first_dx
    }
}

/// A deterministic MLP actor `obs -> hidden (ReLU) -> act`, with `tanh` scaled onto the action bounds.
///
/// With [`TD3_HIDDEN`] it is TD3's ANN actor; with [`PROXY_HIDDEN`] (or e.g. 800/600) it is the proxy
/// actor of Proxy Target. [`MlpActor::set_data_parallel`] runs the two halves of every batch on two
/// Rayon threads, which uses a second core better than splitting each 256-row product.
#[derive(Clone, Debug)]
pub struct MlpActor {
    /// All weights and biases, with their gradients.
    pub params: ParamBuf,
    mlp: Mlp,
    /// Scratch for the loss gradient with respect to the actions.
    d_act: Vec<f32>,
    split: Option<Split>,
}

/// Workspace of a data-parallel actor for the second half of each batch.
#[derive(Clone, Debug)]
struct Split {
    mlp: Mlp,
    /// Parameter gradients of the second half, added into the actor's after each backward pass.
    grads: Vec<f32>,
    /// Actions of the whole batch, both halves.
    out: Vec<f32>,
}

impl MlpActor {
    /// An actor with the given hidden sizes, initialised from `rng` with PyTorch's default init.
    ///
    /// # Errors
    /// As [`Mlp::new`].
    pub fn new<R: Rng + ?Sized>(
        obs_dim: usize,
        hidden: &[usize],
        bounds: TanhScale,
        max_rows: usize,
        rng: &mut R,
    ) -> Result<Self, NnError> {
        let mut sizes = vec![obs_dim];
        sizes.extend_from_slice(hidden);
        sizes.push(bounds.dim());
        let act_dim = bounds.dim();
        let mut layout = ParamLayout::new();
        let mlp = Mlp::new(&mut layout, &sizes, Head::Tanh(bounds), max_rows)?;
        Ok(Self {
            params: layout.init(rng),
            mlp,
            d_act: vec![0.0; act_dim * max_rows],
            split: None,
        })
    }

    /// Whether each batch is split into two halves run on two Rayon threads (pass a single-threaded
    /// [`Gemm`] then). Results are deterministic but differ from the unsplit ones in the last bits,
    /// since the weight gradients are summed per half.
    pub fn set_data_parallel(&mut self, on: bool) {
        self.split = on.then(|| Split {
            mlp: self.mlp.clone(),
            grads: vec![0.0; self.params.len()],
            out: vec![0.0; self.mlp.max_rows() * self.mlp.out_dim()],
        });
    }

    /// The network's structure and workspace (of the first half of a batch when data-parallel).
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    /// Actions (`rows x act_dim`) for a batch of observations (`rows x obs_dim`).
    pub fn forward(&mut self, g: &dyn Gemm, obs: &[f32]) -> &[f32] {
        let p = &self.params.values;
        let Some(split) = &mut self.split else {
            return self.mlp.forward(g, p, obs);
        };
        let in_dim = self.mlp.in_dim();
        assert_eq!(
            obs.len() % in_dim,
            0,
            "actor: observation length is not a multiple of obs_dim"
        );
        let rows = obs.len() / in_dim;
        let (o1, o2) = obs.split_at(rows.div_ceil(2) * in_dim);
        let mlp = &mut self.mlp;
        let (a1, a2) = rayon::join(|| mlp.forward(g, p, o1), || split.mlp.forward(g, p, o2));
        let out = &mut split.out[..a1.len() + a2.len()];
        out[..a1.len()].copy_from_slice(a1);
        out[a1.len()..].copy_from_slice(a2);
        out
    }

    /// Parameter gradients for the action gradient `d_act` of the last forward pass.
    pub fn backward(&mut self, g: &dyn Gemm, d_act: &[f32]) {
        let p = &self.params.values;
        let grads = &mut self.params.grads;
        let Some(split) = &mut self.split else {
            self.mlp.backward(g, p, Some(grads), d_act, false);
            return;
        };
        let (d1, d2) = d_act.split_at(self.mlp.output().len());
        let mlp = &mut self.mlp;
        rayon::join(
            || mlp.backward(g, p, Some(&mut *grads), d1, false),
            || split.mlp.backward(g, p, Some(&mut split.grads), d2, false),
        );
        grads
            .iter_mut()
            .zip(&split.grads)
            .for_each(|(a, &b)| *a += b);
    }

    fn adam_step(&mut self, adam: &mut Adam) {
        // Data-parallel halves also split the optimiser step between the two threads.
        let threads = if self.split.is_some() { 2 } else { 1 };
        adam.step_with(&mut self.params, threads);
    }

    /// One regression step onto `target` actions: loss `Σ (actor(obs) − target)² / denom` (the
    /// MSE for `denom = target.len()`) and one Adam step.
    ///
    /// This is the proxy update of Proxy Target (target = the spiking actor's actions, treated as
    /// constants). Returns the loss before the step.
    pub fn regression_step(
        &mut self,
        g: &dyn Gemm,
        obs: &[f32],
        target: &[f32],
        denom: usize,
        adam: &mut Adam,
    ) -> f32 {
        let mut d_act = std::mem::take(&mut self.d_act);
        let pred = self.forward(g, obs);
        assert_eq!(
            pred.len(),
            target.len(),
            "regression: target length mismatch"
        );
        let loss = squared_error_loss(pred, target, denom);
        squared_error_backward(pred, target, denom, &mut d_act[..target.len()]);
        self.backward(g, &d_act[..target.len()]);
        self.d_act = d_act;
        self.adam_step(adam);
        loss
    }
}
