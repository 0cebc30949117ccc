//! The paper's Table 1 from finished runs: per task × method the max average return (mean ± std
//! over seeds), seeds and steps reached, APG against a baseline (paper Eq. 12), and rliable's
//! aggregates: IQM of baseline-normalised scores and the probability of improvement over the
//! baseline, each with a stratified-bootstrap 95 % interval.

use crate::config::TrainConfig;
use crate::method::{Method, task_rank};
use crate::run_dir::CONFIG;
use crate::stats::{self, BootstrapConfig, IntervalEstimate, ScoreMatrix};
use crate::sweep::status::read_evals;
use anyhow::{Context, Result, bail};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

/// How each number of the table is defined, printed with it.
pub const DEFINITION: &str = "Max average return: per seed, the maximum over its evaluations of \
the mean return of the evaluation episodes; then mean ± std (population) over seeds. APG (paper \
Eq. 12): (mean over tasks of method / baseline − 1) · 100 %. Normalised score: (score − untrained) \
/ (baseline mean − untrained) per task, untrained = the mean step-0 evaluation of the task's runs. \
IQM: interquartile mean of the normalised scores of all runs and tasks; P(>base): probability \
that a run of the method beats one of the baseline on a task, averaged over tasks; [low, high]: \
stratified-bootstrap 95 % percentile intervals (runs resampled within tasks).";

/// One finished (or partial) run as the table sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct RunScore {
    /// Run folder.
    pub dir: PathBuf,
    /// Task.
    pub task: String,
    /// Method.
    pub method: Method,
    /// Seed.
    pub seed: u64,
    /// Max average return.
    pub score: f64,
    /// Return of the step-0 evaluation (the untrained actor).
    pub untrained: f64,
    /// Env steps of the last evaluation.
    pub steps: u64,
}

/// Run folders among `paths`: each is a run folder (with config.toml and evals.csv) or a folder
/// of them (e.g. a sweep's `out`).
pub fn collect(paths: &[PathBuf]) -> Result<Vec<RunScore>> {
    let dirs = crate::run_dir::run_folders(paths)?;
    let mut runs = Vec::new();
    for dir in dirs {
        let text = std::fs::read_to_string(dir.join(CONFIG))?;
        let cfg: TrainConfig =
            toml::from_str(&text).with_context(|| format!("reading {}/{CONFIG}", dir.display()))?;
        let evals = read_evals(&dir);
        let returns: Vec<f64> = evals.iter().map(|e| e.return_mean).collect();
        let Some(score) = stats::max_average_return(&returns) else {
            continue;
        };
        runs.push(RunScore {
            task: cfg.env.clone(),
            method: Method::of(cfg.actor, cfg.target),
            seed: cfg.seed,
            score,
            untrained: evals.first().map_or(0.0, |e| e.return_mean),
            steps: evals.last().map_or(0, |e| e.step),
            dir,
        });
    }
    Ok(runs)
}

/// One cell of the table.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Cell {
    /// Mean over seeds of the max average return.
    pub mean: f64,
    /// Population std over seeds.
    pub std: f64,
    /// Seeds.
    pub seeds: usize,
    /// Fewest env steps reached by a seed.
    pub steps: u64,
}

/// A method's row of aggregates against the baseline.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Aggregate {
    /// APG in percent over the tasks both have.
    pub apg: Option<f64>,
    /// IQM of normalised scores, with its interval.
    pub iqm: Option<[f64; 3]>,
    /// Probability of improvement over the baseline, with its interval.
    pub p_improve: Option<[f64; 3]>,
}

/// The table: cells by (task, method), aggregates by method.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Table {
    /// Tasks, in the paper's column order.
    pub tasks: Vec<String>,
    /// Methods, in the paper's order.
    pub methods: Vec<String>,
    /// Baseline method.
    pub baseline: String,
    /// `cells[task][method]`.
    pub cells: BTreeMap<String, BTreeMap<String, Cell>>,
    /// Aggregates by method.
    pub aggregates: BTreeMap<String, Aggregate>,
    /// The definition of the numbers.
    pub definition: String,
}

fn interval(e: IntervalEstimate) -> [f64; 3] {
    [e.point, e.lower, e.upper]
}

