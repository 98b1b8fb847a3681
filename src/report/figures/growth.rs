//! The map's growth with the number of motor samples: one panel per count, one for the quality
//! measures, and a dashed vertical line at each change of the world.

use std::path::Path;

use super::lines::{marked_line_panel, y_axis, Axis, Line};
use super::{no_data, render, FigureError, FONT, PALETTE};

/// The map's growth: x = motor samples (log scale), several y series in stacked panels (one per
/// series, e.g. kernel sets, members, rho edges) and one quality panel (0..1) gathering the series
/// whose name starts with "trust" or "cont". `series` is a list of (name, values) aligned with
/// `samples`. Missing values are NaN and skipped. `changes` (motor samples) are drawn as dashed
/// vertical lines in every panel; with changes the x axis is linear, so that what follows a
/// change is not squeezed into the last decade.
pub fn growth(
    path: &Path,
    title: &str,
    samples: &[f64],
    series: &[(&str, Vec<f64>)],
    changes: &[f64],
) -> Result<(), FigureError> {
    let log = changes.is_empty();
    let is_quality = |name: &str| {
        let n = name.to_ascii_lowercase();
        n.starts_with("trust") || n.starts_with("cont")
    };
    let (quality, counts): (Vec<_>, Vec<_>) = series.iter().partition(|(name, _)| is_quality(name));
    let n_panels = counts.len() + usize::from(!quality.is_empty());
    let x_ok = samples.iter().copied().filter(|x| x.is_finite() && *x > 0.0);
    let (lo, hi) = x_ok.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    let height = 90 + 290 * n_panels.max(1) as u32;
    render(path, (1200, height), title, |area| {
        // (plotters' log axis loops for ever when the ratio of its ends overflows)
        if n_panels == 0 || lo > hi || !(hi * 1.15 / lo * 1.15 * 10.0).is_finite() {
            return no_data(area);
        }
        // Start at or below a power of ten: plotters labels the log axis from the first decade on.
        let (lo, hi) =
            if log { ((lo / 1.15).min(10f64.powf((lo.log10() + 1e-9).floor())), hi * 1.15) } else { (0.0, hi * 1.02) };
        let panels = area.split_evenly((n_panels, 1));
        for (i, panel) in panels.iter().enumerate() {
            let x_desc = if i + 1 == n_panels { "motor samples" } else { "" };
            let x = Axis { range: lo..hi, log, desc: x_desc };
            if let Some((name, ys)) = counts.get(i) {
                let Some(y) = y_axis(ys, name, true) else {
                    let panel = panel.titled(name, (FONT, 20))?;
                    no_data(&panel)?;
                    continue;
                };
                let line = [Line { name, ys, color: PALETTE[i % PALETTE.len()] }];
                marked_line_panel(panel, &x, &y, samples, &line, false, changes)?;
            } else {
                let color = |k: usize| PALETTE[(k + 2) % PALETTE.len()];
                let lines: Vec<Line> =
                    quality.iter().enumerate().map(|(k, (name, ys))| Line { name, ys, color: color(k) }).collect();
                let y = Axis { range: 0.0..1.02, log: false, desc: "quality" };
                marked_line_panel(panel, &x, &y, samples, &lines, true, changes)?;
            }
        }
        Ok(())
    })
}
