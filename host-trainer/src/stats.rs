//! Aggregate statistics for the experiment tables: the paper's per-seed max average return,
//! mean ± std over seeds and APG (Eq. 12), score normalisation, and rliable's interquartile mean
//! and probability of improvement with stratified-bootstrap confidence intervals
//! (Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice").
//!
//! Scores of one method are a [`ScoreMatrix`] of `runs × tasks`, rliable's layout. Everything here
//! is a pure function of its inputs (a bootstrap's inputs include its seed), checked against
//! rliable itself in `tests/stats_rliable.rs` on fixtures recorded by `tools/rliable/run.sh`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Why a statistic could not be computed from its inputs.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    /// Nothing to aggregate: no values, no runs or no tasks.
    #[error("no values to aggregate")]
    Empty,
    /// A value is NaN or infinite.
    #[error("value {index} is not finite: {value}")]
    NonFinite {
        /// Position of the value in its (row-major) input.
        index: usize,
        /// The value.
        value: f64,
    },
    /// Two per-task inputs (performance and baseline, or two methods' tasks) differ in length.
    #[error("{left} tasks against {right}: both sides must cover the same tasks")]
    LengthMismatch {
        /// Tasks on the left-hand side.
        left: usize,
        /// Tasks on the right-hand side.
        right: usize,
    },
    /// The values do not fill a `runs × tasks` matrix.
    #[error("{len} scores do not fill a {runs} runs × {tasks} tasks matrix")]
    Shape {
        /// Runs asked for.
        runs: usize,
        /// Tasks asked for.
        tasks: usize,
        /// Values given.
        len: usize,
    },
    /// A run has another number of task scores than the first run.
    #[error("run {run} has {len} task scores but run 0 has {tasks}")]
    RaggedRow {
        /// The run.
        run: usize,
        /// Its number of scores.
        len: usize,
        /// The first run's number of scores.
        tasks: usize,
    },
    /// APG divides by the baseline, which is only meaningful when it is positive.
    #[error("baseline of task {index} is {value}: APG needs positive baselines")]
    NonPositiveBaseline {
        /// The task.
        index: usize,
        /// Its baseline.
        value: f64,
    },
    /// The reference score equals the random score, so there is no range to normalise by.
    #[error("reference and random score are both {0}: nothing to normalise by")]
    DegenerateRange(f64),
    /// The confidence level is not strictly between 0 and 1.
    #[error("confidence level {0} is not in (0, 1)")]
    Confidence(f64),
    /// A bootstrap was asked for no resamples.
    #[error("a bootstrap needs at least one resample")]
    NoResamples,
    /// The statistic returned NaN or an infinity on the observed scores.
    #[error("the statistic is not finite on the observed scores: {0}")]
    NonFinitePoint(f64),
    /// The statistic returned NaN or an infinity on a bootstrap resample.
    #[error("the statistic is not finite on bootstrap resample {resample}: {value}")]
    NonFiniteStatistic {
        /// The resample.
        resample: usize,
        /// What the statistic returned.
        value: f64,
    },
}

/// The first non-finite value of `xs`, as the error that names it.
fn check_finite(xs: &[f64]) -> Result<(), StatsError> {
    match xs.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(StatsError::NonFinite {
            index,
            value: xs[index],
        }),
        None => Ok(()),
    }
}

/// The paper's per-seed score: the maximum over a run's evaluations of the mean (10-episode)
/// return; `None` if there are no evaluations or one is not finite.
///
/// A non-finite evaluation means a broken run, and skipping it would overstate the seed's score,
/// so it makes the whole score unknown rather than being ignored.
pub fn max_average_return(evals: &[f64]) -> Option<f64> {
    if evals.is_empty() || evals.iter().any(|x| !x.is_finite()) {
        return None;
    }
    evals.iter().copied().reduce(f64::max)
}