/// Aggregates `runs` into the table against `baseline`.
pub fn build(runs: &[RunScore], baseline: Method, boot: &BootstrapConfig) -> Result<Table> {
    let mut tasks: Vec<String> = Vec::new();
    for r in runs {
        if !tasks.contains(&r.task) {
            tasks.push(r.task.clone());
        }
    }
    tasks.sort_by_key(|t| task_rank(t));
    let methods: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| runs.iter().any(|r| r.method == *m))
        .collect();
    let scores = |task: &str, m: Method| -> Vec<&RunScore> {
        let mut v: Vec<&RunScore> = runs
            .iter()
            .filter(|r| r.task == task && r.method == m)
            .collect();
        v.sort_by_key(|r| r.seed);
        v
    };
    let mut cells: BTreeMap<String, BTreeMap<String, Cell>> = BTreeMap::new();
    for t in &tasks {
        for &m in &methods {
            let s = scores(t, m);
            if s.is_empty() {
                continue;
            }
            let xs: Vec<f64> = s.iter().map(|r| r.score).collect();
            let (mean, std) = stats::mean_std(&xs)?;
            cells.entry(t.clone()).or_default().insert(
                m.name().into(),
                Cell {
                    mean,
                    std,
                    seeds: xs.len(),
                    steps: s.iter().map(|r| r.steps).min().unwrap_or(0),
                },
            );
        }
    }
    let base_mean = |t: &str| {
        cells
            .get(t)
            .and_then(|c| c.get(baseline.name()))
            .map(|c| c.mean)
    };
    let untrained = |t: &str| {
        let u: Vec<f64> = runs
            .iter()
            .filter(|r| r.task == t)
            .map(|r| r.untrained)
            .collect();
        u.iter().sum::<f64>() / u.len().max(1) as f64
    };
    // Normalised runs × tasks matrices over the tasks the baseline has, as many seeds as every
    // task of the method has.
    let matrix = |m: Method| -> Option<ScoreMatrix> {
        let ts: Vec<&String> = tasks.iter().filter(|t| base_mean(t).is_some()).collect();
        let n = ts.iter().map(|t| scores(t, m).len()).min()?;
        if n == 0 {
            return None;
        }
        let mut rows = vec![vec![0.0; ts.len()]; n];
        for (j, t) in ts.iter().enumerate() {
            let (u, b) = (untrained(t), base_mean(t)?);
            for (i, r) in scores(t, m).iter().take(n).enumerate() {
                rows[i][j] = stats::normalise(r.score, u, b).ok()?;
            }
        }
        ScoreMatrix::from_rows(&rows).ok()
    };
    let base_matrix = matrix(baseline);
    let mut aggregates = BTreeMap::new();
    for &m in &methods {
        let common: Vec<&String> = tasks
            .iter()
            .filter(|t| {
                base_mean(t).is_some() && cells.get(*t).is_some_and(|c| c.contains_key(m.name()))
            })
            .collect();
        let perf: Vec<f64> = common.iter().map(|t| cells[*t][m.name()].mean).collect();
        let base: Vec<f64> = common.iter().filter_map(|t| base_mean(t)).collect();
        let apg = stats::apg(&perf, &base).ok();
        let mm = matrix(m);
        let iqm = mm
            .as_ref()
            .and_then(|x| stats::iqm_interval(x, boot).ok())
            .map(interval);
        let p_improve = match (&mm, &base_matrix) {
            (Some(x), Some(y)) if m != baseline => {
                stats::probability_of_improvement_interval(x, y, boot)
                    .ok()
                    .map(interval)
            }
            _ => None,
        };
        aggregates.insert(
            m.name().to_string(),
            Aggregate {
                apg,
                iqm,
                p_improve,
            },
        );
    }
    Ok(Table {
        tasks,
        methods: methods.iter().map(|m| m.name().to_string()).collect(),
        baseline: baseline.name().into(),
        cells,
        aggregates,
        definition: DEFINITION.into(),
    })
}

/// 600, 51k, 1.02M: steps as the paper's axes write them.
fn steps(n: u64) -> String {
    match n {
        0..1_000 => n.to_string(),
        1_000..1_000_000 => format!("{}k", n / 1000),
        _ => format!("{:.2}M", n as f64 / 1e6),
    }
}

