//! TD3's twin Q critics `cat(s, a) -> hidden (ReLU) -> 1`, optionally one critic per core.

use rand::Rng;

use super::NnError;
use super::gemm::Gemm;
use super::layers::{mse_backward, mse_loss};
use super::mlp::{Head, Mlp};
use super::params::{ParamBuf, ParamLayout};

/// Two independent Q networks on `cat(obs, act)`, with Q1's parameters followed by Q2's in one buffer.
///
/// With [`TwinCritic::set_concurrent`] the two networks run on two Rayon threads (`rayon::join`),
/// and the actor loss, which needs Q1 only, runs Q1 on the two halves of the batch; pass a
/// single-threaded [`Gemm`] then, since one thread per small product is what pays here.
#[derive(Clone, Debug)]
pub struct TwinCritic {
    /// Parameters of Q1 (first half) and Q2 (second half), with their gradients.
    pub params: ParamBuf,
    q: [Mlp; 2],
    obs_dim: usize,
    act_dim: usize,
    concurrent: bool,
    /// Per-critic scratch for dL/dQ.
    d_q: [Vec<f32>; 2],
    /// Scratch for min(Q1, Q2).
    q_min: Vec<f32>,
    /// Scratch for dL/da of the actor loss.
    d_act: Vec<f32>,
}

/// Writes `cat(obs, act)` row by row into a critic's input buffer.
fn fill_input(q: &mut Mlp, obs: &[f32], act: &[f32], obs_dim: usize, act_dim: usize) {
    assert_eq!(
        obs.len() % obs_dim,
        0,
        "critic: observation length is not a multiple of obs_dim"
    );
    let rows = obs.len() / obs_dim;
    assert_eq!(act.len(), rows * act_dim, "critic: action length mismatch");
    let input = q.input_mut(rows);
    for ((row, o), a) in input
        .chunks_exact_mut(obs_dim + act_dim)
        .zip(obs.chunks_exact(obs_dim))
        .zip(act.chunks_exact(act_dim))
    {
        row[..obs_dim].copy_from_slice(o);
        row[obs_dim..].copy_from_slice(a);
    }
}

