//! The sensorimotor metric: rho(Ki, Kj), the smallest motor distance between members of two
//! kernel sets (Eq. 14), and rho~, its shortest-path closure (Eq. 15).
//!
//! The motor distance itself is the chordal one of [`crate::motor`].

use crate::motor::Posture;
use crate::motor::{chordal, chordal_distance2, CHORDAL, JOINTS};

/// A dense symmetric N×N matrix of f32 (rho or rho~), +∞ where undefined (an empty set).
#[derive(Debug, Clone, PartialEq)]
pub struct SquareMatrix {
    pub n: usize,
    pub values: Vec<f32>,
}

impl SquareMatrix {
    pub fn filled(n: usize, value: f32) -> SquareMatrix {
        let mut m = SquareMatrix { n, values: vec![value; n * n] };
        for i in 0..n {
            m.values[i * n + i] = 0.0;
        }
        m
    }

    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f32 {
        self.values[i * self.n + j]
    }

    #[inline]
    pub fn set_sym(&mut self, i: usize, j: usize, v: f32) {
        self.values[i * self.n + j] = v;
        self.values[j * self.n + i] = v;
    }

    pub fn row(&self, i: usize) -> &[f32] {
        &self.values[i * self.n..(i + 1) * self.n]
    }

    /// The values as f64, row-major (for the embedding maths).
    pub fn to_f64(&self) -> Vec<f64> {
        self.values.iter().map(|&v| v as f64).collect()
    }
}

/// Kernel sets as the metric sees them: numbered lists of motor configurations (the map's
/// `KernelMap` is one; the metric needs nothing else of it).
pub trait MemberSets {
    /// Number of sets.
    fn len(&self) -> usize;
    /// The members of set `i`.
    fn set(&self, i: usize) -> &[Posture];
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// rho by brute force over all member pairs: the reference for tests.
pub fn rho_brute_force(map: &impl MemberSets) -> SquareMatrix {
    let n = map.len();
    let mut rho = SquareMatrix::filled(n, f32::INFINITY);
    let coords: Vec<Vec<[f32; CHORDAL]>> = (0..n).map(|i| map.set(i).iter().map(chordal).collect()).collect();
    for i in 0..n {
        for j in i + 1..n {
            let mut best = f32::INFINITY;
            for a in &coords[i] {
                for b in &coords[j] {
                    best = best.min(chordal_distance2(a, b));
                }
            }
            rho.set_sym(i, j, best.sqrt());
        }
    }
    rho
}

/// All-pairs shortest paths by Floyd–Warshall: the reference for tests.
pub fn floyd_warshall(weights: &SquareMatrix) -> SquareMatrix {
    let n = weights.n;
    let mut d = weights.clone();
    for k in 0..n {
        for i in 0..n {
            let dik = d.values[i * n + k];
            if !dik.is_finite() {
                continue;
            }
            for j in 0..n {
                let via = dik + d.values[k * n + j];
                if via < d.values[i * n + j] {
                    d.values[i * n + j] = via;
                }
            }
        }
    }
    d
}

// ---------------------------------------------------------------------------------------------
// rho over kernel sets, and rho~.
// ---------------------------------------------------------------------------------------------

/// Lanes of the pair kernel (members of the second set are taken 8 at a time).
pub(crate) const LANES: usize = 16;

/// One kernel set's members in chordal coordinates, in chunks of [`LANES`] members stored
/// coordinate-major, the last chunk padded with far-away points: the pair kernel then vectorises
/// without bounds checks or a remainder loop. Grows in place (the online mapper appends and
/// replaces members).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SetColumns {
    chunks: Vec<[[f32; LANES]; CHORDAL]>,
    rows: Vec<[f32; CHORDAL]>,
}

/// The padding coordinate: farther than any chordal point (coordinates lie in [-1, 1]).
pub(crate) const FAR: f32 = 1e6;

