//! The robustness report's picture: return relative to the report's reference (the float actor's
//! ideal-loop return unless another was given), one coloured square per cell with its value written in it.

use crate::robustness::{Reference, RobustnessReport};
use plotters::prelude::*;
use std::path::Path;

/// Font files tried for labels, in order (Debian's fonts-dejavu-core, which set-up installs).
const FONTS: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Why the heatmap could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum HeatmapError {
    /// No label font.
    #[error(
        "no font for labels at {FONTS:?}: install Debian's fonts-dejavu-core (scripts/setup.sh does)"
    )]
    NoFont,
    /// Reading the font failed.
    #[error("reading the font {0}: {1}")]
    Font(String, std::io::Error),
    /// plotters failed.
    #[error("drawing {0}: {1}")]
    Draw(String, String),
}

/// Red (0) through yellow (0.5) to green (≥ 1): a cell's colour for relative return `r`.
fn colour(r: f64) -> RGBColor {
    let r = if r.is_finite() {
        r.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (a, b) = if r < 0.5 {
        ((215.0, 48.0, 39.0), (254.0, 224.0, 139.0))
    } else {
        ((254.0, 224.0, 139.0), (26.0, 152.0, 80.0))
    };
    let t = if r < 0.5 { r / 0.5 } else { (r - 0.5) / 0.5 };
    let mix = |x: f64, y: f64| (x + (y - x) * t).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Draws `report` to `out` (PNG).
pub fn draw(report: &RobustnessReport, out: &Path) -> Result<(), HeatmapError> {
    let path = FONTS
        .iter()
        .find(|p| Path::new(p).exists())
        .ok_or(HeatmapError::NoFont)?;
    let bytes: &'static [u8] = Box::leak(
        std::fs::read(path)
            .map_err(|e| HeatmapError::Font(path.to_string(), e))?
            .into_boxed_slice(),
    );
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).map_err(|_| {
        HeatmapError::Font(path.to_string(), std::io::ErrorKind::InvalidData.into())
    })?;
    let err =
        |e: &dyn std::fmt::Display| HeatmapError::Draw(out.display().to_string(), e.to_string());
    let (rows, cols, col_name, values) = report.table();
    let (label_w, cell_w, cell_h, top) = (260u32, 90u32, 44u32, 110u32);
    let size = (
        (label_w + cell_w * cols.len() as u32 + 20).max(620),
        top + cell_h * rows.len() as u32 + 20,
    );
    let area = BitMapBackend::new(out, size).into_drawing_area();
    area.fill(&WHITE).map_err(|e| err(&e))?;
    let title = format!(
        "{} on {} ({:?} backend, {} episodes per cell)",
        report
            .model
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
        report.env,
        report.backend,
        report.episodes,
    );
    let subtitle = match report.reference_is {
        Reference::FloatIdealLoop => format!(
            "return relative to the float actor's ideal-loop return ({:.1})",
            report.reference
        ),
        Reference::Given(r) => format!(
            "return relative to {r:.1} (given; this actor's float ideal-loop return: {:.1})",
            report.float_nominal
        ),
    };
    let text = |s: &str, size: u32| (s.to_owned(), ("sans-serif", size).into_font());
    let style = |size: u32| TextStyle::from(("sans-serif", size).into_font()).color(&BLACK);
    area.draw_text(&title, &style(16), (10, 10))
        .map_err(|e| err(&e))?;
    area.draw_text(&subtitle, &style(14), (10, 32))
        .map_err(|e| err(&e))?;
    area.draw_text(&col_name, &style(15), (label_w as i32, 60))
        .map_err(|e| err(&e))?;
    for (j, c) in cols.iter().enumerate() {
        let x = (label_w + cell_w * j as u32 + cell_w / 2 - 12) as i32;
        area.draw(&Text::new(text(c, 15).0, (x, 84), text(c, 15).1))
            .map_err(|e| err(&e))?;
    }
    for (i, (row, vals)) in rows.iter().zip(&values).enumerate() {
        let y = (top + cell_h * i as u32) as i32;
        area.draw_text(row, &style(14), (10, y + cell_h as i32 / 2 - 8))
            .map_err(|e| err(&e))?;
        for (j, &v) in vals.iter().enumerate() {
            let x = (label_w + cell_w * j as u32) as i32;
            area.draw(&Rectangle::new(
                [(x, y), (x + cell_w as i32 - 2, y + cell_h as i32 - 2)],
                colour(v).filled(),
            ))
            .map_err(|e| err(&e))?;
            area.draw_text(
                &format!("{:.0} %", 100.0 * v),
                &style(15),
                (x + 18, y + cell_h as i32 / 2 - 8),
            )
            .map_err(|e| err(&e))?;
        }
    }
    area.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_run_from_red_to_green() {
        assert_eq!(colour(0.0), RGBColor(215, 48, 39));
        assert_eq!(colour(1.0), RGBColor(26, 152, 80));
        assert_eq!(colour(2.0), colour(1.0));
        assert_eq!(colour(f64::NAN), colour(0.0));
    }
}