/// Mean and population standard deviation (ddof = 0, NumPy's `np.std` default) of `xs`, the
/// "mean ± std over 5 seeds" of the paper's tables.
///
/// The paper does not say which std it reports, but its IDP entries only fit ddof = 0. ANN's
/// 7503 ± 3713 (Table 1) fits four seeds at ≈ 9359.5 and one failed seed at 77: ddof = 0 gives
/// 3713, ddof = 1 4151. PN-ANN's 5653 ± 4540 (Table 11) fits three at ≈ 9359.5 and two at ≈ 93:
/// 4540 against 5075. The solved seeds are at the ≈ 9350 that every other method reaches on IDP.
pub fn mean_std(xs: &[f64]) -> Result<(f64, f64), StatsError> {
    if xs.is_empty() {
        return Err(StatsError::Empty);
    }
    check_finite(xs)?;
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    // Two passes: the squared deviations from the mean, not E[x²] − mean², which cancels
    // catastrophically for returns in the thousands with a std of 1 (IDP's 9347 ± 1).
    let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
    Ok((mean, var.sqrt()))
}

/// Average performance gain in percent, the paper's Eq. 12:
/// `APG = ((1/|envs|) · Σ_{env ∈ envs} performance(env) / baseline(env) − 1) · 100 %`.
///
/// `performance[i]` and `baseline[i]` are the two methods' scores on task `i` (in the paper's
/// tables, the mean over seeds of [`max_average_return`]). Baselines must be positive: a ratio to
/// a negative or zero baseline does not measure a gain.
pub fn apg(performance: &[f64], baseline: &[f64]) -> Result<f64, StatsError> {
    if performance.len() != baseline.len() {
        return Err(StatsError::LengthMismatch {
            left: performance.len(),
            right: baseline.len(),
        });
    }
    if performance.is_empty() {
        return Err(StatsError::Empty);
    }
    check_finite(performance)?;
    check_finite(baseline)?;
    if let Some(index) = baseline.iter().position(|&b| b <= 0.0) {
        return Err(StatsError::NonPositiveBaseline {
            index,
            value: baseline[index],
        });
    }
    let ratio_sum: f64 = performance.iter().zip(baseline).map(|(p, b)| p / b).sum();
    Ok((ratio_sum / performance.len() as f64 - 1.0) * 100.0)
}

/// The usual normalised score `(score − random) / (reference − random)`: 0 at the random
/// policy's score, 1 at the reference's.
///
/// For tables against a baseline, pass the baseline's mean as `reference_score` (and 0, or a
/// random policy's return, as `random_score`), so 1 means "as good as the baseline".
pub fn normalise(score: f64, random_score: f64, reference_score: f64) -> Result<f64, StatsError> {
    check_finite(&[score, random_score, reference_score])?;
    let range = reference_score - random_score;
    if range == 0.0 {
        return Err(StatsError::DegenerateRange(random_score));
    }
    Ok((score - random_score) / range)
}

/// One method's finite scores, `runs × tasks` (rliable's layout), stored row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreMatrix {
    runs: usize,
    tasks: usize,
    values: Vec<f64>,
}

impl ScoreMatrix {
    /// A matrix from row-major values: `values[run * tasks + task]`.
    pub fn new(runs: usize, tasks: usize, values: Vec<f64>) -> Result<Self, StatsError> {
        if runs == 0 || tasks == 0 {
            return Err(StatsError::Empty);
        }
        if runs.checked_mul(tasks) != Some(values.len()) {
            return Err(StatsError::Shape {
                runs,
                tasks,
                len: values.len(),
            });
        }
        check_finite(&values)?;
        Ok(Self {
            runs,
            tasks,
            values,
        })
    }

    /// A matrix from one row of task scores per run.
    pub fn from_rows<R: AsRef<[f64]>>(rows: &[R]) -> Result<Self, StatsError> {
        let tasks = rows.first().map_or(0, |r| r.as_ref().len());
        let mut values = Vec::with_capacity(rows.len() * tasks);
        for (run, row) in rows.iter().enumerate() {
            let row = row.as_ref();
            if row.len() != tasks {
                return Err(StatsError::RaggedRow {
                    run,
                    len: row.len(),
                    tasks,
                });
            }
            values.extend_from_slice(row);
        }
        Self::new(rows.len(), tasks, values)
    }

    /// Number of runs (seeds).
    pub fn runs(&self) -> usize {
        self.runs
    }

    /// Number of tasks (environments).
    pub fn tasks(&self) -> usize {
        self.tasks
    }

    /// The score of `run` on `task`, if both are in range.
    pub fn get(&self, run: usize, task: usize) -> Option<f64> {
        (run < self.runs && task < self.tasks).then(|| self.values[run * self.tasks + task])
    }

