//! PNG figures of the report: the learned representation laid over the true fingertip positions
//! (the paper's Fig. 5 and Fig. 6), the planned trajectory on the body (Fig. 8) and the growth of
//! the map with the number of motor samples.
//!
//! Everything is pure Rust: `plotters`' bitmap backend draws the pixels and `ab_glyph` renders the
//! text from a font embedded in the binary (`epaint_default_fonts::UBUNTU_LIGHT`), registered once
//! as `"sans-serif"`; no system font is ever looked up. The functions take plain data only. They
//! never panic on odd input (empty slices, NaN, coincident points): non-finite values are skipped
//! and a panel with nothing to show says "no data".

use std::error::Error;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Errors drawing a figure (plotters' error as a message, plus the path of the figure).
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot draw figure: {message}")]
pub struct FigureError {
    /// The PNG file that could not be drawn.
    pub path: PathBuf,
    /// What went wrong, as reported by the drawing backend.
    pub message: String,
}

/// The outline of the body drawn under the points: a circle or a square in the orthographic
/// views, a wire frame in the oblique 3-D views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BodyOutline {
    /// A sphere of `radius` around `center`.
    Sphere { center: [f64; 3], radius: f64 },
    /// An axis-aligned cube around `center`, edges `2 * half_edge` long.
    Cube { center: [f64; 3], half_edge: f64 },
}

type Res<T = ()> = Result<T, Box<dyn Error>>;
type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type P3 = [f64; 3];
type P2 = (f64, f64);

const FONT: &str = "sans-serif";
const TRUTH: RGBColor = RGBColor(31, 119, 180);
const EMBED: RGBColor = RGBColor(230, 110, 0);
const TIP2: RGBColor = RGBColor(148, 60, 180);
const START: RGBColor = RGBColor(30, 150, 40);
const END: RGBColor = RGBColor(210, 30, 40);
const GREY: RGBColor = RGBColor(140, 140, 140);
const PALETTE: [RGBColor; 6] = [TRUTH, EMBED, START, END, TIP2, RGBColor(140, 86, 75)];
/// Azimuth and elevation (degrees) of the oblique 3-D views.
const OBLIQUE: (f64, f64) = (-55.0, 25.0);

fn ensure_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // A failure here shows up later as a drawing error ("FontUnavailable"), never as a panic.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT);
    });
}

/// Draws a whole figure: white background, `title` on top, `draw` for the rest, then saves it.
fn render(path: &Path, size: (u32, u32), title: &str, draw: impl FnOnce(&Area) -> Res) -> Result<(), FigureError> {
    ensure_font();
    let run = || -> Res {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        root.fill(&WHITE)?;
        // 30 px, smaller when a long title would not fit the width (about 0.55 em a character).
        let px = (30.0f64).min(size.0 as f64 / (0.55 * title.chars().count().max(1) as f64)).max(12.0);
        let rest = root.margin(12, 0, 0, 0).titled(title, (FONT, px))?;
        draw(&rest)?;
        root.present()?;
        Ok(())
    };
    run().map_err(|e| FigureError { path: path.to_path_buf(), message: e.to_string() })
}

fn text(size: u32, h: HPos, v: VPos) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK).pos(Pos::new(h, v))
}

/// Writes "no data" in the middle of `area`.
fn no_data(area: &Area) -> Res {
    let (w, h) = area.dim_in_pixel();
    area.draw(&Text::new("no data", (w as i32 / 2, h as i32 / 2), text(24, HPos::Center, VPos::Center)))?;
    Ok(())
}

