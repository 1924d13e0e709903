//! The learning curves as a PNG (plotters' bitmap backend): validation L1 (top) and the
//! evaluation's success and wrong-target rates (bottom) against training steps, one line per
//! policy. Text is drawn with a bundled font (DejaVu Sans Mono, `assets/`, Bitstream Vera
//! licence) so the picture looks the same on a machine without fonts or fontconfig.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::curve::Curve;

/// The bundled font.
const FONT: &[u8] = include_bytes!("../assets/DejaVuSansMono.ttf");

/// Picture size, pixels.
pub const SIZE: (u32, u32) = (960, 720);

/// Why the picture could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Drawing or encoding failed.
    #[error("{0}: {1}")]
    Draw(PathBuf, String),
    /// Nothing to draw.
    #[error("{0}: no curve has a point")]
    Empty(PathBuf),
}

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is compiled in, so a failure here is a broken build; drawing then fails with
        // plotters' own "font not found" error, which names the problem.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Line colours of the policies, in order.
const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// Draws `curves` (label, curve) into the PNG `path` with `title` above.
pub fn plot_curves(curves: &[(&str, &Curve)], title: &str, path: &Path) -> Result<(), PlotError> {
    register_font();
    let draw = |e: String| PlotError::Draw(path.to_owned(), e);
    let max_step = curves
        .iter()
        .flat_map(|(_, c)| c.points.iter().map(|p| p.step))
        .max()
        .ok_or_else(|| PlotError::Empty(path.to_owned()))?;
    let max_val = curves
        .iter()
        .flat_map(|(_, c)| c.points.iter().filter_map(|p| p.val_l1))
        .fold(0.0_f64, f64::max);
    let x_max = (max_step.max(1) as f64 * 1.02).ceil();
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw(e.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| draw(e.to_string()))?;
    let (top, bottom) = root.split_vertically(SIZE.1 / 2 - 20);

    let mut val = ChartBuilder::on(&top)
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..x_max, 0.0..(max_val * 1.1).max(1e-3))
        .map_err(|e| draw(e.to_string()))?;
    val.configure_mesh()
        .x_desc("training step")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_desc("validation L1 (normalised)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| draw(e.to_string()))?;
    for (i, (label, c)) in curves.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let pts: Vec<(f64, f64)> = c
            .points
            .iter()
            .filter_map(|p| p.val_l1.map(|v| (p.step as f64, v)))
            .collect();
        val.draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
            .map_err(|e| draw(e.to_string()))?
            .label(format!("{label} val L1"))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2)));
        val.draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
            .map_err(|e| draw(e.to_string()))?;
    }
    val.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| draw(e.to_string()))?;

    let mut rate = ChartBuilder::on(&bottom)
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..x_max, 0.0..100.0)
        .map_err(|e| draw(e.to_string()))?;
    rate.configure_mesh()
        .x_desc("training step")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .y_desc("% of trials")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| draw(e.to_string()))?;
    for (i, (label, c)) in curves.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let success: Vec<(f64, f64)> = c
            .points
            .iter()
            .map(|p| (p.step as f64, p.success_pct()))
            .collect();
        rate.draw_series(LineSeries::new(success.clone(), colour.stroke_width(2)))
            .map_err(|e| draw(e.to_string()))?
            .label(format!("{label} success"))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2)));
        rate.draw_series(success.iter().map(|&p| Circle::new(p, 3, colour.filled())))
            .map_err(|e| draw(e.to_string()))?;
        let wrong: Vec<(f64, f64)> = c
            .points
            .iter()
            .filter_map(|p| {
                p.wrong_target
                    .map(|w| (p.step as f64, 100.0 * w as f64 / p.trials.max(1) as f64))
            })
            .collect();
        if !wrong.is_empty() {
            let dashed = colour.mix(0.5).stroke_width(1);
            rate.draw_series(LineSeries::new(wrong, dashed))
                .map_err(|e| draw(e.to_string()))?
                .label(format!("{label} wrong target"))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], dashed));
        }
    }
    rate.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| draw(e.to_string()))?;
    root.present().map_err(|e| draw(e.to_string()))?;
    Ok(())
}

/// Draws the aggregator sweep into the PNG `path`: four panels against the latency (success,
/// largest acceleration before the limiter, limiter ticks per trial, mean tracking error at a
/// chunk switch), one line per aggregator, `title` above.
pub fn plot_sweep(
    cells: &[crate::aggregators::SweepCell],
    title: &str,
    path: &Path,
) -> Result<(), PlotError> {
    register_font();
    let draw = |e: String| PlotError::Draw(path.to_owned(), e);
    if cells.is_empty() {
        return Err(PlotError::Empty(path.to_owned()));
    }
    let mut names: Vec<&str> = Vec::new();
    for c in cells {
        if !names.contains(&c.aggregator.as_str()) {
            names.push(&c.aggregator);
        }
    }
    let x_max = cells
        .iter()
        .map(|c| c.latency_ms)
        .fold(0.0, f64::max)
        .max(1.0)
        * 1.05;
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw(e.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| draw(e.to_string()))?;
    type Figure = fn(&crate::aggregators::SweepCell) -> f64;
    let panels: [(&str, Figure); 4] = [
        ("success (%)", |c| c.success_pct),
        ("max acceleration (rad/s^2)", |c| c.max_acceleration),
        ("limiter ticks per trial", |c| c.limiter_per_trial),
        ("switch error mean (rad)", |c| c.switch_error_mean),
    ];
    for (area, (desc, f)) in root.split_evenly((2, 2)).iter().zip(panels) {
        let y_max = if desc.starts_with("success") {
            100.0
        } else {
            cells.iter().map(f).fold(0.0, f64::max).max(1e-6) * 1.1
        };
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)
            .map_err(|e| draw(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("inference latency (ms)")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_desc(desc)
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| draw(e.to_string()))?;
        for (i, name) in names.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            let pts: Vec<(f64, f64)> = cells
                .iter()
                .filter(|c| c.aggregator == *name)
                .map(|c| (c.latency_ms, f(c)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(|e| draw(e.to_string()))?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| draw(e.to_string()))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(|e| draw(e.to_string()))?;
    }
    root.present().map_err(|e| draw(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::curve::CurvePoint;

    fn curve(success: &[usize]) -> Curve {
        Curve {
            points: success
                .iter()
                .enumerate()
                .map(|(i, &s)| CurvePoint {
                    step: 500 * (i + 1),
                    val_l1: Some(0.3 / (i + 1) as f64),
                    train_loss: 0.4,
                    trials: 10,
                    success: s,
                    bad_grasp: 10 - s,
                    handover_failure: 0,
                    wrong_target: Some(0),
                    misplacement: 0,
                    eval_wall_s: 1.0,
                })
                .collect(),
        }
    }

    #[test]
    fn draws_a_png_with_both_panels_and_refuses_an_empty_plot() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        let (vca, act) = (curve(&[0, 3, 8]), curve(&[0, 1]));
        plot_curves(&[("VCA", &vca), ("ACT", &act)], "test", &path).unwrap();
        let png = std::fs::read(&path).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        // Width and height from the IHDR chunk.
        let w = u32::from_be_bytes(png[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(png[20..24].try_into().unwrap());
        assert_eq!((w, h), SIZE);
        let empty = Curve::default();
        assert!(matches!(
            plot_curves(&[("VCA", &empty)], "t", &dir.path().join("e.png")),
            Err(PlotError::Empty(_))
        ));
    }
}