fn ci(x: Option<[f64; 3]>) -> String {
    x.map_or("–".into(), |[p, l, h]| format!("{p:.2} [{l:.2}, {h:.2}]"))
}

impl Table {
    /// Markdown in the paper's layout: a row per method, a column per task, then the aggregates.
    pub fn markdown(&self) -> String {
        let mut s = String::from("| method |");
        for t in &self.tasks {
            let _ = write!(s, " {t} |");
        }
        let _ = writeln!(
            s,
            " APG vs {} | IQM (norm.) | P(> {}) |",
            self.baseline, self.baseline
        );
        s += "|---|";
        s += &"---|".repeat(self.tasks.len() + 3);
        s.push('\n');
        for m in &self.methods {
            let _ = write!(s, "| {m} |");
            for t in &self.tasks {
                match self.cells.get(t).and_then(|c| c.get(m)) {
                    Some(c) => {
                        let _ = write!(
                            s,
                            " {:.0} ± {:.0} (n={}, {}) |",
                            c.mean,
                            c.std,
                            c.seeds,
                            steps(c.steps)
                        );
                    }
                    None => s += " – |",
                }
            }
            let a = &self.aggregates[m];
            let apg = a.apg.map_or("–".into(), |x| format!("{x:+.2} %"));
            let _ = writeln!(s, " {apg} | {} | {} |", ci(a.iqm), ci(a.p_improve));
        }
        let _ = write!(s, "\n{}\n", self.definition);
        s
    }

    /// One CSV row per task × method.
    pub fn csv(&self) -> String {
        let mut s = String::from("task,method,mean,std,seeds,steps\n");
        for t in &self.tasks {
            for m in &self.methods {
                if let Some(c) = self.cells.get(t).and_then(|c| c.get(m)) {
                    let _ = writeln!(s, "{t},{m},{},{},{},{}", c.mean, c.std, c.seeds, c.steps);
                }
            }
        }
        s
    }
}

/// The table of the runs under `paths` against `baseline`.
pub fn table(paths: &[PathBuf], baseline: Method, boot: &BootstrapConfig) -> Result<Table> {
    let runs = collect(paths)?;
    if runs.is_empty() {
        bail!(
            "no evaluated runs under {}",
            paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    build(&runs, baseline, boot)
}

/// One cell of Table 2: energy per inference, mean over seeds.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EnergyCell {
    /// Energy per inference (nJ) of the method's actor: synaptic operations measured on its
    /// evaluation episodes for spiking actors, dense MACs for ANN actors.
    pub nj: f64,
    /// The dense ANN of the same shape as the spiking actor (its MACs), nJ; none for ANN actors.
    pub same_shape_ann_nj: Option<f64>,
    /// Seeds averaged.
    pub seeds: usize,
}

/// Table 2: energy per inference per task × method.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EnergyTable {
    /// Tasks, in the paper's column order.
    pub tasks: Vec<String>,
    /// Methods, in the paper's order.
    pub methods: Vec<String>,
    /// `cells[task][method]`.
    pub cells: BTreeMap<String, BTreeMap<String, EnergyCell>>,
    /// pJ per synaptic operation.
    pub pj_per_sop: f64,
    /// pJ per multiply-accumulate.
    pub pj_per_mac: f64,
}

/// Energy per inference of one run's actor (nJ) and, for spiking actors, of the same-shape ANN.
type RunEnergy = (f64, Option<f64>);