/// Tick label: at most four significant digits, exponent notation for large or tiny values.
fn fmt_num(v: f64) -> String {
    let a = v.abs();
    if !v.is_finite() || a < 1e-12 {
        return if v.is_finite() { "0".into() } else { String::new() };
    }
    if !(1e-3..1e4).contains(&a) {
        return format!("{v:.2e}").replace(".00e", "e").replace("0e", "e");
    }
    let decimals = (3 - a.log10().floor() as i32).clamp(0, 6) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Tick label on a log axis: only 1, 2 and 5 times a power of ten are labelled.
fn log_tick(v: f64) -> String {
    let m = v / 10f64.powf(v.log10().floor());
    let keep = [1.0, 2.0, 5.0, 10.0].iter().any(|k| (m - k).abs() < 1e-6 * k);
    if keep {
        fmt_num(v)
    } else {
        String::new()
    }
}

fn finite3(p: &P3) -> bool {
    p.iter().all(|c| c.is_finite())
}

fn dot(a: &P3, b: &P3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

// ---------------------------------------------------------------- legend

/// A legend marker.
#[derive(Clone, Copy)]
enum Key {
    Dot(RGBColor),
    Ring(RGBColor),
    Square(RGBColor),
    Line(RGBColor),
}

/// Draws a centred one-line legend in a strip on top of `area`; returns the area below it.
fn legend<'a>(area: &Area<'a>, keys: &[(Key, &str)]) -> Res<Area<'a>> {
    let (strip, rest) = area.split_vertically(40);
    let style = text(20, HPos::Left, VPos::Center);
    let widths: Vec<i32> = keys
        .iter()
        .map(|(_, label)| strip.estimate_text_size(label, &style).map(|(w, _)| w as i32 + 60))
        .collect::<Result<_, _>>()?;
    let (w, h) = strip.dim_in_pixel();
    let (mut x, y) = ((w as i32 - widths.iter().sum::<i32>()) / 2 + 10, h as i32 / 2);
    for ((key, label), dx) in keys.iter().zip(widths) {
        match *key {
            Key::Dot(c) => strip.draw(&Circle::new((x, y), 6, c.filled()))?,
            Key::Ring(c) => strip.draw(&Circle::new((x, y), 6, c.stroke_width(2)))?,
            Key::Square(c) => strip.draw(&Rectangle::new([(x - 7, y - 7), (x + 7, y + 7)], c.filled()))?,
            Key::Line(c) => strip.draw(&PathElement::new(vec![(x - 12, y), (x + 12, y)], c.stroke_width(3)))?,
        }
        strip.draw(&Text::new(label.to_string(), (x + 20, y), style.clone()))?;
        x += dx;
    }
    Ok(rest)
}

// ---------------------------------------------------------------- 3-D views

/// An orthographic projection on the plane spanned by the orthonormal `u` (right) and `v` (up).
#[derive(Clone, Copy)]
struct View {
    u: P3,
    v: P3,
    /// Axis names of an axis-aligned view (ticks are drawn); `None` for an oblique view.
    axes: Option<(&'static str, &'static str)>,
}

const XY: View = View { u: [1.0, 0.0, 0.0], v: [0.0, 1.0, 0.0], axes: Some(("x", "y")) };
const XZ: View = View { u: [1.0, 0.0, 0.0], v: [0.0, 0.0, 1.0], axes: Some(("x", "z")) };
const YZ: View = View { u: [0.0, 1.0, 0.0], v: [0.0, 0.0, 1.0], axes: Some(("y", "z")) };

fn oblique() -> View {
    let (az, el) = (OBLIQUE.0.to_radians(), OBLIQUE.1.to_radians());
    View { u: [-az.sin(), az.cos(), 0.0], v: [-el.sin() * az.cos(), -el.sin() * az.sin(), el.cos()], axes: None }
}

impl View {
    fn project(&self, p: &P3) -> Option<P2> {
        finite3(p).then(|| (dot(&self.u, p), dot(&self.v, p)))
    }

