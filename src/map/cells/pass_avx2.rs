//! The two passes of [`CellIndex::candidates`] on AVX2: 8 boxes a comparison in pass 1 (a group's
//! cells tested only in the parts whose box lies within the group's bound), and in pass 2 a chunk
//! as two registers of 8 behind the dot-product filter; the same visits and candidates as the
//! portable passes.

use super::boxes::Group;
use super::{CellIndex, CELLS_PER_GROUP, GROUP_BLOCK, PART_CELLS};
use crate::metric::{SquareMatrix, CHUNK};
use crate::motor::CHORDAL;

impl CellIndex {
    /// Pass 1 on AVX2: [`CellIndex::pass1_avx512`] with 8 boxes a comparison (the same lower
    /// bounds, so the same visits).
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn pass1_avx2(
        &self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        visits: &mut Vec<(u32, u32, f32)>,
        count: &mut [u32],
    ) {
        use std::arch::x86_64::*;
        let groups = self.groups.len();
        let mut passed: Vec<u32> = Vec::with_capacity(groups);
        for (r, p) in queries.iter().enumerate() {
            let (cell_bound, group_bound) = self.bounds_of(set_of[r] as usize);
            passed.clear();
            for (b, block) in self.group_blocks.iter().enumerate() {
                let base = b * GROUP_BLOCK;
                let mut pass = 0u32;
                for half in 0..GROUP_BLOCK / 8 {
                    let len = groups.saturating_sub(base + half * 8).min(8);
                    if len == 0 {
                        break;
                    }
                    // SAFETY: lanes half * 8..half * 8 + 8 lie within a block's GROUP_BLOCK = 16;
                    // groups base + half * 8.. exist (len > 0) and within_avx2 reads only the
                    // bounds of the `len` that do.
                    pass |= unsafe {
                        within_avx2(
                            box_distances2_avx2(p, &block.lo, &block.hi, half * 8),
                            group_bound.as_ptr().add(base + half * 8),
                            len,
                        )
                    } << (half * 8);
                }
                while pass != 0 {
                    passed.push((base + pass.trailing_zeros() as usize) as u32);
                    pass &= pass - 1;
                }
            }
            prefetch_bounds(&self.groups, &passed, cell_bound);
            for &g in &passed {
                let group = &self.groups[g as usize];
                // The parts whose box lies within the group's bound (a part's cells lie in its
                // box and have bounds at most the group's: the others would visit none).
                // SAFETY: lanes 0..8 are the whole rows of the parts' boxes.
                let lb = unsafe { box_distances2_avx2(p, &group.part_lo, &group.part_hi, 0) };
                let mut parts =
                    _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(lb, _mm256_set1_ps(group_bound[g as usize]))) as u32
                        & ((1 << (CELLS_PER_GROUP / PART_CELLS)) - 1);
                while parts != 0 {
                    let part = parts.trailing_zeros() as usize;
                    parts &= parts - 1;
                    // (A part with no cells lies at FAR, which an infinite bound still takes.)
                    let first = group.cells.start + part * PART_CELLS;
                    if first >= group.cells.end {
                        break;
                    }
                    let len = (group.cells.end - first).min(PART_CELLS);
                    // SAFETY: part < CELLS_PER_GROUP / PART_CELLS, so its lanes lie within the
                    // rows of CELLS_PER_GROUP; cells first..first + len exist, and within_avx2
                    // reads only their bounds.
                    let mut near = unsafe {
                        within_avx2(
                            box_distances2_avx2(p, &group.cell_lo, &group.cell_hi, part * PART_CELLS),
                            cell_bound.as_ptr().add(first),
                            len,
                        )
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

    /// Pass 2 on AVX2: [`CellIndex::pass2_avx512`] with a chunk as two registers of 8.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn pass2_avx2(
        &self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        rho: &SquareMatrix,
        start: &[u32],
        by_cell: &[(u32, f32)],
        cells: std::ops::Range<usize>,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        use crate::metric::{any_at_least4_avx2, at_least_avx2, chunk_dots4_avx2, dot_floor};
        for c in cells {
            let cell = &self.cells[c];
            let list = &by_cell[start[c] as usize..start[c + 1] as usize];
            for visits in list.chunks(4) {
                let q: [&[f32; CHORDAL]; 4] =
                    std::array::from_fn(|b| &queries[visits[b.min(visits.len() - 1)].0 as usize]);
                let floors: [f32; 4] = std::array::from_fn(|b| dot_floor(visits[b.min(visits.len() - 1)].1));
                for chunk in &cell.chunks {
                    let dots = chunk_dots4_avx2(q, &chunk.x);
                    let valid = (1u32 << chunk.fill) - 1;
                    let mut any = any_at_least4_avx2(&dots, floors, valid) & ((1 << visits.len()) - 1);
                    while any != 0 {
                        let b = any.trailing_zeros() as usize;
                        any &= any - 1;
                        let r = visits[b].0;
                        let near = at_least_avx2(dots[b], floors[b]) & valid;
                        let mut lanes = [0f32; CHUNK];
                        // SAFETY: `lanes` holds 16 f32, two registers of 8.
                        unsafe {
                            std::arch::x86_64::_mm256_storeu_ps(lanes.as_mut_ptr(), dots[b][0]);
                            std::arch::x86_64::_mm256_storeu_ps(lanes.as_mut_ptr().add(8), dots[b][1]);
                        }
                        self.check_lanes(chunk, near, &lanes, r, set_of[r as usize] as usize, q[b], rho, out);
                    }
                }
            }
        }
    }
}

/// Asks for the bounds of the cells of the groups `passed` (one query's row, a cache line or
/// two a group, read next), so that their misses overlap instead of coming one at a time.
#[inline(always)]
fn prefetch_bounds(groups: &[Group], passed: &[u32], cell_bound: &[f32]) {
    for &g in passed {
        let cells = &groups[g as usize].cells;
        for c in cells.clone().step_by(16) {
            // SAFETY: prefetching has no effect on memory; the address lies within the row.
            unsafe {
                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                    cell_bound.as_ptr().add(c) as *const i8
                )
            };
        }
    }
}

/// Squared distances from `p` to the 8 boxes at lanes `at..at + 8` of `W` (coordinate-major):
/// [`super::boxes::box_distance2`] lane by lane, in one AVX2 register.
///
/// # Safety
/// `at + 8 <= W`, and the CPU runs AVX2.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn box_distances2_avx2<const W: usize>(
    p: &[f32; CHORDAL],
    lo: &[[f32; W]; CHORDAL],
    hi: &[[f32; W]; CHORDAL],
    at: usize,
) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    let zero = _mm256_setzero_ps();
    let mut acc = zero;
    for k in 0..CHORDAL {
        let pk = _mm256_set1_ps(p[k]);
        // SAFETY: lanes at..at + 8 lie within each row of W (the caller's promise).
        let (l, h) = unsafe { (_mm256_loadu_ps(lo[k].as_ptr().add(at)), _mm256_loadu_ps(hi[k].as_ptr().add(at))) };
        let g = _mm256_max_ps(_mm256_max_ps(_mm256_sub_ps(l, pk), _mm256_sub_ps(pk, h)), zero);
        acc = _mm256_add_ps(acc, _mm256_mul_ps(g, g));
    }
    acc
}

/// The lanes (of the first `len`) of `lb` at most the bounds at `bound..bound + len`, which
/// are the only ones read.
///
/// # Safety
/// `bound..bound + len` is readable, `len <= 8`, and the CPU runs AVX2.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn within_avx2(lb: std::arch::x86_64::__m256, bound: *const f32, len: usize) -> u32 {
    use std::arch::x86_64::*;
    let mask = _mm256_cmpgt_epi32(_mm256_set1_epi32(len as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
    // SAFETY: the `len` bounds the mask reads are readable (the caller's promise); the others
    // are masked out and not read.
    let b = unsafe { _mm256_maskload_ps(bound, mask) };
    (_mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(lb, b)) as u32) & ((1u32 << len) - 1)
}
