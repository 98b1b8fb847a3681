//! The member-pair kernels on AVX2 and FMA: a chunk of 16 members as two registers of 8, behind
//! the dot-product filter ([`super::dot_floor`]); the pairs the filter keeps are measured exactly
//! as [`super::chunk_distances2`] does, so the answers are the portable ones.

use super::pairs::set_min_distance2_body;
use super::{dot_floor, SetColumns, CHUNK};
use crate::motor::CHORDAL;

/// [`super::pairs_avx512::closest_pair_avx512`] on AVX2: the same filter and order, a chunk as two registers of 8.
#[target_feature(enable = "avx2,fma")]
pub(super) fn closest_pair_avx2(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
    let count = a_slots.map_or(a.rows.len(), |s| s.len());
    let slot = |t: usize| a_slots.map_or(t as u32, |s| s[t]);
    let mut best = (f32::INFINITY, u32::MAX, u32::MAX);
    let mut floor = f32::NEG_INFINITY;
    for first in (0..count).step_by(4) {
        let len = (count - first).min(4);
        let members: [u32; 4] = std::array::from_fn(|k| slot(first + k.min(len - 1)));
        let block = &members[..len];
        let q: [&[f32; CHORDAL]; 4] = std::array::from_fn(|k| &a.rows[members[k] as usize]);
        for (c, chunk) in b.chunks.iter().enumerate() {
            let valid = b.valid_lanes(c) as u32;
            let dots = chunk_dots4_avx2(q, chunk);
            let mut any = any_at_least4_avx2(&dots, [floor; 4], valid) & ((1 << len) - 1);
            while any != 0 {
                let k = any.trailing_zeros() as usize;
                any &= any - 1;
                let ia = block[k];
                let acc = chunk_distances2_avx2(q[k], chunk);
                let mut near = 0u32;
                for l in 0..CHUNK {
                    near |= ((acc[l] <= best.0) as u32) << l;
                }
                near &= valid;
                while near != 0 {
                    let l = near.trailing_zeros() as usize;
                    near &= near - 1;
                    let pair = (acc[l], ia, (c * CHUNK + l) as u32);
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

/// The dot products of four queries with the 16 members of one chunk on AVX2: for each query,
/// the chunk's two halves of 8 lanes; four independent chains of fused multiply-adds per half,
/// each row loaded once (as [`super::pairs_avx512::chunk_dots4_avx512`]). Never inlined: inlined into
/// [`closest_pair_avx2`]'s loops, the compiler kept the 48 broadcasts of the four queries across
/// the chunks and, short of registers, an accumulator on the stack (a store and a load in its
/// chain at every coordinate); called, it uses 14 registers and nothing spills (closest pair of
/// 100 × 100 members: 8.0 → 4.4 µs; the cells' pass 2 no slower).
#[inline(never)]
#[target_feature(enable = "avx2,fma")]
pub(crate) fn chunk_dots4_avx2(
    q: [&[f32; CHORDAL]; 4],
    chunk: &[[f32; CHUNK]; CHORDAL],
) -> [[std::arch::x86_64::__m256; 2]; 4] {
    use std::arch::x86_64::*;
    let [q0, q1, q2, q3] = q;
    let z = _mm256_setzero_ps();
    // Eight independent chains, written out (in a loop over the queries the compiler chained
    // them one query at a time, waiting on each fused multiply-add's latency).
    let (mut a0, mut b0, mut a1, mut b1, mut a2, mut b2, mut a3, mut b3) = (z, z, z, z, z, z, z, z);
    for k in 0..CHORDAL {
        // SAFETY: each row of a chunk is 16 contiguous f32.
        let (lo, hi) = unsafe { (_mm256_loadu_ps(chunk[k].as_ptr()), _mm256_loadu_ps(chunk[k].as_ptr().add(8))) };
        let (s0, s1, s2, s3) = (
            _mm256_broadcast_ss(&q0[k]),
            _mm256_broadcast_ss(&q1[k]),
            _mm256_broadcast_ss(&q2[k]),
            _mm256_broadcast_ss(&q3[k]),
        );
        a0 = _mm256_fmadd_ps(s0, lo, a0);
        a1 = _mm256_fmadd_ps(s1, lo, a1);
        a2 = _mm256_fmadd_ps(s2, lo, a2);
        a3 = _mm256_fmadd_ps(s3, lo, a3);
        b0 = _mm256_fmadd_ps(s0, hi, b0);
        b1 = _mm256_fmadd_ps(s1, hi, b1);
        b2 = _mm256_fmadd_ps(s2, hi, b2);
        b3 = _mm256_fmadd_ps(s3, hi, b3);
    }
    [[a0, b0], [a1, b1], [a2, b2], [a3, b3]]
}

/// The lanes (bit l for lane l of 16) of a chunk's two halves of dot products at least `floor`.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) fn at_least_avx2(dots: [std::arch::x86_64::__m256; 2], floor: f32) -> u32 {
    use std::arch::x86_64::*;
    let f = _mm256_set1_ps(floor);
    let lo = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(dots[0], f)) as u32;
    let hi = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(dots[1], f)) as u32;
    lo | (hi << 8)
}

/// Which of four queries (bit b for query b) have a dot product at least their floor in one of
/// the lanes `valid`. All four are tested before any is read (tested one by one, the compiler
/// put each query's dot products after the previous test and chained them); a full chunk tests
/// the larger of its two halves, one comparison a query.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) fn any_at_least4_avx2(dots: &[[std::arch::x86_64::__m256; 2]; 4], floors: [f32; 4], valid: u32) -> u32 {
    use std::arch::x86_64::*;
    let mut m = 0u32;
    if valid == 0xffff {
        for b in 0..4 {
            let top = _mm256_max_ps(dots[b][0], dots[b][1]);
            m |= ((_mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(top, _mm256_set1_ps(floors[b]))) != 0) as u32) << b;
        }
    } else {
        for b in 0..4 {
            m |= ((at_least_avx2(dots[b], floors[b]) & valid != 0) as u32) << b;
        }
    }
    m
}

