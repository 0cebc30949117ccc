//! Learning curves from run folders: per task one panel, per method the mean over seeds with a
//! ±std band, in colours that colour-blind readers can tell apart; PNG and SVG.

use crate::config::TrainConfig;
use crate::method::{Method, task_rank};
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

/// (step, value) rows of one run's curve.
type EvalCurve = Vec<(u64, f64)>;

/// One run's curve: `evals.csv`'s mean return, or a column of `metrics.csv` (e.g. `target_gap`,
/// the MSE between target and online actions of the paper's Fig. 2(d)); NaN rows are skipped.
fn read_series(dir: &Path, metric: Option<&str>) -> Result<EvalCurve> {
    let path = dir.join(if metric.is_some() {
        "metrics.csv"
    } else {
        "evals.csv"
    });
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let header: Vec<&str> = text.lines().next().unwrap_or("").split(',').collect();
    let col = match metric {
        None => 1,
        Some(m) => header.iter().position(|h| *h == m).with_context(|| {
            format!(
                "{} has no column {m:?} (columns: {})",
                path.display(),
                header.join(", ")
            )
        })?,
    };
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (Some(step), Some(v)) = (f.first(), f.get(col)) else {
            bail!("{}:{}: malformed row", path.display(), i + 1)
        };
        let v: f64 = v
            .parse()
            .with_context(|| format!("{}:{}: bad value", path.display(), i + 1))?;
        if v.is_finite() {
            rows.push((
                step.parse()
                    .with_context(|| format!("{}:{}: bad step", path.display(), i + 1))?,
                v,
            ));
        }
    }
    Ok(rows)
}

/// The paper's method order.
fn method_rank(method: &str) -> usize {
    Method::from_name(method).map_or(Method::ALL.len(), |m| m as usize)
}

/// Okabe & Ito's eight colours (2008), distinguishable with the common colour-vision deficiencies;
/// each method keeps its colour in every panel and figure.
const OKABE_ITO: [(u8, u8, u8); 8] = [
    (0, 0, 0),
    (230, 159, 0),
    (86, 180, 233),
    (0, 158, 115),
    (240, 228, 66),
    (0, 114, 178),
    (213, 94, 0),
    (204, 121, 167),
];

/// The `i`-th Okabe–Ito colour (cycling), for lines that are not methods.
pub fn palette(i: usize) -> RGBColor {
    let (r, g, b) = OKABE_ITO[i % OKABE_ITO.len()];
    RGBColor(r, g, b)
}

fn method_colour(method: &str) -> RGBColor {
    let (r, g, b) = OKABE_ITO[method_rank(method) % OKABE_ITO.len()];
    RGBColor(r, g, b)
}

/// `0`, `50k`, `1.5M`: env steps as axis labels.
fn step_label(x: &f64) -> String {
    let x = x.round();
    if x.abs() >= 1e6 {
        let m = x / 1e6;
        if m.fract() == 0.0 {
            format!("{m:.0}M")
        } else {
            format!("{m:.1}M")
        }
    } else if x.abs() >= 1e3 {
        let k = x / 1e3;
        if k.fract() == 0.0 {
            format!("{k:.0}k")
        } else {
            format!("{k:.1}k")
        }
    } else {
        format!("{x:.0}")
    }
}

/// Groups runs by (env, method, loop conditions when not ideal) and averages their curves
/// (returns, or the `metric` column of metrics.csv) over the common steps; `runs` may name run
/// folders or folders of them.
pub fn curves(runs: &[PathBuf], metric: Option<&str>) -> Result<Vec<Curve>> {
    let runs = crate::run_dir::run_folders(runs)?;
    let mut groups: BTreeMap<(String, String), Vec<EvalCurve>> = BTreeMap::new();
    for dir in &runs {
        let cfg_path = dir.join("config.toml");
        let text = std::fs::read_to_string(&cfg_path)
            .with_context(|| format!("reading {}", cfg_path.display()))?;
        let cfg: TrainConfig =
            toml::from_str(&text).with_context(|| format!("parsing {}", cfg_path.display()))?;
        let method = if cfg.conditions.is_nominal() {
            cfg.method()
        } else {
            format!("{} [{}]", cfg.method(), cfg.conditions.label())
        };
        groups
            .entry((cfg.env.clone(), method))
            .or_default()
            .push(read_series(dir, metric)?);
    }
    let mut out: Vec<Curve> = groups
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
        .collect();
    out.sort_by_key(|c| (task_rank(&c.env), c.env.clone(), method_rank(&c.method)));
    Ok(out)
}

/// Registers the labels' font with plotters (once per figure is harmless).
pub fn register_font() -> Result<()> {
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
    y_desc: &str,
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
    let (rows, cols) = grid(envs.len());
    let panels = area.split_evenly((rows, cols));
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
            .y_desc(y_desc)
            .x_label_formatter(&step_label)
            .y_label_formatter(&|y| axis_label(*y, hi - lo))
            .x_labels(6)
            .draw()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        for c in &mine {
            let color = method_colour(&c.method).to_rgba();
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

/// Rows and columns of panels for `n` tasks: one column up to two tasks, then up to three columns.
fn grid(n: usize) -> (usize, usize) {
    let cols = match n {
        0..=2 => 1,
        3..=4 => 2,
        _ => 3,
    };
    (n.div_ceil(cols).max(1), cols)
}

/// Plots the runs' learning curves (or their `metric`) into `out` (PNG) and the same name with `.svg`.
pub fn plot(runs: &[PathBuf], out: &Path, metric: Option<&str>) -> Result<Vec<Curve>> {
    let curves = curves(runs, metric)?;
    let y_desc = metric.unwrap_or("average return");
    if curves.is_empty() {
        bail!("no runs to plot");
    }
    register_font()?;
    let envs = curves
        .iter()
        .map(|c| &c.env)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    let (rows, cols) = grid(envs);
    let size = (900 * cols as u32, 420 * rows as u32);
    let svg = out.with_extension("svg");
    draw(
        SVGBackend::new(&svg, size).into_drawing_area(),
        &curves,
        y_desc,
    )?;
    draw(
        BitMapBackend::new(out, size).into_drawing_area(),
        &curves,
        y_desc,
    )?;
    Ok(curves)
}

/// A y tick label with as many decimals as a span of `span` needs (returns in thousands show
/// none, an MSE of 0.01 shows three), and scientific notation for spans below 1e-3.
fn axis_label(y: f64, span: f64) -> String {
    if span >= 10.0 {
        format!("{y:.0}")
    } else if span >= 1e-3 {
        let decimals = (1.0 - span.log10().floor()).max(1.0) as usize;
        format!("{y:.decimals$}")
    } else {
        format!("{y:.1e}")
    }
}

#[cfg(test)]
mod tests {
    use super::axis_label;

    #[test]
    fn tick_labels_resolve_the_axis_span() {
        assert_eq!(axis_label(9348.7, 9000.0), "9349");
        assert_eq!(axis_label(4.26, 5.0), "4.3");
        assert_eq!(axis_label(0.0129, 0.03), "0.013");
        assert_eq!(axis_label(2.5e-5, 1e-4), "2.5e-5");
    }
}