    /// The direction towards the viewer, u x v.
    fn normal(&self) -> P3 {
        let (u, v) = (self.u, self.v);
        [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
    }

    /// Height of `p` towards the viewer.
    fn depth(&self, p: &P3) -> f64 {
        dot(&self.normal(), p)
    }

    /// Whether `p` lies on the half of the body's surface turned away from the viewer (judged by
    /// the nearest face of a cube); always false in axis-aligned views and without a body.
    fn far_side(&self, body: &BodyOutline, p: &P3) -> bool {
        let (Some(c), None) = (body_center(body), self.axes) else { return false };
        let (d, w) = ([p[0] - c[0], p[1] - c[1], p[2] - c[2]], self.normal());
        match body {
            BodyOutline::Sphere { .. } => dot(&d, &w) < 0.0,
            BodyOutline::Cube { .. } => {
                let k = (0..3).max_by(|&a, &b| d[a].abs().total_cmp(&d[b].abs())).unwrap_or(0);
                d[k] * w[k] < 0.0
            }
        }
    }
}

/// What a view panel shows on top of the body outline, drawn in order.
enum Item {
    /// Markers (circles, or squares if `square`).
    Dots { pts: Vec<P3>, size: u32, style: ShapeStyle, square: bool },
    /// Straight segments.
    Lines { segs: Vec<(P3, P3)>, style: ShapeStyle },
}

fn dots(pts: &[P3], size: u32, style: ShapeStyle) -> Item {
    Item::Dots { pts: pts.to_vec(), size, style, square: false }
}

/// A polyline through `pts`, as segments between consecutive points.
fn polyline(pts: &[P3], style: ShapeStyle) -> Item {
    Item::Lines { segs: pts.windows(2).map(|w| (w[0], w[1])).collect(), style }
}

/// Thin grey segments from each `a[i]` to `b[i]`.
fn links(a: &[P3], b: &[P3]) -> Item {
    Item::Lines { segs: a.iter().copied().zip(b.iter().copied()).collect(), style: GREY.mix(0.55).stroke_width(1) }
}

/// How a curve of the body outline is stroked: silhouette or visible edge, visible great circle
/// (oblique views), part behind the body (oblique views, dashed).
#[derive(Clone, Copy, PartialEq)]
enum Stroke {
    Outline,
    Guide,
    Hidden,
}

/// The centre of the body, if its outline is drawable.
fn body_center(body: &BodyOutline) -> Option<P3> {
    let (BodyOutline::Sphere { center, radius: s } | BodyOutline::Cube { center, half_edge: s }) = *body;
    (finite3(&center) && s.is_finite() && s > 0.0).then_some(center)
}

/// The projected body outline: a circle or a square in axis-aligned views; in oblique views the
/// silhouette plus three great circles of the sphere, or the cube's edges, back parts dashed.
fn outline(body: &BodyOutline, view: &View) -> Vec<(Vec<P2>, Stroke)> {
    let Some(c) = body_center(body) else { return vec![] };
    let (oblique, cd) = (view.axes.is_none(), view.depth(&c));
    match *body {
        BodyOutline::Sphere { radius: r, .. } => {
            let circle = |e1: P3, e2: P3| -> Vec<P3> {
                let at = |t: f64| [0, 1, 2].map(|i| c[i] + r * (t.cos() * e1[i] + t.sin() * e2[i]));
                (0..=96).map(|k| at(k as f64 / 96.0 * std::f64::consts::TAU)).collect()
            };
            let silhouette = circle(view.u, view.v).iter().filter_map(|p| view.project(p)).collect();
            let mut out = vec![(silhouette, Stroke::Outline)];
            let e = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            for (e1, e2) in [(e[0], e[1]), (e[0], e[2]), (e[1], e[2])].into_iter().filter(|_| oblique) {
                let mut runs: Vec<(Vec<P2>, Stroke)> = vec![];
                for w in circle(e1, e2).windows(2) {
                    let mid = [0, 1, 2].map(|i| (w[0][i] + w[1][i]) / 2.0);
                    let kind = if view.depth(&mid) >= cd { Stroke::Guide } else { Stroke::Hidden };
                    let (Some(a), Some(b)) = (view.project(&w[0]), view.project(&w[1])) else { continue };
                    match runs.last_mut() {
                        Some((run, k)) if *k == kind => run.push(b),
                        _ => runs.push((vec![a, b], kind)),
                    }
                }
                out.extend(runs);
            }
            out
        }
        BodyOutline::Cube { half_edge: h, .. } => {
            let corner = |m: usize| [0, 1, 2].map(|i| c[i] + if m >> i & 1 == 1 { h } else { -h });
            // In an oblique view the three edges at the corner farthest from the viewer are hidden.
            let back = (0..8).min_by(|&a, &b| view.depth(&corner(a)).total_cmp(&view.depth(&corner(b))));
            let back = back.filter(|_| oblique);
            (0..8usize)
                .flat_map(|m| (0..3).filter(move |i| m >> i & 1 == 0).map(move |i| (m, m | 1 << i)))
                .filter_map(|(a, b)| {
                    let kind = if back == Some(a) || back == Some(b) { Stroke::Hidden } else { Stroke::Outline };
                    Some((vec![view.project(&corner(a))?, view.project(&corner(b))?], kind))
                })
                .collect()
        }
    }
}

/// Ranges with equal data units per pixel on both axes, framing `pts` for a `pw` x `ph` plot.
fn equal_ranges(pts: impl Iterator<Item = P2>, pw: u32, ph: u32) -> Option<(Range<f64>, Range<f64>)> {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in pts {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !(x0 <= x1 && y0 <= y1) {
        return None;
    }
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let span = (x1 - x0).max(y1 - y0);
    let (wx, wy) = if span <= 1e-9 * cx.abs().max(cy.abs()).max(1.0) {
        let s = (0.1 * cx.abs().max(cy.abs())).max(1.0); // all points equal
        (s, s)
    } else {
        ((x1 - x0).max(span * 0.05), (y1 - y0).max(span * 0.05))
    };
    let s = (wx / pw as f64).max(wy / ph as f64) * 1.08;
    let (hw, hh) = (s * pw as f64 / 2.0, s * ph as f64 / 2.0);
    let r = (cx - hw..cx + hw, cy - hh..cy + hh);
    [r.0.start, r.0.end, r.1.start, r.1.end].iter().all(|v| v.is_finite()).then_some(r)
}

/// One projected panel (axis-aligned with ticks, or oblique with an axis triad and the far side of
/// the body faded), the generic building block of the representation and trajectory figures.
fn view_panel(area: &Area, caption: &str, view: &View, body: &BodyOutline, items: &[Item]) -> Res {
    let area = area.margin(10, 0, 0, 0).titled(caption, (FONT, 22))?;
    let curves = outline(body, view);
    let proj = |p: &P3| view.project(p);
    let item_pts = items.iter().flat_map(|it| -> Vec<P2> {
        match it {
            Item::Dots { pts, .. } => pts.iter().filter_map(proj).collect(),
            Item::Lines { segs, .. } => segs.iter().flat_map(|(a, b)| [proj(a), proj(b)]).flatten().collect(),
        }
    });
    let n_data = item_pts.clone().count();
    let all = item_pts.chain(curves.iter().flat_map(|(c, _)| c.iter().copied()));
    let (margin, xl, yl) = if view.axes.is_some() { (12u32, 50u32, 70u32) } else { (12, 0, 0) };
    let (w, h) = area.dim_in_pixel();
    let (pw, ph) = (w.saturating_sub(2 * margin + 12 + yl).max(1), h.saturating_sub(2 * margin + xl).max(1));
    let Some((xr, yr)) = equal_ranges(all, pw, ph) else { return no_data(&area) };
    let frame = [(xr.start, yr.start), (xr.end, yr.end)];
    let (xspan, o) = (xr.end - xr.start, (xr.start, yr.start));
    let mut chart = ChartBuilder::on(&area)
        .margin(margin)
        .margin_right(margin + 12)
        .x_label_area_size(xl)
        .y_label_area_size(yl)
        .build_cartesian_2d(xr, yr)?;
    let is_far = |p: &P3| view.far_side(body, p);
    if let Some((xd, yd)) = view.axes {
        chart
            .configure_mesh()
            .x_desc(xd)
            .y_desc(yd)
            .axis_desc_style((FONT, 22))
            .label_style((FONT, 17))
            .light_line_style(TRANSPARENT)
            .bold_line_style(BLACK.mix(0.07))
            .x_label_formatter(&|v| fmt_num(*v))
            .y_label_formatter(&|v| fmt_num(*v))
            .draw()?;
        chart.draw_series([Rectangle::new(frame, BLACK.stroke_width(1))])?;
    } else {
        // Axis triad in the lower left corner: the projected unit vectors of x, y and z.
        let (len, o) = (0.07 * xspan, (o.0 + 0.08 * xspan, o.1 + 0.08 * xspan));
        for (k, name) in ["x", "y", "z"].iter().enumerate() {
            let (du, dv) = (view.u[k] * len, view.v[k] * len);
            chart.draw_series([PathElement::new(vec![o, (o.0 + du, o.1 + dv)], BLACK.stroke_width(2))])?;
            let at = (o.0 + 1.45 * du, o.1 + 1.45 * dv);
            chart.draw_series([Text::new(name.to_string(), at, text(20, HPos::Center, VPos::Center))])?;
        }
    }
    let draw_dots = |chart: &mut ChartContext<'_, BitMapBackend<'_>, _>, far: bool| -> Res {
        for it in items {
            let Item::Dots { pts, size, style, square } = it else { continue };
            let style = if far { ShapeStyle { color: style.color.mix(0.25), ..*style } } else { *style };
            let (s, pts) = (*size as i32, pts.iter().filter(|p| is_far(p) == far).filter_map(proj));
            if *square {
                chart.draw_series(pts.map(|p| EmptyElement::at(p) + Rectangle::new([(-s, -s), (s, s)], style)))?;
            } else {
                chart.draw_series(pts.map(|p| Circle::new(p, *size, style)))?;
            }
        }
        Ok(())
    };
    draw_dots(&mut chart, true)?;
    for (c, kind) in curves {
        match kind {
            Stroke::Outline => chart.draw_series([PathElement::new(c, BLACK.mix(0.6).stroke_width(2))])?,
            Stroke::Guide => chart.draw_series([PathElement::new(c, BLACK.mix(0.3).stroke_width(1))])?,
            Stroke::Hidden => chart.draw_series([DashedPathElement::new(c, 6, 5, BLACK.mix(0.35).stroke_width(1))])?,
        };
    }
    for it in items {
        let Item::Lines { segs, style } = it else { continue };
        let segs = segs.iter().filter_map(|(a, b)| Some(vec![proj(a)?, proj(b)?]));
        chart.draw_series(segs.map(|s| PathElement::new(s, *style)))?;
    }
    draw_dots(&mut chart, false)?;
    if n_data == 0 {
        no_data(&area)?;
    }
    Ok(())
}

/// The three axis-aligned views side by side (x-y, x-z, y-z), all showing the same items.
fn three_views(areas: &[Area], body: &BodyOutline, items: &[Item]) -> Res {
    for (area, (view, name)) in areas.iter().zip([(XY, "x-y view"), (XZ, "x-z view"), (YZ, "y-z view")]) {
        view_panel(area, name, &view, body, items)?;
    }
    Ok(())
}

fn oblique_caption(what: &str) -> String {
    format!("{what}: oblique view (azimuth {:.0}\u{b0}, elevation {:.0}\u{b0}), far side faded", OBLIQUE.0, OBLIQUE.1)
}

// ---------------------------------------------------------------- line charts

/// One line series of a line panel.
struct Line<'a> {
    name: &'a str,
    ys: &'a [f64],
    color: RGBColor,
}

/// One axis of a line panel.
struct Axis<'a> {
    range: Range<f64>,
    log: bool,
    desc: &'a str,
}