/// The squared chordal distances from `p` to the 16 members of one chunk on AVX2: the same
/// multiplications and additions, in the same order, as [`super::chunk_distances2`] (never fused), so
/// the same numbers.
#[inline]
#[target_feature(enable = "avx2")]
fn chunk_distances2_avx2(p: &[f32; CHORDAL], chunk: &[[f32; CHUNK]; CHORDAL]) -> [f32; CHUNK] {
    use std::arch::x86_64::*;
    let (mut lo, mut hi) = (_mm256_setzero_ps(), _mm256_setzero_ps());
    for k in 0..CHORDAL {
        let pk = _mm256_set1_ps(p[k]);
        // SAFETY: each row of a chunk is 16 contiguous f32.
        let (a, b) = unsafe { (_mm256_loadu_ps(chunk[k].as_ptr()), _mm256_loadu_ps(chunk[k].as_ptr().add(8))) };
        let (da, db) = (_mm256_sub_ps(pk, a), _mm256_sub_ps(pk, b));
        lo = _mm256_add_ps(lo, _mm256_mul_ps(da, da));
        hi = _mm256_add_ps(hi, _mm256_mul_ps(db, db));
    }
    let mut out = [0f32; CHUNK];
    // SAFETY: `out` holds 16 f32.
    unsafe {
        _mm256_storeu_ps(out.as_mut_ptr(), lo);
        _mm256_storeu_ps(out.as_mut_ptr().add(8), hi);
    }
    out
}

/// [`super::pairs_avx512::nearest_members_avx512`] on AVX2: the same filter, a chunk as two registers of 8.
#[target_feature(enable = "avx2,fma")]
pub(super) fn nearest_members_avx2(queries: &[[f32; CHORDAL]], b: &SetColumns, out: &mut [(f32, u32)]) {
    let mut floor: Vec<f32> = out.iter().map(|o| dot_floor(o.0)).collect();
    for (c, chunk) in b.chunks.iter().enumerate() {
        let valid = b.valid_lanes(c) as u32;
        let mut blocks = queries.chunks_exact(4);
        let mut r = 0;
        for block in &mut blocks {
            let dots = chunk_dots4_avx2([&block[0], &block[1], &block[2], &block[3]], chunk);
            let mut near = any_at_least4_avx2(&dots, [floor[r], floor[r + 1], floor[r + 2], floor[r + 3]], valid);
            while near != 0 {
                let b = near.trailing_zeros() as usize;
                near &= near - 1;
                nearest_exact_avx2(&block[b], chunk, c, valid, &mut out[r + b], &mut floor[r + b]);
            }
            r += 4;
        }
        for (b, q) in blocks.remainder().iter().enumerate() {
            nearest_exact_avx2(q, chunk, c, valid, &mut out[r + b], &mut floor[r + b]);
        }
    }
}

/// The exact half of [`nearest_members_avx2`], as [`super::pairs_avx512::nearest_exact_avx512`].
#[inline]
#[target_feature(enable = "avx2")]
fn nearest_exact_avx2(
    q: &[f32; CHORDAL],
    chunk: &[[f32; CHUNK]; CHORDAL],
    c: usize,
    valid: u32,
    o: &mut (f32, u32),
    f: &mut f32,
) {
    let acc = chunk_distances2_avx2(q, chunk);
    let mut least = (f32::INFINITY, 0usize);
    for l in 0..CHUNK {
        if valid & (1 << l) != 0 && acc[l] < least.0 {
            least = (acc[l], l);
        }
    }
    if least.0 < o.0 {
        *o = (least.0, (c * CHUNK + least.1) as u32);
        *f = dot_floor(least.0);
    }
}

#[target_feature(enable = "avx2,fma")]
pub(super) fn set_min_distance2_avx2(a: &SetColumns, b: &SetColumns) -> f32 {
    set_min_distance2_body(a, b)
}
