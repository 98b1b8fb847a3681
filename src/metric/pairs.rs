//! The member-pair kernels over [`SetColumns`]: the closest pair between two sets
//! ([`closest_pair`]), the nearest member to each of many queries ([`nearest_members`]) and the
//! smallest distance between two sets (rho's kernel). Each dispatches on [`crate::isa::isa`] to
//! the portable body here or to the vector kernels of `pairs_avx2` and `pairs_avx512`; every
//! level computes the same numbers: each squared distance is the same sequence of multiplications
//! and additions over the 12 coordinates (never fused: the scalar
//! [`crate::motor::chordal_distance2`] gives the same), only the number of pairs per instruction
//! differs.

use super::{chunk_distances2, SetColumns, CHUNK};
#[cfg(target_arch = "x86_64")]
use super::{pairs_avx2, pairs_avx512};
use crate::isa::{isa, Isa};
use crate::motor::CHORDAL;

/// One member `p` (index `ia`) of the first set against every chunk of `b`, keeping the best
/// pair per lane.
#[inline(always)]
fn closest_pair_visit(
    b: &SetColumns,
    ia: u32,
    p: &[f32; CHORDAL],
    best: &mut [f32; CHUNK],
    best_a: &mut [u32; CHUNK],
    best_b: &mut [u32; CHUNK],
) {
    for (c, chunk) in b.chunks.iter().enumerate() {
        let acc = chunk_distances2(p, chunk);
        for l in 0..CHUNK {
            let better = acc[l] < best[l];
            best[l] = if better { acc[l] } else { best[l] };
            best_a[l] = if better { ia } else { best_a[l] };
            best_b[l] = if better { (c * CHUNK + l) as u32 } else { best_b[l] };
        }
    }
}

/// The closest pair between the members `a_slots` of `a` (all of `a` if None) and the members of
/// `b`: (squared distance, index in a, index in b). Ties go to the first pair found.
#[inline(always)]
fn closest_pair_body(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
    let mut best = [f32::INFINITY; CHUNK];
    let mut best_a = [0u32; CHUNK];
    let mut best_b = [0u32; CHUNK];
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
    for l in 0..CHUNK {
        if best[l] < out.0 || (best[l] == out.0 && (best_a[l], best_b[l]) < (out.1, out.2)) {
            out = (best[l], best_a[l], best_b[l]);
        }
    }
    out
}

/// The closest pair between members of `a` (only `a_slots`, if given) and of `b`:
/// (squared chordal distance, index in a, index in b); +∞ if either side is empty.
pub fn closest_pair(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
    if a.is_empty() || b.is_empty() || a_slots.is_some_and(|s| s.is_empty()) {
        return (f32::INFINITY, u32::MAX, u32::MAX);
    }
    match isa() {
        // SAFETY: isa() is at most the level the CPU reports (AVX-512F with AVX2 and FMA).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { pairs_avx512::closest_pair_avx512(a, a_slots, b) },
        // SAFETY: isa() is at most the level the CPU reports (AVX2 with FMA).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { pairs_avx2::closest_pair_avx2(a, a_slots, b) },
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
            for l in 0..CHUNK {
                nearer |= acc[l] < o.0;
            }
            if !nearer {
                continue;
            }
            let mut lane_best = (acc[0], 0usize);
            for l in 1..CHUNK {
                if acc[l] < lane_best.0 {
                    lane_best = (acc[l], l);
                }
            }
            if lane_best.0 < o.0 {
                *o = (lane_best.0, (c * CHUNK + lane_best.1) as u32);
            }
        }
    }
}

/// For each query row r, on entry `out[r].0` is a bound (a squared chordal distance, +∞ for
/// none); on return `out[r]` = (squared distance, index) of the member of `b` nearest to the
/// query if one is strictly nearer than the bound (ties to the lowest index), else unchanged.
/// `out` must be as long as `queries`. A tight bound is what makes this fast: a chunk of members
/// none of which beats it costs one vector comparison.
pub fn nearest_members(queries: &[[f32; CHORDAL]], b: &SetColumns, out: &mut [(f32, u32)]) {
    match isa() {
        // SAFETY: isa() is at most the level the CPU reports (AVX-512F with AVX2 and FMA).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { pairs_avx512::nearest_members_avx512(queries, b, out) },
        // SAFETY: isa() is at most the level the CPU reports (AVX2 with FMA).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { pairs_avx2::nearest_members_avx2(queries, b, out) },
        _ => nearest_members_body(queries, b, out),
    }
}

/// The smallest squared distance between a member of `a` and one of `b`.
#[inline(always)]
pub(super) fn set_min_distance2_body(a: &SetColumns, b: &SetColumns) -> f32 {
    let mut best = [f32::INFINITY; CHUNK];
    for p in &a.rows {
        for chunk in &b.chunks {
            let acc = chunk_distances2(p, chunk);
            for l in 0..CHUNK {
                best[l] = if acc[l] < best[l] { acc[l] } else { best[l] };
            }
        }
    }
    best.iter().fold(f32::INFINITY, |m, &v| if v < m { v } else { m })
}

pub(super) fn set_min_distance2(a: &SetColumns, b: &SetColumns) -> f32 {
    if a.is_empty() || b.is_empty() {
        return f32::INFINITY;
    }
    match isa() {
        // SAFETY: isa() is at most the level the CPU reports (AVX-512F with AVX2 and FMA).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { pairs_avx512::set_min_distance2_avx512(a, b) },
        // SAFETY: isa() is at most the level the CPU reports (AVX2 with FMA).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { pairs_avx2::set_min_distance2_avx2(a, b) },
        _ => set_min_distance2_body(a, b),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motor::{chordal, chordal_distance2};
    use rand::{Rng, SeedableRng};

    /// Every instruction level of the pair kernels gives the same numbers and the same indices.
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
        // The four kernels on one level: (closest pair, closest pair from three members,
        // smallest distance, nearest members under the bounds).
        let run = |level: Isa| {
            let mut out = bounded.clone();
            let got = match level {
                // SAFETY: available() lists only levels this CPU runs (AVX-512F with AVX2 and FMA).
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => unsafe {
                    pairs_avx512::nearest_members_avx512(&queries, &b, &mut out);
                    (
                        pairs_avx512::closest_pair_avx512(&a, None, &b),
                        pairs_avx512::closest_pair_avx512(&a, Some(&[3, 9, 30]), &b),
                        pairs_avx512::set_min_distance2_avx512(&a, &b),
                    )
                },
                // SAFETY: available() lists only levels this CPU runs (AVX2 with FMA).
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => unsafe {
                    pairs_avx2::nearest_members_avx2(&queries, &b, &mut out);
                    (
                        pairs_avx2::closest_pair_avx2(&a, None, &b),
                        pairs_avx2::closest_pair_avx2(&a, Some(&[3, 9, 30]), &b),
                        pairs_avx2::set_min_distance2_avx2(&a, &b),
                    )
                },
                _ => {
                    nearest_members_body(&queries, &b, &mut out);
                    (
                        closest_pair_body(&a, None, &b),
                        closest_pair_body(&a, Some(&[3, 9, 30]), &b),
                        set_min_distance2_body(&a, &b),
                    )
                }
            };
            (got.0, got.1, got.2, out)
        };
        let portable = run(Isa::Portable);
        for level in crate::isa::available() {
            assert_eq!(run(level), portable, "{level:?}");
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
}
