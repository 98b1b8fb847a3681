//! PNG figures of the report: the learned representation laid over the true fingertip positions
//! (the paper's Fig. 5 and Fig. 6), the planned trajectory on the body (Fig. 8) and the growth of
//! the map with the number of motor samples.
//!
//! Everything is pure Rust: `plotters`' bitmap backend draws the pixels and `ab_glyph` renders the
//! text from a font embedded in the binary (`epaint_default_fonts::UBUNTU_LIGHT`), registered once
//! as `"sans-serif"`; no system font is ever looked up. The functions take plain data only. They
//! never panic on odd input (empty slices, NaN, coincident points): non-finite values are skipped
//! and a panel with nothing to show says "no data".
//!
//! One file per figure ([`representation`], [`trajectory`], [`growth`]), on the 3-D panels of
//! [`views`] and the line charts of [`lines`]; this one holds the drawing basics and the legend.

use std::error::Error;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

mod growth;
mod lines;
mod representation;
mod timeline;
mod trajectory;
mod views;

pub use growth::growth;
pub use representation::{representation_one_tip, representation_two_tips};
pub use timeline::timeline;
pub use trajectory::planned_trajectory;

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

/// Draws a whole figure: white background, `title` on top, `draw` for the rest, then saves it
/// under a temporary name and renames it, so that a viewer watching the file (figures refreshed
/// while the agent runs) never reads half a picture.
fn render(path: &Path, size: (u32, u32), title: &str, draw: impl FnOnce(&Area) -> Res) -> Result<(), FigureError> {
    ensure_font();
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let partial = path.with_file_name(format!(".{name}.partial.png"));
    let run = || -> Res {
        let root = BitMapBackend::new(&partial, size).into_drawing_area();
        root.fill(&WHITE)?;
        // 30 px, smaller when a long title would not fit the width (about 0.55 em a character).
        let px = (30.0f64).min(size.0 as f64 / (0.55 * title.chars().count().max(1) as f64)).max(12.0);
        let rest = root.margin(12, 0, 0, 0).titled(title, (FONT, px))?;
        draw(&rest)?;
        root.present()?;
        drop(root);
        std::fs::File::open(&partial)?.sync_all()?;
        std::fs::rename(&partial, path)?;
        Ok(())
    };
    run().map_err(|e| {
        let _ = std::fs::remove_file(&partial);
        FigureError { path: path.to_path_buf(), message: e.to_string() }
    })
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
