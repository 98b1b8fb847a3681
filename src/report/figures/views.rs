//! The 3-D panels of the figures: orthographic views (axis-aligned with ticks, or oblique with the
//! far side of the body faded), the body's outline in them, and what is drawn on top ([`Item`]).

use std::ops::Range;

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::{dot, finite3, fmt_num, no_data, text, Area, BodyOutline, Res, FONT, GREY, OBLIQUE, P2, P3};

/// An orthographic projection on the plane spanned by the orthonormal `u` (right) and `v` (up).
#[derive(Clone, Copy)]
pub(super) struct View {
    u: P3,
    v: P3,
    /// Axis names of an axis-aligned view (ticks are drawn); `None` for an oblique view.
    axes: Option<(&'static str, &'static str)>,
}

pub(super) const XY: View = View { u: [1.0, 0.0, 0.0], v: [0.0, 1.0, 0.0], axes: Some(("x", "y")) };
pub(super) const XZ: View = View { u: [1.0, 0.0, 0.0], v: [0.0, 0.0, 1.0], axes: Some(("x", "z")) };
pub(super) const YZ: View = View { u: [0.0, 1.0, 0.0], v: [0.0, 0.0, 1.0], axes: Some(("y", "z")) };

pub(super) fn oblique() -> View {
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
pub(super) enum Item {
    /// Markers (circles, or squares if `square`).
    Dots { pts: Vec<P3>, size: u32, style: ShapeStyle, square: bool },
    /// Straight segments.
    Lines { segs: Vec<(P3, P3)>, style: ShapeStyle },
}

pub(super) fn dots(pts: &[P3], size: u32, style: ShapeStyle) -> Item {
    Item::Dots { pts: pts.to_vec(), size, style, square: false }
}

/// A polyline through `pts`, as segments between consecutive points.
pub(super) fn polyline(pts: &[P3], style: ShapeStyle) -> Item {
    Item::Lines { segs: pts.windows(2).map(|w| (w[0], w[1])).collect(), style }
}

/// Thin grey segments from each `a[i]` to `b[i]`.
pub(super) fn links(a: &[P3], b: &[P3]) -> Item {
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
pub(super) fn view_panel(area: &Area, caption: &str, view: &View, body: &BodyOutline, items: &[Item]) -> Res {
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
pub(super) fn three_views(areas: &[Area], body: &BodyOutline, items: &[Item]) -> Res {
    for (area, (view, name)) in areas.iter().zip([(XY, "x-y view"), (XZ, "x-z view"), (YZ, "y-z view")]) {
        view_panel(area, name, &view, body, items)?;
    }
    Ok(())
}

pub(super) fn oblique_caption(what: &str) -> String {
    format!("{what}: oblique view (azimuth {:.0}\u{b0}, elevation {:.0}\u{b0}), far side faded", OBLIQUE.0, OBLIQUE.1)
}