/// A line chart of `lines` against `xs`; non-finite values (and non-positive ones on a log axis)
/// break the lines. `legend` adds a legend box.
fn line_panel(area: &Area, x: &Axis, y: &Axis, xs: &[f64], lines: &[Line], legend: bool) -> Res {
    let (xr, yr) = (x.range.clone(), y.range.clone());
    match (x.log, y.log) {
        (false, false) => lines_on(area, xr, yr, (x, y), xs, lines, legend),
        (true, false) => lines_on(area, xr.log_scale(), yr, (x, y), xs, lines, legend),
        (false, true) => lines_on(area, xr, yr.log_scale(), (x, y), xs, lines, legend),
        (true, true) => lines_on(area, xr.log_scale(), yr.log_scale(), (x, y), xs, lines, legend),
    }
}

fn lines_on<X, Y>(
    area: &Area,
    x_spec: X,
    y_spec: Y,
    (x, y): (&Axis, &Axis),
    xs: &[f64],
    lines: &[Line],
    legend: bool,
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
fn y_axis<'a>(values: &[f64], desc: &'a str, allow_log: bool) -> Option<Axis<'a>> {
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

// ---------------------------------------------------------------- public figures

const REPRESENTATION_KEYS: [(Key, &str); 3] = [
    (Key::Dot(TRUTH), "true fingertip position"),
    (Key::Dot(EMBED), "learned representation (aligned)"),
    (Key::Line(GREY), "true -> embedded"),
];

