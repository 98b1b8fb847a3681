//! The paper's Fig. 8: the planned trajectory on the body, in three orthographic views, and the
//! distance to the goal sensation step by step.

use std::path::Path;

use plotters::prelude::*;

use super::lines::{line_panel, y_axis, Axis, Line};
use super::views::{dots, polyline, three_views, Item};
use super::{legend, no_data, render, BodyOutline, FigureError, Key, END, FONT, GREY, P3, START, TIP2, TRUTH};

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
