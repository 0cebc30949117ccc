//! The paper's Fig. 2 mechanism, measured: how smoothly a target network follows a frozen online
//! actor. (a) a spiking target Polyak-averaged (τ) toward a trained spiking actor, (b) an ANN
//! target Polyak-averaged toward an ANN actor, (c) the proxy network regressing (K Adam steps per
//! update) toward the spiking actor. Each logs its tanh-normalised outputs on fixed replay states
//! at every update; jumps larger than ε and the total variation per output dimension say how
//! much each target jumps.

use crate::checkpoint::Checkpoint;
use crate::checkpoint::state::restore_actor;
use crate::learner::{env_shape, rng_for, spiking_actor};
use crate::nn::{Adam, GemmEngine, MlpActor, TanhScale};
use crate::run_dir::CHECKPOINT;
use anyhow::{Context, Result, bail};
use rand::Rng;
use std::path::Path;

/// Settings of a measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmoothnessConfig {
    /// Target updates logged.
    pub updates: usize,
    /// Fixed replay states the outputs are logged on.
    pub states: usize,
    /// Polyak rate τ of (a) and (b).
    pub tau: f32,
    /// A change of a normalised output larger than this between two updates counts as a jump.
    pub eps: f32,
    /// Adam steps per update of the proxy (K), each on a fresh replay batch.
    pub proxy_iters: usize,
    /// Regression steps that make the ANN online actor of (b) imitate the spiking actor.
    pub ann_fit_steps: usize,
    /// Seed of the fresh targets and of the state sample.
    pub seed: u64,
}

impl Default for SmoothnessConfig {
    fn default() -> Self {
        SmoothnessConfig {
            updates: 3000,
            states: 256,
            tau: 0.005,
            eps: 0.05,
            proxy_iters: 3,
            ann_fit_steps: 3000,
            seed: 0,
        }
    }
}

/// One target's trajectory and its summary.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Series {
    /// `snn-polyak`, `ann-polyak` or `proxy`.
    pub name: String,
    /// Normalised outputs on the first fixed state after each update, `[update][dim]`.
    pub first_state: Vec<Vec<f32>>,
    /// Per output dimension: jumps larger than ε per state, mean over the fixed states.
    pub jumps: Vec<f64>,
    /// Per output dimension: total variation Σ|Δ| per state, mean over the fixed states.
    pub total_variation: Vec<f64>,
    /// Per output dimension: the largest single change on any state.
    pub max_jump: Vec<f64>,
    /// Mean squared gap to the online actor's normalised outputs after the last update.
    pub final_gap: f64,
}

/// Normalised outputs `(a − mid) / half` in (−1, 1), the tanh of the actor's pre-activation.
fn normalise(actions: &[f32], low: &[f32], high: &[f32]) -> Vec<f32> {
    let d = low.len();
    actions
        .iter()
        .enumerate()
        .map(|(i, &a)| {
            let (l, h) = (low[i % d], high[i % d]);
            (a - (h + l) / 2.0) / ((h - l) / 2.0)
        })
        .collect()
}

/// Accumulates the per-dimension jump statistics of a trajectory of normalised outputs.
struct Tracker {
    dims: usize,
    eps: f32,
    prev: Option<Vec<f32>>,
    jumps: Vec<f64>,
    tv: Vec<f64>,
    max: Vec<f64>,
    first: Vec<Vec<f32>>,
}

impl Tracker {
    fn new(dims: usize, eps: f32) -> Self {
        Tracker {
            dims,
            eps,
            prev: None,
            jumps: vec![0.0; dims],
            tv: vec![0.0; dims],
            max: vec![0.0; dims],
            first: Vec::new(),
        }
    }

    fn push(&mut self, y: Vec<f32>) {
        self.first.push(y[..self.dims].to_vec());
        if let Some(p) = &self.prev {
            for (i, (a, b)) in y.iter().zip(p).enumerate() {
                let d = f64::from((a - b).abs());
                let k = i % self.dims;
                self.tv[k] += d;
                self.max[k] = self.max[k].max(d);
                if d > f64::from(self.eps) {
                    self.jumps[k] += 1.0;
                }
            }
        }
        self.prev = Some(y);
    }

    fn finish(self, name: &str, states: usize, online: &[f32]) -> Series {
        let last = self.prev.unwrap_or_default();
        let gap = last
            .iter()
            .zip(online)
            .map(|(a, b)| f64::from((a - b) * (a - b)))
            .sum::<f64>()
            / last.len().max(1) as f64;
        let per_state = |v: Vec<f64>| v.into_iter().map(|x| x / states as f64).collect();
        Series {
            name: name.into(),
            first_state: self.first,
            jumps: per_state(self.jumps),
            total_variation: per_state(self.tv),
            max_jump: self.max,
            final_gap: gap,
        }
    }
}

