//! The member-pair kernels on AVX-512F: a chunk of 16 members in one register, behind the
//! dot-product filter ([`super::dot_floor`]), four members of the first set per load of a chunk;
//! the pairs the filter keeps are measured exactly as [`super::chunk_distances2`] does, so the
//! answers are the portable ones.

use super::pairs::set_min_distance2_body;
use super::{dot_floor, SetColumns, CHUNK};
use crate::motor::CHORDAL;

/// [`super::pairs::closest_pair_body`] behind the dot-product filter ([`dot_floor`] of the best pair so far),
/// four members of `a` per load of a chunk of `b`. The pairs are visited in another order, so
/// the best is kept as the lexicographic least (d², index in a, index in b): the pair
/// [`super::pairs::closest_pair_body`] returns.
#[target_feature(enable = "avx512f,avx2,fma")]
pub(super) fn closest_pair_avx512(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
    use std::arch::x86_64::*;
    let count = a_slots.map_or(a.rows.len(), |s| s.len());
    let slot = |t: usize| a_slots.map_or(t as u32, |s| s[t]);
    let mut best = (f32::INFINITY, u32::MAX, u32::MAX);
    let mut floor = f32::NEG_INFINITY;
    for first in (0..count).step_by(4) {
        // Four members of a (the last repeated to fill a short block; only `len` count).
        let len = (count - first).min(4);
        let members: [u32; 4] = std::array::from_fn(|k| slot(first + k.min(len - 1)));
        let block = &members[..len];
        let q: [&[f32; CHORDAL]; 4] = std::array::from_fn(|k| &a.rows[members[k] as usize]);
        for (c, chunk) in b.chunks.iter().enumerate() {
            let valid = b.valid_lanes(c);
            let dots = chunk_dots4_avx512(q, chunk);
            for (k, &ia) in block.iter().enumerate() {
                if _mm512_mask_cmp_ps_mask::<_CMP_GE_OQ>(valid, dots[k], _mm512_set1_ps(floor)) == 0 {
                    continue;
                }
                let acc = chunk_distances2_avx512(q[k], chunk);
                let mut near = _mm512_mask_cmp_ps_mask::<_CMP_LE_OQ>(valid, acc, _mm512_set1_ps(best.0)) as u32;
                if near == 0 {
                    continue;
                }
                let mut lanes = [0f32; CHUNK];
                // SAFETY: `lanes` holds 16 f32.
                unsafe { _mm512_storeu_ps(lanes.as_mut_ptr(), acc) };
                while near != 0 {
                    let l = near.trailing_zeros() as usize;
                    near &= near - 1;
                    let pair = (lanes[l], ia, (c * CHUNK + l) as u32);
                    if pair.0 < best.0 || (pair.0 == best.0 && (pair.1, pair.2) < (best.1, best.2)) {
                        best = pair;
                        floor = dot_floor(best.0);
                    }
                }
            }
        }
    }
    best
}

/// The squared chordal distances from `p` to the 16 members of one chunk in one AVX-512
/// register: the same multiplications and additions, in the same order, as
/// [`super::chunk_distances2`] (never fused), so the same numbers.
#[inline]
#[target_feature(enable = "avx512f")]
fn chunk_distances2_avx512(p: &[f32; CHORDAL], chunk: &[[f32; CHUNK]; CHORDAL]) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let mut acc = _mm512_setzero_ps();
    for k in 0..CHORDAL {
        // SAFETY: each row of a chunk is 16 contiguous f32.
        let d = _mm512_sub_ps(_mm512_set1_ps(p[k]), unsafe { _mm512_loadu_ps(chunk[k].as_ptr()) });
        acc = _mm512_add_ps(acc, _mm512_mul_ps(d, d));
    }
    acc
}

