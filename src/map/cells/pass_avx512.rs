//! The two passes of [`CellIndex::candidates`] on AVX-512F: sixteen boxes a comparison in pass 1,
//! and in pass 2 a chunk in one register behind the dot-product filter; the same visits and
//! candidates as the portable passes.

use super::{CellIndex, CELLS_PER_GROUP, GROUP_BLOCK};
use crate::metric::{SquareMatrix, CHUNK};

/// f32 lanes of an AVX-512 register: the boxes pass 1 tests a comparison.
const REGISTER_LANES: usize = 16;
use crate::motor::CHORDAL;

impl CellIndex {
    /// Pass 1 of [`CellIndex::candidates`] on AVX-512: sixteen group boxes, then sixteen cell
    /// boxes, a comparison (the same lower bounds as [`super::boxes::box_distance2`], so the same visits).
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) fn pass1_avx512(
        &self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        visits: &mut Vec<(u32, u32, f32)>,
        count: &mut [u32],
    ) {
        use std::arch::x86_64::*;
        let groups = self.groups.len();
        for (r, p) in queries.iter().enumerate() {
            let (cell_bound, group_bound) = self.bounds_of(set_of[r] as usize);
            for (b, block) in self.group_blocks.iter().enumerate() {
                let base = b * GROUP_BLOCK;
                let valid = ((1u32 << (groups - base).min(GROUP_BLOCK)) - 1) as u16;
                // SAFETY: lanes 0..16 are a block's whole rows; group base exists (a block holds at
                // least one group) and the masked load reads only the bounds of those that do.
                let mut pass = unsafe {
                    let lb = box_distances2_avx512(p, &block.lo, &block.hi, 0);
                    let bound = _mm512_maskz_loadu_ps(valid, group_bound.as_ptr().add(base));
                    _mm512_mask_cmp_ps_mask::<_CMP_LE_OQ>(valid, lb, bound) as u32
                };
                while pass != 0 {
                    let group = &self.groups[base + pass.trailing_zeros() as usize];
                    pass &= pass - 1;
                    for half in 0..CELLS_PER_GROUP / REGISTER_LANES {
                        let first = group.cells.start + half * REGISTER_LANES;
                        let len = group.cells.end.saturating_sub(first).min(REGISTER_LANES);
                        if len == 0 {
                            break;
                        }
                        let valid = ((1u32 << len) - 1) as u16;
                        // SAFETY: half < CELLS_PER_GROUP / 16, so its lanes lie within the rows of
                        // CELLS_PER_GROUP; cell `first` exists (len > 0) and the masked load reads
                        // only the bounds of the `len` that do.
                        let mut near = unsafe {
                            let lb = box_distances2_avx512(p, &group.cell_lo, &group.cell_hi, half * REGISTER_LANES);
                            let bound = _mm512_maskz_loadu_ps(valid, cell_bound.as_ptr().add(first));
                            _mm512_mask_cmp_ps_mask::<_CMP_LE_OQ>(valid, lb, bound) as u32
                        };
                        while near != 0 {
                            let c = first + near.trailing_zeros() as usize;
                            near &= near - 1;
                            visits.push((c as u32, r as u32, cell_bound[c]));
                            count[c] += 1;
                        }
                    }
                }
            }
        }
    }

    /// Pass 2 of [`CellIndex::candidates`] on AVX-512, four visits of a cell at a time: the
    /// dot-product filter ([`crate::metric::dot_floor`]) against the cell's bound, then against
    /// the lane's own set's level in `rho_code`, and only then the exact distance and rho.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) fn pass2_avx512(
        &self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        rho: &SquareMatrix,
        start: &[u32],
        by_cell: &[(u32, f32)],
        cells: std::ops::Range<usize>,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        use crate::metric::{chunk_dots4_avx512, dot_floor};
        use std::arch::x86_64::*;
        for c in cells {
            let cell = &self.cells[c];
            let list = &by_cell[start[c] as usize..start[c + 1] as usize];
            for visits in list.chunks(4) {
                let q: [&[f32; CHORDAL]; 4] =
                    std::array::from_fn(|b| &queries[visits[b.min(visits.len() - 1)].0 as usize]);
                let floors: [f32; 4] = std::array::from_fn(|b| dot_floor(visits[b.min(visits.len() - 1)].1));
                for chunk in &cell.chunks {
                    let dots = chunk_dots4_avx512(q, &chunk.x);
                    let valid = ((1u32 << chunk.fill) - 1) as u16;
                    for (b, &(r, _)) in visits.iter().enumerate() {
                        let near =
                            _mm512_mask_cmp_ps_mask::<_CMP_GE_OQ>(valid, dots[b], _mm512_set1_ps(floors[b])) as u32;
                        if near == 0 {
                            continue;
                        }
                        let mut lanes = [0f32; CHUNK];
                        // SAFETY: `lanes` holds 16 f32.
                        unsafe { _mm512_storeu_ps(lanes.as_mut_ptr(), dots[b]) };
                        self.check_lanes(chunk, near, &lanes, r, set_of[r as usize] as usize, q[b], rho, out);
                    }
                }
            }
        }
    }
}

/// Squared distances from `p` to the 16 boxes at lanes `at..at + 16` of `W` (coordinate-major):
/// [`super::boxes::box_distance2`] lane by lane, in one register.
///
/// # Safety
/// `at + 16 <= W`, and the CPU runs AVX-512F.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn box_distances2_avx512<const W: usize>(
    p: &[f32; CHORDAL],
    lo: &[[f32; W]; CHORDAL],
    hi: &[[f32; W]; CHORDAL],
    at: usize,
) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let zero = _mm512_setzero_ps();
    let mut acc = zero;
    for k in 0..CHORDAL {
        let pk = _mm512_set1_ps(p[k]);
        // SAFETY: lanes at..at + 16 lie within each row of W (the caller's promise).
        let (l, h) = unsafe { (_mm512_loadu_ps(lo[k].as_ptr().add(at)), _mm512_loadu_ps(hi[k].as_ptr().add(at))) };
        let g = _mm512_max_ps(_mm512_max_ps(_mm512_sub_ps(l, pk), _mm512_sub_ps(pk, h)), zero);
        acc = _mm512_add_ps(acc, _mm512_mul_ps(g, g));
    }
    acc
}
