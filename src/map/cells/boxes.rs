//! The boxes of the cell index: a cell's members in chunks ([`Chunk`]), a cell and its bounding
//! box ([`Cell`]), a group of cells with its cells' and parts' boxes coordinate-major
//! ([`Group`]), the groups' boxes again a block at a time ([`GroupBlock`]), and the box
//! arithmetic (distances to boxes, widening, growth).

use super::{CELLS_PER_GROUP, GROUP_BLOCK, PART_CELLS};
use crate::metric::{CHUNK, FAR};
use crate::motor::CHORDAL;

/// Up to [`CHUNK`] members of a cell, coordinate-major (empty lanes at [`FAR`]), with their sets
/// and slots (`u32::MAX`: a lane left by a replaced member).
#[derive(Debug, Clone)]
pub(super) struct Chunk {
    pub(super) x: [[f32; CHUNK]; CHORDAL],
    pub(super) set: [u32; CHUNK],
    pub(super) slot: [u32; CHUNK],
    pub(super) fill: usize,
}

impl Chunk {
    pub(super) fn new() -> Chunk {
        Chunk { x: [[FAR; CHUNK]; CHORDAL], set: [0; CHUNK], slot: [u32::MAX; CHUNK], fill: 0 }
    }
}

/// A leaf of the k-d split: its bounding box, its members and the sets among them.
#[derive(Debug, Clone)]
pub(super) struct Cell {
    pub(super) lo: [f32; CHORDAL],
    pub(super) hi: [f32; CHORDAL],
    pub(super) chunks: Vec<Chunk>,
    /// The sets present, sorted.
    pub(super) sets: Vec<u32>,
    pub(super) group: usize,
}

/// [`CELLS_PER_GROUP`] consecutive cells: their joint box and each cell's and part's box.
#[derive(Debug, Clone)]
pub(super) struct Group {
    pub(super) lo: [f32; CHORDAL],
    pub(super) hi: [f32; CHORDAL],
    pub(super) cells: std::ops::Range<usize>,
    /// The cells' boxes, coordinate-major (absent cells at [`FAR`]): one pass tests them all.
    pub(super) cell_lo: [[f32; CELLS_PER_GROUP]; CHORDAL],
    pub(super) cell_hi: [[f32; CELLS_PER_GROUP]; CHORDAL],
    /// The boxes of the group's parts of [`PART_CELLS`] cells (lanes `0..CELLS_PER_GROUP /
    /// PART_CELLS`; absent parts at [`FAR`]): pass 1 on AVX2 tests a part's cells only if the
    /// part's box lies within the group's bound.
    pub(super) part_lo: [[f32; 8]; CHORDAL],
    pub(super) part_hi: [[f32; 8]; CHORDAL],
}

impl Group {
    /// Widens the box of cell `at` of the group (and of its part) to take `x`.
    pub(super) fn widen_cell(&mut self, at: usize, x: &[f32; CHORDAL]) {
        for k in 0..CHORDAL {
            self.cell_lo[k][at] = self.cell_lo[k][at].min(x[k]);
            self.cell_hi[k][at] = self.cell_hi[k][at].max(x[k]);
            self.part_lo[k][at / PART_CELLS] = self.part_lo[k][at / PART_CELLS].min(x[k]);
            self.part_hi[k][at / PART_CELLS] = self.part_hi[k][at / PART_CELLS].max(x[k]);
        }
    }
}

/// The boxes of [`GROUP_BLOCK`] consecutive groups, coordinate-major (absent groups at
/// [`FAR`]), for the AVX-512 passes over the groups.
#[derive(Debug, Clone)]
pub(super) struct GroupBlock {
    pub(super) lo: [[f32; GROUP_BLOCK]; CHORDAL],
    pub(super) hi: [[f32; GROUP_BLOCK]; CHORDAL],
}

/// Squared distances from `p` to a group's cell boxes (0 inside), never more than the squared
/// distance to any member inside (each term and partial sum is monotone in float arithmetic).
#[inline(always)]
pub(super) fn cell_distances2(
    p: &[f32; CHORDAL],
    lo: &[[f32; CELLS_PER_GROUP]; CHORDAL],
    hi: &[[f32; CELLS_PER_GROUP]; CHORDAL],
) -> [f32; CELLS_PER_GROUP] {
    let mut acc = [0f32; CELLS_PER_GROUP];
    for k in 0..CHORDAL {
        for l in 0..CELLS_PER_GROUP {
            let below = lo[k][l] - p[k];
            let above = p[k] - hi[k][l];
            let g = if below > above { below } else { above };
            let g = if g > 0.0 { g } else { 0.0 };
            acc[l] += g * g;
        }
    }
    acc
}

/// The squared distance from `p` to a box (0 inside).
#[inline(always)]
pub(super) fn box_distance2(p: &[f32; CHORDAL], lo: &[f32; CHORDAL], hi: &[f32; CHORDAL]) -> f32 {
    let mut acc = 0f32;
    for k in 0..CHORDAL {
        let below = lo[k] - p[k];
        let above = p[k] - hi[k];
        let g = if below > above { below } else { above };
        let g = if g > 0.0 { g } else { 0.0 };
        acc += g * g;
    }
    acc
}

/// Widens a box to take `x`.
#[inline(always)]
pub(super) fn widen(lo: &mut [f32; CHORDAL], hi: &mut [f32; CHORDAL], x: &[f32; CHORDAL]) {
    for k in 0..CHORDAL {
        lo[k] = lo[k].min(x[k]);
        hi[k] = hi[k].max(x[k]);
    }
}

/// How much a box grows, in the sum of its sides, to take `x`, and the sum of its sides: a new
/// member joins the box it widens least, and of the boxes that already hold it the tightest (the
/// first of those, the cells that happened to come first would take every new member inside
/// them and grow without bound).
pub(super) fn growth(lo: &[f32; CHORDAL], hi: &[f32; CHORDAL], x: &[f32; CHORDAL]) -> (f32, f32) {
    let (mut g, mut size) = (0f32, 0f32);
    for k in 0..CHORDAL {
        g += (lo[k] - x[k]).max(0.0) + (x[k] - hi[k]).max(0.0);
        size += hi[k] - lo[k];
    }
    (g, size)
}

/// How much each of `W` boxes (coordinate-major) grows, in the sum of its sides, to take `x`:
/// [`growth`] lane by lane.
#[inline(always)]
pub(super) fn lane_growth<const W: usize>(
    lo: &[[f32; W]; CHORDAL],
    hi: &[[f32; W]; CHORDAL],
    x: &[f32; CHORDAL],
) -> ([f32; W], [f32; W]) {
    let (mut g, mut size) = ([0f32; W], [0f32; W]);
    for k in 0..CHORDAL {
        for l in 0..W {
            g[l] += (lo[k][l] - x[k]).max(0.0) + (x[k] - hi[k][l]).max(0.0);
            size[l] += hi[k][l] - lo[k][l];
        }
    }
    (g, size)
}