/// Runs `a` and `b` on two Rayon threads or one after the other.
fn twin<A, B, RA, RB>(concurrent: bool, a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    if concurrent {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}

impl TwinCritic {
    /// Twin critics with the given hidden sizes, PyTorch-default init from `rng` (Q1 drawn first),
    /// workspaces for up to `max_rows` rows, running sequentially until [`TwinCritic::set_concurrent`].
    ///
    /// # Errors
    /// As [`Mlp::new`], e.g. a zero dimension.
    pub fn new<R: Rng + ?Sized>(
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        max_rows: usize,
        rng: &mut R,
    ) -> Result<Self, NnError> {
        let mut sizes = vec![obs_dim + act_dim];
        sizes.extend_from_slice(hidden);
        sizes.push(1);
        let mut layout = ParamLayout::new();
        let q1 = Mlp::new(&mut layout, &sizes, Head::Linear, max_rows)?;
        let q2 = Mlp::new(&mut layout, &sizes, Head::Linear, max_rows)?;
        Ok(Self {
            params: layout.init(rng),
            q: [q1, q2],
            obs_dim,
            act_dim,
            concurrent: false,
            d_q: [vec![0.0; max_rows], vec![0.0; max_rows]],
            q_min: vec![0.0; max_rows],
            d_act: vec![0.0; max_rows * act_dim],
        })
    }

    /// Whether Q1 and Q2 (or, for the actor loss, two half-batches) run on two Rayon threads.
    pub fn set_concurrent(&mut self, concurrent: bool) {
        self.concurrent = concurrent;
    }

    /// The two networks' structures; [`Mlp::region`] locates each in [`TwinCritic::params`].
    pub fn nets(&self) -> &[Mlp; 2] {
        &self.q
    }

    /// `min(Q1, Q2)(obs, act)` per row, the clipped double-Q target before reward and discount.
    pub fn min_q(&mut self, g: &dyn Gemm, obs: &[f32], act: &[f32]) -> &[f32] {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let split = self.q[0].region().end;
        let (p1, p2) = self.params.values.split_at(split);
        let [q1, q2] = &mut self.q;
        let run = |q: &mut Mlp, p: &[f32]| {
            fill_input(q, obs, act, od, ad);
            q.forward_input(g, p);
        };
        twin(self.concurrent, || run(q1, p1), || run(q2, p2));
        let rows = obs.len() / od;
        let out = &mut self.q_min[..rows];
        for ((m, &a), &b) in out
            .iter_mut()
            .zip(self.q[0].output())
            .zip(self.q[1].output())
        {
            *m = a.min(b);
        }
        out
    }

    /// TD3's critic loss `MSE(Q1(s,a), y) + MSE(Q2(s,a), y)`; writes its gradient into `params.grads`
    /// and returns the loss.
    pub fn loss_backward(&mut self, g: &dyn Gemm, obs: &[f32], act: &[f32], y: &[f32]) -> f32 {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let split = self.q[0].region().end;
        let (p1, p2) = self.params.values.split_at(split);
        let (g1, g2) = self.params.grads.split_at_mut(split);
        let [q1, q2] = &mut self.q;
        let [d1, d2] = &mut self.d_q;
        let run = |q: &mut Mlp, p: &[f32], grads: &mut [f32], d_q: &mut [f32]| {
            fill_input(q, obs, act, od, ad);
            let pred = q.forward_input(g, p);
            let d_q = &mut d_q[..pred.len()];
            let loss = mse_loss(pred, y);
            mse_backward(pred, y, d_q);
            q.backward(g, p, Some(grads), d_q, false);
            loss
        };
        let (l1, l2) = twin(
            self.concurrent,
            || run(q1, p1, g1, d1),
            || run(q2, p2, g2, d2),
        );
        l1 + l2
    }

    /// TD3's actor loss `-mean Q1(obs, act)` and its gradient with respect to `act` (`rows x act_dim`).
    ///
    /// The critic's parameter gradients are neither computed nor touched. When concurrent, the two
    /// halves of the batch run through Q1 on two threads (Q2's workspace serves the second half).
    pub fn actor_loss_grad(&mut self, g: &dyn Gemm, obs: &[f32], act: &[f32]) -> (f32, &[f32]) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        assert_eq!(
            obs.len() % od,
            0,
            "critic: observation length is not a multiple of obs_dim"
        );
        let rows = obs.len() / od;
        let [qa, qb] = &mut self.q;
        let p1 = &self.params.values[qa.region()];
        let [da, db] = &mut self.d_q;
        // Σ Q1 over the given rows, and the input gradient of -Σ Q1 / rows.
        let run = |q: &mut Mlp, obs: &[f32], act: &[f32], d_q: &mut [f32]| -> f64 {
            fill_input(q, obs, act, od, ad);
            let qv = q.forward_input(g, p1);
            let sum = qv.iter().map(|&v| f64::from(v)).sum::<f64>();
            let d_q = &mut d_q[..qv.len()];
            d_q.fill(-1.0 / rows as f32);
            q.backward(g, p1, None, d_q, true);
            sum
        };
        let sum = if self.concurrent {
            let r1 = rows.div_ceil(2);
            let (o1, o2) = obs.split_at(r1 * od);
            let (a1, a2) = act.split_at(r1 * ad);
            let (s1, s2) = rayon::join(|| run(qa, o1, a1, da), || run(qb, o2, a2, db));
            s1 + s2
        } else {
            run(qa, obs, act, da)
        };
        let d_act = &mut self.d_act[..rows * ad];
        let halves: &[&Mlp] = if self.concurrent {
            &[&*qa, &*qb]
        } else {
            &[&*qa]
        };
        let grads = halves
            .iter()
            .flat_map(|q| q.input_grad().chunks_exact(od + ad));
        for (da, dx) in d_act.chunks_exact_mut(ad).zip(grads) {
            da.copy_from_slice(&dx[od..]);
        }
        (-(sum / rows as f64) as f32, d_act)
    }
}
