//! The paper's Fig. 5 and Fig. 6: the learned representation laid over the true fingertip
//! positions (one tip: three orthographic views; two tips: one oblique view per tip).

use std::path::Path;

use plotters::prelude::*;

use super::views::{dots, links, oblique, oblique_caption, three_views, view_panel, Item};
use super::{legend, render, BodyOutline, FigureError, Key, EMBED, GREY, P3, TRUTH};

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
