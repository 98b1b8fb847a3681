//! The sensorimotor metric: rho(Ki, Kj), the smallest motor distance between members of two
//! kernel sets (Eq. 14), and rho~, its shortest-path closure (Eq. 15).
//!
//! The motor distance itself is the chordal one of [`crate::motor`]. Here: [`compute`] (rho and
//! rho~ of a map, [`Metric`]); the pieces live in
//! - `matrix`: [`SquareMatrix`], [`MemberSets`] (what a kernel map is to the metric), [`OrdF32`];
//! - `columns`: [`SetColumns`], a set's members in chunks of [`CHUNK`] for the pair kernels, and
//!   the arithmetic they share ([`chunk_distances2`], [`dot_floor`]);
//! - `pairs`: the member-pair kernels ([`closest_pair`], [`nearest_members`], rho's), dispatched
//!   on [`crate::isa::isa`] to the portable bodies or `pairs_avx2` / `pairs_avx512`;
//! - `shortest_paths`: rho~ by a cache-blocked Floyd–Warshall ([`shortest_paths`]);
//! - `reference`: the plain references for tests ([`rho_brute_force`], [`floyd_warshall`],
//!   [`dijkstra`]).

mod columns;
mod matrix;
mod pairs;
#[cfg(target_arch = "x86_64")]
mod pairs_avx2;
#[cfg(target_arch = "x86_64")]
mod pairs_avx512;
mod reference;
mod shortest_paths;

pub use columns::SetColumns;
pub(crate) use columns::{chunk_distances2, dot_floor, CHUNK, FAR};
pub use matrix::{MemberSets, OrdF32, SquareMatrix};
pub use pairs::{closest_pair, nearest_members};
#[cfg(target_arch = "x86_64")]
pub(crate) use pairs_avx2::{any_at_least4_avx2, at_least_avx2, chunk_dots4_avx2};
#[cfg(target_arch = "x86_64")]
pub(crate) use pairs_avx512::chunk_dots4_avx512;
pub use reference::{dijkstra, floyd_warshall, rho_brute_force};
pub use shortest_paths::shortest_paths;

use crate::motor::{chordal, chordal_distance2, CHORDAL};
use pairs::set_min_distance2;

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
pub fn compute(map: &(impl MemberSets + Sync), rho_members: Option<usize>, threads: usize) -> Metric {
    let n = map.len();
    // The sets' members in columns (spread first where capped), sets claimed by the threads.
    let mut sets = vec![SetColumns::default(); n];
    crate::threads::for_each_chunk("metric-sets", threads, &mut sets, 1, |i, slot| {
        let coords: Vec<[f32; CHORDAL]> = map.set(i).iter().map(chordal).collect();
        slot[0] = SetColumns::new(match rho_members {
            Some(cap) if coords.len() > cap => spread_subsample(&coords, cap),
            _ => coords,
        });
    });
    let members_used = sets.iter().map(SetColumns::len).sum();
    let mut rho = SquareMatrix::filled(n, f32::INFINITY);
    // Upper triangle, row by row (rows are claimed dynamically: their lengths differ).
    crate::threads::for_each_chunk("metric", threads, &mut rho.values, n, |i, row| {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::KernelMap;
    use crate::motor::{motor_distance, JOINTS};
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
