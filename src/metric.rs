//! The sensorimotor metric: rho(Ki, Kj), the smallest motor distance between members of two
//! kernel sets (Eq. 14), and rho~, its shortest-path closure (Eq. 15).
//!
//! Motor distance: the chordal distance of the joint angles on the torus, i.e. the Euclidean
//! distance between the points (cos q_p, sin q_p)_p of R^12: `d² = Σ_p 2 − 2 cos(q_p − q'_p)`.
//! It respects the wrap of Eq. 9 (−π+ε and π−ε are close), equals the plain angle distance to
//! second order for small differences, and, being Euclidean in R^12, allows k-d trees.

use crate::body::JOINTS;
use crate::map::KernelMap;

/// Coordinates of a motor configuration in the chordal space R^12.
pub const CHORDAL: usize = 2 * JOINTS;

#[inline]
pub fn chordal(q: &[f32; JOINTS]) -> [f32; CHORDAL] {
    let mut out = [0f32; CHORDAL];
    for p in 0..JOINTS {
        let (s, c) = q[p].sin_cos();
        out[2 * p] = c;
        out[2 * p + 1] = s;
    }
    out
}

/// The wrap-aware motor distance between two configurations (chordal, see the module doc).
#[inline]
pub fn motor_distance(a: &[f32; JOINTS], b: &[f32; JOINTS]) -> f32 {
    let mut d2 = 0f32;
    for p in 0..JOINTS {
        d2 += 2.0 - 2.0 * (a[p] - b[p]).cos();
    }
    d2.max(0.0).sqrt()
}

#[inline]
pub fn chordal_distance2(a: &[f32; CHORDAL], b: &[f32; CHORDAL]) -> f32 {
    let mut d2 = 0f32;
    for k in 0..CHORDAL {
        let d = a[k] - b[k];
        d2 += d * d;
    }
    d2
}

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