/// Measures the three targets of Fig. 2 against the spiking actor of the run in `run`.
pub fn measure(run: &Path, cfg: &SmoothnessConfig) -> Result<Vec<Series>> {
    let ck = Checkpoint::load(&run.join(CHECKPOINT))?;
    let tc = &ck.meta.config;
    if tc.actor.neuron().is_none() {
        bail!(
            "{} trained an ANN actor; Fig. 2 needs a spiking one",
            run.display()
        );
    }
    let shape = env_shape(tc)?;
    let (low, high) = (&shape.low[..], &shape.high[..]);
    let od = shape.obs_dim;
    let replay = ck.array("replay.obs")?;
    let len = replay.len() / od;
    if len == 0 {
        bail!("{} has an empty replay buffer", run.display());
    }
    let n = cfg.states.max(1);
    // Workspaces big enough for the fixed states; nothing else depends on the batch size here.
    let tc = &crate::config::TrainConfig {
        td3: crate::td3::Hyper {
            batch_size: tc.td3.batch_size.max(n),
            ..tc.td3
        },
        ..tc.clone()
    };
    let mut rng = rng_for(cfg.seed, 10);
    let pick = |rng: &mut rand_chacha::ChaCha8Rng, rows: usize| -> Vec<f32> {
        (0..rows)
            .flat_map(|_| {
                let i = rng.random_range(0..len);
                replay[i * od..(i + 1) * od].to_vec()
            })
            .collect()
    };
    let states = pick(&mut rng, n);
    let g = GemmEngine::SEQUENTIAL;

    let mut online = spiking_actor(tc, &shape)?;
    restore_actor(&ck, &mut online).context("loading the online actor")?;
    let online_out = normalise(online.forward(&g, &states), low, high);
    let dims = low.len();

    // (a) A spiking target from a fresh initialisation, Polyak-averaged toward the frozen actor.
    let fresh = crate::config::TrainConfig {
        seed: cfg.seed + 1_000,
        ..tc.clone()
    };
    let mut snn_target = spiking_actor(&fresh, &shape)?;
    let mut a = Tracker::new(dims, cfg.eps);
    for _ in 0..cfg.updates {
        snn_target.params.polyak_from(&online.params, cfg.tau);
        a.push(normalise(snn_target.forward(&g, &states), low, high));
    }

    // (b) An ANN actor fitted to the spiking one, then a fresh ANN target Polyak-averaged to it.
    let bounds = TanhScale::from_bounds(low, high)?;
    let rows = tc.td3.batch_size;
    let mut ann_online = MlpActor::new(
        od,
        &tc.proxy_hidden,
        bounds.clone(),
        rows,
        &mut rng_for(cfg.seed, 11),
    )?;
    let mut adam = Adam::new(ann_online.params.len(), tc.proxy_lr);
    for _ in 0..cfg.ann_fit_steps {
        let batch = pick(&mut rng, rows);
        let want = online.forward(&g, &batch).to_vec();
        ann_online.regression_step(&g, &batch, &want, want.len(), &mut adam);
    }
    let ann_out = normalise(ann_online.forward(&g, &states), low, high);
    let mut ann_target = MlpActor::new(
        od,
        &tc.proxy_hidden,
        bounds.clone(),
        rows,
        &mut rng_for(cfg.seed, 12),
    )?;
    let mut b = Tracker::new(dims, cfg.eps);
    for _ in 0..cfg.updates {
        ann_target.params.polyak_from(&ann_online.params, cfg.tau);
        b.push(normalise(ann_target.forward(&g, &states), low, high));
    }

    // (c) The proxy: K regression steps per update toward the spiking actor on fresh batches.
    let mut proxy = MlpActor::new(
        od,
        &tc.proxy_hidden,
        bounds,
        rows,
        &mut rng_for(cfg.seed, 13),
    )?;
    let mut padam = Adam::new(proxy.params.len(), tc.proxy_lr);
    let mut c = Tracker::new(dims, cfg.eps);
    for _ in 0..cfg.updates {
        for _ in 0..cfg.proxy_iters.max(1) {
            let batch = pick(&mut rng, rows);
            let want = online.forward(&g, &batch).to_vec();
            proxy.regression_step(&g, &batch, &want, want.len(), &mut padam);
        }
        c.push(normalise(proxy.forward(&g, &states), low, high));
    }
    Ok(vec![
        a.finish("snn-polyak", n, &online_out),
        b.finish("ann-polyak", n, &ann_out),
        c.finish("proxy", n, &online_out),
    ])
}

/// `update,series,dim,value` rows of the first state's trajectories, for re-plotting.
pub fn csv(series: &[Series]) -> String {
    let mut s = String::from("update,series,dim,value\n");
    for x in series {
        for (u, y) in x.first_state.iter().enumerate() {
            for (d, v) in y.iter().enumerate() {
                s += &format!("{},{},{d},{v}\n", u + 1, x.name);
            }
        }
    }
    s
}

fn draw<DB: plotters::prelude::DrawingBackend>(
    area: plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    series: &[Series],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    use plotters::prelude::*;
    area.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let panels = area.split_evenly((1, series.len()));
    for (panel, s) in panels.iter().zip(series) {
        let updates = s.first_state.len().max(1) as f64;
        let mut chart = ChartBuilder::on(panel)
            .caption(&s.name, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..updates, -1.05f64..1.05)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        chart
            .configure_mesh()
            .x_desc("target updates")
            .y_desc("normalised output")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let dims = s.first_state.first().map_or(0, Vec::len);
        for d in 0..dims {
            let colour = crate::plot::palette(d);
            chart
                .draw_series(LineSeries::new(
                    s.first_state
                        .iter()
                        .enumerate()
                        .map(|(u, y)| (u as f64 + 1.0, f64::from(y[d]))),
                    colour.stroke_width(1),
                ))
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        }
    }
    area.present().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(())
}

/// Plots the three trajectories side by side as in Fig. 2(a)-(c): PNG at `out` and SVG beside it.
pub fn plot(series: &[Series], out: &Path) -> Result<()> {
    use plotters::prelude::*;
    crate::plot::register_font()?;
    let size = (420 * series.len() as u32, 360);
    draw(
        SVGBackend::new(&out.with_extension("svg"), size).into_drawing_area(),
        series,
    )?;
    draw(BitMapBackend::new(out, size).into_drawing_area(), series)?;
    Ok(())
}