    /// All scores, row-major.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The scores of every run on `task` (empty if `task` is out of range).
    pub fn task_scores(&self, task: usize) -> impl Iterator<Item = f64> + '_ {
        let runs = if task < self.tasks { self.runs } else { 0 };
        (0..runs).map(move |run| self.values[run * self.tasks + task])
    }
}

/// Interquartile mean over all runs × tasks pooled, rliable's `metrics.aggregate_iqm`
/// (`scipy.stats.trim_mean(scores, 0.25, axis=None)`): the mean of the sorted scores after
/// dropping `⌊n/4⌋` from each end.
pub fn iqm(scores: &ScoreMatrix) -> f64 {
    let mut sorted = scores.values.clone();
    sorted.sort_unstable_by(f64::total_cmp);
    // scipy cuts int(0.25 · n) from each side; 0.25 · n is exact in f64, so this is n / 4.
    let cut = sorted.len() / 4;
    let kept = &sorted[cut..sorted.len() - cut];
    kept.iter().sum::<f64>() / kept.len() as f64
}

/// Probability of improvement `P(X > Y)`, rliable's `metrics.probability_of_improvement`: per
/// task the Mann–Whitney U of X over Y divided by `runs_x · runs_y` (pairs with `x > y` count 1,
/// ties 1/2), averaged over tasks. X and Y may have different numbers of runs.
pub fn probability_of_improvement(x: &ScoreMatrix, y: &ScoreMatrix) -> Result<f64, StatsError> {
    if x.tasks != y.tasks {
        return Err(StatsError::LengthMismatch {
            left: x.tasks,
            right: y.tasks,
        });
    }
    let sum: f64 = (0..x.tasks).map(|task| task_improvement(x, y, task)).sum();
    Ok(sum / x.tasks as f64)
}

/// `P(X > Y)` on one task by counting all pairs, which is U / (n_x · n_y) exactly: twice the U
/// statistic is an integer, so the only rounding is the final division (scipy's rank sums agree
/// to the last bits). rliable's special case of identical columns (0.5) is what this gives too.
fn task_improvement(x: &ScoreMatrix, y: &ScoreMatrix, task: usize) -> f64 {
    let mut twice_u: u64 = 0;
    for xi in x.task_scores(task) {
        for yj in y.task_scores(task) {
            twice_u += if xi > yj { 2 } else { u64::from(xi == yj) };
        }
    }
    twice_u as f64 / (2 * x.runs * y.runs) as f64
}

/// Settings of a stratified bootstrap: rliable's defaults are 50,000 resamples and 95 %.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BootstrapConfig {
    /// Number of bootstrap resamples.
    pub resamples: usize,
    /// Coverage of the two-sided interval, in (0, 1).
    pub confidence: f64,
    /// Seed of the ChaCha8 generator, so a table is the same every time it is made.
    pub seed: u64,
}

impl Default for BootstrapConfig {
    /// rliable's `get_interval_estimates` defaults (50,000 resamples, 95 %), seed 0.
    fn default() -> Self {
        Self {
            resamples: 50_000,
            confidence: 0.95,
            seed: 0,
        }
    }
}

/// A point estimate with its bootstrap confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalEstimate {
    /// The statistic on the observed scores.
    pub point: f64,
    /// Lower bound of the interval.
    pub lower: f64,
    /// Upper bound of the interval.
    pub upper: f64,
}

/// Overwrites `out` with a stratified resample of `scores`: each cell `(run, task)` takes the
/// score of a uniformly drawn run on the same task, as rliable's `StratifiedBootstrap` does
/// (`np.random.choice(runs, (runs, tasks))`): runs are resampled within each task, tasks are kept.
fn resample_into(scores: &ScoreMatrix, rng: &mut ChaCha8Rng, out: &mut ScoreMatrix) {
    let tasks = scores.tasks;
    for (cell, value) in out.values.iter_mut().enumerate() {
        let run = rng.random_range(0..scores.runs);
        *value = scores.values[run * tasks + cell % tasks];
    }
}

/// The statistic's value on a fresh resample, or the error naming a non-finite one.
fn finite_replicate(resample: usize, value: f64) -> Result<f64, StatsError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(StatsError::NonFiniteStatistic { resample, value })
    }
}

