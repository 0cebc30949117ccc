//! host-trainer's aggregate statistics against rliable's own numbers on fixed score matrices
//! (fixtures recorded by `tools/rliable/run.sh` into `tests/fixtures/rliable/`).
//!
//! Point estimates must agree to 1e-9. The bootstrap intervals cannot agree draw for draw (rliable
//! resamples with NumPy's MT19937, this crate with ChaCha8), so each of rliable's bounds is checked
//! to be a quantile of the *same* bootstrap distribution at its level within Monte Carlo error:
//! with B resamples on each side, the fraction of our replicates below rliable's p-quantile is p
//! up to a standard error σ = √(2 · p(1 − p) / B) — √(p(1 − p)/B) from where rliable's sample
//! quantile falls, the same again from our empirical CDF, independent. A bound passes if our
//! empirical CDF at it (the span from "<" to "≤", which covers atoms of the discrete bootstrap
//! distribution) comes within K_SIGMA · σ of p. With B = 50,000 and p = 2.5 % that is
//! σ ≈ 0.099 percentage points, so the band is 2.5 % ± 0.39 pp; everything is seeded, so the
//! outcome is fixed, and at 4σ over 12 bounds a correct implementation fails with odds < 1e-3.
//!
//! The last tests show these checks can fail: a plain mean, a bootstrap pooling all cells instead
//! of resampling within tasks, and ties counted as losses are each rejected.

use std::path::PathBuf;