impl SetColumns {
    pub fn new(rows: Vec<[f32; CHORDAL]>) -> SetColumns {
        let mut s =
            SetColumns { chunks: Vec::with_capacity(rows.len().div_ceil(LANES)), rows: Vec::with_capacity(rows.len()) };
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
    fn valid_lanes(&self, c: usize) -> u16 {
        let held = (self.rows.len() - c * LANES).min(LANES);
        ((1u32 << held) - 1) as u16
    }

    pub fn push(&mut self, row: [f32; CHORDAL]) {
        let m = self.rows.len();
        if m.is_multiple_of(LANES) {
            self.chunks.push([[FAR; LANES]; CHORDAL]);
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
            self.chunks[m / LANES][k][m % LANES] = row[k];
        }
    }
}

/// The squared chordal distances from `p` to the [`LANES`] members of one chunk: the arithmetic
/// every pair kernel shares (plain multiplications and additions, as [`chordal_distance2`]).
#[inline(always)]
pub(crate) fn chunk_distances2(p: &[f32; CHORDAL], chunk: &[[f32; LANES]; CHORDAL]) -> [f32; LANES] {
    let mut acc = [0f32; LANES];
    for k in 0..CHORDAL {
        for l in 0..LANES {
            let d = p[k] - chunk[k][l];
            acc[l] += d * d;
        }
    }
    acc
}

/// One member `p` (index `ia`) of the first set against every chunk of `b`, keeping the best
/// pair per lane.
#[inline(always)]
fn closest_pair_visit(
    b: &SetColumns,
    ia: u32,
    p: &[f32; CHORDAL],
    best: &mut [f32; LANES],
    best_a: &mut [u32; LANES],
    best_b: &mut [u32; LANES],
) {
    for (c, chunk) in b.chunks.iter().enumerate() {
        let acc = chunk_distances2(p, chunk);
        for l in 0..LANES {
            let better = acc[l] < best[l];
            best[l] = if better { acc[l] } else { best[l] };
            best_a[l] = if better { ia } else { best_a[l] };
            best_b[l] = if better { (c * LANES + l) as u32 } else { best_b[l] };
        }
    }
}

/// The closest pair between the members `a_slots` of `a` (all of `a` if None) and the members of
/// `b`: (squared distance, index in a, index in b). Ties go to the first pair found.
#[inline(always)]
fn closest_pair_body(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
    let mut best = [f32::INFINITY; LANES];
    let mut best_a = [0u32; LANES];
    let mut best_b = [0u32; LANES];
    match a_slots {
        Some(slots) => {
            for &ia in slots {
                closest_pair_visit(b, ia, &a.rows[ia as usize], &mut best, &mut best_a, &mut best_b);
            }
        }
        None => {
            for (ia, p) in a.rows.iter().enumerate() {
                closest_pair_visit(b, ia as u32, p, &mut best, &mut best_a, &mut best_b);
            }
        }
    }
    let mut out = (f32::INFINITY, 0, 0);
    for l in 0..LANES {
        if best[l] < out.0 || (best[l] == out.0 && (best_a[l], best_b[l]) < (out.1, out.2)) {
            out = (best[l], best_a[l], best_b[l]);
        }
    }
    out
}

/// [`closest_pair_avx512`] on AVX2: the same filter and order, a chunk as two registers of 8.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn closest_pair_avx2(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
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
            // SAFETY: AVX2 and FMA are enabled on this function.
            let dots = unsafe { chunk_dots4_avx2(q, chunk) };
            // SAFETY: as above.
            let mut any = unsafe { any_at_least4_avx2(&dots, [floor; 4], valid) } & ((1 << len) - 1);
            while any != 0 {
                let k = any.trailing_zeros() as usize;
                any &= any - 1;
                let ia = block[k];
                // SAFETY: as above.
                let acc = unsafe { chunk_distances2_avx2(q[k], chunk) };
                let mut near = 0u32;
                for l in 0..LANES {
                    near |= ((acc[l] <= best.0) as u32) << l;
                }
                near &= valid;
                while near != 0 {
                    let l = near.trailing_zeros() as usize;
                    near &= near - 1;
                    let pair = (acc[l], ia, (c * LANES + l) as u32);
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
/// each row loaded once (as [`chunk_dots4_avx512`]). Never inlined: inlined into
/// [`closest_pair_avx2`]'s loops, the compiler kept the 48 broadcasts of the four queries across
/// the chunks and, short of registers, an accumulator on the stack (a store and a load in its
/// chain at every coordinate); called, it uses 14 registers and nothing spills (closest pair of
/// 100 × 100 members: 8.0 → 4.4 µs; the cells' pass 2 no slower).
#[cfg(target_arch = "x86_64")]
#[inline(never)]
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn chunk_dots4_avx2(
    q: [&[f32; CHORDAL]; 4],
    chunk: &[[f32; LANES]; CHORDAL],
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
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn at_least_avx2(dots: [std::arch::x86_64::__m256; 2], floor: f32) -> u32 {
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
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn any_at_least4_avx2(
    dots: &[[std::arch::x86_64::__m256; 2]; 4],
    floors: [f32; 4],
    valid: u32,
) -> u32 {
    use std::arch::x86_64::*;
    let mut m = 0u32;
    if valid == 0xffff {
        for b in 0..4 {
            let top = _mm256_max_ps(dots[b][0], dots[b][1]);
            m |= ((_mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(top, _mm256_set1_ps(floors[b]))) != 0) as u32) << b;
        }
    } else {
        for b in 0..4 {
            // SAFETY: AVX2 is enabled on this function.
            m |= ((unsafe { at_least_avx2(dots[b], floors[b]) } & valid != 0) as u32) << b;
        }
    }
    m
}

/// The squared chordal distances from `p` to the 16 members of one chunk on AVX2: the same
/// multiplications and additions, in the same order, as [`chunk_distances2`] (never fused), so
/// the same numbers.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn chunk_distances2_avx2(p: &[f32; CHORDAL], chunk: &[[f32; LANES]; CHORDAL]) -> [f32; LANES] {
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
    let mut out = [0f32; LANES];
    // SAFETY: `out` holds 16 f32.
    unsafe {
        _mm256_storeu_ps(out.as_mut_ptr(), lo);
        _mm256_storeu_ps(out.as_mut_ptr().add(8), hi);
    }
    out
}

/// [`closest_pair_body`] behind the dot-product filter ([`dot_floor`] of the best pair so far),
/// four members of `a` per load of a chunk of `b`. The pairs are visited in another order, so
/// the best is kept as the lexicographic least (d², index in a, index in b): the pair
/// [`closest_pair_body`] returns.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn closest_pair_avx512(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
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
            // SAFETY: AVX-512F is enabled on this function.
            let dots = unsafe { chunk_dots4_avx512(q, chunk) };
            for (k, &ia) in block.iter().enumerate() {
                if _mm512_mask_cmp_ps_mask::<_CMP_GE_OQ>(valid, dots[k], _mm512_set1_ps(floor)) == 0 {
                    continue;
                }
                // SAFETY: as above.
                let acc = unsafe { chunk_distances2_avx512(q[k], chunk) };
                let mut near = _mm512_mask_cmp_ps_mask::<_CMP_LE_OQ>(valid, acc, _mm512_set1_ps(best.0)) as u32;
                if near == 0 {
                    continue;
                }
                let mut lanes = [0f32; LANES];
                // SAFETY: `lanes` holds 16 f32.
                unsafe { _mm512_storeu_ps(lanes.as_mut_ptr(), acc) };
                while near != 0 {
                    let l = near.trailing_zeros() as usize;
                    near &= near - 1;
                    let pair = (lanes[l], ia, (c * LANES + l) as u32);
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

/// The closest pair between members of `a` (only `a_slots`, if given) and of `b`:
/// (squared chordal distance, index in a, index in b); +∞ if either side is empty.
pub fn closest_pair(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
    if a.is_empty() || b.is_empty() || a_slots.is_some_and(|s| s.is_empty()) {
        return (f32::INFINITY, u32::MAX, u32::MAX);
    }
    match pair_isa() {
        // SAFETY: each is only taken when the CPU reports its instructions.
        #[cfg(target_arch = "x86_64")]
        PairIsa::Avx512 => unsafe { closest_pair_avx512(a, a_slots, b) },
        #[cfg(target_arch = "x86_64")]
        PairIsa::Avx2 => unsafe { closest_pair_avx2(a, a_slots, b) },
        _ => closest_pair_body(a, a_slots, b),
    }
}

/// For each query row r: the member of `b` nearest to it if strictly nearer than `out[r].0`, as
/// (squared distance, index in b), written into `out[r]`. One pass over `b` serves every query
/// (the online mapper's flush).
#[inline(always)]
fn nearest_members_body(queries: &[[f32; CHORDAL]], b: &SetColumns, out: &mut [(f32, u32)]) {
    for (c, chunk) in b.chunks.iter().enumerate() {
        for (q, o) in queries.iter().zip(out.iter_mut()) {
            let acc = chunk_distances2(q, chunk);
            // Most chunks hold nothing nearer than the best so far: one vector comparison
            // says so, and only the others are reduced lane by lane.
            let mut nearer = false;
            for l in 0..LANES {
                nearer |= acc[l] < o.0;
            }
            if !nearer {
                continue;
            }
            let mut lane_best = (acc[0], 0usize);
            for l in 1..LANES {
                if acc[l] < lane_best.0 {
                    lane_best = (acc[l], l);
                }
            }
            if lane_best.0 < o.0 {
                *o = (lane_best.0, (c * LANES + lane_best.1) as u32);
            }
        }
    }
}

/// [`nearest_members_avx512`] on AVX2: the same filter, a chunk as two registers of 8.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn nearest_members_avx2(queries: &[[f32; CHORDAL]], b: &SetColumns, out: &mut [(f32, u32)]) {
    let mut floor: Vec<f32> = out.iter().map(|o| dot_floor(o.0)).collect();
    for (c, chunk) in b.chunks.iter().enumerate() {
        let valid = b.valid_lanes(c) as u32;
        let mut blocks = queries.chunks_exact(4);
        let mut r = 0;
        for block in &mut blocks {
            // SAFETY: AVX2 and FMA are enabled on this function; the block holds four queries.
            let dots = unsafe { chunk_dots4_avx2([&block[0], &block[1], &block[2], &block[3]], chunk) };
            // SAFETY: as above.
            let mut near =
                unsafe { any_at_least4_avx2(&dots, [floor[r], floor[r + 1], floor[r + 2], floor[r + 3]], valid) };
            while near != 0 {
                let b = near.trailing_zeros() as usize;
                near &= near - 1;
                // SAFETY: as above.
                unsafe { nearest_exact_avx2(&block[b], chunk, c, valid, &mut out[r + b], &mut floor[r + b]) };
            }
            r += 4;
        }
        for (b, q) in blocks.remainder().iter().enumerate() {
            // SAFETY: as above.
            unsafe { nearest_exact_avx2(q, chunk, c, valid, &mut out[r + b], &mut floor[r + b]) };
        }
    }
}

/// The exact half of [`nearest_members_avx2`], as [`nearest_exact_avx512`].
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn nearest_exact_avx2(
    q: &[f32; CHORDAL],
    chunk: &[[f32; LANES]; CHORDAL],
    c: usize,
    valid: u32,
    o: &mut (f32, u32),
    f: &mut f32,
) {
    // SAFETY: AVX2 is enabled on this function.
    let acc = unsafe { chunk_distances2_avx2(q, chunk) };
    let mut least = (f32::INFINITY, 0usize);
    for l in 0..LANES {
        if valid & (1 << l) != 0 && acc[l] < least.0 {
            least = (acc[l], l);
        }
    }
    if least.0 < o.0 {
        *o = (least.0, (c * LANES + least.1) as u32);
        *f = dot_floor(least.0);
    }
}

/// The squared chordal distances from `p` to the 16 members of one chunk in one AVX-512
/// register: the same multiplications and additions, in the same order, as
/// [`chunk_distances2`] (never fused), so the same numbers.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn chunk_distances2_avx512(
    p: &[f32; CHORDAL],
    chunk: &[[f32; LANES]; CHORDAL],
) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let mut acc = _mm512_setzero_ps();
    for k in 0..CHORDAL {
        // SAFETY: each row of a chunk is 16 contiguous f32.
        let d = _mm512_sub_ps(_mm512_set1_ps(p[k]), unsafe { _mm512_loadu_ps(chunk[k].as_ptr()) });
        acc = _mm512_add_ps(acc, _mm512_mul_ps(d, d));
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
pub(crate) const DOT_MARGIN: f32 = 1e-4;

/// [`nearest_members_body`] behind the dot-product filter: a chunk whose members all have dot
/// products below a query's [`dot_floor`] costs 12 fused multiply-adds and one mask; the others
/// are measured exactly as [`chunk_distances2`] does, so the answers are the same.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn nearest_members_avx512(queries: &[[f32; CHORDAL]], b: &SetColumns, out: &mut [(f32, u32)]) {
    use std::arch::x86_64::*;
    let mut floor: Vec<f32> = out.iter().map(|o| dot_floor(o.0)).collect();
    for (c, chunk) in b.chunks.iter().enumerate() {
        let valid = b.valid_lanes(c);
        let mut blocks = queries.chunks_exact(4);
        let mut r = 0;
        for block in &mut blocks {
            // SAFETY: AVX-512F is enabled on this function; the block holds four queries.
            let dots = unsafe { chunk_dots4_avx512([&block[0], &block[1], &block[2], &block[3]], chunk) };
            for (b, d) in dots.iter().enumerate() {
                if _mm512_mask_cmp_ps_mask::<_CMP_GE_OQ>(valid, *d, _mm512_set1_ps(floor[r + b])) != 0 {
                    // SAFETY: as above.
                    unsafe { nearest_exact_avx512(&block[b], chunk, c, valid, &mut out[r + b], &mut floor[r + b]) };
                }
            }
            r += 4;
        }
        for (b, q) in blocks.remainder().iter().enumerate() {
            // SAFETY: as above.
            unsafe { nearest_exact_avx512(q, chunk, c, valid, &mut out[r + b], &mut floor[r + b]) };
        }
    }
}

/// The dot products of four queries with the 16 members of one chunk: four independent chains
/// of fused multiply-adds over each row, loaded once (one chain alone waits on its latency).
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn chunk_dots4_avx512(
    q: [&[f32; CHORDAL]; 4],
    chunk: &[[f32; LANES]; CHORDAL],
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
/// [`chunk_distances2`] computes them, the nearest valid lane if it beats the bound.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn nearest_exact_avx512(
    q: &[f32; CHORDAL],
    chunk: &[[f32; LANES]; CHORDAL],
    c: usize,
    valid: u16,
    o: &mut (f32, u32),
    f: &mut f32,
) {
    use std::arch::x86_64::*;
    // SAFETY: AVX-512F is enabled on this function.
    let acc = unsafe { chunk_distances2_avx512(q, chunk) };
    // The least valid lane, the first of them (padding lanes are farther than any member).
    let least = _mm512_mask_reduce_min_ps(valid, acc);
    if least < o.0 {
        let lane = _mm512_mask_cmp_ps_mask::<_CMP_EQ_OQ>(valid, acc, _mm512_set1_ps(least)).trailing_zeros();
        *o = (least, c as u32 * LANES as u32 + lane);
        *f = dot_floor(least);
    }
}

/// For each query row r, on entry `out[r].0` is a bound (a squared chordal distance, +∞ for
/// none); on return `out[r]` = (squared distance, index) of the member of `b` nearest to the
/// query if one is strictly nearer than the bound (ties to the lowest index), else unchanged.
/// `out` must be as long as `queries`. A tight bound is what makes this fast: a chunk of members
/// none of which beats it costs one vector comparison.
pub fn nearest_members(queries: &[[f32; CHORDAL]], b: &SetColumns, out: &mut [(f32, u32)]) {
    match pair_isa() {
        // SAFETY: each is only taken when the CPU reports its instructions.
        #[cfg(target_arch = "x86_64")]
        PairIsa::Avx512 => unsafe { nearest_members_avx512(queries, b, out) },
        #[cfg(target_arch = "x86_64")]
        PairIsa::Avx2 => unsafe { nearest_members_avx2(queries, b, out) },
        _ => nearest_members_body(queries, b, out),
    }
}

/// The smallest squared distance between a member of `a` and one of `b`.
#[inline(always)]
fn set_min_distance2_body(a: &SetColumns, b: &SetColumns) -> f32 {
    let mut best = [f32::INFINITY; LANES];
    for p in &a.rows {
        for chunk in &b.chunks {
            let acc = chunk_distances2(p, chunk);
            for l in 0..LANES {
                best[l] = if acc[l] < best[l] { acc[l] } else { best[l] };
            }
        }
    }
    best.iter().fold(f32::INFINITY, |m, &v| if v < m { v } else { m })
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn set_min_distance2_avx2(a: &SetColumns, b: &SetColumns) -> f32 {
    set_min_distance2_body(a, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn set_min_distance2_avx512(a: &SetColumns, b: &SetColumns) -> f32 {
    set_min_distance2_body(a, b)
}

fn set_min_distance2(a: &SetColumns, b: &SetColumns) -> f32 {
    if a.is_empty() || b.is_empty() {
        return f32::INFINITY;
    }
    match pair_isa() {
        // SAFETY: each is only taken when the CPU reports its instructions.
        #[cfg(target_arch = "x86_64")]
        PairIsa::Avx512 => unsafe { set_min_distance2_avx512(a, b) },
        #[cfg(target_arch = "x86_64")]
        PairIsa::Avx2 => unsafe { set_min_distance2_avx2(a, b) },
        _ => set_min_distance2_body(a, b),
    }
}

/// The instructions the member-pair kernels run on. Every level computes the same numbers: each
/// squared distance is the same sequence of multiplications and additions over the 12
/// coordinates (never fused: the scalar [`chordal_distance2`] gives the same), only the number of
/// pairs per instruction differs. `SM_PAIR_ISA=avx2|portable` caps it (to compare).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(dead_code)]
pub(crate) enum PairIsa {
    Portable,
    Avx2,
    Avx512,
}

pub(crate) fn pair_isa() -> PairIsa {
    static ISA: std::sync::OnceLock<PairIsa> = std::sync::OnceLock::new();
    *ISA.get_or_init(|| {
        let cap = std::env::var("SM_PAIR_ISA").unwrap_or_default();
        #[cfg(target_arch = "x86_64")]
        {
            if cap != "avx2" && cap != "portable" && std::is_x86_feature_detected!("avx512f") && cpu_has_avx2() {
                return PairIsa::Avx512;
            }
            if cap != "portable" && cpu_has_avx2() {
                return PairIsa::Avx2;
            }
        }
        let _ = cap;
        PairIsa::Portable
    })
}

fn cpu_has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// rho and rho~ of a map.
#[derive(Debug, Clone)]
pub struct Metric {
    /// rho(Ki, Kj) (Eq. 14) over the members used (see [`compute`]); +∞ where a set is empty.
    pub rho: SquareMatrix,
    /// rho~ (Eq. 15): shortest paths on the complete graph of rho.
    pub rho_tilde: SquareMatrix,
    /// Members that entered rho (all of them unless `rho_members` capped a set).
    pub members_used: usize,
}

/// rho(Ki, Kj) for every pair of sets, and rho~.
///
/// With `rho_members = Some(c)`, a set larger than c enters rho through c of its members spread by
/// farthest-point selection in motor space (the set's extremes are kept, so rho is overestimated
/// by at most the subset's covering radius); `None` uses every member: Eq. 14 exactly.
///
/// Why not a tree: on the reference agent about one pair in five has rho(i, j) = rho~(i, j) (the
/// direct edge is the shortest path), even between far sets, so every pair needs its exact
/// minimum, and the sets are long thin tubes in motor space (one fingertip leaves q6 free) whose
/// bounding boxes prune almost nothing: branch and bound between per-set k-d trees measured
/// slower than this vectorised kernel (3.2 s against 0.3 s at 10^7 samples).
pub fn compute(map: &impl MemberSets, rho_members: Option<usize>, threads: usize) -> Metric {
    let n = map.len();
    let sets: Vec<SetColumns> = (0..n)
        .map(|i| {
            let coords: Vec<[f32; CHORDAL]> = map.set(i).iter().map(chordal).collect();
            SetColumns::new(match rho_members {
                Some(cap) if coords.len() > cap => spread_subsample(&coords, cap),
                _ => coords,
            })
        })
        .collect();
    let members_used = sets.iter().map(SetColumns::len).sum();
    let mut rho = SquareMatrix::filled(n, f32::INFINITY);
    // Upper triangle, row by row (rows are claimed dynamically: their lengths differ).
    parallel_rows(n, threads, &mut rho.values, |i, row| {
        for j in i + 1..n {
            row[j] = set_min_distance2(&sets[i], &sets[j]).sqrt();
        }
    });
    for i in 0..n {
        for j in i + 1..n {
            let v = rho.values[i * n + j];
            rho.values[j * n + i] = v;
        }
    }
    let rho_tilde = shortest_paths(&rho, threads);
    Metric { rho, rho_tilde, members_used }
}

/// Up to `k` points spread by farthest-point selection (from the first).
fn spread_subsample(points: &[[f32; CHORDAL]], k: usize) -> Vec<[f32; CHORDAL]> {
    spread_indices(points, k).into_iter().map(|i| points[i]).collect()
}

/// Indices of up to `k` points spread by farthest-point selection from the first (all of them,
/// in order, if there are at most `k`).
pub fn spread_indices(points: &[[f32; CHORDAL]], k: usize) -> Vec<usize> {
    if points.len() <= k {
        return (0..points.len()).collect();
    }
    let mut chosen = vec![0];
    let mut d: Vec<f32> = points.iter().map(|p| chordal_distance2(p, &points[0])).collect();
    while chosen.len() < k {
        let (i, _) = d.iter().enumerate().fold((0, -1.0f32), |best, (i, &v)| if v > best.1 { (i, v) } else { best });
        chosen.push(i);
        for (dj, p) in d.iter_mut().zip(points) {
            *dj = dj.min(chordal_distance2(p, &points[i]));
        }
    }
    chosen
}

/// Runs `f(row, &mut row_values)` for every row of an n-column buffer, rows split over threads.
pub fn parallel_rows<T: Send, F: Fn(usize, &mut [T]) + Sync>(n: usize, threads: usize, values: &mut [T], f: F) {
    if n == 0 {
        return;
    }
    let threads = threads.clamp(1, n);
    let next = std::sync::atomic::AtomicUsize::new(0);
    // Rows are claimed one at a time, each written by exactly one thread.
    let rows: Vec<std::sync::Mutex<&mut [T]>> = values.chunks_mut(n).map(std::sync::Mutex::new).collect();
    std::thread::scope(|scope| {
        for t in 0..threads {
            let (next, rows, f) = (&next, &rows, &f);
            std::thread::Builder::new()
                .name(format!("metric-{t}"))
                .spawn_scoped(scope, move || loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if i >= rows.len() {
                        break;
                    }
                    if let Ok(mut row) = rows[i].lock() {
                        f(i, &mut row);
                    }
                })
                .expect("spawning a metric thread");
        }
    });
}

/// All-pairs shortest paths of a dense weight matrix (rho~ from rho, Eq. 15): Floyd–Warshall,
/// cache-blocked (see [`blocked_floyd_warshall`]), the tiles of each phase split over `threads`
/// threads, the min-plus kernel vectorised (AVX2 where the CPU has it). Weights are non-negative,
/// +∞ where there is no edge; symmetric input gives the exact shortest-path distances (and half
/// the work: only the upper tiles are computed). The result is the same, bit for bit, whatever
/// `threads` is.
///
/// A compact graph (Dijkstra over the lightest edges, then adding every edge that would shorten a
/// path) is exact too, but on the reference agent one pair in five is its own shortest path, so
/// the graph ends dense and the dense method is faster (0.04 s against 0.39 s at N = 1000, with
/// the row-parallel Floyd–Warshall that the blocked one replaced; the blocked one is faster still).
/// Memory: the result and, while it runs, one tiled copy of the matrix.
pub fn shortest_paths(weights: &SquareMatrix, threads: usize) -> SquareMatrix {
    let isa = if cpu_has_avx2() { Isa::Avx2 } else { Isa::Portable };
    blocked_floyd_warshall::<FW_TILE>(weights, threads, is_symmetric(weights), isa)
}

/// Edge of the tiles of [`shortest_paths`].
const FW_TILE: usize = 64;

/// Which compiled version of the min-plus kernels runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Isa {
    Portable,
    Avx2,
}

/// A T×T block of a distance matrix, row-major.
type Tile<const T: usize> = [[f32; T]; T];

fn new_tile<const T: usize>() -> Box<Tile<T>> {
    vec![[f32::INFINITY; T]; T].into_boxed_slice().try_into().expect("T rows")
}

fn transpose_into<const T: usize>(src: &Tile<T>, dst: &mut Tile<T>) {
    for (i, row) in src.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            dst[j][i] = v;
        }
    }
}

/// Bitwise symmetry (so that the mirrored half of [`blocked_floyd_warshall`] is exactly what
/// computing it would give).
fn is_symmetric(m: &SquareMatrix) -> bool {
    let n = m.n;
    const B: usize = 64;
    for i0 in (0..n).step_by(B) {
        for j0 in (i0..n).step_by(B) {
            for i in i0..(i0 + B).min(n) {
                for j in j0.max(i + 1)..(j0 + B).min(n) {
                    if m.values[i * n + j].to_bits() != m.values[j * n + i].to_bits() {
                        return false;
                    }
                }
            }
        }
    }
    true
}

/// Blocked Floyd–Warshall over T×T tiles (the matrix padded with +∞ to a multiple of T: padding
/// lies on no path and changes no sum). For each diagonal tile K: phase 1 closes tile (K, K)
/// (plain Floyd–Warshall inside it); phase 2 updates the other tiles of row and column K through
/// it, `C = min(C, D ⊗ C)` and `C = min(C, C ⊗ D)` with ⊗ the min-plus product (exact: D is
/// closed); phase 3 updates every other tile, `(I, J) = min((I, J), (I, K) ⊗ (K, J))`. The tiles
/// of a phase are independent and go to whichever thread claims them; each is computed whole by
/// one thread in a fixed order (k ascending for every entry), so the split changes no operation.
///
/// `symmetric`: the input is symmetric, so is every intermediate, and tile (J, I) is the
/// transpose of tile (I, J) bit for bit (IEEE addition commutes): phase 2 computes row K and
/// mirrors it into column K, phase 3 computes the tiles with I ≤ J only, and the lower tiles are
/// mirrored at the end.
fn blocked_floyd_warshall<const T: usize>(
    weights: &SquareMatrix,
    threads: usize,
    symmetric: bool,
    isa: Isa,
) -> SquareMatrix {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::RwLock;
    let n = weights.n;
    if n == 0 {
        return weights.clone();
    }
    let b = n.div_ceil(T);
    let tiles: Vec<RwLock<Box<Tile<T>>>> = (0..b * b)
        .map(|t| {
            let (ti, tj) = (t / b, t % b);
            let mut tile = new_tile::<T>();
            if !(symmetric && ti > tj) {
                let cols = T.min(n - tj * T);
                for (i, row) in tile.iter_mut().enumerate().take(T.min(n - ti * T)) {
                    row[..cols].copy_from_slice(&weights.values[(ti * T + i) * n + tj * T..][..cols]);
                }
            }
            RwLock::new(tile)
        })
        .collect();
    let tile = |i: usize, j: usize| &tiles[i * b + j];
    // Phase 3's tiles, as (I, J) over the b − 1 tile indices other than K (shifted past K).
    let others = |i: usize, k: usize| if i >= k { i + 1 } else { i };
    let phase3: Vec<(usize, usize)> =
        (0..b - 1).flat_map(|i| (if symmetric { i } else { 0 }..b - 1).map(move |j| (i, j))).collect();
    let phase2 = if symmetric { b - 1 } else { 2 * (b - 1) };
    let threads = threads.clamp(1, phase3.len().max(1));
    let barrier = std::sync::Barrier::new(threads);
    // One claim counter per round and phase.
    let claims: Vec<AtomicUsize> = (0..2 * b).map(|_| AtomicUsize::new(0)).collect();
    std::thread::scope(|scope| {
        for t in 0..threads {
            let (barrier, claims, phase3, tile) = (&barrier, &claims, &phase3, &tile);
            std::thread::Builder::new()
                .name(format!("rho-tilde-{t}"))
                .spawn_scoped(scope, move || {
                    let (mut d, mut old, mut copy) = (new_tile::<T>(), new_tile::<T>(), new_tile::<T>());
                    for k in 0..b {
                        // Phase 1, by every thread on its own copy (the same bits everywhere):
                        // cheaper than a barrier. Thread 0 stores it once all have read it.
                        d.copy_from_slice(&tile(k, k).read().expect("tile lock")[..]);
                        close_tile(&mut d, isa);
                        loop {
                            let task = claims[2 * k].fetch_add(1, Ordering::Relaxed);
                            if task >= phase2 {
                                break;
                            }
                            let j = others(task % (b - 1), k);
                            if symmetric {
                                // Row tile (K, J), from its upper twin when below the diagonal.
                                if j > k {
                                    old.copy_from_slice(&tile(k, j).read().expect("tile lock")[..]);
                                } else {
                                    transpose_into(&tile(j, k).read().expect("tile lock"), &mut old);
                                }
                                copy.copy_from_slice(&old[..]);
                                min_plus(&mut old, &d, &copy, isa);
                                tile(k, j).write().expect("tile lock").copy_from_slice(&old[..]);
                                transpose_into(&old, &mut tile(j, k).write().expect("tile lock"));
                            } else if task < b - 1 {
                                let mut c = tile(k, j).write().expect("tile lock");
                                copy.copy_from_slice(&c[..]);
                                min_plus(&mut c, &d, &copy, isa);
                            } else {
                                let mut c = tile(j, k).write().expect("tile lock");
                                copy.copy_from_slice(&c[..]);
                                min_plus(&mut c, &copy, &d, isa);
                            }
                        }
                        barrier.wait();
                        if t == 0 {
                            tile(k, k).write().expect("tile lock").copy_from_slice(&d[..]);
                        }
                        loop {
                            let task = claims[2 * k + 1].fetch_add(1, Ordering::Relaxed);
                            let Some(&(i, j)) = phase3.get(task) else { break };
                            let (i, j) = (others(i, k), others(j, k));
                            let (a, bt) =
                                (tile(i, k).read().expect("tile lock"), tile(k, j).read().expect("tile lock"));
                            min_plus(&mut tile(i, j).write().expect("tile lock"), &a, &bt, isa);
                        }
                        barrier.wait();
                    }
                })
                .expect("spawning a shortest-path thread");
        }
    });
    let tiles: Vec<Box<Tile<T>>> = tiles.into_iter().map(|t| t.into_inner().expect("tile lock")).collect();
    let mut out = SquareMatrix { n, values: vec![0f32; n * n] };
    let mut mirrored = new_tile::<T>();
    for ti in 0..b {
        for tj in 0..b {
            let src = if symmetric && ti > tj {
                transpose_into(&tiles[tj * b + ti], &mut mirrored);
                &mirrored
            } else {
                &tiles[ti * b + tj]
            };
            let cols = T.min(n - tj * T);
            for (i, row) in src.iter().enumerate().take(T.min(n - ti * T)) {
                out.values[(ti * T + i) * n + tj * T..][..cols].copy_from_slice(&row[..cols]);
            }
        }
    }
    out
}

/// `c = min(c, a ⊗ b)`, the min-plus product of T×T tiles (`c` distinct from `a` and `b`): for
/// every entry, `c[i][j] = min(c[i][j], a[i][k] + b[k][j])` for k ascending. Blocks of R rows × W
/// columns of `c` stay in registers over the whole k loop.
#[inline(always)]
fn min_plus_body<const T: usize, const R: usize, const W: usize>(c: &mut Tile<T>, a: &Tile<T>, b: &Tile<T>) {
    const { assert!(T.is_multiple_of(R) && T.is_multiple_of(W)) };
    for ib in 0..T / R {
        let a_rows: [&[f32; T]; R] = std::array::from_fn(|r| &a[ib * R + r]);
        for jb in 0..T / W {
            let mut acc: [[f32; W]; R] =
                std::array::from_fn(|r| c[ib * R + r][jb * W..][..W].try_into().expect("W columns"));
            for (k, b_row) in b.iter().enumerate() {
                let bk: &[f32; W] = b_row[jb * W..][..W].try_into().expect("W columns");
                for (acc_row, a_row) in acc.iter_mut().zip(&a_rows) {
                    let aik = a_row[k];
                    for (x, &p) in acc_row.iter_mut().zip(bk) {
                        let via = aik + p;
                        *x = if via < *x { via } else { *x };
                    }
                }
            }
            for (r, acc_row) in acc.iter().enumerate() {
                c[ib * R + r][jb * W..][..W].copy_from_slice(acc_row);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn min_plus_avx2<const T: usize>(c: &mut Tile<T>, a: &Tile<T>, b: &Tile<T>) {
    // 2 × 32: eight 8-lane accumulators.
    min_plus_body::<T, 2, 32>(c, a, b)
}

#[inline]
fn min_plus<const T: usize>(c: &mut Tile<T>, a: &Tile<T>, b: &Tile<T>, isa: Isa) {
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx2 {
        // SAFETY: `Isa::Avx2` is only chosen when the CPU reports AVX2 and FMA.
        return unsafe { min_plus_avx2(c, a, b) };
    }
    let _ = isa;
    min_plus_body::<T, 2, 16>(c, a, b)
}

/// Plain Floyd–Warshall inside one tile (phase 1), in place.
#[inline(always)]
fn close_tile_body<const T: usize>(c: &mut Tile<T>) {
    for k in 0..T {
        // Row k does not change in step k (non-negative diagonal).
        let pivot = c[k];
        for row in c.iter_mut() {
            let dik = row[k];
            for (x, &p) in row.iter_mut().zip(&pivot) {
                let via = dik + p;
                *x = if via < *x { via } else { *x };
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn close_tile_avx2<const T: usize>(c: &mut Tile<T>) {
    close_tile_body(c)
}

#[inline]
fn close_tile<const T: usize>(c: &mut Tile<T>, isa: Isa) {
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx2 {
        // SAFETY: `Isa::Avx2` is only chosen when the CPU reports AVX2 and FMA.
        return unsafe { close_tile_avx2(c) };
    }
    let _ = isa;
    close_tile_body(c)
}

/// Single-source shortest paths over an adjacency list into `dist` (length n).
pub fn dijkstra(adjacency: &[Vec<(u32, f32)>], source: usize, dist: &mut [f32]) {
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;
    dist.fill(f32::INFINITY);
    dist[source] = 0.0;
    let mut heap = BinaryHeap::new();
    heap.push(Reverse((OrdF32(0.0), source as u32)));
    while let Some(Reverse((OrdF32(d), u))) = heap.pop() {
        if d > dist[u as usize] {
            continue;
        }
        for &(v, w) in &adjacency[u as usize] {
            let nd = d + w;
            if nd < dist[v as usize] {
                dist[v as usize] = nd;
                heap.push(Reverse((OrdF32(nd), v)));
            }
        }
    }
}

/// f32 with a total order, for heaps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrdF32(pub f32);
impl Eq for OrdF32 {}
impl PartialOrd for OrdF32 {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for OrdF32 {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::KernelMap;
    use crate::motor::motor_distance;
    use rand::{Rng, SeedableRng};

    /// A map of `sets` kernel sets with random sizes (some empty) and random members.
    fn random_map(sets: usize, seed: u64) -> KernelMap {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        let members: Vec<Vec<[f32; JOINTS]>> = (0..sets)
            .map(|i| {
                let size = if i % 7 == 3 { 0 } else { rng.random_range(1..40) };
                // Clustered around a centre so that rho has structure; angles near ±π exercise the wrap.
                let centre: [f32; JOINTS] = std::array::from_fn(|_| rng.random_range(-3.1..3.1));
                (0..size)
                    .map(|_| {
                        std::array::from_fn(|p| {
                            crate::motor::wrap_angle((centre[p] + rng.random_range(-0.4..0.4)) as f64) as f32
                        })
                    })
                    .collect()
            })
            .collect();
        KernelMap::from_sets(1, 0.1, vec![0.0; sets], vec![[0.0; JOINTS]; sets], &members)
    }

    #[test]
    fn chordal_distance_wraps() {
        let a = [3.1f32, 0.0, 0.0, 0.0, 0.0, 0.0];
        let b = [-3.1f32, 0.0, 0.0, 0.0, 0.0, 0.0];
        // 0.083 rad apart across the wrap, not 6.2.
        let d = motor_distance(&a, &b);
        assert!((d - 2.0 * ((2.0 * std::f32::consts::PI - 6.2) / 2.0).sin()).abs() < 1e-5, "{d}");
        assert!((chordal_distance2(&chordal(&a), &chordal(&b)).sqrt() - d).abs() < 1e-5);
        // Small differences: the plain Euclidean distance of the angles, to second order.
        let c = [0.01f32, -0.02, 0.0, 0.03, 0.0, 0.0];
        let plain = (0.01f32 * 0.01 + 0.02 * 0.02 + 0.03 * 0.03).sqrt();
        assert!((motor_distance(&[0.0; 6], &c) - plain).abs() < 1e-5);
    }

    /// Every instruction level of the pair kernels gives the same numbers and the same indices.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn pair_kernels_agree_across_instruction_sets() {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(17);
        let mut draw = |n: usize| -> Vec<[f32; CHORDAL]> {
            (0..n).map(|_| chordal(&std::array::from_fn(|_| rng.random_range(-3.1f32..3.1)))).collect()
        };
        let (mut a, mut b) = (draw(37), draw(53));
        // Ties: two members of b at the same place, met by two members of a.
        b[50] = b[7];
        a[30] = b[7];
        a[9] = b[7];
        let (a, b) = (SetColumns::new(a), SetColumns::new(b));
        let queries: Vec<[f32; CHORDAL]> = a.rows().to_vec();
        // No bound, a loose one, and one a float above the nearest member's distance (the fast
        // filters' rounding must not drop it).
        let bounded: Vec<(f32, u32)> = queries
            .iter()
            .enumerate()
            .map(|(r, q)| {
                let nearest = b.rows().iter().map(|x| chordal_distance2(q, x)).fold(f32::INFINITY, f32::min);
                (
                    if r % 3 == 0 {
                        f32::INFINITY
                    } else if r % 3 == 1 {
                        2.0
                    } else {
                        f32::from_bits(nearest.to_bits() + 1)
                    },
                    u32::MAX,
                )
            })
            .collect();
        let portable = {
            let mut out = bounded.clone();
            nearest_members_body(&queries, &b, &mut out);
            (
                closest_pair_body(&a, None, &b),
                closest_pair_body(&a, Some(&[3, 9, 30]), &b),
                set_min_distance2_body(&a, &b),
                out,
            )
        };
        let avx2 = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
        if avx2 {
            let mut out = bounded.clone();
            // SAFETY: AVX2 and FMA are present (checked above).
            let got = unsafe {
                nearest_members_avx2(&queries, &b, &mut out);
                (
                    closest_pair_avx2(&a, None, &b),
                    closest_pair_avx2(&a, Some(&[3, 9, 30]), &b),
                    set_min_distance2_avx2(&a, &b),
                    out,
                )
            };
            assert_eq!(portable, got, "avx2");
        }
        if avx2 && std::is_x86_feature_detected!("avx512f") {
            let mut out = bounded.clone();
            // SAFETY: AVX-512F, AVX2 and FMA are present (checked above).
            let got = unsafe {
                nearest_members_avx512(&queries, &b, &mut out);
                (
                    closest_pair_avx512(&a, None, &b),
                    closest_pair_avx512(&a, Some(&[3, 9, 30]), &b),
                    set_min_distance2_avx512(&a, &b),
                    out,
                )
            };
            assert_eq!(portable, got, "avx512");
        }
        assert!(portable.3.iter().any(|o| o.1 == u32::MAX) && portable.3.iter().any(|o| o.1 != u32::MAX));
        assert!(
            portable.3.iter().skip(2).step_by(3).all(|o| o.1 != u32::MAX),
            "the member a float inside its bound is found"
        );
    }

    #[test]
    fn nearest_members_equals_a_plain_scan_ties_to_the_lowest_index() {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        for (queries, members) in [(1usize, 1usize), (3, 7), (4, 8), (5, 9), (9, 41), (13, 64)] {
            let rows: Vec<[f32; CHORDAL]> =
                (0..members).map(|_| chordal(&std::array::from_fn(|_| rng.random_range(-3.1f32..3.1)))).collect();
            // A duplicate, for the tie.
            let mut rows = rows;
            if members > 2 {
                rows[members - 1] = rows[1];
            }
            let b = SetColumns::new(rows.clone());
            let mut qs: Vec<[f32; CHORDAL]> =
                (0..queries).map(|_| chordal(&std::array::from_fn(|_| rng.random_range(-3.1f32..3.1)))).collect();
            qs[0] = rows[members.min(2) - 1];
            // No bound, then a bound of the median distance (only nearer members may answer).
            for bounded in [false, true] {
                let bounds: Vec<f32> = qs
                    .iter()
                    .map(|q| {
                        let mut d: Vec<f32> = rows.iter().map(|r| chordal_distance2(q, r)).collect();
                        d.sort_by(f32::total_cmp);
                        if bounded {
                            d[d.len() / 2]
                        } else {
                            f32::INFINITY
                        }
                    })
                    .collect();
                let mut out: Vec<(f32, u32)> = bounds.iter().map(|&b| (b, u32::MAX)).collect();
                nearest_members(&qs, &b, &mut out);
                for ((q, o), bound) in qs.iter().zip(&out).zip(&bounds) {
                    let mut expected = (*bound, u32::MAX);
                    for (i, r) in rows.iter().enumerate() {
                        let d2 = chordal_distance2(q, r);
                        if d2 < expected.0 {
                            expected = (d2, i as u32);
                        }
                    }
                    assert_eq!(*o, expected, "{queries} queries, {members} members, bounded {bounded}");
                }
            }
        }
    }

    #[test]
    fn rho_equals_brute_force_and_is_symmetric() {
        for seed in 0..4 {
            let map = random_map(60, seed);
            let brute = rho_brute_force(&map);
            for threads in [1, 2, 3] {
                let m = compute(&map, None, threads);
                assert_eq!(m.members_used, map.members.len());
                for i in 0..map.len() {
                    for j in 0..map.len() {
                        let (a, b) = (m.rho.get(i, j), brute.get(i, j));
                        assert!(a == b || (a - b).abs() < 1e-5, "rho({i},{j}) {a} vs {b}");
                        assert_eq!(m.rho.get(i, j), m.rho.get(j, i));
                    }
                }
            }
        }
    }

    #[test]
    fn rho_tilde_equals_dijkstra_on_the_complete_graph() {
        let map = random_map(80, 11);
        let m = compute(&map, None, 2);
        let n = map.len();
        let adjacency: Vec<Vec<(u32, f32)>> = (0..n)
            .map(|i| {
                (0..n).filter(|&j| j != i && m.rho.get(i, j).is_finite()).map(|j| (j as u32, m.rho.get(i, j))).collect()
            })
            .collect();
        let fw = floyd_warshall(&m.rho);
        let mut dist = vec![0f32; n];
        for s in 0..n {
            dijkstra(&adjacency, s, &mut dist);
            for t in 0..n {
                let got = m.rho_tilde.get(s, t);
                assert!(got == dist[t] || (got - dist[t]).abs() < 1e-4, "{s}->{t}: {got} vs {}", dist[t]);
                assert!(got == fw.get(s, t) || (got - fw.get(s, t)).abs() < 1e-4);
                assert!(got <= m.rho.get(s, t));
            }
        }
        // Triangle inequality.
        for a in 0..n {
            for b in 0..n {
                for c in 0..n {
                    let (ab, bc, ac) = (m.rho_tilde.get(a, b), m.rho_tilde.get(b, c), m.rho_tilde.get(a, c));
                    if ab.is_finite() && bc.is_finite() {
                        assert!(ac <= ab + bc + 1e-4);
                    }
                }
            }
        }
    }

    /// A random non-negative weight matrix with a zero diagonal and about one entry in five +∞
    /// (symmetric or not).
    fn random_weights(n: usize, symmetric: bool, seed: u64) -> SquareMatrix {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut m = SquareMatrix::filled(n, f32::INFINITY);
        for i in 0..n {
            for j in 0..n {
                if i == j || (symmetric && j < i) {
                    continue;
                }
                let v = if rng.random_range(0..5) == 0 { f32::INFINITY } else { rng.random_range(0.01f32..2.0) };
                if symmetric {
                    m.set_sym(i, j, v);
                } else {
                    m.values[i * n + j] = v;
                }
            }
        }
        m
    }

    fn assert_close_to_reference(got: &SquareMatrix, reference: &SquareMatrix, what: &str) {
        for (e, (&a, &b)) in got.values.iter().zip(&reference.values).enumerate() {
            assert!(a == b || (a - b).abs() <= 1e-4 * b.abs(), "{what}: entry {e}: {a} vs {b}");
        }
    }

    #[test]
    fn blocked_floyd_warshall_equals_the_plain_one_bit_identical_across_threads() {
        let isa = if cpu_has_avx2() { Isa::Avx2 } else { Isa::Portable };
        for (s, n) in [1usize, 2, 31, 65, 130, 257].into_iter().enumerate() {
            for symmetric in [true, false] {
                let w = random_weights(n, symmetric, 100 + s as u64);
                assert_eq!(is_symmetric(&w), symmetric || n == 1);
                let reference = floyd_warshall(&w);
                let first = shortest_paths(&w, 1);
                let what = format!("n = {n}, symmetric {symmetric}");
                assert_close_to_reference(&first, &reference, &what);
                for threads in [2, 3] {
                    assert_eq!(shortest_paths(&w, threads), first, "{what}, {threads} threads");
                }
                // Smaller tiles (more of them), the portable kernels, and, on symmetric input,
                // the general path: all the same bits as the mirrored fast path.
                for threads in [1, 2, 3] {
                    let small = blocked_floyd_warshall::<32>(&w, threads, symmetric, isa);
                    assert_close_to_reference(&small, &reference, &what);
                    if threads > 1 {
                        assert_eq!(
                            small,
                            blocked_floyd_warshall::<32>(&w, 1, symmetric, isa),
                            "{what}, tile 32, {threads} threads"
                        );
                    }
                    assert_eq!(
                        blocked_floyd_warshall::<FW_TILE>(&w, threads, symmetric, Isa::Portable),
                        first,
                        "{what}, portable"
                    );
                    if symmetric {
                        assert_eq!(
                            blocked_floyd_warshall::<FW_TILE>(&w, threads, false, isa),
                            first,
                            "{what}, general path"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn capped_rho_bounds_the_exact_one() {
        let map = random_map(40, 5);
        let exact = compute(&map, None, 2);
        let capped = compute(&map, Some(5), 2);
        assert!(capped.members_used < map.members.len());
        for i in 0..40 {
            for j in 0..40 {
                assert!(capped.rho.get(i, j) >= exact.rho.get(i, j));
            }
        }
    }
}