/// Truth and embedding as dots, with a thin link between matched points.
fn representation_items(truth: &[P3], embedded: &[P3]) -> [Item; 3] {
    [links(truth, embedded), dots(truth, 3, TRUTH.mix(0.85).filled()), dots(embedded, 3, EMBED.mix(0.85).filled())]
}

/// The paper's Fig. 5: the learned representation (aligned embedding, one 3-D point per kernel set)
/// laid over the true fingertip positions of the targets, in three orthographic views (x-y, x-z,
/// y-z) side by side, with the body's outline (circle or square) in each view, true positions as one
/// colour, embedding as another, and a thin line from each true point to its embedded point.
/// `title` goes on top (e.g. scenario name + T/C numbers).
pub fn representation_one_tip(
    path: &Path,
    title: &str,
    truth: &[[f64; 3]],
    embedded: &[[f64; 3]],
    body: &BodyOutline,
) -> Result<(), FigureError> {
    render(path, (1800, 720), title, |area| {
        let rest = legend(area, &REPRESENTATION_KEYS)?;
        three_views(&rest.split_evenly((1, 3)), body, &representation_items(truth, embedded))
    })
}

/// The paper's Fig. 6 for two fingertips, split in two 3-D views: left the first tips, right the
/// second tips (`truth[i]` = (tip1, tip2) already in matched order; `embedded[i]` = the 6-D aligned
/// embedding as two 3-D points), each panel a fixed oblique orthographic projection (equal scales)
/// with the body outline as a wire frame.
pub fn representation_two_tips(
    path: &Path,
    title: &str,
    truth: &[[[f64; 3]; 2]],
    embedded: &[[[f64; 3]; 2]],
    body: &BodyOutline,
) -> Result<(), FigureError> {
    render(path, (1600, 860), title, |area| {
        let rest = legend(area, &REPRESENTATION_KEYS)?;
        for (k, panel) in rest.split_evenly((1, 2)).iter().enumerate() {
            let t: Vec<P3> = truth.iter().map(|p| p[k]).collect();
            let e: Vec<P3> = embedded.iter().map(|p| p[k]).collect();
            let caption = oblique_caption(&format!("fingertip {}", k + 1));
            view_panel(panel, &caption, &oblique(), body, &representation_items(&t, &e))?;
        }
        Ok(())
    })
}