/// The bootstrap distribution of `statistic`: its value on `resamples` stratified resamples of
/// `scores` (runs resampled within each task), in draw order, from a ChaCha8 generator seeded
/// with `seed`.
pub fn stratified_bootstrap<F>(
    scores: &ScoreMatrix,
    mut statistic: F,
    resamples: usize,
    seed: u64,
) -> Result<Vec<f64>, StatsError>
where
    F: FnMut(&ScoreMatrix) -> f64,
{
    if resamples == 0 {
        return Err(StatsError::NoResamples);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // One buffer for all resamples: the statistic only borrows it.
    let mut resampled = scores.clone();
    (0..resamples)
        .map(|resample| {
            resample_into(scores, &mut rng, &mut resampled);
            finite_replicate(resample, statistic(&resampled))
        })
        .collect()
}

/// The bootstrap distribution of a two-method `statistic`, X and Y each resampled independently
/// within each task, as rliable's `StratifiedIndependentBootstrap` (used for the probability of
/// improvement, whose runs X and Y do not pair up).
pub fn stratified_independent_bootstrap<F>(
    x: &ScoreMatrix,
    y: &ScoreMatrix,
    mut statistic: F,
    resamples: usize,
    seed: u64,
) -> Result<Vec<f64>, StatsError>
where
    F: FnMut(&ScoreMatrix, &ScoreMatrix) -> f64,
{
    if resamples == 0 {
        return Err(StatsError::NoResamples);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut rx, mut ry) = (x.clone(), y.clone());
    (0..resamples)
        .map(|resample| {
            resample_into(x, &mut rng, &mut rx);
            resample_into(y, &mut rng, &mut ry);
            finite_replicate(resample, statistic(&rx, &ry))
        })
        .collect()
}

/// The `q`-quantile of sorted values with NumPy's default ("linear") interpolation, which arch's
/// percentile interval uses (`np.percentile`): position `q · (n − 1)` between order statistics.
fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let Some(&b) = sorted.get(lo + 1) else {
        return sorted[sorted.len() - 1];
    };
    let (a, t) = (sorted[lo], pos - lo as f64);
    // NumPy's two-sided lerp: exact at both ends and monotone.
    if t >= 0.5 {
        b - (b - a) * (1.0 - t)
    } else {
        a + (b - a) * t
    }
}

/// The percentile interval of a bootstrap distribution: its `(1 − confidence)/2` and
/// `(1 + confidence)/2` quantiles, arch's (and so rliable's default) `method='percentile'`.
pub fn percentile_interval(replicates: &[f64], confidence: f64) -> Result<(f64, f64), StatsError> {
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(StatsError::Confidence(confidence));
    }
    if replicates.is_empty() {
        return Err(StatsError::Empty);
    }
    check_finite(replicates)?;
    let mut sorted = replicates.to_vec();
    sorted.sort_unstable_by(f64::total_cmp);
    let alpha = (1.0 - confidence) / 2.0;
    Ok((
        quantile_sorted(&sorted, alpha),
        quantile_sorted(&sorted, 1.0 - alpha),
    ))
}

/// `statistic` on `scores` with its stratified-bootstrap percentile interval, as rliable's
/// `get_interval_estimates(..., method='percentile', task_bootstrap=False)`.
pub fn interval_estimate<F>(
    scores: &ScoreMatrix,
    mut statistic: F,
    config: &BootstrapConfig,
) -> Result<IntervalEstimate, StatsError>
where
    F: FnMut(&ScoreMatrix) -> f64,
{
    // Checked before the (possibly long) bootstrap rather than after it.
    if !(config.confidence > 0.0 && config.confidence < 1.0) {
        return Err(StatsError::Confidence(config.confidence));
    }
    let point = statistic(scores);
    if !point.is_finite() {
        return Err(StatsError::NonFinitePoint(point));
    }
    let replicates = stratified_bootstrap(scores, statistic, config.resamples, config.seed)?;
    let (lower, upper) = percentile_interval(&replicates, config.confidence)?;
    Ok(IntervalEstimate {
        point,
        lower,
        upper,
    })
}

/// The IQM of `scores` with its stratified-bootstrap percentile interval.
pub fn iqm_interval(
    scores: &ScoreMatrix,
    config: &BootstrapConfig,
) -> Result<IntervalEstimate, StatsError> {
    interval_estimate(scores, iqm, config)
}

