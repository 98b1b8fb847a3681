//! A quantity over time with events marked: one panel of line series against minutes, a dashed
//! vertical line at each event (the faults of a soak: memory and quality over the run).

use std::path::Path;

use super::lines::{marked_line_panel, y_axis, Axis, Line};
use super::{no_data, render, FigureError, PALETTE};

/// `series` (name, values aligned with `minutes`) against `minutes`, `markers` (minutes) as
/// dashed lines; `unit_range` fixes y to [0, 1.02] (quality measures). Non-finite values are
/// skipped; nothing finite draws "no data".
pub fn timeline(
    path: &Path,
    title: &str,
    y_desc: &str,
    minutes: &[f64],
    series: &[(&str, Vec<f64>)],
    markers: &[f64],
    unit_range: bool,
) -> Result<(), FigureError> {
    let end = minutes.iter().chain(markers).copied().filter(|v| v.is_finite()).fold(0.0f64, f64::max);
    let all: Vec<f64> = series.iter().flat_map(|(_, v)| v.iter().copied()).collect();
    render(path, (1200, 600), title, |area| {
        let y = if unit_range {
            Some(Axis { range: 0.0..1.02, log: false, desc: y_desc })
        } else {
            y_axis(&all, y_desc, false)
        };
        let Some(y) = y.filter(|_| end > 0.0) else { return no_data(area) };
        let x = Axis { range: 0.0..end * 1.02, log: false, desc: "minutes" };
        let lines: Vec<Line> = series
            .iter()
            .enumerate()
            .map(|(k, (name, ys))| Line { name, ys, color: PALETTE[k % PALETTE.len()] })
            .collect();
        marked_line_panel(area, &x, &y, minutes, &lines, true, markers)
    })
}
