//! rho~ from rho (Eq. 15): all-pairs shortest paths by a cache-blocked Floyd–Warshall, the tiles
//! of each phase shared among named threads, the min-plus kernels compiled for AVX2 where the CPU
//! has it (the same bits on every level and any thread count).

use super::SquareMatrix;
use crate::isa::{isa, Isa};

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
    blocked_floyd_warshall::<FW_TILE>(weights, threads, is_symmetric(weights), isa())
}

/// Edge of the tiles of [`shortest_paths`].
const FW_TILE: usize = 64;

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
/// `isa`: the level the min-plus kernels run on (AVX-512 runs the AVX2 ones); at most what the
/// CPU runs ([`crate::isa::isa`], or a level of [`crate::isa::available`] in tests).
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
fn min_plus_avx2<const T: usize>(c: &mut Tile<T>, a: &Tile<T>, b: &Tile<T>) {
    // 2 × 32: eight 8-lane accumulators.
    min_plus_body::<T, 2, 32>(c, a, b)
}

#[inline]
fn min_plus<const T: usize>(c: &mut Tile<T>, a: &Tile<T>, b: &Tile<T>, isa: Isa) {
    #[cfg(target_arch = "x86_64")]
    if isa >= Isa::Avx2 {
        // SAFETY: the callers pass a level the CPU runs (see `blocked_floyd_warshall`), and
        // AVX2 or above has AVX2 and FMA.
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
fn close_tile_avx2<const T: usize>(c: &mut Tile<T>) {
    close_tile_body(c)
}

#[inline]
fn close_tile<const T: usize>(c: &mut Tile<T>, isa: Isa) {
    #[cfg(target_arch = "x86_64")]
    if isa >= Isa::Avx2 {
        // SAFETY: the callers pass a level the CPU runs (see `blocked_floyd_warshall`), and
        // AVX2 or above has AVX2 and FMA.
        return unsafe { close_tile_avx2(c) };
    }
    let _ = isa;
    close_tile_body(c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metric::floyd_warshall;
    use rand::{Rng, SeedableRng};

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
        let isa = crate::isa::detected();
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
                // Smaller tiles (more of them), every instruction level, and, on symmetric input,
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
                    for level in crate::isa::available() {
                        assert_eq!(
                            blocked_floyd_warshall::<FW_TILE>(&w, threads, symmetric, level),
                            first,
                            "{what}, {level:?}"
                        );
                    }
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
}
