//! `firmware-sim robustness`: the deployed actor's return over a grid of loop conditions
//! (latency, lost and corrupted frames, sensor noise, ADC and PWM resolution), relative to the
//! float actor's return in the ideal loop, as JSON and a heatmap.
//!
//! Every cell runs the same episode seeds (episode e: `env.reset(Some(seed + e))`, faults seeded
//! `seed + e`), so cells differ only in their conditions. One controller serves the whole grid
//! (one QEMU process on that backend); each episode starts with a `Reset`.

use crate::hil::{Hil, HilConfig, HilError};
use crate::report::{self, RunOptions};
use loop_conditions::{Adc, FaultConfig, LoopConditions, Pwm};
use mujoco_tasks as env;
use serde::Serialize;
use std::path::PathBuf;

/// The values each condition takes; the grid is their product.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Axes {
    /// Actuation latencies, control periods.
    pub latency: Vec<usize>,
    /// Probabilities of a lost sensor frame.
    pub drop_rate: Vec<f64>,
    /// Probabilities of a corrupted sensor frame.
    pub corrupt_rate: Vec<f64>,
    /// Sensor noise standard deviations.
    pub noise: Vec<f64>,
    /// ADC resolutions (0: unquantised).
    pub obs_bits: Vec<u8>,
    /// PWM resolutions (0: unquantised).
    pub act_bits: Vec<u8>,
}