/// `P(X > Y)` with its percentile interval, X and Y resampled independently within each task.
pub fn probability_of_improvement_interval(
    x: &ScoreMatrix,
    y: &ScoreMatrix,
    config: &BootstrapConfig,
) -> Result<IntervalEstimate, StatsError> {
    if !(config.confidence > 0.0 && config.confidence < 1.0) {
        return Err(StatsError::Confidence(config.confidence));
    }
    let point = probability_of_improvement(x, y)?;
    // Same task count is checked above, so the statistic cannot fail on a resample.
    let statistic =
        |rx: &ScoreMatrix, ry: &ScoreMatrix| probability_of_improvement(rx, ry).unwrap_or(f64::NAN);
    let replicates =
        stratified_independent_bootstrap(x, y, statistic, config.resamples, config.seed)?;
    let (lower, upper) = percentile_interval(&replicates, config.confidence)?;
    Ok(IntervalEstimate {
        point,
        lower,
        upper,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(rows: &[&[f64]]) -> ScoreMatrix {
        ScoreMatrix::from_rows(rows).unwrap()
    }

    #[test]
    fn max_average_return_is_the_best_evaluation() {
        assert_eq!(max_average_return(&[1.0, 3.5, 2.0]), Some(3.5));
        assert_eq!(max_average_return(&[-5.0, -2.0, -7.5]), Some(-2.0));
        assert_eq!(max_average_return(&[42.0]), Some(42.0));
    }

    #[test]
    fn max_average_return_of_nothing_or_a_broken_run_is_unknown() {
        assert_eq!(max_average_return(&[]), None);
        assert_eq!(max_average_return(&[1.0, f64::NAN, 2.0]), None);
        assert_eq!(max_average_return(&[1.0, f64::INFINITY]), None);
        assert_eq!(max_average_return(&[f64::NEG_INFINITY, 1.0]), None);
    }

    #[test]
    fn mean_std_uses_the_population_std() {
        // Σ(x − 5)² = 32 over 8 values: population variance 4 (the sample one would be 32/7).
        assert_eq!(
            mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]).unwrap(),
            (5.0, 2.0)
        );
        assert_eq!(mean_std(&[3.0]).unwrap(), (3.0, 0.0));
        // IDP-like: returns in the thousands, deviations of one (variance 2/5).
        let (mean, std) = mean_std(&[9347.0, 9348.0, 9346.0, 9347.0, 9347.0]).unwrap();
        assert_eq!(mean, 9347.0);
        assert!((std - 0.4f64.sqrt()).abs() < 1e-12, "{std}");
    }

    #[test]
    fn mean_std_reproduces_the_papers_ann_idp_entry() {
        // Four seeds solving IDP and one failing give Table 1's 7503 ± 3713 with ddof = 0 only.
        let (mean, std) = mean_std(&[9359.5, 9359.5, 9359.5, 9359.5, 77.0]).unwrap();
        assert!((mean - 7503.0).abs() < 1e-9, "{mean}");
        assert!((std - 3713.0).abs() < 1e-9, "{std}");
    }

    #[test]
    fn mean_std_rejects_empty_and_non_finite_input() {
        assert_eq!(mean_std(&[]), Err(StatsError::Empty));
        let err = mean_std(&[1.0, f64::NAN]).unwrap_err();
        assert!(
            matches!(err, StatsError::NonFinite { index: 1, value } if value.is_nan()),
            "{err:?}"
        );
        assert_eq!(
            mean_std(&[f64::INFINITY]),
            Err(StatsError::NonFinite {
                index: 0,
                value: f64::INFINITY
            })
        );
    }

    #[test]
    fn apg_by_hand() {
        // ((2/1 + 3/2) / 2 − 1) · 100 = 75 %.
        assert_eq!(apg(&[2.0, 3.0], &[1.0, 2.0]).unwrap(), 75.0);
        assert_eq!(apg(&[4.0, 5.0, 6.0], &[4.0, 5.0, 6.0]).unwrap(), 0.0);
        // Gains and losses average out: (1.5 + 0.5) / 2 − 1 = 0.
        assert_eq!(apg(&[3.0, 1.0], &[2.0, 2.0]).unwrap(), 0.0);
        assert_eq!(apg(&[1.0], &[4.0]).unwrap(), -75.0);
    }

    #[test]
    fn apg_reproduces_the_papers_tables_from_their_means() {
        // Table 1 means (IDP, Ant, HalfCheetah, Hopper, Walker2d); the table's means are rounded
        // to integers, which moves the APG by up to ≈ 0.02 percentage points.
        let ann = [7503.0, 4770.0, 10857.0, 3410.0, 4340.0];
        let vanilla_lif = [9347.0, 4294.0, 9404.0, 3520.0, 1862.0];
        let pt_lif = [9348.0, 5383.0, 10103.0, 3385.0, 4314.0];
        let rows: [(&[f64], &[f64], f64); 6] = [
            (&vanilla_lif, &ann, -10.54),
            (&[9351.0, 4590.0, 9594.0, 2772.0, 3307.0], &ann, -6.66),
            (&[9352.0, 5584.0, 9222.0, 3403.0, 4200.0], &ann, 4.64),
            (&[9351.0, 5014.0, 9663.0, 3526.0, 4564.0], &ann, 5.46),
            (&pt_lif, &ann, 5.84),
            // Table 8: PT-LIF against vanilla LIF.
            (&pt_lif, &vanilla_lif, 32.15),
        ];
        for (performance, baseline, reported) in rows {
            let gain = apg(performance, baseline).unwrap();
            assert!(
                (gain - reported).abs() < 0.03,
                "APG {gain} against the paper's {reported}"
            );
        }
    }

    #[test]
    fn apg_rejects_bad_input() {
        assert_eq!(
            apg(&[1.0, 2.0], &[1.0]),
            Err(StatsError::LengthMismatch { left: 2, right: 1 })
        );
        assert_eq!(apg(&[], &[]), Err(StatsError::Empty));
        assert_eq!(
            apg(&[1.0, 2.0], &[1.0, 0.0]),
            Err(StatsError::NonPositiveBaseline {
                index: 1,
                value: 0.0
            })
        );
        assert_eq!(
            apg(&[1.0], &[-3.0]),
            Err(StatsError::NonPositiveBaseline {
                index: 0,
                value: -3.0
            })
        );
        assert!(matches!(
            apg(&[f64::NAN], &[1.0]),
            Err(StatsError::NonFinite { index: 0, .. })
        ));
        assert!(matches!(
            apg(&[1.0], &[f64::NAN]),
            Err(StatsError::NonFinite { index: 0, .. })
        ));
    }

    #[test]
    fn normalise_maps_random_to_0_and_reference_to_1() {
        assert_eq!(normalise(5.0, 1.0, 9.0).unwrap(), 0.5);
        assert_eq!(normalise(1.0, 1.0, 9.0).unwrap(), 0.0);
        assert_eq!(normalise(9.0, 1.0, 9.0).unwrap(), 1.0);
        // Against a baseline's mean, with 0 as the random score: a fraction of the baseline.
        assert_eq!(normalise(5383.0, 0.0, 4770.0).unwrap(), 5383.0 / 4770.0);
        assert_eq!(normalise(-1.0, 1.0, 9.0).unwrap(), -0.25);
        assert_eq!(
            normalise(3.0, 2.0, 2.0),
            Err(StatsError::DegenerateRange(2.0))
        );
        assert!(matches!(
            normalise(f64::NAN, 0.0, 1.0),
            Err(StatsError::NonFinite { index: 0, .. })
        ));
        assert!(matches!(
            normalise(1.0, 0.0, f64::INFINITY),
            Err(StatsError::NonFinite { index: 2, .. })
        ));
    }

    #[test]
    fn score_matrix_layout_and_errors() {
        let m = matrix(&[&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]]);
        assert_eq!((m.runs(), m.tasks()), (2, 3));
        assert_eq!(m.get(1, 0), Some(4.0));
        assert_eq!(m.get(2, 0), None);
        assert_eq!(m.get(0, 3), None);
        assert_eq!(m.task_scores(2).collect::<Vec<_>>(), [3.0, 6.0]);
        assert_eq!(m.task_scores(3).count(), 0);
        assert_eq!(
            m,
            ScoreMatrix::new(2, 3, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap()
        );

        assert_eq!(ScoreMatrix::new(0, 3, vec![]), Err(StatsError::Empty));
        assert_eq!(ScoreMatrix::new(2, 0, vec![]), Err(StatsError::Empty));
        assert_eq!(
            ScoreMatrix::new(2, 2, vec![1.0; 3]),
            Err(StatsError::Shape {
                runs: 2,
                tasks: 2,
                len: 3
            })
        );
        assert_eq!(
            ScoreMatrix::new(usize::MAX, 2, vec![1.0]),
            Err(StatsError::Shape {
                runs: usize::MAX,
                tasks: 2,
                len: 1
            })
        );
        assert_eq!(
            ScoreMatrix::from_rows::<Vec<f64>>(&[]),
            Err(StatsError::Empty)
        );
        assert_eq!(ScoreMatrix::from_rows(&[[0.0; 0]]), Err(StatsError::Empty));
        assert_eq!(
            ScoreMatrix::from_rows(&[&[1.0, 2.0][..], &[3.0][..]]),
            Err(StatsError::RaggedRow {
                run: 1,
                len: 1,
                tasks: 2
            })
        );
        assert!(matches!(
            ScoreMatrix::from_rows(&[[1.0, 2.0], [3.0, f64::NAN]]),
            Err(StatsError::NonFinite { index: 3, .. })
        ));
    }

    #[test]
    fn iqm_trims_a_quarter_from_each_end() {
        // 8 scores: drop 2 from each end, mean of 3, 4, 5, 6.
        assert_eq!(
            iqm(&matrix(&[&[8.0, 1.0, 7.0, 2.0], &[3.0, 6.0, 4.0, 5.0]])),
            4.5
        );
        // 5 scores: drop ⌊5/4⌋ = 1 from each end, so the outlier 100 does not count.
        assert_eq!(
            iqm(&matrix(&[&[1.0], &[100.0], &[3.0], &[2.0], &[4.0]])),
            3.0
        );
        // 3 scores: nothing is trimmed.
        assert_eq!(iqm(&matrix(&[&[1.0, 2.0, 6.0]])), 3.0);
    }

    #[test]
    fn probability_of_improvement_counts_ties_as_half() {
        // Pairs (1,1) tie, (1,0), (2,1), (2,0) wins: 3.5 / 4.
        let x = matrix(&[&[1.0], &[2.0]]);
        let y = matrix(&[&[1.0], &[0.0]]);
        assert_eq!(probability_of_improvement(&x, &y).unwrap(), 0.875);
        assert_eq!(probability_of_improvement(&y, &x).unwrap(), 0.125);
        assert_eq!(probability_of_improvement(&x, &x).unwrap(), 0.5);
        // Two tasks are averaged; X has 2 runs and Y 3: task 0 has 6/6, task 1 has 0/6.
        let x = matrix(&[&[5.0, 0.0], &[6.0, 1.0]]);
        let y = matrix(&[&[1.0, 2.0], &[2.0, 3.0], &[3.0, 4.0]]);
        assert_eq!(probability_of_improvement(&x, &y).unwrap(), 0.5);
        let three = matrix(&[&[1.0, 2.0, 3.0]]);
        assert_eq!(
            probability_of_improvement(&x, &three),
            Err(StatsError::LengthMismatch { left: 2, right: 3 })
        );
    }

    #[test]
    fn percentile_interval_interpolates_like_numpy() {
        let replicates: Vec<f64> = (0..=100).rev().map(f64::from).collect();
        // (1 − 0.5) / 2 is exact, so the bounds are order statistics 25 and 75.
        assert_eq!(percentile_interval(&replicates, 0.5).unwrap(), (25.0, 75.0));
        // np.percentile([0, 1, 2, 3], [5, 95]) = [0.15, 2.85].
        let (lo, hi) = percentile_interval(&[3.0, 0.0, 2.0, 1.0], 0.9).unwrap();
        assert!(
            (lo - 0.15).abs() < 1e-12 && (hi - 2.85).abs() < 1e-12,
            "{lo} {hi}"
        );
        assert_eq!(percentile_interval(&[7.0], 0.95).unwrap(), (7.0, 7.0));
    }

    #[test]
    fn percentile_interval_rejects_bad_input() {
        for confidence in [0.0, 1.0, -0.5, 1.5, f64::NAN] {
            assert!(matches!(
                percentile_interval(&[1.0], confidence),
                Err(StatsError::Confidence(_))
            ));
        }
        assert_eq!(percentile_interval(&[], 0.95), Err(StatsError::Empty));
        assert!(matches!(
            percentile_interval(&[1.0, f64::NAN], 0.95),
            Err(StatsError::NonFinite { index: 1, .. })
        ));
    }

    #[test]
    fn bootstrap_is_deterministic_per_seed() {
        let m = matrix(&[&[0.1, 1.0], &[0.5, 2.0], &[0.9, 3.5]]);
        let a = stratified_bootstrap(&m, iqm, 200, 7).unwrap();
        assert_eq!(a, stratified_bootstrap(&m, iqm, 200, 7).unwrap());
        assert_ne!(a, stratified_bootstrap(&m, iqm, 200, 8).unwrap());
        assert_eq!(a.len(), 200);
    }

    #[test]
    fn bootstrap_resamples_runs_within_tasks() {
        // Each task's runs agree, so resampling runs within a task changes nothing: every
        // resample has the observed IQM. Pooling cells across tasks would vary it.
        let m = matrix(&[
            &[0.0, 1.0, 5.0, 9.0],
            &[0.0, 1.0, 5.0, 9.0],
            &[0.0, 1.0, 5.0, 9.0],
        ]);
        let replicates = stratified_bootstrap(&m, iqm, 500, 1).unwrap();
        assert!(replicates.iter().all(|&r| r == iqm(&m)), "{replicates:?}");
        let estimate = iqm_interval(
            &m,
            &BootstrapConfig {
                resamples: 500,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(
            estimate,
            IntervalEstimate {
                point: 3.0,
                lower: 3.0,
                upper: 3.0
            }
        );
    }

    #[test]
    fn independent_bootstrap_resamples_each_method() {
        let x = matrix(&[&[1.0], &[2.0], &[3.0]]);
        let y = matrix(&[&[1.5], &[2.5]]);
        let config = BootstrapConfig {
            resamples: 2_000,
            confidence: 0.9,
            seed: 3,
        };
        let estimate = probability_of_improvement_interval(&x, &y, &config).unwrap();
        assert_eq!(estimate.point, 0.5);
        assert!(estimate.lower < 0.5 && estimate.upper > 0.5, "{estimate:?}");
        assert!(
            estimate.lower >= 0.0 && estimate.upper <= 1.0,
            "{estimate:?}"
        );
    }

    #[test]
    fn bootstrap_rejects_bad_settings_and_statistics() {
        let m = matrix(&[&[1.0, 2.0], &[3.0, 4.0]]);
        assert_eq!(
            stratified_bootstrap(&m, iqm, 0, 0),
            Err(StatsError::NoResamples)
        );
        let pair = |_: &ScoreMatrix, _: &ScoreMatrix| 0.0;
        assert_eq!(
            stratified_independent_bootstrap(&m, &m, pair, 0, 0),
            Err(StatsError::NoResamples)
        );
        let config = BootstrapConfig {
            resamples: 10,
            confidence: 1.0,
            seed: 0,
        };
        assert_eq!(iqm_interval(&m, &config), Err(StatsError::Confidence(1.0)));
        assert_eq!(
            probability_of_improvement_interval(&m, &m, &config),
            Err(StatsError::Confidence(1.0))
        );
        let config = BootstrapConfig {
            resamples: 10,
            ..Default::default()
        };
        let one_task = matrix(&[&[1.0]]);
        assert_eq!(
            probability_of_improvement_interval(&m, &one_task, &config),
            Err(StatsError::LengthMismatch { left: 2, right: 1 })
        );
        assert!(matches!(
            interval_estimate(&m, |_| f64::NAN, &config),
            Err(StatsError::NonFinitePoint(v)) if v.is_nan()
        ));
        // Finite on the observed scores, infinite on the third resample.
        let mut calls = 0;
        let flaky = |s: &ScoreMatrix| {
            calls += 1;
            if calls == 4 { f64::INFINITY } else { iqm(s) }
        };
        assert_eq!(
            interval_estimate(&m, flaky, &config),
            Err(StatsError::NonFiniteStatistic {
                resample: 2,
                value: f64::INFINITY
            })
        );
    }

    #[test]
    fn default_config_is_rliables() {
        assert_eq!(
            BootstrapConfig::default(),
            BootstrapConfig {
                resamples: 50_000,
                confidence: 0.95,
                seed: 0
            }
        );
    }
}