/// rho by brute force over all member pairs: the reference for tests.
pub fn rho_brute_force(map: &KernelMap) -> SquareMatrix {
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
const LANES: usize = 8;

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
const FAR: f32 = 1e6;

impl SetColumns {
    pub fn new(rows: Vec<[f32; CHORDAL]>) -> SetColumns {
        let mut s = SetColumns { chunks: Vec::with_capacity(rows.len().div_ceil(LANES)), rows: Vec::with_capacity(rows.len()) };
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

    pub fn push(&mut self, row: [f32; CHORDAL]) {
        let m = self.rows.len();
        if m % LANES == 0 {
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

/// The closest pair between the members `a_slots` of `a` (all of `a` if None) and the members of
/// `b`: (squared distance, index in a, index in b). Ties go to the first pair found.
#[inline(always)]
fn closest_pair_body(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
    let mut best = [f32::INFINITY; LANES];
    let mut best_a = [0u32; LANES];
    let mut best_b = [0u32; LANES];
    let mut visit = |ia: u32, p: &[f32; CHORDAL]| {
        for (c, chunk) in b.chunks.iter().enumerate() {
            let mut acc = [0f32; LANES];
            for k in 0..CHORDAL {
                for l in 0..LANES {
                    let d = p[k] - chunk[k][l];
                    acc[l] += d * d;
                }
            }
            for l in 0..LANES {
                let better = acc[l] < best[l];
                best[l] = if better { acc[l] } else { best[l] };
                best_a[l] = if better { ia } else { best_a[l] };
                best_b[l] = if better { (c * LANES + l) as u32 } else { best_b[l] };
            }
        }
    };
    match a_slots {
        Some(slots) => {
            for &ia in slots {
                visit(ia, &a.rows[ia as usize]);
            }
        }
        None => {
            for (ia, p) in a.rows.iter().enumerate() {
                visit(ia as u32, p);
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

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn closest_pair_avx2(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
    closest_pair_body(a, a_slots, b)
}

/// The closest pair between members of `a` (only `a_slots`, if given) and of `b`:
/// (squared chordal distance, index in a, index in b); +∞ if either side is empty.
pub fn closest_pair(a: &SetColumns, a_slots: Option<&[u32]>, b: &SetColumns) -> (f32, u32, u32) {
    if a.is_empty() || b.is_empty() || a_slots.is_some_and(|s| s.is_empty()) {
        return (f32::INFINITY, u32::MAX, u32::MAX);
    }
    #[cfg(target_arch = "x86_64")]
    if cpu_avx2_cached() {
        // SAFETY: only taken when the CPU reports AVX2 and FMA.
        return unsafe { closest_pair_avx2(a, a_slots, b) };
    }
    closest_pair_body(a, a_slots, b)
}

/// For each query row r: the member of `b` nearest to it, as (squared distance, index in b),
/// written into `out[r]`. One pass over `b` serves every query (the online mapper's flush).
#[inline(always)]
fn nearest_members_body(queries: &[[f32; CHORDAL]], b: &SetColumns, out: &mut [(f32, u32)]) {
    for o in out.iter_mut() {
        *o = (f32::INFINITY, u32::MAX);
    }
    for (c, chunk) in b.chunks.iter().enumerate() {
        for (q, o) in queries.iter().zip(out.iter_mut()) {
            let mut acc = [0f32; LANES];
            for k in 0..CHORDAL {
                for l in 0..LANES {
                    let d = q[k] - chunk[k][l];
                    acc[l] += d * d;
                }
            }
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

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn nearest_members_avx2(queries: &[[f32; CHORDAL]], b: &SetColumns, out: &mut [(f32, u32)]) {
    nearest_members_body(queries, b, out)
}

/// For each query row r, `out[r]` = (squared chordal distance, index) of its nearest member of
/// `b`, or (+∞, u32::MAX) if `b` is empty. `out` must be as long as `queries`.
pub fn nearest_members(queries: &[[f32; CHORDAL]], b: &SetColumns, out: &mut [(f32, u32)]) {
    #[cfg(target_arch = "x86_64")]
    if cpu_avx2_cached() {
        // SAFETY: only taken when the CPU reports AVX2 and FMA.
        return unsafe { nearest_members_avx2(queries, b, out) };
    }
    nearest_members_body(queries, b, out)
}

/// The smallest squared distance between a member of `a` and one of `b`.
#[inline(always)]
fn set_min_distance2_body(a: &SetColumns, b: &SetColumns) -> f32 {
    let mut best = [f32::INFINITY; LANES];
    for p in &a.rows {
        for chunk in &b.chunks {
            let mut acc = [0f32; LANES];
            for k in 0..CHORDAL {
                for l in 0..LANES {
                    let d = p[k] - chunk[k][l];
                    acc[l] += d * d;
                }
            }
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

fn set_min_distance2(a: &SetColumns, b: &SetColumns, avx2: bool) -> f32 {
    if a.is_empty() || b.is_empty() {
        return f32::INFINITY;
    }
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is only true when the CPU reports AVX2 and FMA (see `compute`).
        return unsafe { set_min_distance2_avx2(a, b) };
    }
    let _ = avx2;
    set_min_distance2_body(a, b)
}

fn cpu_avx2_cached() -> bool {
    static AVX2: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AVX2.get_or_init(cpu_has_avx2)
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
pub fn compute(map: &KernelMap, rho_members: Option<usize>, threads: usize) -> Metric {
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
    let avx2 = cpu_has_avx2();
    let mut rho = SquareMatrix::filled(n, f32::INFINITY);
    // Upper triangle, row by row (rows are claimed dynamically: their lengths differ).
    parallel_rows(n, threads, &mut rho.values, |i, row| {
        for j in i + 1..n {
            row[j] = set_min_distance2(&sets[i], &sets[j], avx2).sqrt();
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
/// rows split over `threads` threads, the inner loop vectorised (AVX2 where the CPU has it).
///
/// A compact graph (Dijkstra over the lightest edges, then adding every edge that would shorten a
/// path) is exact too, but on the reference agent one pair in five is its own shortest path, so
/// the graph ends dense and the dense method is faster (0.04 s against 0.39 s at N = 1000).
pub fn shortest_paths(weights: &SquareMatrix, threads: usize) -> SquareMatrix {
    let n = weights.n;
    let mut d = weights.clone();
    if n == 0 {
        return d;
    }
    let threads = threads.clamp(1, n);
    let rows_per_thread = n.div_ceil(threads);
    let avx2 = cpu_has_avx2();
    let pivot = std::sync::RwLock::new(vec![0f32; n]);
    let barrier = std::sync::Barrier::new(threads);
    std::thread::scope(|scope| {
        for (t, block) in d.values.chunks_mut(rows_per_thread * n).enumerate() {
            let (pivot, barrier) = (&pivot, &barrier);
            let first_row = t * rows_per_thread;
            std::thread::Builder::new()
                .name(format!("rho-tilde-{t}"))
                .spawn_scoped(scope, move || {
                    let rows = block.len() / n;
                    for k in 0..n {
                        // The owner of row k publishes it; row k does not change in iteration k.
                        if (first_row..first_row + rows).contains(&k) {
                            if let Ok(mut p) = pivot.write() {
                                p.copy_from_slice(&block[(k - first_row) * n..(k - first_row + 1) * n]);
                            }
                        }
                        barrier.wait();
                        if let Ok(p) = pivot.read() {
                            for r in 0..rows {
                                let row = &mut block[r * n..(r + 1) * n];
                                let dik = row[k];
                                if dik.is_finite() {
                                    relax_row(row, dik, &p, avx2);
                                }
                            }
                        }
                        barrier.wait();
                    }
                })
                .expect("spawning a shortest-path thread");
        }
    });
    d
}

#[inline(always)]
fn relax_row_body(row: &mut [f32], dik: f32, pivot: &[f32]) {
    for (x, &p) in row.iter_mut().zip(pivot) {
        let via = dik + p;
        *x = if via < *x { via } else { *x };
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn relax_row_avx2(row: &mut [f32], dik: f32, pivot: &[f32]) {
    relax_row_body(row, dik, pivot)
}

#[inline]
fn relax_row(row: &mut [f32], dik: f32, pivot: &[f32], avx2: bool) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is only true when the CPU reports AVX2 and FMA.
        return unsafe { relax_row_avx2(row, dik, pivot) };
    }
    let _ = avx2;
    relax_row_body(row, dik, pivot)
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
                    .map(|_| std::array::from_fn(|p| crate::explore::wrap_angle((centre[p] + rng.random_range(-0.4..0.4)) as f64) as f32))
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
    fn nearest_members_equals_a_plain_scan_ties_to_the_lowest_index() {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        for (queries, members) in [(1usize, 1usize), (3, 7), (4, 8), (5, 9), (9, 41), (13, 64)] {
            let rows: Vec<[f32; CHORDAL]> = (0..members).map(|_| chordal(&std::array::from_fn(|_| rng.random_range(-3.1f32..3.1)))).collect();
            // A duplicate, for the tie.
            let mut rows = rows;
            if members > 2 {
                rows[members - 1] = rows[1];
            }
            let b = SetColumns::new(rows.clone());
            let mut qs: Vec<[f32; CHORDAL]> = (0..queries).map(|_| chordal(&std::array::from_fn(|_| rng.random_range(-3.1f32..3.1)))).collect();
            qs[0] = rows[members.min(2) - 1];
            let mut out = vec![(0.0, 0); queries];
            nearest_members(&qs, &b, &mut out);
            for (q, o) in qs.iter().zip(&out) {
                let mut expected = (f32::INFINITY, u32::MAX);
                for (i, r) in rows.iter().enumerate() {
                    let d2 = chordal_distance2(q, r);
                    if d2 < expected.0 {
                        expected = (d2, i as u32);
                    }
                }
                assert_eq!(*o, expected, "{queries} queries, {members} members");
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
            .map(|i| (0..n).filter(|&j| j != i && m.rho.get(i, j).is_finite()).map(|j| (j as u32, m.rho.get(i, j))).collect())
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