/// Energy per inference of one run's actor: (nJ, same-shape ANN nJ for spiking actors).
fn run_energy(
    dir: &std::path::Path,
    model: &snn_core::EnergyModel,
    episodes: usize,
) -> Result<RunEnergy> {
    use crate::checkpoint::Checkpoint;
    use crate::checkpoint::state::restore_actor;
    use crate::learner::{env_shape, spiking_actor};
    let ck = Checkpoint::load(&dir.join(crate::run_dir::CHECKPOINT))?;
    let cfg = &ck.meta.config;
    let shape = env_shape(cfg)?;
    if cfg.actor.neuron().is_none() {
        let mut sizes = vec![shape.obs_dim];
        sizes.extend_from_slice(&cfg.ann_hidden);
        sizes.push(shape.low.len());
        let macs: usize = sizes.windows(2).map(|w| w[0] * w[1]).sum();
        return Ok((macs as f64 * model.pj_per_mac / 1000.0, None));
    }
    let mut actor = spiking_actor(cfg, &shape)?;
    restore_actor(&ck, &mut actor)?;
    let bytes = actor
        .to_model_spec(&shape.low, &shape.high)
        .to_bytes(snn_core::WeightFormat::I16)?;
    let r = crate::export::evaluate_model(&bytes, &cfg.env, cfg.seed + 100, episodes)?;
    // evaluate_model prices with the paper's constants; rescale to the ones asked for.
    let paper = snn_core::EnergyModel::PAPER;
    Ok((
        r.snn_nj * model.pj_per_sop / paper.pj_per_sop,
        Some(r.ann_nj * model.pj_per_mac / paper.pj_per_mac),
    ))
}

/// Table 2 of the runs under `paths` (each needs its checkpoint): `episodes` evaluation episodes
/// per run measure the synaptic operations.
pub fn energy_table(
    paths: &[PathBuf],
    model: &snn_core::EnergyModel,
    episodes: usize,
) -> Result<EnergyTable> {
    let runs = collect(paths)?;
    let mut by: BTreeMap<(String, Method), Vec<RunEnergy>> = BTreeMap::new();
    for r in &runs {
        if !r.dir.join(crate::run_dir::CHECKPOINT).is_file() {
            continue;
        }
        let e = run_energy(&r.dir, model, episodes)
            .with_context(|| format!("measuring {}", r.dir.display()))?;
        by.entry((r.task.clone(), r.method)).or_default().push(e);
    }
    let mut tasks: Vec<String> = by.keys().map(|(t, _)| t.clone()).collect();
    tasks.dedup();
    tasks.sort_by_key(|t| task_rank(t));
    let methods: Vec<String> = Method::ALL
        .into_iter()
        .filter(|m| by.keys().any(|(_, k)| k == m))
        .map(|m| m.name().to_string())
        .collect();
    let mut cells: BTreeMap<String, BTreeMap<String, EnergyCell>> = BTreeMap::new();
    for ((t, m), es) in by {
        let n = es.len() as f64;
        let ann: Vec<f64> = es.iter().filter_map(|e| e.1).collect();
        cells.entry(t).or_default().insert(
            m.name().into(),
            EnergyCell {
                nj: es.iter().map(|e| e.0).sum::<f64>() / n,
                same_shape_ann_nj: (!ann.is_empty())
                    .then(|| ann.iter().sum::<f64>() / ann.len() as f64),
                seeds: es.len(),
            },
        );
    }
    Ok(EnergyTable {
        tasks,
        methods,
        cells,
        pj_per_sop: model.pj_per_sop,
        pj_per_mac: model.pj_per_mac,
    })
}

impl EnergyTable {
    /// Markdown in the paper's Table 2 layout, with an average column.
    pub fn markdown(&self) -> String {
        let mut s = String::from("| method |");
        for t in &self.tasks {
            let _ = write!(s, " {t} |");
        }
        s += " Average |\n|---|";
        s += &"---|".repeat(self.tasks.len() + 1);
        s.push('\n');
        for m in &self.methods {
            let _ = write!(s, "| {m} |");
            let mut vals = Vec::new();
            for t in &self.tasks {
                match self.cells.get(t).and_then(|c| c.get(m)) {
                    Some(c) => {
                        vals.push(c.nj);
                        let ann = c
                            .same_shape_ann_nj
                            .map_or(String::new(), |a| format!(" (ANN of its shape {a:.0})"));
                        let _ = write!(s, " {:.2}{ann} |", c.nj);
                    }
                    None => s += " – |",
                }
            }
            let avg = vals.iter().sum::<f64>() / vals.len().max(1) as f64;
            let _ = writeln!(s, " {avg:.2} |");
        }
        let _ = write!(
            s,
            "\nEnergy per inference in nJ, mean over seeds: spiking actors {} pJ per synaptic \
             operation measured on evaluation episodes (the fixed-point actor's SOPs), ANN actors \
             {} pJ per multiply-accumulate of their dense layers.\n",
            self.pj_per_sop, self.pj_per_mac
        );
        s
    }
}