/// The paper's Fig. 8: the planned trajectory on the body. `tips[t]` = the true fingertip
/// position(s) of executed command t (1 or 2 tips), `contact[t]` whether it touched (filled marker)
/// or not (ring), `targets` = true fingertip positions of all targets (grey dots, first tip only).
/// The first executed command is marked "start", the last one "end" (where the plan reached or gave
/// up on the goal). Three orthographic views plus one panel of "distance to goal sensation vs step"
/// from `sensation_distance`.
pub fn planned_trajectory(
    path: &Path,
    title: &str,
    tips: &[Vec<[f64; 3]>],
    contact: &[bool],
    targets: &[[f64; 3]],
    sensation_distance: &[f64],
    body: &BodyOutline,
) -> Result<(), FigureError> {
    render(path, (1500, 1460), title, |area| {
        let n_tips = tips.iter().map(Vec::len).max().unwrap_or(0).min(2);
        let mut keys = vec![(Key::Dot(GREY), "targets"), (Key::Line(TRUTH), "fingertip 1 path")];
        if n_tips > 1 {
            keys.push((Key::Line(TIP2), "fingertip 2 path"));
        }
        keys.extend([
            (Key::Dot(BLACK), "contact"),
            (Key::Ring(BLACK), "no contact"),
            (Key::Square(START), "start"),
            (Key::Square(END), "end"),
        ]);
        let rest = legend(area, &keys)?;
        let mut items = vec![dots(targets, 2, GREY.mix(0.45).filled())];
        for (k, color) in [TRUTH, TIP2].into_iter().enumerate().take(n_tips.max(1)) {
            let path: Vec<P3> = tips.iter().filter_map(|t| t.get(k).copied()).collect();
            let touched = |want: bool| -> Vec<P3> {
                tips.iter().zip(contact).filter(|(_, &c)| c == want).filter_map(|(t, _)| t.get(k).copied()).collect()
            };
            items.push(polyline(&path, color.stroke_width(2)));
            items.push(dots(&touched(true), 5, color.filled()));
            items.push(dots(&touched(false), 5, color.stroke_width(2)));
            let ends = [path.first(), path.last()];
            for (end, c) in ends.into_iter().zip([START, END]).filter_map(|(p, c)| Some((*p?, c))) {
                items.push(Item::Dots { pts: vec![end], size: 8, style: c.filled(), square: true });
            }
        }
        let cells = rest.split_evenly((2, 2));
        three_views(&cells[..3], body, &items)?;
        let cell = cells[3].margin(10, 0, 0, 0).titled("distance to the goal sensation", (FONT, 22))?;
        let xs: Vec<f64> = (0..sensation_distance.len()).map(|i| i as f64).collect();
        let Some(y) = y_axis(sensation_distance, "distance to goal sensation", false) else { return no_data(&cell) };
        let x = Axis { range: 0.0..(xs.len().saturating_sub(1) as f64).max(1.0), log: false, desc: "step" };
        let line = [Line { name: "distance", ys: sensation_distance, color: END }];
        line_panel(&cell, &x, &y, &xs, &line, false)
    })
}