/// [`super::pairs::nearest_members_body`] behind the dot-product filter: a chunk whose members all have dot
/// products below a query's [`dot_floor`] costs 12 fused multiply-adds and one mask; the others
/// are measured exactly as [`super::chunk_distances2`] does, so the answers are the same.
#[target_feature(enable = "avx512f,avx2,fma")]
pub(super) fn nearest_members_avx512(queries: &[[f32; CHORDAL]], b: &SetColumns, out: &mut [(f32, u32)]) {
    use std::arch::x86_64::*;
    let mut floor: Vec<f32> = out.iter().map(|o| dot_floor(o.0)).collect();
    for (c, chunk) in b.chunks.iter().enumerate() {
        let valid = b.valid_lanes(c);
        let mut blocks = queries.chunks_exact(4);
        let mut r = 0;
        for block in &mut blocks {
            let dots = chunk_dots4_avx512([&block[0], &block[1], &block[2], &block[3]], chunk);
            for (b, d) in dots.iter().enumerate() {
                if _mm512_mask_cmp_ps_mask::<_CMP_GE_OQ>(valid, *d, _mm512_set1_ps(floor[r + b])) != 0 {
                    nearest_exact_avx512(&block[b], chunk, c, valid, &mut out[r + b], &mut floor[r + b]);
                }
            }
            r += 4;
        }
        for (b, q) in blocks.remainder().iter().enumerate() {
            nearest_exact_avx512(q, chunk, c, valid, &mut out[r + b], &mut floor[r + b]);
        }
    }
}

/// The dot products of four queries with the 16 members of one chunk: four independent chains
/// of fused multiply-adds over each row, loaded once (one chain alone waits on its latency).
#[inline]
#[target_feature(enable = "avx512f")]
pub(crate) fn chunk_dots4_avx512(
    q: [&[f32; CHORDAL]; 4],
    chunk: &[[f32; CHUNK]; CHORDAL],
) -> [std::arch::x86_64::__m512; 4] {
    use std::arch::x86_64::*;
    let [q0, q1, q2, q3] = q;
    let (mut d0, mut d1, mut d2, mut d3) =
        (_mm512_setzero_ps(), _mm512_setzero_ps(), _mm512_setzero_ps(), _mm512_setzero_ps());
    for k in 0..CHORDAL {
        // SAFETY: each row of a chunk is 16 contiguous f32.
        let row = unsafe { _mm512_loadu_ps(chunk[k].as_ptr()) };
        d0 = _mm512_fmadd_ps(_mm512_set1_ps(q0[k]), row, d0);
        d1 = _mm512_fmadd_ps(_mm512_set1_ps(q1[k]), row, d1);
        d2 = _mm512_fmadd_ps(_mm512_set1_ps(q2[k]), row, d2);
        d3 = _mm512_fmadd_ps(_mm512_set1_ps(q3[k]), row, d3);
    }
    [d0, d1, d2, d3]
}

/// The exact half of [`nearest_members_avx512`]: the chunk's squared distances as
/// [`super::chunk_distances2`] computes them, the nearest valid lane if it beats the bound.
#[inline]
#[target_feature(enable = "avx512f")]
fn nearest_exact_avx512(
    q: &[f32; CHORDAL],
    chunk: &[[f32; CHUNK]; CHORDAL],
    c: usize,
    valid: u16,
    o: &mut (f32, u32),
    f: &mut f32,
) {
    use std::arch::x86_64::*;
    let acc = chunk_distances2_avx512(q, chunk);
    // The least valid lane, the first of them (padding lanes are farther than any member).
    let least = _mm512_mask_reduce_min_ps(valid, acc);
    if least < o.0 {
        let lane = _mm512_mask_cmp_ps_mask::<_CMP_EQ_OQ>(valid, acc, _mm512_set1_ps(least)).trailing_zeros();
        *o = (least, c as u32 * CHUNK as u32 + lane);
        *f = dot_floor(least);
    }
}

#[target_feature(enable = "avx512f,avx2,fma")]
pub(super) fn set_min_distance2_avx512(a: &SetColumns, b: &SetColumns) -> f32 {
    set_min_distance2_body(a, b)
}
