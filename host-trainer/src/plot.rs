//! Learning curves from run folders: mean and standard-deviation band over seeds, PNG and SVG.

use crate::config::TrainConfig;
use anyhow::{Context, Result, bail};
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Font files tried for labels, in order (Debian's fonts-dejavu-core, which set-up installs).
const FONTS: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// One method's curve on one env: evaluation steps with mean and std of the return over seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// Env id.
    pub env: String,
    /// Method name (e.g. `pt-lif`).
    pub method: String,
    /// Runs (seeds) averaged.
    pub runs: usize,
    /// (step, mean, std) at the steps every run evaluated.
    pub points: Vec<(u64, f64, f64)>,
}

/// (step, mean return) rows of one run's evals.csv.
type EvalCurve = Vec<(u64, f64)>;

fn read_evals(dir: &Path) -> Result<EvalCurve> {
    let path = dir.join("evals.csv");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let mut f = line.split(',');
        let (Some(step), Some(ret)) = (f.next(), f.next()) else {
            bail!("{}:{}: malformed row", path.display(), i + 1)
        };
        rows.push((
            step.parse()
                .with_context(|| format!("{}:{}: bad step", path.display(), i + 1))?,
            ret.parse()
                .with_context(|| format!("{}:{}: bad return", path.display(), i + 1))?,
        ));
    }
    Ok(rows)
}

/// Groups runs by (env, method) and averages their evaluation curves over the common steps.
pub fn curves(runs: &[PathBuf]) -> Result<Vec<Curve>> {
    let mut groups: BTreeMap<(String, String), Vec<EvalCurve>> = BTreeMap::new();
    for dir in runs {
        let cfg_path = dir.join("config.toml");
        let text = std::fs::read_to_string(&cfg_path)
            .with_context(|| format!("reading {}", cfg_path.display()))?;
        let cfg: TrainConfig =
            toml::from_str(&text).with_context(|| format!("parsing {}", cfg_path.display()))?;
        groups
            .entry((cfg.env.clone(), cfg.method()))
            .or_default()
            .push(read_evals(dir)?);
    }
    Ok(groups
        .into_iter()
        .map(|((env, method), evals)| {
            let shortest = evals.iter().map(Vec::len).min().unwrap_or(0);
            let points = (0..shortest)
                .map(|i| {
                    let xs: Vec<f64> = evals.iter().map(|e| e[i].1).collect();
                    let (m, s) = crate::evaluate::mean_std(&xs);
                    (evals[0][i].0, m, s)
                })
                .collect();
            Curve {
                env,
                method,
                runs: evals.len(),
                points,
            }
        })
        .collect())
}

fn register_font() -> Result<()> {
    let path = FONTS.iter().find(|p| Path::new(p).exists()).with_context(|| {
        format!("no font for plot labels at {FONTS:?}: install Debian's fonts-dejavu-core (scripts/setup.sh does)")
    })?;
    let bytes: &'static [u8] = Box::leak(std::fs::read(path)?.into_boxed_slice());
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| anyhow::anyhow!("{path} is not a usable font"))
}

fn draw<DB: DrawingBackend>(
    area: DrawingArea<DB, plotters::coord::Shift>,
    curves: &[Curve],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    area.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let envs: Vec<&str> = {
        let mut e: Vec<&str> = curves.iter().map(|c| c.env.as_str()).collect();
        e.dedup();
        e
    };
    let panels = area.split_evenly((envs.len(), 1));
    for (panel, env) in panels.iter().zip(&envs) {
        let mine: Vec<&Curve> = curves.iter().filter(|c| c.env == *env).collect();
        let x_max = mine
            .iter()
            .flat_map(|c| c.points.last())
            .map(|p| p.0)
            .max()
            .unwrap_or(1)
            .max(1) as f64;
        let lo = mine
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.1 - p.2))
            .fold(f64::INFINITY, f64::min);
        let hi = mine
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.1 + p.2))
            .fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if lo.is_finite() && hi > lo {
            (lo, hi)
        } else {
            (0.0, 1.0)
        };
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(panel)
            .caption(*env, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        chart
            .configure_mesh()
            .x_desc("env steps")
            .y_desc("average return")
            .draw()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        for (i, c) in mine.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let band: Vec<(f64, f64)> = c
                .points
                .iter()
                .map(|p| (p.0 as f64, p.1 + p.2))
                .chain(c.points.iter().rev().map(|p| (p.0 as f64, p.1 - p.2)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, color.mix(0.2))))
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let label = format!(
                "{} ({} seed{})",
                c.method,
                c.runs,
                if c.runs == 1 { "" } else { "s" }
            );
            chart
                .draw_series(LineSeries::new(
                    c.points.iter().map(|p| (p.0 as f64, p.1)),
                    color.stroke_width(2),
                ))
                .map_err(|e| anyhow::anyhow!("{e:?}"))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    }
    area.present().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(())
}

/// Plots the runs' learning curves into `out` (PNG) and the same name with `.svg`.
pub fn plot(runs: &[PathBuf], out: &Path) -> Result<Vec<Curve>> {
    let curves = curves(runs)?;
    if curves.is_empty() {
        bail!("no runs to plot");
    }
    register_font()?;
    let envs = curves
        .iter()
        .map(|c| &c.env)
        .collect::<std::collections::BTreeSet<_>>()
        .len() as u32;
    let size = (900, 420 * envs);
    let svg = out.with_extension("svg");
    draw(SVGBackend::new(&svg, size).into_drawing_area(), &curves)?;
    draw(BitMapBackend::new(out, size).into_drawing_area(), &curves)?;
    Ok(curves)
}