/// The map's growth: x = motor samples (log scale), several y series in stacked panels (one per
/// series, e.g. kernel sets, members, rho edges) and one quality panel (0..1) gathering the series
/// whose name starts with "trust" or "cont". `series` is a list of (name, values) aligned with
/// `samples`. Missing values are NaN and skipped.
pub fn growth(path: &Path, title: &str, samples: &[f64], series: &[(&str, Vec<f64>)]) -> Result<(), FigureError> {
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
        let (lo, hi) = ((lo / 1.15).min(10f64.powf((lo.log10() + 1e-9).floor())), hi * 1.15);
        let panels = area.split_evenly((n_panels, 1));
        for (i, panel) in panels.iter().enumerate() {
            let x_desc = if i + 1 == n_panels { "motor samples" } else { "" };
            let x = Axis { range: lo..hi, log: true, desc: x_desc };
            if let Some((name, ys)) = counts.get(i) {
                let Some(y) = y_axis(ys, name, true) else {
                    let panel = panel.titled(name, (FONT, 20))?;
                    no_data(&panel)?;
                    continue;
                };
                line_panel(panel, &x, &y, samples, &[Line { name, ys, color: PALETTE[i % PALETTE.len()] }], false)?;
            } else {
                let color = |k: usize| PALETTE[(k + 2) % PALETTE.len()];
                let lines: Vec<Line> =
                    quality.iter().enumerate().map(|(k, (name, ys))| Line { name, ys, color: color(k) }).collect();
                line_panel(panel, &x, &Axis { range: 0.0..1.02, log: false, desc: "quality" }, samples, &lines, true)?;
            }
        }
        Ok(())
    })
}