impl Axes {
    /// The axes as (name, number of values), in grid order (the last varies fastest).
    fn sizes(&self) -> [(&'static str, usize); 6] {
        [
            ("latency", self.latency.len()),
            ("drop", self.drop_rate.len()),
            ("corrupt", self.corrupt_rate.len()),
            ("noise", self.noise.len()),
            ("ADC bits", self.obs_bits.len()),
            ("PWM bits", self.act_bits.len()),
        ]
    }

    /// Every cell's conditions, the last axis varying fastest.
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for &latency in &self.latency {
            for &drop_rate in &self.drop_rate {
                for &corrupt_rate in &self.corrupt_rate {
                    for &noise in &self.noise {
                        for &obs_bits in &self.obs_bits {
                            for &act_bits in &self.act_bits {
                                out.push(Cell {
                                    latency,
                                    drop_rate,
                                    corrupt_rate,
                                    noise,
                                    obs_bits,
                                    act_bits,
                                });
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

/// The conditions of one cell.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Cell {
    /// Actuation latency.
    pub latency: usize,
    /// Lost-frame probability.
    pub drop_rate: f64,
    /// Corrupted-frame probability.
    pub corrupt_rate: f64,
    /// Sensor noise.
    pub noise: f64,
    /// ADC bits (0: unquantised).
    pub obs_bits: u8,
    /// PWM bits (0: unquantised).
    pub act_bits: u8,
}

impl Cell {
    fn values(&self) -> [String; 6] {
        let bits = |b: u8| if b == 0 { "off".into() } else { b.to_string() };
        [
            self.latency.to_string(),
            format!("{}", self.drop_rate),
            format!("{}", self.corrupt_rate),
            format!("{}", self.noise),
            bits(self.obs_bits),
            bits(self.act_bits),
        ]
    }

    fn conditions(&self) -> LoopConditions {
        LoopConditions {
            obs_bits: (self.obs_bits != 0).then_some(self.obs_bits),
            act_bits: (self.act_bits != 0).then_some(self.act_bits),
            latency: self.latency,
            faults: FaultConfig {
                noise: self.noise,
                drop_rate: self.drop_rate,
                corrupt_rate: self.corrupt_rate,
            },
            ..LoopConditions::default()
        }
    }
}

/// One cell's result.
#[derive(Clone, Debug, Serialize)]
pub struct CellResult {
    /// Its conditions.
    #[serde(flatten)]
    pub cell: Cell,
    /// HIL return per episode.
    pub returns: Vec<f64>,
    /// Mean HIL return.
    pub mean: f64,
    /// Mean HIL return over the report's reference return.
    pub relative: f64,
    /// Frames lost, all episodes.
    pub dropped: u64,
    /// Frames rejected, all episodes.
    pub rejected: u64,
}

/// The whole grid.
#[derive(Clone, Debug, Serialize)]
pub struct RobustnessReport {
    /// The model file.
    pub model: PathBuf,
    /// The task.
    pub env: String,
    /// The controller backend.
    pub backend: report::Backend,
    /// Episodes per cell.
    pub episodes: usize,
    /// Base seed.
    pub seed: u64,
    /// The loop the model records it was trained in (format version 4), if any.
    pub trained_for: Option<snn_core::LoopRecord>,
    /// The float actor's mean return in the ideal loop on the same seeds.
    pub float_nominal: f64,
    /// The return the cells are relative to: `float_nominal`, or the one given.
    pub reference: f64,
    /// Where `reference` came from.
    pub reference_is: Reference,
    /// The grid's axes.
    pub axes: Axes,
    /// Every cell, the last axis varying fastest.
    pub cells: Vec<CellResult>,
}

/// What a grid's returns are relative to.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reference {
    /// The float actor's return in the ideal loop on the same seeds.
    FloatIdealLoop,
    /// A given return, e.g. the nominal actor's, so that reports of several actors share a scale
    /// (an actor trained for a delay fails in the ideal loop, which makes its own a poor one).
    Given(f64),
}

/// Runs the grid `axes` with the model, task, backend, episodes and seed of `opts` (its own
/// converter and fault settings are ignored; the grid's apply), reporting each finished cell.
pub fn run(
    opts: &RunOptions,
    axes: &Axes,
    reference: Reference,
    mut progress: impl FnMut(usize, usize, &CellResult),
) -> Result<RobustnessReport, HilError> {
    let sizes = axes.sizes();
    if let Some((name, _)) = sizes.iter().find(|(_, n)| *n == 0) {
        return Err(HilError::Config(format!("the {name} axis has no values")));
    }
    let buf = report::read_model(&opts.model)?;
    let model = buf.model().map_err(|source| HilError::Model {
        path: opts.model.clone(),
        source,
    })?;
    let env_name = report::resolve_env(
        &opts.model,
        opts.env.as_deref(),
        model.provenance().map(|p| p.env),
        opts.allow_env_mismatch,
    )?;
    let mut env = env::make(&env_name)?;
    let cells = axes.cells();
    // Every cell's settings are checked before the first episode runs.
    for c in &cells {
        c.conditions().validate()?;
    }
    let seeds: Vec<u64> = (0..opts.episodes)
        .map(|e| opts.seed.wrapping_add(e as u64))
        .collect();
    let mut float = 0.0;
    for &s in &seeds {
        float += report::float_episode(&model, &mut *env, s)?.0;
    }
    let float_nominal = float / seeds.len().max(1) as f64;
    let reference_return = match reference {
        Reference::FloatIdealLoop => float_nominal,
        Reference::Given(r) if r.is_finite() && r != 0.0 => r,
        Reference::Given(r) => {
            return Err(HilError::Config(format!(
                "the reference return must be finite and not 0, not {r}"
            )));
        }
    };
    let first = RunOptions {
        obs_bits: None,
        act_bits: None,
        latency: 0,
        faults: FaultConfig::default(),
        env: Some(env_name.clone()),
        allow_env_mismatch: true,
        ..opts.clone()
    };
    let (mut hil, _, _) = report::build(&first, &*env)?;
    let range = LoopConditions {
        obs_range: opts.obs_range.clone(),
        ..LoopConditions::default()
    }
    .obs_ranges(&env_name, env.obs_dim())?;
    let mut results = Vec::with_capacity(cells.len());
    for (i, cell) in cells.iter().enumerate() {
        let c = cell.conditions();
        hil.set_config(HilConfig {
            adc: Adc::new(c.obs_bits, &range)?,
            pwm: Pwm::new(c.act_bits, env.action_low(), env.action_high())?,
            latency: c.latency,
            faults: c.faults,
        })?;
        let r = run_cell(&mut hil, &mut *env, &seeds, *cell, reference_return)?;
        progress(i, cells.len(), &r);
        results.push(r);
    }
    Ok(RobustnessReport {
        model: opts.model.clone(),
        env: env_name,
        backend: opts.backend,
        episodes: opts.episodes,
        seed: opts.seed,
        trained_for: (!model.control.is_nominal()).then_some(model.control),
        float_nominal,
        reference: reference_return,
        reference_is: reference,
        axes: axes.clone(),
        cells: results,
    })
}

fn run_cell(
    hil: &mut Hil,
    env: &mut dyn mujoco_tasks::Env,
    seeds: &[u64],
    cell: Cell,
    reference: f64,
) -> Result<CellResult, HilError> {
    let (mut returns, mut dropped, mut rejected) = (Vec::new(), 0, 0);
    for &s in seeds {
        let ep = hil.episode(env, s, false)?;
        returns.push(ep.ret);
        dropped += ep.dropped;
        rejected += ep.rejected;
    }
    let mean = returns.iter().sum::<f64>() / returns.len().max(1) as f64;
    Ok(CellResult {
        cell,
        returns,
        mean,
        relative: mean / reference.abs(),
        dropped,
        rejected,
    })
}

impl RobustnessReport {
    /// The heatmap's layout: columns are the last axis with more than one value, rows every
    /// combination of the other varying axes (labelled by them); a grid of one cell is one
    /// square. Returns (row labels, column labels, column axis name, relative return per row).
    pub fn table(&self) -> (Vec<String>, Vec<String>, String, Vec<Vec<f64>>) {
        let sizes = self.axes.sizes();
        let varying: Vec<usize> = (0..6).filter(|&a| sizes[a].1 > 1).collect();
        let Some(&col_axis) = varying.last() else {
            return (
                vec![String::new()],
                vec![String::new()],
                String::new(),
                vec![self.cells.iter().map(|c| c.relative).collect()],
            );
        };
        let row_axes = &varying[..varying.len() - 1];
        let mut rows: Vec<String> = Vec::new();
        let mut cols: Vec<String> = Vec::new();
        let mut values: Vec<Vec<f64>> = Vec::new();
        for c in &self.cells {
            let v = c.cell.values();
            let row = row_axes
                .iter()
                .map(|&a| format!("{} {}", sizes[a].0, v[a]))
                .collect::<Vec<_>>()
                .join(", ");
            let col = v[col_axis].clone();
            let r = match rows.iter().position(|x| *x == row) {
                Some(r) => r,
                None => {
                    rows.push(row);
                    values.push(Vec::new());
                    rows.len() - 1
                }
            };
            if !cols.contains(&col) {
                cols.push(col);
            }
            values[r].push(c.relative);
        }
        (rows, cols, sizes[col_axis].0.to_string(), values)
    }
}
