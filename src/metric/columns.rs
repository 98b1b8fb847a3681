//! One kernel set's members laid out for the pair kernels ([`SetColumns`]: chunks of [`CHUNK`]
//! members, coordinate-major), and the arithmetic every pair kernel shares: the squared
//! distances to one chunk ([`chunk_distances2`]) and the dot-product filter ([`dot_floor`]).

use crate::motor::{CHORDAL, JOINTS};

/// Members per chunk of a [`SetColumns`]: the lanes of the pair kernels (one AVX-512 register,
/// two of AVX2).
pub(crate) const CHUNK: usize = 16;

/// One kernel set's members in chordal coordinates, in chunks of [`CHUNK`] members stored
/// coordinate-major, the last chunk padded with far-away points: the pair kernel then vectorises
/// without bounds checks or a remainder loop. Grows in place (the online mapper appends and
/// replaces members).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SetColumns {
    pub(super) chunks: Vec<[[f32; CHUNK]; CHORDAL]>,
    pub(super) rows: Vec<[f32; CHORDAL]>,
}

/// The padding coordinate: farther than any chordal point (coordinates lie in [-1, 1]).
pub(crate) const FAR: f32 = 1e6;

impl SetColumns {
    pub fn new(rows: Vec<[f32; CHORDAL]>) -> SetColumns {
        let mut s =
            SetColumns { chunks: Vec::with_capacity(rows.len().div_ceil(CHUNK)), rows: Vec::with_capacity(rows.len()) };
        for r in rows {
            s.push(r);
        }
        s
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    pub fn rows(&self) -> &[[f32; CHORDAL]] {
        &self.rows
    }

    /// The lanes of chunk `c` that hold members (all but the padding of the last chunk).
    #[inline(always)]
    pub(super) fn valid_lanes(&self, c: usize) -> u16 {
        let held = (self.rows.len() - c * CHUNK).min(CHUNK);
        ((1u32 << held) - 1) as u16
    }

    pub fn push(&mut self, row: [f32; CHORDAL]) {
        let m = self.rows.len();
        if m.is_multiple_of(CHUNK) {
            self.chunks.push([[FAR; CHUNK]; CHORDAL]);
        }
        self.rows.push(row);
        self.write(m, &row);
    }

    pub fn replace(&mut self, slot: usize, row: [f32; CHORDAL]) {
        self.rows[slot] = row;
        self.write(slot, &row);
    }

    fn write(&mut self, m: usize, row: &[f32; CHORDAL]) {
        for k in 0..CHORDAL {
            self.chunks[m / CHUNK][k][m % CHUNK] = row[k];
        }
    }
}

/// The squared chordal distances from `p` to the [`CHUNK`] members of one chunk: the arithmetic
/// every pair kernel shares (plain multiplications and additions, as [`crate::motor::chordal_distance2`]).
#[inline(always)]
pub(crate) fn chunk_distances2(p: &[f32; CHORDAL], chunk: &[[f32; CHUNK]; CHORDAL]) -> [f32; CHUNK] {
    let mut acc = [0f32; CHUNK];
    for k in 0..CHORDAL {
        for l in 0..CHUNK {
            let d = p[k] - chunk[k][l];
            acc[l] += d * d;
        }
    }
    acc
}

/// Chordal points lie on a product of circles, |x|² = [`JOINTS`] each, so d² = 2·JOINTS − 2·p·x:
/// a member can be nearer than `bound2` (squared) only if its dot product with p is at least
/// this. [`DOT_MARGIN`] covers the rounding of both forms (|x|² is 6 to ~7e-7, twice the fused
/// dot product to ~6e-6, the canonical d² to ~1.4e-5 at its largest, 24), so the filter never
/// drops a member the exact test would keep; the members it keeps are then tested exactly.
#[inline(always)]
pub(crate) fn dot_floor(bound2: f32) -> f32 {
    (2.0 * JOINTS as f32 - bound2 - DOT_MARGIN) * 0.5
}

/// See [`dot_floor`]: about five times the worst rounding of the two forms together (~2e-5).
pub(super) const DOT_MARGIN: f32 = 1e-4;
