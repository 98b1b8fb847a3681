//! The line charts of the figures: one panel of line series against a linear or logarithmic x
//! axis, and the choice of a y axis for a series.

use std::ops::Range;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

use super::{fmt_num, log_tick, Area, Res, FONT, P2};

/// One line series of a line panel.
pub(super) struct Line<'a> {
    pub(super) name: &'a str,
    pub(super) ys: &'a [f64],
    pub(super) color: RGBColor,
}

/// One axis of a line panel.
pub(super) struct Axis<'a> {
    pub(super) range: Range<f64>,
    pub(super) log: bool,
    pub(super) desc: &'a str,
}

/// A line chart of `lines` against `xs`; non-finite values (and non-positive ones on a log axis)
/// break the lines. `legend` adds a legend box.
pub(super) fn line_panel(area: &Area, x: &Axis, y: &Axis, xs: &[f64], lines: &[Line], legend: bool) -> Res {
    marked_line_panel(area, x, y, xs, lines, legend, &[])
}

/// [`line_panel`] with a dashed vertical line at each x of `markers` (events: the faults of a
/// soak).
pub(super) fn marked_line_panel(
    area: &Area,
    x: &Axis,
    y: &Axis,
    xs: &[f64],
    lines: &[Line],
    legend: bool,
    markers: &[f64],
) -> Res {
    let (xr, yr) = (x.range.clone(), y.range.clone());
    let m = markers;
    match (x.log, y.log) {
        (false, false) => lines_on(area, xr, yr, (x, y), xs, lines, legend, m),
        (true, false) => lines_on(area, xr.log_scale(), yr, (x, y), xs, lines, legend, m),
        (false, true) => lines_on(area, xr, yr.log_scale(), (x, y), xs, lines, legend, m),
        (true, true) => lines_on(area, xr.log_scale(), yr.log_scale(), (x, y), xs, lines, legend, m),
    }
}

#[allow(clippy::too_many_arguments)]
fn lines_on<X, Y>(
    area: &Area,
    x_spec: X,
    y_spec: Y,
    (x, y): (&Axis, &Axis),
    xs: &[f64],
    lines: &[Line],
    legend: bool,
    markers: &[f64],
) -> Res
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .margin(15)
        .margin_right(40)
        .x_label_area_size(if x.desc.is_empty() { 35 } else { 60 })
        .y_label_area_size(90)
        .build_cartesian_2d(x_spec, y_spec)?;
    chart
        .configure_mesh()
        .x_desc(x.desc)
        .y_desc(y.desc)
        .axis_desc_style((FONT, 22))
        .label_style((FONT, 17))
        .light_line_style(TRANSPARENT)
        .bold_line_style(BLACK.mix(0.08))
        .x_label_formatter(&|v| if x.log { log_tick(*v) } else { fmt_num(*v) })
        .y_label_formatter(&|v| if y.log { log_tick(*v) } else { fmt_num(*v) })
        .draw()?;
    for &m in markers.iter().filter(|&&m| m.is_finite() && x.range.contains(&m)) {
        let (lo, hi) = (y.range.start, y.range.end);
        let dashes = (0..40).map(|k| {
            let a = lo + (hi - lo) * k as f64 / 40.0;
            PathElement::new(vec![(m, a), (m, a + (hi - lo) / 80.0)], super::GREY.stroke_width(2))
        });
        chart.draw_series(dashes)?;
    }
    let ok = |&(px, py): &P2| px.is_finite() && py.is_finite() && (!x.log || px > 0.0) && (!y.log || py > 0.0);
    let mut labelled = false;
    for line in lines {
        let pts: Vec<P2> = xs.iter().copied().zip(line.ys.iter().copied()).collect();
        let runs: Vec<&[P2]> = pts.split(|p| !ok(p)).filter(|r| !r.is_empty()).collect();
        let style = line.color.stroke_width(3);
        for (i, run) in runs.iter().enumerate() {
            let series = chart.draw_series(LineSeries::new(run.iter().copied(), style).point_size(3))?;
            if i == 0 {
                let c = line.color;
                labelled = true;
                series
                    .label(line.name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3)));
            }
        }
    }
    if legend && labelled {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font((FONT, 19))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK.mix(0.4))
            .draw()?;
    }
    Ok(())
}

/// A y axis for `values`: logarithmic if `allow_log` and they are positive and span two decades or
/// more, otherwise linear from 0 (or the minimum, if negative), padded on top. `None` if nothing is
/// finite.
pub(super) fn y_axis<'a>(values: &[f64], desc: &'a str, allow_log: bool) -> Option<Axis<'a>> {
    let fin = values.iter().copied().filter(|v| v.is_finite());
    let (lo, hi) = fin.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !(lo <= hi && (hi - lo).is_finite() && (hi * 1.5).is_finite()) {
        return None;
    }
    if allow_log && lo > 0.0 && hi / lo >= 100.0 && (hi / lo * 10.0).is_finite() {
        return Some(Axis { range: lo / 1.5..hi * 1.5, log: true, desc });
    }
    let lo = lo.min(0.0);
    let pad = if hi - lo < 1e-12 { hi.abs().max(1.0) * 0.1 } else { (hi - lo) * 0.08 };
    Some(Axis { range: lo..hi + pad, log: false, desc })
}
