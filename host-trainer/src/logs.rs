//! The run's logs: evaluation and metric rows, the running sums of a logging interval, and their
//! CSV files.

use std::fmt::Write as _;

/// One evaluation: mean and std of the episode returns, mean episode length.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalRow {
    /// Env steps taken when the evaluation ran.
    pub step: u64,
    /// Mean return over the episodes.
    pub return_mean: f64,
    /// Standard deviation of the returns (population).
    pub return_std: f64,
    /// Mean episode length.
    pub episode_len_mean: f64,
}

impl EvalRow {
    /// The row of an evaluation at `step` with these episode returns and lengths.
    pub fn of(step: u64, returns: &[f64], lens: &[usize]) -> Self {
        let (return_mean, return_std) = crate::evaluate::mean_std(returns);
        EvalRow {
            step,
            return_mean,
            return_std,
            episode_len_mean: lens.iter().sum::<usize>() as f64 / lens.len().max(1) as f64,
        }
    }
}

/// Training metrics averaged over one logging interval.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MetricRow {
    /// Env steps taken at the end of the interval.
    pub step: u64,
    /// Mean critic loss.
    pub critic_loss: f64,
    /// Mean actor loss (none if the actor was not updated in the interval).
    pub actor_loss: Option<f64>,
    /// Mean proxy loss (none without a proxy).
    pub proxy_loss: Option<f64>,
    /// MSE between target and online actions on the last batch (paper Fig. 2(d)).
    pub target_gap: f64,
    /// Firing rate of each spiking layer in the last actor update.
    pub firing_rates: Vec<f32>,
    /// Env steps per second over the interval (wall clock; not part of determinism).
    pub steps_per_s: f64,
}

/// Sums and counts of the losses of the current logging interval (persisted in checkpoints, so
/// a resumed run logs the same means).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(from = "IntervalRepr")]
pub struct IntervalSums {
    /// Sum of the critic losses.
    pub critic_loss: f64,
    /// Critic updates.
    pub critic_updates: f64,
    /// Sum of the actor losses.
    pub actor_loss: f64,
    /// Actor updates.
    pub actor_updates: f64,
    /// Sum of the proxy losses.
    pub proxy_loss: f64,
    /// Proxy updates.
    pub proxy_updates: f64,
}

/// The named form, and the `[f64; 6]` of checkpoints written before the names (same order).
#[derive(serde::Deserialize)]
#[serde(untagged)]
enum IntervalRepr {
    Named {
        critic_loss: f64,
        critic_updates: f64,
        actor_loss: f64,
        actor_updates: f64,
        proxy_loss: f64,
        proxy_updates: f64,
    },
    Indexed([f64; 6]),
}

impl From<IntervalRepr> for IntervalSums {
    fn from(r: IntervalRepr) -> Self {
        let [
            critic_loss,
            critic_updates,
            actor_loss,
            actor_updates,
            proxy_loss,
            proxy_updates,
        ] = match r {
            IntervalRepr::Named {
                critic_loss,
                critic_updates,
                actor_loss,
                actor_updates,
                proxy_loss,
                proxy_updates,
            } => [
                critic_loss,
                critic_updates,
                actor_loss,
                actor_updates,
                proxy_loss,
                proxy_updates,
            ],
            IntervalRepr::Indexed(a) => a,
        };
        IntervalSums {
            critic_loss,
            critic_updates,
            actor_loss,
            actor_updates,
            proxy_loss,
            proxy_updates,
        }
    }
}

impl IntervalSums {
    /// Adds one training step's losses.
    pub fn add(&mut self, critic: f32, actor: Option<f32>, proxy: Option<f32>) {
        self.critic_loss += f64::from(critic);
        self.critic_updates += 1.0;
        if let Some(a) = actor {
            self.actor_loss += f64::from(a);
            self.actor_updates += 1.0;
        }
        if let Some(p) = proxy {
            self.proxy_loss += f64::from(p);
            self.proxy_updates += 1.0;
        }
    }

    /// Mean critic, actor and proxy losses (`None` where nothing was updated).
    pub fn means(&self) -> (Option<f64>, Option<f64>, Option<f64>) {
        let mean = |s: f64, n: f64| (n > 0.0).then(|| s / n);
        (
            mean(self.critic_loss, self.critic_updates),
            mean(self.actor_loss, self.actor_updates),
            mean(self.proxy_loss, self.proxy_updates),
        )
    }
}

/// `evals.csv`: `step,return_mean,return_std,episode_len_mean`.
pub fn evals_csv(rows: &[EvalRow]) -> String {
    let mut s = String::from("step,return_mean,return_std,episode_len_mean\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{}",
            r.step, r.return_mean, r.return_std, r.episode_len_mean
        );
    }
    s
}

/// `metrics.csv` with one firing-rate column per spiking layer (`layers`, 0 for ANNs).
pub fn metrics_csv(rows: &[MetricRow], layers: usize) -> String {
    let mut s = String::from("step,critic_loss,actor_loss,proxy_loss,target_gap");
    for l in 0..layers {
        let _ = write!(s, ",firing_rate_l{}", l + 1);
    }
    s.push_str(",steps_per_s\n");
    for r in rows {
        let opt = |x: Option<f64>| x.map_or("NaN".to_string(), |v| v.to_string());
        let _ = write!(
            s,
            "{},{},{},{},{}",
            r.step,
            r.critic_loss,
            opt(r.actor_loss),
            opt(r.proxy_loss),
            r.target_gap
        );
        for l in 0..layers {
            let _ = write!(s, ",{}", r.firing_rates.get(l).copied().unwrap_or(f32::NAN));
        }
        let _ = writeln!(s, ",{:.2}", r.steps_per_s);
    }
    s
}
