//! The replay buffer: a ring of transitions, sampled uniformly with replacement (sfujim/TD3).

use rand::Rng;

/// A batch of transitions laid out row-major, ready for the networks.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// Rows in the batch.
    pub rows: usize,
    /// Observations, `rows × obs_dim`.
    pub obs: Vec<f32>,
    /// Actions taken, `rows × act_dim`.
    pub action: Vec<f32>,
    /// Rewards.
    pub reward: Vec<f32>,
    /// Next observations.
    pub next_obs: Vec<f32>,
    /// 0 where the episode terminated (not merely truncated), else 1.
    pub not_done: Vec<f32>,
}

impl Batch {
    /// A batch with room for `rows` transitions of the given dimensions.
    pub fn new(rows: usize, obs_dim: usize, act_dim: usize) -> Self {
        Batch {
            rows,
            obs: vec![0.0; rows * obs_dim],
            action: vec![0.0; rows * act_dim],
            reward: vec![0.0; rows],
            next_obs: vec![0.0; rows * obs_dim],
            not_done: vec![0.0; rows],
        }
    }
}

/// Fixed-capacity storage of transitions; the oldest is overwritten when full.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    capacity: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    not_done: Vec<f32>,
}

impl ReplayBuffer {
    /// An empty buffer; memory grows with use up to `capacity` transitions.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        ReplayBuffer {
            obs_dim,
            act_dim,
            capacity: capacity.max(1),
            len: 0,
            next: 0,
            obs: Vec::new(),
            action: Vec::new(),
            reward: Vec::new(),
            next_obs: Vec::new(),
            not_done: Vec::new(),
        }
    }

    /// Stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum number of transitions.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Stores one transition; `done` is the stored flag (terminated, not truncated).
    pub fn push(&mut self, obs: &[f32], action: &[f32], reward: f32, next_obs: &[f32], done: bool) {
        debug_assert_eq!(obs.len(), self.obs_dim);
        debug_assert_eq!(action.len(), self.act_dim);
        let (od, ad) = (self.obs_dim, self.act_dim);
        let nd = if done { 0.0 } else { 1.0 };
        if self.len < self.capacity && self.next == self.len {
            self.obs.extend_from_slice(obs);
            self.action.extend_from_slice(action);
            self.reward.push(reward);
            self.next_obs.extend_from_slice(next_obs);
            self.not_done.push(nd);
        } else {
            let i = self.next;
            self.obs[i * od..(i + 1) * od].copy_from_slice(obs);
            self.action[i * ad..(i + 1) * ad].copy_from_slice(action);
            self.reward[i] = reward;
            self.next_obs[i * od..(i + 1) * od].copy_from_slice(next_obs);
            self.not_done[i] = nd;
        }
        self.next = (self.next + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Fills `batch` with `batch.rows` transitions drawn uniformly with replacement.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R, batch: &mut Batch) {
        assert!(!self.is_empty(), "replay: sampling an empty buffer");
        let (od, ad) = (self.obs_dim, self.act_dim);
        for r in 0..batch.rows {
            let i = rng.random_range(0..self.len);
            batch.obs[r * od..(r + 1) * od].copy_from_slice(&self.obs[i * od..(i + 1) * od]);
            batch.action[r * ad..(r + 1) * ad].copy_from_slice(&self.action[i * ad..(i + 1) * ad]);
            batch.reward[r] = self.reward[i];
            batch.next_obs[r * od..(r + 1) * od]
                .copy_from_slice(&self.next_obs[i * od..(i + 1) * od]);
            batch.not_done[r] = self.not_done[i];
        }
    }

    /// Every stored array with its name, for checkpoints.
    pub fn arrays(&self) -> [(&'static str, &[f32]); 5] {
        let [o, a, r, n, d] = Self::ARRAY_NAMES;
        [
            (o, &self.obs),
            (a, &self.action),
            (r, &self.reward),
            (n, &self.next_obs),
            (d, &self.not_done),
        ]
    }

    /// Names of the arrays of [`ReplayBuffer::arrays`], in the order [`ReplayBuffer::restore`] takes them.
    pub const ARRAY_NAMES: [&'static str; 5] = [
        "replay.obs",
        "replay.action",
        "replay.reward",
        "replay.next_obs",
        "replay.not_done",
    ];

    /// Write position and length, for checkpoints.
    pub fn cursor(&self) -> (usize, usize) {
        (self.len, self.next)
    }

    /// Rebuilds a buffer from checkpointed arrays; `None` if they do not fit together.
    pub fn restore(
        capacity: usize,
        obs_dim: usize,
        act_dim: usize,
        (len, next): (usize, usize),
        [obs, action, reward, next_obs, not_done]: [Vec<f32>; 5],
    ) -> Option<Self> {
        let ok = len <= capacity
            && next < capacity.max(1)
            && obs.len() == len * obs_dim
            && action.len() == len * act_dim
            && reward.len() == len
            && next_obs.len() == len * obs_dim
            && not_done.len() == len;
        ok.then(|| ReplayBuffer {
            obs_dim,
            act_dim,
            capacity: capacity.max(1),
            len,
            next,
            obs,
            action,
            reward,
            next_obs,
            not_done,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn ring_overwrites_the_oldest_and_samples_only_stored_rows() {
        let mut rb = ReplayBuffer::new(3, 1, 1);
        for i in 0..5 {
            let x = i as f32;
            rb.push(&[x], &[x], x, &[x + 0.5], i == 4);
        }
        assert_eq!(rb.len(), 3);
        let mut b = Batch::new(200, 1, 1);
        rb.sample(&mut ChaCha8Rng::seed_from_u64(0), &mut b);
        let mut seen: Vec<f32> = b.reward.clone();
        seen.sort_by(f32::total_cmp);
        seen.dedup();
        assert_eq!(seen, vec![2.0, 3.0, 4.0]);
        for r in 0..b.rows {
            assert_eq!(b.obs[r], b.reward[r]);
            assert_eq!(b.next_obs[r], b.reward[r] + 0.5);
            assert_eq!(b.not_done[r], if b.reward[r] == 4.0 { 0.0 } else { 1.0 });
        }
    }
}