use host_trainer::stats::{
    ScoreMatrix, iqm, percentile_interval, probability_of_improvement, stratified_bootstrap,
    stratified_independent_bootstrap,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How many Monte Carlo standard errors a bound's quantile level may be off.
const K_SIGMA: f64 = 4.0;
/// Point estimates are the same arithmetic up to summation order.
const POINT_TOL: f64 = 1e-9;
/// Seed of our bootstraps (any fixed value; rliable's side is fixed by the fixture).
const SEED: u64 = 2025;

/// rliable's point estimate and percentile interval.
#[derive(Debug, serde::Deserialize)]
struct Estimate {
    point: f64,
    ci: [f64; 2],
}

/// One fixture file.
#[derive(Debug, serde::Deserialize)]
struct Fixture {
    #[serde(skip)]
    name: String,
    reps: usize,
    confidence: f64,
    x: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
    iqm_x: Estimate,
    iqm_y: Estimate,
    poi_x_over_y: Estimate,
}

impl Fixture {
    fn x(&self) -> ScoreMatrix {
        ScoreMatrix::from_rows(&self.x).unwrap()
    }

    fn y(&self) -> ScoreMatrix {
        ScoreMatrix::from_rows(&self.y).unwrap()
    }

    /// (label, scores, rliable's IQM estimate) for X and Y.
    fn iqm_cases(&self) -> [(&'static str, ScoreMatrix, &Estimate); 2] {
        [("x", self.x(), &self.iqm_x), ("y", self.y(), &self.iqm_y)]
    }
}

fn fixtures() -> Vec<Fixture> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rliable");
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    paths.sort();
    // Guards against a test that passes because it found nothing to check.
    assert!(
        paths.len() >= 3,
        "expected the 3 rliable fixtures in {}",
        dir.display()
    );
    paths
        .iter()
        .map(|path| {
            let text = std::fs::read_to_string(path).unwrap();
            let mut fixture: Fixture =
                serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            fixture.name = path.file_stem().unwrap().to_string_lossy().into_owned();
            fixture
        })
        .collect()
}

/// Whether rliable's `bound`, meant as the `level`-quantile, is one of `replicates` (the same
/// bootstrap distribution, drawn with another RNG) within K_SIGMA Monte Carlo standard errors.
/// Either way the message says where the bound sits in our distribution.
fn bound_agrees(
    replicates: &[f64],
    bound: f64,
    level: f64,
    rliable_reps: usize,
) -> Result<String, String> {
    let n = replicates.len() as f64;
    let below = replicates.iter().filter(|&&r| r < bound).count() as f64 / n;
    let at_or_below = replicates.iter().filter(|&&r| r <= bound).count() as f64 / n;
    // Both sides' errors: rliable's quantile with its reps, our CDF with ours.
    let sigma = (level * (1.0 - level) * (1.0 / rliable_reps as f64 + 1.0 / n)).sqrt();
    let band = K_SIGMA * sigma;
    let message = format!(
        "rliable's {bound} is at levels [{below:.5}, {at_or_below:.5}] of ours, \
         target {level:.3} ± {band:.5}"
    );
    if below - band <= level && level <= at_or_below + band {
        Ok(message)
    } else {
        Err(message)
    }
}

/// Both bounds of rliable's interval checked against `replicates`.
fn interval_agrees(replicates: &[f64], fixture: &Fixture, ci: [f64; 2]) -> Result<String, String> {
    let alpha = (1.0 - fixture.confidence) / 2.0;
    let lower = bound_agrees(replicates, ci[0], alpha, fixture.reps);
    let upper = bound_agrees(replicates, ci[1], 1.0 - alpha, fixture.reps);
    let message = |l: &Result<String, String>, u: &Result<String, String>| {
        let text = |r: &Result<String, String>| r.clone().unwrap_or_else(|e| format!("FAIL {e}"));
        format!("lower {}; upper {}", text(l), text(u))
    };
    match (&lower, &upper) {
        (Ok(_), Ok(_)) => Ok(message(&lower, &upper)),
        _ => Err(message(&lower, &upper)),
    }
}

fn assert_close(ours: f64, theirs: f64, what: &str) {
    assert!(
        (ours - theirs).abs() <= POINT_TOL,
        "{what}: ours {ours}, rliable {theirs}"
    );
}

#[test]
fn fixtures_are_the_recorded_setup() {
    for f in fixtures() {
        assert_eq!(f.reps, 50_000, "{}", f.name);
        assert_eq!(f.confidence, 0.95, "{}", f.name);
        assert_eq!(f.x().tasks(), f.y().tasks(), "{}", f.name);
    }
}

#[test]
fn iqm_matches_rliable() {
    for f in fixtures() {
        for (label, scores, expected) in f.iqm_cases() {
            assert_close(
                iqm(&scores),
                expected.point,
                &format!("{} IQM {label}", f.name),
            );
        }
    }
}

#[test]
fn probability_of_improvement_matches_rliable() {
    for f in fixtures() {
        let ours = probability_of_improvement(&f.x(), &f.y()).unwrap();
        assert_close(ours, f.poi_x_over_y.point, &format!("{} P(X > Y)", f.name));
    }
}

#[test]
fn iqm_interval_agrees_with_rliable_within_monte_carlo_error() {
    for f in fixtures() {
        for (label, scores, expected) in f.iqm_cases() {
            let replicates = stratified_bootstrap(&scores, iqm, f.reps, SEED).unwrap();
            let ours = percentile_interval(&replicates, f.confidence).unwrap();
            eprintln!(
                "{} IQM {label}: ours {ours:?}, rliable {:?}",
                f.name, expected.ci
            );
            match interval_agrees(&replicates, &f, expected.ci) {
                Ok(m) => eprintln!("  {m}"),
                Err(e) => panic!("{} IQM {label} interval: {e}", f.name),
            }
        }
    }
}

#[test]
fn probability_of_improvement_interval_agrees_with_rliable_within_monte_carlo_error() {
    for f in fixtures() {
        let poi = |x: &ScoreMatrix, y: &ScoreMatrix| probability_of_improvement(x, y).unwrap();
        let replicates =
            stratified_independent_bootstrap(&f.x(), &f.y(), poi, f.reps, SEED).unwrap();
        let ours = percentile_interval(&replicates, f.confidence).unwrap();
        eprintln!(
            "{} P(X > Y): ours {ours:?}, rliable {:?}",
            f.name, f.poi_x_over_y.ci
        );
        match interval_agrees(&replicates, &f, f.poi_x_over_y.ci) {
            Ok(m) => eprintln!("  {m}"),
            Err(e) => panic!("{} P(X > Y) interval: {e}", f.name),
        }
    }
}

/// The mean over all runs × tasks: a plausible but wrong stand-in for the IQM.
fn plain_mean(scores: &ScoreMatrix) -> f64 {
    scores.values().iter().sum::<f64>() / scores.values().len() as f64
}

#[test]
fn a_plain_mean_does_not_pass_for_the_iqm() {
    for f in fixtures() {
        for (label, scores, expected) in f.iqm_cases() {
            let what = format!("{} {label}", f.name);
            // The fixtures' outliers put the mean far from the IQM, far beyond the point tolerance.
            assert!(
                (plain_mean(&scores) - expected.point).abs() > 1e-3,
                "{what}: mean equals IQM"
            );
            let replicates = stratified_bootstrap(&scores, plain_mean, f.reps, SEED).unwrap();
            match interval_agrees(&replicates, &f, expected.ci) {
                Ok(m) => panic!("{what}: the mean's interval passed: {m}"),
                Err(e) => eprintln!("{what} mean, rejected as it should be: {e}"),
            }
        }
    }
}

#[test]
fn a_bootstrap_pooling_tasks_does_not_pass() {
    // Resampling cells from the whole matrix, ignoring tasks, mixes the tasks' scales: on the
    // fixture whose tasks range from 0.2 to 3 its interval must fail the check.
    let f = fixtures()
        .into_iter()
        .find(|f| f.name == "medium_10x5")
        .expect("medium_10x5 fixture");
    let scores = f.x();
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let values = scores.values();
    let replicates: Vec<f64> = (0..f.reps)
        .map(|_| {
            let pooled: Vec<f64> = (0..values.len())
                .map(|_| values[rng.random_range(0..values.len())])
                .collect();
            iqm(&ScoreMatrix::new(scores.runs(), scores.tasks(), pooled).unwrap())
        })
        .collect();
    match interval_agrees(&replicates, &f, f.iqm_x.ci) {
        Ok(m) => panic!("the pooled bootstrap passed: {m}"),
        Err(e) => eprintln!("pooled bootstrap, rejected as it should be: {e}"),
    }
}

#[test]
fn ties_counted_as_losses_do_not_pass() {
    // The fixtures have X–Y ties within tasks; counting them 0 instead of 1/2 changes P(X > Y).
    let strict = |x: &ScoreMatrix, y: &ScoreMatrix| {
        let per_task = (0..x.tasks()).map(|task| {
            let wins: usize = x
                .task_scores(task)
                .map(|xi| y.task_scores(task).filter(|&yj| xi > yj).count())
                .sum();
            wins as f64 / (x.runs() * y.runs()) as f64
        });
        per_task.sum::<f64>() / x.tasks() as f64
    };
    for f in fixtures() {
        let ours = strict(&f.x(), &f.y());
        assert!(
            (ours - f.poi_x_over_y.point).abs() > POINT_TOL,
            "{}: strict count matched",
            f.name
        );
    }
}
