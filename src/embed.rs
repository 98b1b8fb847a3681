//! Embedding and evaluation maths (Marcel et al., *Building a Sensorimotor Representation of a
//! Naive Agent's Tactile Space*): turning the agent's learned distances into coordinates, and
//! scoring those coordinates against the truth.
//!
//! * Embedding: classical (Torgerson) MDS by block power iteration, then Curvilinear Component
//!   Analysis (Demartines & Hérault 1997) started from it.
//! * Alignment to the truth: Umeyama's least-squares similarity in any dimension (optionally
//!   allowing a mirror image), and its two-fingertip variant where the truth's tips are unordered.
//! * Truth distances: Euclidean, and the order-free two-tip distance.
//! * Quality: trustworthiness and continuity (Venna & Kaski 2001), intrinsic dimension by TwoNN
//!   (Facco et al. 2017).
//!
//! Conventions: plain row-major flat slices. A distance matrix is `&[f64]` of length `n * n`
//! (symmetric, zero diagonal); a point set is `&[f64]` of length `n * dim`. Nothing here panics on
//! input: degenerate input (n < 3, zero distances, wrong lengths, non-finite values) gives a
//! documented neutral result instead. Everything is deterministic; the few loops that run on two
//! threads split the work so that the result does not depend on the split.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use nalgebra::{DMatrix, SymmetricEigen, QR, SVD};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

// ---------------------------------------------------------------------------------------------
// Small parallel helper
// ---------------------------------------------------------------------------------------------

/// At most this many threads (the target machine has two cores).
const MAX_THREADS: usize = 2;
/// Below this many inner-loop operations a job stays on the calling thread.
const PAR_MIN_WORK: usize = 1 << 18;

fn thread_count(work: usize) -> usize {
    if work < PAR_MIN_WORK {
        return 1;
    }
    std::thread::available_parallelism().map(|p| p.get()).unwrap_or(1).clamp(1, MAX_THREADS)
}

/// A block of rows waiting for a worker: its first row index and its rows.
type Slot<'a, T> = Mutex<Option<(usize, &'a mut [T])>>;

/// Runs `f(first_row, rows)` over contiguous blocks of whole rows of `out` (rows of `row_len`
/// elements), on up to [`MAX_THREADS`] named threads. Each block is written by exactly one call
/// and `f` must only depend on the row indices, so the result does not depend on the threading.
/// If a thread cannot be spawned the calling thread does the remaining blocks.
fn par_rows<T, F>(out: &mut [T], row_len: usize, work: usize, f: F)
where
    T: Send,
    F: Fn(usize, &mut [T]) + Sync,
{
    if row_len == 0 || out.is_empty() {
        return;
    }
    let rows = out.len() / row_len;
    let threads = thread_count(work).min(rows);
    if threads <= 1 {
        f(0, out);
        return;
    }
    // A few blocks per thread, for load balance when rows cost unequal amounts.
    let blocks = (threads * 4).min(rows);
    let per = rows.div_ceil(blocks);
    let mut slots: Vec<Slot<'_, T>> = Vec::with_capacity(blocks);
    let mut rest = out;
    let mut first = 0;
    while first < rows {
        let take = per.min(rows - first);
        let (chunk, tail) = std::mem::take(&mut rest).split_at_mut(take * row_len);
        rest = tail;
        slots.push(Mutex::new(Some((first, chunk))));
        first += take;
    }
    let next = AtomicUsize::new(0);
    let work_loop = || loop {
        let b = next.fetch_add(1, Ordering::Relaxed);
        let Some(slot) = slots.get(b) else { break };
        let job = match slot.lock() {
            Ok(mut g) => g.take(),
            Err(poisoned) => poisoned.into_inner().take(),
        };
        if let Some((first_row, chunk)) = job {
            f(first_row, chunk);
        }
    };
    std::thread::scope(|s| {
        for t in 1..threads {
            // A failed spawn only means fewer helpers: the blocks stay in the queue.
            let _ = std::thread::Builder::new().name(format!("embed-{t}")).spawn_scoped(s, work_loop);
        }
        work_loop();
    });
}

// ---------------------------------------------------------------------------------------------
// Distance matrices
// ---------------------------------------------------------------------------------------------

/// Euclidean distance matrix of a point set (`points`: n x dim row-major), n x n row-major.
///
/// Exactly symmetric with a zero diagonal. If `points` is shorter than `n * dim` the result is the
/// n x n zero matrix.
pub fn distance_matrix(points: &[f64], n: usize, dim: usize) -> Vec<f64> {
    if n == 0 || dim == 0 || points.len() < n * dim {
        return vec![0.0; n * n];
    }
    let pts = &points[..n * dim];
    // (a - b)^2 == (b - a)^2 exactly, so every matrix below is exactly symmetric.
    fn euclid<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
        let mut s = 0.0;
        for c in 0..D {
            s += (a[c] - b[c]) * (a[c] - b[c]);
        }
        s.sqrt()
    }
    match dim {
        1 => pairwise::<1>(pts, n, euclid::<1>),
        2 => pairwise::<2>(pts, n, euclid::<2>),
        3 => pairwise::<3>(pts, n, euclid::<3>),
        4 => pairwise::<4>(pts, n, euclid::<4>),
        6 => pairwise::<6>(pts, n, euclid::<6>),
        _ => {
            let mut out = vec![0.0; n * n];
            par_rows(&mut out, n, n * n * dim, |first, rows| {
                for (r, row) in rows.chunks_exact_mut(n).enumerate() {
                    let pi = &pts[(first + r) * dim..(first + r + 1) * dim];
                    for (o, pj) in row.iter_mut().zip(pts.chunks_exact(dim)) {
                        let s: f64 = pi.iter().zip(pj).map(|(a, b)| (a - b) * (a - b)).sum();
                        *o = s.sqrt();
                    }
                    row[first + r] = 0.0;
                }
            });
            out
        }
    }
}

/// n x n matrix of `f(p_i, p_j)` over rows of D coordinates, zero diagonal, rows on up to two
/// threads.
fn pairwise<const D: usize>(flat: &[f64], n: usize, f: fn(&[f64; D], &[f64; D]) -> f64) -> Vec<f64> {
    let pts: Vec<[f64; D]> = flat
        .chunks_exact(D)
        .map(|c| {
            let mut a = [0.0; D];
            a.copy_from_slice(c);
            a
        })
        .collect();
    let mut out = vec![0.0; n * n];
    par_rows(&mut out, n, n * n * D, |first, rows| {
        for (r, row) in rows.chunks_exact_mut(n).enumerate() {
            let pi = &pts[first + r];
            for (o, pj) in row.iter_mut().zip(&pts) {
                *o = f(pi, pj);
            }
            row[first + r] = 0.0;
        }
    });
    out
}

/// Two-tip truth distance matrix. Rows of `points6` are (x1,y1,z1,x2,y2,z2); since the tips are
/// alike the distance between rows p = (p1, p2) and q = (q1, q2) is
/// `sqrt(min(|p1-q1|^2 + |p2-q2|^2, |p1-q2|^2 + |p2-q1|^2))`. Returns n x n row-major (zero matrix
/// if `points6` is shorter than `n * 6`).
pub fn unordered_pair_distance_matrix(points6: &[f64], n: usize) -> Vec<f64> {
    if n == 0 || points6.len() < n * 6 {
        return vec![0.0; n * n];
    }
    fn unordered(p: &[f64; 6], q: &[f64; 6]) -> f64 {
        let mut same = 0.0;
        let mut swap = 0.0;
        for c in 0..3 {
            let a = p[c] - q[c];
            let b = p[c + 3] - q[c + 3];
            let e = p[c] - q[c + 3];
            let f = p[c + 3] - q[c];
            same += a * a + b * b;
            swap += e * e + f * f;
        }
        // Exchanging p and q exchanges nothing here (squares of negated terms, and `swap`
        // pairs the same terms), so the matrix is exactly symmetric.
        same.min(swap).sqrt()
    }
    pairwise::<6>(&points6[..n * 6], n, unordered)
}

// ---------------------------------------------------------------------------------------------
// Classical MDS
// ---------------------------------------------------------------------------------------------

/// Up to this size the double-centred matrix is decomposed densely.
const MDS_DENSE_MAX: usize = 128;
/// Seed of the (deterministic) start block of the subspace iteration.
const MDS_START_SEED: u64 = 0x6d64_735f_7374_6172;
/// Stop when every wanted Ritz pair has residual |B v - θ v| <= tol * max |θ|.
const MDS_TOL: f64 = 1e-9;
const MDS_MAX_ITER: usize = 300;

/// Classical (Torgerson) MDS of a distance matrix into `dim` dimensions: the top `dim`
/// eigenpairs (λ, v) of B = -1/2 J D² J give the coordinates `sqrt(λ) v`. Returns n x dim
/// row-major. Eigenvalues that are not positive (a non-Euclidean or lower-dimensional D) give
/// zero coordinates. Non-finite distances are replaced by the largest finite one.
///
/// For n > 128 neither B nor a dense eigendecomposition is formed: block power (subspace)
/// iteration with Rayleigh-Ritz, from a fixed pseudo-random start block of `2 dim + 6` columns
/// (rounded up to a multiple of 4), to a relative residual of 1e-9. Each product B X is computed
/// straight from `dist` as -1/2 (D² X - r 1ᵀX - 1 rᵀX + g 1 1ᵀX) (r the row means of D², g their
/// mean) on up to two threads, so the extra memory is O(n dim) and D must be symmetric (as a
/// distance matrix is). If large negative eigenvalues of B crowd the positive ones out of the
/// block, the iteration is repeated on B + σI with σ = -λ_min. The sign of each output axis is
/// fixed (its largest component is positive), so the result is fully deterministic.
pub fn classical_mds(dist: &[f64], n: usize, dim: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * dim];
    if n < 2 || dim == 0 || dist.len() != n * n {
        return out;
    }
    let k = dim.min(n);
    let (vals, vecs) = if n <= MDS_DENSE_MAX {
        dense_top(&double_centred(dist, n), k)
    } else {
        top_eigenpairs(&CentredOp::new(dist, n), k)
    };
    for (c, &lambda) in vals.iter().enumerate().take(k) {
        if lambda.is_nan() || lambda <= 0.0 || lambda.is_infinite() {
            continue;
        }
        let col = vecs.column(c);
        // Deterministic sign: the component of largest magnitude (first one on ties) is positive.
        let mut big = 0.0f64;
        let mut sign = 1.0;
        for &v in col.iter() {
            if v.abs() > big {
                big = v.abs();
                sign = if v < 0.0 { -1.0 } else { 1.0 };
            }
        }
        let s = sign * lambda.sqrt();
        for (i, &v) in col.iter().enumerate() {
            out[i * dim + c] = s * v;
        }
    }
    out
}

/// The Euclidean distances (n x n row-major) of the classical MDS of `dist` in `rank`
/// dimensions: the nearest Euclidean distances of that rank to D in the strain sense, which drops
/// D's non-Euclidean part (the negative eigenvalues of B) and its smallest components. An exactly
/// Euclidean D of rank <= `rank` comes back unchanged (up to rounding). Degenerate input as
/// [`classical_mds`] (zero coordinates, so zero distances).
///
/// This is what CCA reduces in the pipeline: CCA (Demartines & Hérault) reduces points of an
/// input space, and a learned rho~ is far from Euclidean (on the reference agents about half the
/// eigenvalues of B are negative, the most negative one a tenth of the largest), so it is given
/// coordinates of a dimension above the output first.
pub fn mds_distances(dist: &[f64], n: usize, rank: usize) -> Vec<f64> {
    distance_matrix(&classical_mds(dist, n, rank), n, rank)
}

/// B = -1/2 J D² J as an n x n matrix (symmetric, so storage order does not matter), for the
/// small dense case; an asymmetric D is symmetrised (mean of D²_ij and D²_ji).
fn double_centred(dist: &[f64], n: usize) -> DMatrix<f64> {
    let far = dist.iter().copied().filter(|d| d.is_finite()).fold(0.0f64, |m, d| m.max(d.abs()));
    let sq = |d: f64| {
        let d = if d.is_finite() { d } else { far };
        d * d
    };
    let mut b = vec![0.0; n * n];
    // Symmetrised squares, tile by tile so both reads stay in cache.
    const TILE: usize = 64;
    for ib in (0..n).step_by(TILE) {
        for jb in (ib..n).step_by(TILE) {
            for i in ib..(ib + TILE).min(n) {
                let j0 = if ib == jb { i + 1 } else { jb };
                for j in j0..(jb + TILE).min(n) {
                    let s = 0.5 * (sq(dist[i * n + j]) + sq(dist[j * n + i]));
                    b[i * n + j] = s;
                    b[j * n + i] = s;
                }
            }
        }
    }
    let inv_n = 1.0 / n as f64;
    let means: Vec<f64> = b.chunks_exact(n).map(|r| r.iter().sum::<f64>() * inv_n).collect();
    let grand = means.iter().sum::<f64>() * inv_n;
    for (row, &ri) in b.chunks_exact_mut(n).zip(&means) {
        for (x, &rj) in row.iter_mut().zip(&means) {
            *x = -0.5 * (*x - ri - rj + grand);
        }
    }
    DMatrix::from_vec(n, n, b)
}

/// A symmetric n x n operator, applied to a block of column vectors.
trait SymOp {
    fn size(&self) -> usize;
    /// z = A q (both n x p).
    fn apply(&self, q: &DMatrix<f64>, z: &mut DMatrix<f64>);
}

impl SymOp for DMatrix<f64> {
    fn size(&self) -> usize {
        self.nrows()
    }
    fn apply(&self, q: &DMatrix<f64>, z: &mut DMatrix<f64>) {
        self.mul_to(q, z);
    }
}

/// B = -1/2 J D² J applied straight from the distance matrix, never formed.
struct CentredOp<'a> {
    dist: &'a [f64],
    n: usize,
    /// Stand-in for non-finite distances: the largest finite one.
    far: f64,
    /// Row means of D², and their mean.
    row_means: Vec<f64>,
    grand: f64,
}

impl<'a> CentredOp<'a> {
    fn new(dist: &'a [f64], n: usize) -> CentredOp<'a> {
        let mut row_far = vec![0.0f64; n];
        par_rows(&mut row_far, 1, n * n, |first, out| {
            for (r, o) in out.iter_mut().enumerate() {
                let row = &dist[(first + r) * n..(first + r + 1) * n];
                *o = row.iter().filter(|d| d.is_finite()).fold(0.0f64, |m, d| m.max(d.abs()));
            }
        });
        let far = row_far.iter().fold(0.0f64, |m, &d| m.max(d));
        let mut row_means = vec![0.0; n];
        par_rows(&mut row_means, 1, n * n, |first, out| {
            for (r, o) in out.iter_mut().enumerate() {
                let row = &dist[(first + r) * n..(first + r + 1) * n];
                let s: f64 = row.iter().map(|&d| if d.is_finite() { d * d } else { far * far }).sum();
                *o = s / n as f64;
            }
        });
        let grand = row_means.iter().sum::<f64>() / n as f64;
        CentredOp { dist, n, far, row_means, grand }
    }
}

impl SymOp for CentredOp<'_> {
    fn size(&self) -> usize {
        self.n
    }

    fn apply(&self, q: &DMatrix<f64>, z: &mut DMatrix<f64>) {
        let (n, p) = (self.n, q.ncols());
        // Row-major copy of q: the transpose's column-major storage.
        let qt = q.transpose();
        let x = qt.as_slice();
        let mut y = vec![0.0; n * p];
        match p {
            4 => sq_dist_product::<4>(self.dist, n, self.far, x, &mut y),
            8 => sq_dist_product::<8>(self.dist, n, self.far, x, &mut y),
            12 => sq_dist_product::<12>(self.dist, n, self.far, x, &mut y),
            16 => sq_dist_product::<16>(self.dist, n, self.far, x, &mut y),
            20 => sq_dist_product::<20>(self.dist, n, self.far, x, &mut y),
            _ => sq_dist_product_dyn(self.dist, n, p, self.far, x, &mut y),
        }
        // Centring: B x = -1/2 (D² x - r (1ᵀx) - 1 (rᵀx) + g 1 (1ᵀx)).
        let mut ones_x = vec![0.0; p];
        let mut r_x = vec![0.0; p];
        for (xi, &ri) in x.chunks_exact(p).zip(&self.row_means) {
            for c in 0..p {
                ones_x[c] += xi[c];
                r_x[c] += ri * xi[c];
            }
        }
        for (i, (yi, &ri)) in y.chunks_exact(p).zip(&self.row_means).enumerate() {
            for c in 0..p {
                z[(i, c)] = -0.5 * (yi[c] - ri * ones_x[c] - r_x[c] + self.grand * ones_x[c]);
            }
        }
    }
}

/// y = D² x for x, y n x P row-major (P a compile-time block width, so the P accumulators stay
/// in registers); rows on up to two threads.
fn sq_dist_product<const P: usize>(dist: &[f64], n: usize, far: f64, x: &[f64], y: &mut [f64]) {
    par_rows(y, P, n * n * P, |first, rows| {
        for (r, out) in rows.chunks_exact_mut(P).enumerate() {
            let i = first + r;
            let mut acc = [0.0; P];
            for (&d, xj) in dist[i * n..(i + 1) * n].iter().zip(x.chunks_exact(P)) {
                let d = if d.is_finite() { d } else { far };
                let w = d * d;
                for c in 0..P {
                    acc[c] += w * xj[c];
                }
            }
            out.copy_from_slice(&acc);
        }
    });
}

fn sq_dist_product_dyn(dist: &[f64], n: usize, p: usize, far: f64, x: &[f64], y: &mut [f64]) {
    par_rows(y, p, n * n * p, |first, rows| {
        for (r, out) in rows.chunks_exact_mut(p).enumerate() {
            let i = first + r;
            for (&d, xj) in dist[i * n..(i + 1) * n].iter().zip(x.chunks_exact(p)) {
                let d = if d.is_finite() { d } else { far };
                let w = d * d;
                for (o, v) in out.iter_mut().zip(xj) {
                    *o += w * v;
                }
            }
        }
    });
}

/// The k algebraically largest eigenpairs of the symmetric operator `op` by subspace iteration,
/// eigenvalues descending, the eigenvectors as the columns of an n x k matrix.
fn top_eigenpairs<O: SymOp>(op: &O, k: usize) -> (Vec<f64>, DMatrix<f64>) {
    let n = op.size();
    let k = k.min(n);
    let p = (2 * k + 6).next_multiple_of(4).min(n);
    let first = subspace_iteration(op, k, p, 0.0);
    let positives = first.vals.iter().filter(|&&v| v > 0.0).count();
    if positives < k && first.min_ritz < -1e-9 * first.max_abs {
        // Negative eigenvalues at least as large in magnitude filled the block: shift them away.
        let shift = -first.min_ritz;
        let second = subspace_iteration(op, k, p, shift);
        return (second.vals, second.vecs);
    }
    (first.vals, first.vecs)
}

fn dense_top(b: &DMatrix<f64>, k: usize) -> (Vec<f64>, DMatrix<f64>) {
    let n = b.nrows();
    let Some(eig) = SymmetricEigen::try_new(b.clone(), f64::EPSILON, 100_000) else {
        return (vec![0.0; k], DMatrix::zeros(n, k));
    };
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &c| eig.eigenvalues[c].total_cmp(&eig.eigenvalues[a]).then(a.cmp(&c)));
    let vals = order[..k].iter().map(|&c| eig.eigenvalues[c]).collect();
    let vecs = DMatrix::from_fn(n, k, |i, c| eig.eigenvectors[(i, order[c])]);
    (vals, vecs)
}

struct Subspace {
    /// Top k Ritz values of B (shift removed), descending.
    vals: Vec<f64>,
    vecs: DMatrix<f64>,
    /// Smallest Ritz value of B in the block, and the largest magnitude.
    min_ritz: f64,
    max_abs: f64,
}

/// Block power iteration on B + shift I with Rayleigh-Ritz, block of p columns, wanting the k
/// algebraically largest pairs.
fn subspace_iteration<O: SymOp>(op: &O, k: usize, p: usize, shift: f64) -> Subspace {
    let n = op.size();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(MDS_START_SEED);
    let start = DMatrix::from_fn(n, p, |_, _| rng.random::<f64>() - 0.5);
    let mut q = QR::new(start).q();
    let mut z = DMatrix::zeros(n, p);
    let mut result = Subspace { vals: vec![0.0; k], vecs: DMatrix::zeros(n, k), min_ritz: 0.0, max_abs: 0.0 };
    for it in 0..MDS_MAX_ITER {
        op.apply(&q, &mut z);
        if shift != 0.0 {
            for (zv, qv) in z.iter_mut().zip(q.iter()) {
                *zv += shift * qv;
            }
        }
        let mut h = q.tr_mul(&z);
        let ht = h.transpose();
        h += ht;
        h *= 0.5;
        let Some(eig) = SymmetricEigen::try_new(h, f64::EPSILON, 100_000) else {
            break;
        };
        let mut order: Vec<usize> = (0..p).collect();
        order.sort_by(|&a, &c| eig.eigenvalues[c].total_cmp(&eig.eigenvalues[a]).then(a.cmp(&c)));
        let w = DMatrix::from_fn(p, k, |r, c| eig.eigenvectors[(r, order[c])]);
        let theta: Vec<f64> = order[..k].iter().map(|&c| eig.eigenvalues[c]).collect();
        let ritz_vecs = &q * &w;
        let bw = &z * &w;
        let max_abs = eig.eigenvalues.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let converged = (0..k).all(|c| {
            let r = bw.column(c) - ritz_vecs.column(c) * theta[c];
            r.norm() <= MDS_TOL * max_abs
        });
        result = Subspace {
            vals: theta.iter().map(|t| t - shift).collect(),
            vecs: ritz_vecs,
            min_ritz: eig.eigenvalues.iter().fold(f64::INFINITY, |m, &v| m.min(v)) - shift,
            max_abs,
        };
        if converged || it + 1 == MDS_MAX_ITER || !max_abs.is_finite() {
            break;
        }
        q = QR::new(z.clone()).q();
    }
    result
}

// ---------------------------------------------------------------------------------------------
// Curvilinear Component Analysis
// ---------------------------------------------------------------------------------------------

/// Learning rate at the first and at the last step.
const CCA_ALPHA_START: f64 = 0.5;
const CCA_ALPHA_END: f64 = 0.01;
/// The neighbourhood radius ends at this quantile of the input distances.
const CCA_LAMBDA_END_QUANTILE: f64 = 0.05;

/// Curvilinear Component Analysis (Demartines & Hérault 1997) of `dist` into `dim` dimensions,
/// starting from `init` (n x dim, e.g. the MDS result). Returns n x dim row-major.
///
/// Per epoch every point i is visited once in a seeded random order and every other point j is
/// moved: `y_j += α (D_ij - d_ij) / d_ij · F(d_ij, λ) · (y_j - y_i)` with d the current output
/// distance and the step neighbourhood F = 1 if d <= λ else 0. α decays exponentially from 0.5 to
/// 0.01 and λ from max(D) to the 5 % quantile of D over all the steps. Deterministic for a seed.
///
/// Coincident output points and non-finite input distances exert no force. An `init` of the
/// wrong length or with non-finite values is replaced by [`classical_mds`]; `epochs == 0`, n < 2 or an all-zero D return the
/// start unchanged; a wrongly sized `dist` returns `init` (or zeros).
pub fn cca(dist: &[f64], n: usize, dim: usize, init: &[f64], epochs: usize, seed: u64) -> Vec<f64> {
    if dist.len() != n * n {
        return if init.len() == n * dim { init.to_vec() } else { vec![0.0; n * dim] };
    }
    let mut y = if init.len() == n * dim && init.iter().all(|v| v.is_finite()) {
        init.to_vec()
    } else {
        classical_mds(dist, n, dim)
    };
    if n < 2 || dim == 0 || epochs == 0 {
        return y;
    }
    let Some((lambda_start, lambda_end)) = cca_radii(dist, n) else {
        return y;
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let sched = Schedule::new(epochs * n, lambda_start, lambda_end);
    match dim {
        1 => cca_fixed::<1>(dist, n, &mut y, epochs, &sched, &mut rng),
        2 => cca_fixed::<2>(dist, n, &mut y, epochs, &sched, &mut rng),
        3 => cca_fixed::<3>(dist, n, &mut y, epochs, &sched, &mut rng),
        4 => cca_fixed::<4>(dist, n, &mut y, epochs, &sched, &mut rng),
        6 => cca_fixed::<6>(dist, n, &mut y, epochs, &sched, &mut rng),
        _ => cca_dyn(dist, n, dim, &mut y, epochs, &sched, &mut rng),
    }
    y
}

/// λ's start (max finite D) and end (a small quantile of D), or None if D has no positive entry.
fn cca_radii(dist: &[f64], n: usize) -> Option<(f64, f64)> {
    let max = dist.iter().copied().filter(|d| d.is_finite()).fold(0.0f64, f64::max);
    if max <= 0.0 {
        return None;
    }
    // A deterministic strided sample of the upper triangle is plenty for a quantile.
    const SAMPLE: usize = 200_000;
    let pairs = n * (n - 1) / 2;
    let stride = pairs.div_ceil(SAMPLE).max(1);
    let mut sample = Vec::with_capacity(pairs.min(SAMPLE) + 1);
    let mut skip = 0usize;
    for i in 0..n {
        for &d in &dist[i * n + i + 1..(i + 1) * n] {
            if skip == 0 {
                skip = stride;
                if d.is_finite() && d >= 0.0 {
                    sample.push(d);
                }
            }
            skip -= 1;
        }
    }
    let mut end = 0.0;
    if !sample.is_empty() {
        let q = ((sample.len() - 1) as f64 * CCA_LAMBDA_END_QUANTILE).round() as usize;
        let (_, v, _) = sample.select_nth_unstable_by(q, f64::total_cmp);
        end = *v;
    }
    if end <= 0.0 || end > max {
        end = max * 1e-2;
    }
    Some((max, end))
}

/// Exponential decay of α and λ over `steps` visits.
struct Schedule {
    steps: usize,
    lambda_start: f64,
    lambda_end: f64,
}

impl Schedule {
    fn new(steps: usize, lambda_start: f64, lambda_end: f64) -> Schedule {
        Schedule { steps, lambda_start, lambda_end }
    }

    /// (α, λ²) at visit `s`.
    fn at(&self, s: usize) -> (f64, f64) {
        let t = if self.steps > 1 { s as f64 / (self.steps - 1) as f64 } else { 0.0 };
        let alpha = CCA_ALPHA_START * (CCA_ALPHA_END / CCA_ALPHA_START).powf(t);
        let lambda = self.lambda_start * (self.lambda_end / self.lambda_start).powf(t);
        (alpha, lambda * lambda)
    }
}

fn cca_fixed<const D: usize>(
    dist: &[f64],
    n: usize,
    flat: &mut [f64],
    epochs: usize,
    sched: &Schedule,
    rng: &mut Xoshiro256PlusPlus,
) {
    let mut y: Vec<[f64; D]> = flat
        .chunks_exact(D)
        .map(|c| {
            let mut a = [0.0; D];
            a.copy_from_slice(c);
            a
        })
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    let mut step = 0;
    for _ in 0..epochs {
        order.shuffle(rng);
        for &i in &order {
            let (alpha, lambda2) = sched.at(step);
            step += 1;
            let yi = y[i];
            let row = &dist[i * n..(i + 1) * n];
            for (yj, &dij) in y.iter_mut().zip(row) {
                let mut diff = [0.0; D];
                let mut s = 0.0;
                for c in 0..D {
                    diff[c] = yj[c] - yi[c];
                    s += diff[c] * diff[c];
                }
                // Also skips j == i (s == 0), coincident points and NaN/inf D.
                if s > lambda2 || s == 0.0 || !dij.is_finite() {
                    continue;
                }
                let d = s.sqrt();
                let g = alpha * (dij - d) / d;
                for c in 0..D {
                    yj[c] += g * diff[c];
                }
            }
        }
    }
    for (dst, src) in flat.chunks_exact_mut(D).zip(&y) {
        dst.copy_from_slice(src);
    }
}

fn cca_dyn(
    dist: &[f64],
    n: usize,
    dim: usize,
    y: &mut [f64],
    epochs: usize,
    sched: &Schedule,
    rng: &mut Xoshiro256PlusPlus,
) {
    let mut order: Vec<usize> = (0..n).collect();
    let mut yi = vec![0.0; dim];
    let mut diff = vec![0.0; dim];
    let mut step = 0;
    for _ in 0..epochs {
        order.shuffle(rng);
        for &i in &order {
            let (alpha, lambda2) = sched.at(step);
            step += 1;
            yi.copy_from_slice(&y[i * dim..(i + 1) * dim]);
            let row = &dist[i * n..(i + 1) * n];
            for (yj, &dij) in y.chunks_exact_mut(dim).zip(row) {
                let mut s = 0.0;
                for ((e, a), b) in diff.iter_mut().zip(yj.iter()).zip(&yi) {
                    *e = a - b;
                    s += *e * *e;
                }
                if s > lambda2 || s == 0.0 || !dij.is_finite() {
                    continue;
                }
                let d = s.sqrt();
                let g = alpha * (dij - d) / d;
                for (a, e) in yj.iter_mut().zip(&diff) {
                    *a += g * e;
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Similarity alignment
// ---------------------------------------------------------------------------------------------

/// Result of a similarity alignment source -> target: `aligned_i = scale * rotation * source_i +
/// translation`.
#[derive(Debug, Clone, PartialEq)]
pub struct Alignment {
    pub scale: f64,
    /// dim x dim row-major; its determinant is -1 when a mirror was allowed and fitted better.
    pub rotation: Vec<f64>,
    /// dim
    pub translation: Vec<f64>,
    pub mirrored: bool,
    /// RMS over points of |aligned_i - target_i|
    pub residual_rms: f64,
    /// source mapped into the target frame, n*dim
    pub aligned: Vec<f64>,
}

impl Alignment {
    /// The identity map of `source` onto `target` (residual infinite if the lengths are wrong).
    fn identity(source: &[f64], target: &[f64], n: usize, dim: usize) -> Alignment {
        let mut rotation = vec![0.0; dim * dim];
        for c in 0..dim {
            rotation[c * dim + c] = 1.0;
        }
        let ok = source.len() >= n * dim && target.len() >= n * dim;
        let aligned = if ok { source[..n * dim].to_vec() } else { vec![0.0; n * dim] };
        let residual_rms = if !ok { f64::INFINITY } else { rms_residual(&aligned, &target[..n * dim], n) };
        Alignment { scale: 1.0, rotation, translation: vec![0.0; dim], mirrored: false, residual_rms, aligned }
    }

    /// Maps further points (m x dim row-major) with this alignment.
    pub fn apply(&self, points: &[f64]) -> Vec<f64> {
        let dim = self.translation.len();
        if dim == 0 {
            return Vec::new();
        }
        let mut out = vec![0.0; points.len() - points.len() % dim];
        if self.rotation.len() != dim * dim {
            return out;
        }
        for (o, p) in out.chunks_exact_mut(dim).zip(points.chunks_exact(dim)) {
            for (r, (oc, tc)) in o.iter_mut().zip(&self.translation).enumerate() {
                let rot = &self.rotation[r * dim..(r + 1) * dim];
                *oc = self.scale * rot.iter().zip(p).map(|(a, b)| a * b).sum::<f64>() + tc;
            }
        }
        out
    }
}

fn rms_residual(a: &[f64], b: &[f64], n: usize) -> f64 {
    if n == 0 {
        return 0.0;
    }
    let s: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    (s / n as f64).sqrt()
}

/// Umeyama's least-squares similarity (rotation, uniform scale, translation) mapping `source`
/// onto `target` (both n x dim row-major), for any dim (in 3-D it is Horn's quaternion
/// solution). With `allow_mirror` the better of the proper (det +1) and the improper (det -1)
/// solutions is returned (the proper one on a tie), since CCA may return a mirror image.
///
/// Degenerate input: n == 0 or dim == 0 gives the identity; a source collapsed to one point gives
/// scale 1, identity rotation and the centroid shift; wrong lengths give the identity with an
/// infinite residual.
pub fn align_similarity(source: &[f64], target: &[f64], n: usize, dim: usize, allow_mirror: bool) -> Alignment {
    if n == 0 || dim == 0 || source.len() < n * dim || target.len() < n * dim {
        return Alignment::identity(source, target, n, dim);
    }
    let src = &source[..n * dim];
    let tgt = &target[..n * dim];
    let inv_n = 1.0 / n as f64;
    let mut mx = vec![0.0; dim];
    let mut my = vec![0.0; dim];
    for (x, y) in src.chunks_exact(dim).zip(tgt.chunks_exact(dim)) {
        for c in 0..dim {
            mx[c] += x[c];
            my[c] += y[c];
        }
    }
    mx.iter_mut().chain(my.iter_mut()).for_each(|v| *v *= inv_n);
    // Σ = 1/n Σ_i (y_i - my)(x_i - mx)^T, and the source variance.
    let mut cov = DMatrix::<f64>::zeros(dim, dim);
    let mut var_x = 0.0;
    for (x, y) in src.chunks_exact(dim).zip(tgt.chunks_exact(dim)) {
        for r in 0..dim {
            let yr = y[r] - my[r];
            for c in 0..dim {
                cov[(r, c)] += yr * (x[c] - mx[c]);
            }
            var_x += (x[r] - mx[r]) * (x[r] - mx[r]);
        }
    }
    cov *= inv_n;
    var_x *= inv_n;

    let build = |rot: &DMatrix<f64>, scale: f64| -> Alignment {
        let mut rotation = vec![0.0; dim * dim];
        for r in 0..dim {
            for c in 0..dim {
                rotation[r * dim + c] = rot[(r, c)];
            }
        }
        let mut translation = my.clone();
        for r in 0..dim {
            for c in 0..dim {
                translation[r] -= scale * rotation[r * dim + c] * mx[c];
            }
        }
        let mut a = Alignment { scale, rotation, translation, mirrored: false, residual_rms: 0.0, aligned: Vec::new() };
        a.aligned = a.apply(src);
        a.residual_rms = rms_residual(&a.aligned, tgt, n);
        a.mirrored = rot.determinant() < 0.0;
        a
    };

    let identity = DMatrix::<f64>::identity(dim, dim);
    if var_x.is_nan() || var_x <= 0.0 || var_x.is_infinite() {
        return build(&identity, 1.0);
    }
    let Some(svd) = SVD::try_new(cov, true, true, f64::EPSILON, 10_000) else {
        return build(&identity, 1.0);
    };
    let (Some(u), Some(vt)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return build(&identity, 1.0);
    };
    let sv = &svd.singular_values;
    let uvt = u * vt;
    let sum_sv: f64 = sv.iter().sum();
    if uvt.determinant() >= 0.0 {
        return build(&uvt, sum_sv / var_x);
    }
    // det(U V^T) = -1: the proper solution flips the axis of the smallest singular value.
    let mut smallest = 0;
    for c in 1..dim {
        if sv[c] < sv[smallest] {
            smallest = c;
        }
    }
    let mut u_flip = u.clone();
    u_flip.column_mut(smallest).neg_mut();
    let proper = build(&(&u_flip * vt), (sum_sv - 2.0 * sv[smallest]) / var_x);
    if !allow_mirror {
        return proper;
    }
    let improper = build(&uvt, sum_sv / var_x);
    let tie = 1e-12 * (proper.residual_rms.abs() + 1e-300);
    if improper.residual_rms < proper.residual_rms - tie {
        improper
    } else {
        proper
    }
}

/// Rounds of the order/alignment alternation in [`align_unordered_pairs`].
const PAIR_ROUNDS: usize = 20;

/// Two fingertips: `target` rows are (x1,y1,z1,x2,y2,z2) with the two tips unordered. Aligns the
/// 6-D `source` to it, choosing per row the tip order that fits best: alternate (align; re-choose
/// each row's order by the smaller residual, keeping it on a tie) until no row changes or 20
/// rounds. Returns the alignment against the re-ordered target, and the chosen order per row
/// (false = as given, true = swapped).
///
/// The alternation only finds a local optimum, so it is run from three starts and the best end
/// is kept: every row as given, an order propagated along a minimum spanning tree of the source
/// (each row takes the order that puts its target next to its tree parent's, which is what any
/// continuous map from the source must do), and that order with every row swapped (the tree
/// fixes the orders only up to a global swap). O(n²) for the tree, O(n) per round.
///
/// Fits equal up to rounding go to the order with fewer swapped rows: with `allow_mirror` a
/// global swap of the tips is itself an improper 6-D isometry, so an order and its complement
/// then fit equally well. Wrong lengths give the identity alignment with an infinite residual and
/// no swaps.
pub fn align_unordered_pairs(source: &[f64], target: &[f64], n: usize, allow_mirror: bool) -> (Alignment, Vec<bool>) {
    const DIM: usize = 6;
    if n == 0 || source.len() < n * DIM || target.len() < n * DIM {
        return (Alignment::identity(source, target, n, DIM), vec![false; n]);
    }
    let src = &source[..n * DIM];
    let tgt = &target[..n * DIM];
    let as_given = vec![false; n];
    let first = alternate_orders(src, tgt, n, allow_mirror, as_given);
    // The tree fixes the orders only up to a global swap of the tips, which in 6-D is an
    // improper map (three coordinate transpositions): try both.
    let tree = tree_orders(src, tgt, n);
    let flipped: Vec<bool> = tree.iter().map(|&o| !o).collect();
    // Equal fits (up to rounding) are decided for the fewer swapped rows: with a mirror allowed,
    // an order and its complement fit equally well.
    let tol = 1e-10 * spread(tgt, n, DIM);
    let swaps = |o: &[bool]| o.iter().filter(|&&s| s).count();
    let mut best = first;
    for start in [tree, flipped] {
        if start == best.1 {
            continue;
        }
        let other = alternate_orders(src, tgt, n, allow_mirror, start);
        let (r_other, r_best) = (other.0.residual_rms, best.0.residual_rms);
        if r_other < r_best - tol || (r_other <= r_best + tol && swaps(&other.1) < swaps(&best.1)) {
            best = other;
        }
    }
    best
}

/// RMS distance of the points from their centroid.
fn spread(points: &[f64], n: usize, dim: usize) -> f64 {
    if n == 0 || dim == 0 {
        return 0.0;
    }
    let mut mean = vec![0.0; dim];
    for p in points.chunks_exact(dim) {
        mean.iter_mut().zip(p).for_each(|(m, v)| *m += v / n as f64);
    }
    let s: f64 =
        points.chunks_exact(dim).map(|p| p.iter().zip(&mean).map(|(v, m)| (v - m) * (v - m)).sum::<f64>()).sum();
    (s / n as f64).sqrt()
}

fn row6(row: &[f64]) -> [f64; 6] {
    [row[0], row[1], row[2], row[3], row[4], row[5]]
}

fn swapped_row(row: &[f64]) -> [f64; 6] {
    [row[3], row[4], row[5], row[0], row[1], row[2]]
}

fn reorder(tgt: &[f64], orders: &[bool]) -> Vec<f64> {
    let mut out = tgt.to_vec();
    for (row, &s) in out.chunks_exact_mut(6).zip(orders) {
        if s {
            let sw = swapped_row(row);
            row.copy_from_slice(&sw);
        }
    }
    out
}

fn alternate_orders(
    src: &[f64],
    tgt: &[f64],
    n: usize,
    allow_mirror: bool,
    mut orders: Vec<bool>,
) -> (Alignment, Vec<bool>) {
    let mut al = align_similarity(src, &reorder(tgt, &orders), n, 6, allow_mirror);
    for _ in 0..PAIR_ROUNDS {
        let mut changed = false;
        for ((o, a), t) in orders.iter_mut().zip(al.aligned.chunks_exact(6)).zip(tgt.chunks_exact(6)) {
            let sw = swapped_row(t);
            let given: f64 = a.iter().zip(t).map(|(x, y)| (x - y) * (x - y)).sum();
            let swap: f64 = a.iter().zip(&sw).map(|(x, y)| (x - y) * (x - y)).sum();
            let want = if swap < given {
                true
            } else if given < swap {
                false
            } else {
                *o
            };
            if want != *o {
                *o = want;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        al = align_similarity(src, &reorder(tgt, &orders), n, 6, allow_mirror);
    }
    (al, orders)
}

/// Tip orders propagated along a minimum spanning tree of the source points (Prim, O(n²)).
fn tree_orders(src: &[f64], tgt: &[f64], n: usize) -> Vec<bool> {
    let mut orders = vec![false; n];
    let mut in_tree = vec![false; n];
    let mut best = vec![f64::INFINITY; n];
    let mut parent = vec![0usize; n];
    let sq = |a: &[f64], b: &[f64]| -> f64 { a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum() };
    let mut current = 0;
    in_tree[0] = true;
    for _ in 1..n {
        let pc = &src[current * 6..current * 6 + 6];
        let mut next = usize::MAX;
        let mut next_d = f64::INFINITY;
        for j in 0..n {
            if in_tree[j] {
                continue;
            }
            let d = sq(pc, &src[j * 6..j * 6 + 6]);
            if d < best[j] {
                best[j] = d;
                parent[j] = current;
            }
            if next == usize::MAX || best[j] < next_d {
                next = j;
                next_d = best[j];
            }
        }
        if next == usize::MAX {
            break;
        }
        in_tree[next] = true;
        let par = parent[next];
        let tp = &tgt[par * 6..par * 6 + 6];
        let tp = if orders[par] { swapped_row(tp) } else { row6(tp) };
        let t = &tgt[next * 6..next * 6 + 6];
        orders[next] = sq(&swapped_row(t), &tp) < sq(t, &tp);
        current = next;
    }
    orders
}

// ---------------------------------------------------------------------------------------------
// Trustworthiness and continuity
// ---------------------------------------------------------------------------------------------

/// Distances ordered with NaN as +infinity.
#[inline(always)]
fn key(d: f64) -> f64 {
    if d.is_nan() {
        f64::INFINITY
    } else {
        d
    }
}

/// The k nearest of point `i` in `row` (excluding i itself), by (distance, index), into `out`.
fn knn_into(row: &[f64], i: usize, k: usize, out: &mut Vec<(f64, usize)>) {
    out.clear();
    if k == 0 {
        return;
    }
    for (j, &d) in row.iter().enumerate() {
        if j == i {
            continue;
        }
        let d = key(d);
        if out.len() < k {
            // j exceeds every index already kept, so it goes after its equals.
            let pos = out.partition_point(|e| e.0 <= d);
            out.insert(pos, (d, j));
        } else if d < out[k - 1].0 {
            out.pop();
            let pos = out.partition_point(|e| e.0 <= d);
            out.insert(pos, (d, j));
        }
    }
}

/// Rank (nearest = 1) of j among i's neighbours in `row`, ties by index.
fn rank_of(row: &[f64], i: usize, j: usize) -> usize {
    let kj = key(row[j]);
    let mut c = 0usize;
    for &v in &row[..j] {
        c += (key(v) <= kj) as usize;
    }
    for &v in &row[j + 1..] {
        c += (key(v) < kj) as usize;
    }
    // i itself is not a neighbour.
    let vi = key(row[i]);
    if vi < kj || (vi == kj && i < j) {
        c -= 1;
    }
    c + 1
}

/// The usable k (the rank formula needs the k farthest disjoint from the k nearest), 0 if none.
fn effective_k(n: usize, k: usize) -> usize {
    if n < 3 {
        0
    } else {
        k.min((n - 1) / 2)
    }
}

/// Σ_i Σ_{j ∈ kNN_nbr(i) \ kNN_rank(i)} (r_rank(i,j) - k), as an exact integer.
fn rank_penalty(nbr: &[f64], rank: &[f64], n: usize, k: usize) -> u64 {
    let mut per_point = vec![0u64; n];
    par_rows(&mut per_point, 1, n * n * 3, |first, out| {
        let mut a = Vec::with_capacity(k + 1);
        let mut b = Vec::with_capacity(k + 1);
        for (r, o) in out.iter_mut().enumerate() {
            let i = first + r;
            let nrow = &nbr[i * n..(i + 1) * n];
            let rrow = &rank[i * n..(i + 1) * n];
            knn_into(nrow, i, k, &mut a);
            knn_into(rrow, i, k, &mut b);
            let mut s = 0u64;
            for &(_, j) in &a {
                if !b.iter().any(|e| e.1 == j) {
                    // Not among the k nearest, so its rank is above k.
                    s += rank_of(rrow, i, j).saturating_sub(k) as u64;
                }
            }
            *o = s;
        }
    });
    per_point.iter().sum()
}

fn rank_quality(nbr: &[f64], rank: &[f64], n: usize, k: usize) -> f64 {
    let k = effective_k(n, k);
    if k == 0 || nbr.len() != n * n || rank.len() != n * n {
        return 1.0;
    }
    let total = rank_penalty(nbr, rank, n, k) as f64;
    let (nf, kf) = (n as f64, k as f64);
    1.0 - 2.0 / (nf * kf * (2.0 * nf - 3.0 * kf - 1.0)) * total
}

/// Trustworthiness (Venna & Kaski 2001) of an embedding with k neighbours:
/// T = 1 - 2/(n k (2n - 3k - 1)) Σ_i Σ_{j ∈ U_k(i)} (r(i,j) - k), U_k(i) the k nearest of i in
/// the embedding that are not among its k nearest in the original space, r(i,j) the rank of j
/// among i's neighbours in the original space (nearest = 1). `original` and `embedded` are n x n
/// distance matrices; ties are broken by index, NaN counts as infinitely far.
///
/// k is clamped to (n - 1) / 2, the largest k the normalisation holds for; with no usable k
/// (n < 3, k == 0) or wrongly sized matrices the result is 1. Per point: two O(n) k-nearest
/// scans and one O(n) rank count per intruder, on up to two threads; exact integer sums, so the
/// result is deterministic.
pub fn trustworthiness(original: &[f64], embedded: &[f64], n: usize, k: usize) -> f64 {
    rank_quality(embedded, original, n, k)
}

/// Continuity: [`trustworthiness`] with the roles of the two spaces swapped (original neighbours
/// missing from the embedding, ranked in the embedding).
pub fn continuity(original: &[f64], embedded: &[f64], n: usize, k: usize) -> f64 {
    rank_quality(original, embedded, n, k)
}

// ---------------------------------------------------------------------------------------------
// Intrinsic dimension
// ---------------------------------------------------------------------------------------------

/// Fraction of the largest μ discarded by TwoNN.
const TWONN_DISCARD: f64 = 0.1;

/// Intrinsic dimension by TwoNN (Facco et al. 2017) from an n x n distance matrix.
///
/// μ_i = r2/r1 with r1 <= r2 the distances to i's two nearest neighbours (points with r1 == 0
/// or a non-finite r2 are skipped). The μ are sorted, the largest 10 % discarded, and d is
/// Facco's least-squares slope through the origin of -ln(1 - F(μ)) against ln μ, with the
/// empirical F(μ_(i)) = i / N over all N usable points (unlike the plain MLE N'/Σ ln μ this is not
/// biased by the discarding). Returns 0 when it is undefined: n < 3, fewer than 2 usable points,
/// or every kept μ equal to 1.
/// Correlation dimension (Grassberger & Procaccia) from a distance matrix: the slope of
/// log C(r) against log r, C(r) the fraction of pairs closer than r, between the radii at which
/// C = `low` and C = `high` (e.g. 1% and 10%). Unlike TwoNN it does not assume locally
/// Poisson-distributed points, so it suits farthest-point targets, which are evenly spaced (TwoNN
/// sees r2/r1 ≈ 1 there and overestimates the dimension). 0 when undefined.
pub fn correlation_dimension(dist: &[f64], n: usize, low: f64, high: f64) -> f64 {
    if n < 3 || dist.len() != n * n || !(0.0 < low && low < high && high < 1.0) {
        return 0.0;
    }
    let mut pairs: Vec<f64> = Vec::with_capacity(n * (n - 1) / 2);
    for i in 0..n {
        for j in i + 1..n {
            let d = dist[i * n + j];
            if d.is_finite() && d >= 0.0 {
                pairs.push(d);
            }
        }
    }
    if pairs.len() < 10 {
        return 0.0;
    }
    let at = |q: f64, pairs: &mut Vec<f64>| {
        let k = ((pairs.len() as f64 * q) as usize).min(pairs.len() - 1);
        *pairs.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
    };
    let r_low = at(low, &mut pairs);
    let r_high = at(high, &mut pairs);
    if !(r_low > 0.0 && r_high > r_low) {
        return 0.0;
    }
    (high / low).ln() / (r_high / r_low).ln()
}

pub fn twonn_dimension(dist: &[f64], n: usize) -> f64 {
    if n < 3 || dist.len() != n * n {
        return 0.0;
    }
    let mut mu: Vec<f64> = Vec::with_capacity(n);
    for (i, row) in dist.chunks_exact(n).enumerate() {
        let (mut r1, mut r2) = (f64::INFINITY, f64::INFINITY);
        for (j, &d) in row.iter().enumerate() {
            if j == i || d.is_nan() || d < 0.0 {
                continue;
            }
            if d < r1 {
                r2 = r1;
                r1 = d;
            } else if d < r2 {
                r2 = d;
            }
        }
        if r1 > 0.0 && r2.is_finite() {
            mu.push(r2 / r1);
        }
    }
    twonn_fit(&mut mu)
}

/// Facco's fit of d to the ratios μ (sorted in place): slope through the origin of
/// -ln(1 - i/N) against ln μ_(i) over the smallest 90 %.
fn twonn_fit(mu: &mut [f64]) -> f64 {
    let total = mu.len();
    if total < 2 {
        return 0.0;
    }
    mu.sort_by(f64::total_cmp);
    let kept = (((1.0 - TWONN_DISCARD) * total as f64).floor() as usize).clamp(1, total - 1);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, &m) in mu[..kept].iter().enumerate() {
        let x = m.ln();
        let y = -(1.0 - (i + 1) as f64 / total as f64).ln();
        sxy += x * y;
        sxx += x * x;
    }
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn rng(seed: u64) -> Xoshiro256PlusPlus {
        Xoshiro256PlusPlus::seed_from_u64(seed)
    }

    fn uniform(n: usize, seed: u64) -> Vec<f64> {
        let mut r = rng(seed);
        (0..n).map(|_| r.random::<f64>() - 0.5).collect()
    }

    /// n points evenly spread on a sphere of radius r (Fibonacci lattice).
    fn fibonacci_sphere(n: usize, r: f64) -> Vec<f64> {
        let golden = PI * (3.0 - 5f64.sqrt());
        let mut p = Vec::with_capacity(3 * n);
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let rho = (1.0 - z * z).sqrt();
            let t = golden * i as f64;
            p.extend([r * rho * t.cos(), r * rho * t.sin(), r * z]);
        }
        p
    }

    /// A random rotation (det +1) of `dim` dimensions, row-major.
    fn random_rotation(dim: usize, seed: u64) -> Vec<f64> {
        let mut r = rng(seed);
        let m = DMatrix::from_fn(dim, dim, |_, _| r.random::<f64>() - 0.5);
        let mut q = QR::new(m).q();
        if q.determinant() < 0.0 {
            q.column_mut(0).neg_mut();
        }
        (0..dim * dim).map(|e| q[(e / dim, e % dim)]).collect()
    }

    /// s R x + t for every row.
    fn transform(points: &[f64], _dim: usize, s: f64, rot: &[f64], t: &[f64]) -> Vec<f64> {
        let a = Alignment {
            scale: s,
            rotation: rot.to_vec(),
            translation: t.to_vec(),
            mirrored: false,
            residual_rms: 0.0,
            aligned: Vec::new(),
        };
        a.apply(points)
    }

    fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
    }

    fn tc(original: &[f64], points: &[f64], n: usize, dim: usize, k: usize) -> (f64, f64) {
        let e = distance_matrix(points, n, dim);
        (trustworthiness(original, &e, n, k), continuity(original, &e, n, k))
    }

    // ----- distances -----

    #[test]
    fn distance_matrix_values() {
        let p = [0.0, 0.0, 3.0, 4.0, 1.0, 0.0];
        let d = distance_matrix(&p, 3, 2);
        let want = [0.0, 5.0, 1.0, 5.0, 0.0, 20f64.sqrt(), 1.0, 20f64.sqrt(), 0.0];
        assert!(max_abs_diff(&d, &want) < 1e-15);
        // Large enough for two threads: still exactly symmetric with a zero diagonal.
        let n = 700;
        let q = uniform(n * 3, 1);
        let d = distance_matrix(&q, n, 3);
        for i in 0..n {
            assert_eq!(d[i * n + i], 0.0);
            for j in 0..n {
                assert_eq!(d[i * n + j], d[j * n + i]);
            }
        }
        let (i, j) = (17, 650);
        let s: f64 = (0..3).map(|c| (q[i * 3 + c] - q[j * 3 + c]).powi(2)).sum();
        assert!((d[i * n + j] - s.sqrt()).abs() < 1e-15);
        assert!(distance_matrix(&p, 4, 2).iter().all(|&v| v == 0.0), "short input gives zeros");
        assert!(distance_matrix(&[], 0, 3).is_empty());
    }

    #[test]
    fn unordered_pair_distance_ignores_tip_order() {
        // Row 1 is row 0 with its tips swapped and tip 1 moved by (0, 0, 2).
        let p = [
            0.0, 0.0, 0.0, 1.0, 0.0, 0.0, /**/ 1.0, 0.0, 0.0, 0.0, 0.0, 2.0, /**/ 5.0, 5.0, 5.0, 5.0, 5.0,
            5.0,
        ];
        let d = unordered_pair_distance_matrix(&p, 3);
        assert!((d[1] - 2.0).abs() < 1e-15, "matched order: only the moved tip counts, got {}", d[1]);
        assert_eq!(d[1], d[3]);
        let plain = distance_matrix(&p, 3, 6);
        assert!(plain[1] > 2.0, "the ordered distance is larger");
        // Swapping the tips of any rows changes nothing.
        let n = 300;
        let q = uniform(n * 6, 2);
        let mut swapped = q.clone();
        for i in (0..n).step_by(3) {
            let s = swapped_row(&swapped[i * 6..i * 6 + 6]);
            swapped[i * 6..i * 6 + 6].copy_from_slice(&s);
        }
        let a = unordered_pair_distance_matrix(&q, n);
        let b = unordered_pair_distance_matrix(&swapped, n);
        assert!(max_abs_diff(&a, &b) < 1e-15);
        let e = distance_matrix(&q, n, 6);
        assert!(a.iter().zip(&e).all(|(u, o)| *u <= o + 1e-12), "never above the ordered distance");
        assert!(a.iter().zip(&e).any(|(u, o)| u < o));
    }

    // ----- MDS -----

    #[test]
    fn mds_recovers_3d_cloud() {
        for &n in &[60usize, 300] {
            // Anisotropic cloud, so the three eigenvalues are distinct.
            let mut p = uniform(n * 3, 3);
            for r in p.chunks_exact_mut(3) {
                r[0] *= 4.0;
                r[1] *= 2.0;
            }
            let d = distance_matrix(&p, n, 3);
            let y = classical_mds(&d, n, 3);
            let a = align_similarity(&y, &p, n, 3, true);
            assert!(a.residual_rms < 1e-9, "n = {n}: residual {}", a.residual_rms);
            assert!((a.scale - 1.0).abs() < 1e-9);
            // The embedding is centred, axes by decreasing variance.
            let var = |c: usize| y.chunks_exact(3).map(|r| r[c] * r[c]).sum::<f64>();
            assert!(var(0) > var(1) && var(1) > var(2));
        }
    }

    #[test]
    fn mds_extra_dimensions_of_planar_data_are_zero() {
        let n = 200;
        let p = uniform(n * 2, 4);
        let d = distance_matrix(&p, n, 2);
        let y = classical_mds(&d, n, 4);
        let a = align_similarity(&y.chunks_exact(4).flat_map(|r| [r[0], r[1]]).collect::<Vec<_>>(), &p, n, 2, true);
        assert!(a.residual_rms < 1e-9);
        let rest: f64 = y.chunks_exact(4).map(|r| r[2].abs() + r[3].abs()).fold(0.0, f64::max);
        assert!(rest < 1e-6, "axes 3-4 of planar data: {rest}");
    }

    #[test]
    fn mds_matches_dense_eigendecomposition_on_non_euclidean_distances() {
        // City-block distances are not Euclidean: B has negative eigenvalues.
        let n = 300;
        let p = uniform(n * 3, 5);
        let d: Vec<f64> = (0..n * n)
            .map(|e| {
                let (i, j) = (e / n, e % n);
                (0..3).map(|c| (p[i * 3 + c] - p[j * 3 + c]).abs()).sum()
            })
            .collect();
        let b = double_centred(&d, n);
        let (dense_vals, dense_vecs) = dense_top(&b, 3);
        let y = classical_mds(&d, n, 3);
        for c in 0..3 {
            let l: f64 = y.chunks_exact(3).map(|r| r[c] * r[c]).sum();
            assert!((l - dense_vals[c]).abs() < 1e-8 * dense_vals[0], "eigenvalue {c}: {l} vs {}", dense_vals[c]);
            // Same axis up to sign.
            let dot: f64 = (0..n).map(|i| y[i * 3 + c] * dense_vecs[(i, c)]).sum::<f64>() / l.sqrt();
            assert!((dot.abs() - 1.0).abs() < 1e-6, "axis {c}: |cos| = {}", dot.abs());
        }
    }

    #[test]
    fn subspace_iteration_survives_dominant_negative_eigenvalues() {
        // 16 negative eigenvalues larger in magnitude than every positive one fill the first
        // block (of 12), so this needs the shifted restart.
        let n = 200;
        let mut lambdas: Vec<f64> = (0..n).map(|i| 0.01 * (i % 7) as f64 - 0.03).collect();
        for (i, l) in lambdas.iter_mut().take(16).enumerate() {
            *l = -20.0 + i as f64 * 0.5;
        }
        lambdas[100] = 6.0;
        lambdas[101] = 4.0;
        lambdas[102] = 3.0;
        let q = QR::new(DMatrix::from_fn(n, n, {
            let mut r = rng(6);
            move |_, _| r.random::<f64>() - 0.5
        }))
        .q();
        let b = &q * DMatrix::from_diagonal(&nalgebra::DVector::from_vec(lambdas)) * q.transpose();
        let (vals, vecs) = top_eigenpairs(&b, 3);
        for (c, want) in [6.0, 4.0, 3.0].iter().enumerate() {
            assert!((vals[c] - want).abs() < 1e-8, "eigenvalue {c}: {}", vals[c]);
            let dot: f64 = (0..n).map(|i| vecs[(i, c)] * q[(i, 100 + c)]).sum();
            assert!((dot.abs() - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn mds_degenerate_input() {
        assert!(classical_mds(&[], 0, 3).is_empty());
        assert_eq!(classical_mds(&[0.0], 1, 3), vec![0.0; 3]);
        let two = classical_mds(&[0.0, 2.0, 2.0, 0.0], 2, 2);
        assert!((two[0] - two[2]).abs() - 2.0 < 1e-12 && two[1] == 0.0 && two[3] == 0.0);
        for n in [5usize, 200] {
            let zero = classical_mds(&vec![0.0; n * n], n, 3);
            assert!(zero.iter().all(|&v| v == 0.0));
            let mut d = distance_matrix(&uniform(n * 3, 7), n, 3);
            d[1] = f64::NAN;
            d[n] = f64::INFINITY;
            assert!(classical_mds(&d, n, 3).iter().all(|v| v.is_finite()));
        }
        assert_eq!(classical_mds(&[0.0; 5], 2, 2), vec![0.0; 4], "wrong length");
        assert!(classical_mds(&[0.0; 4], 2, 0).is_empty());
    }

    #[test]
    fn mds_is_deterministic() {
        let n = 250;
        let d = distance_matrix(&uniform(n * 3, 8), n, 3);
        assert_eq!(classical_mds(&d, n, 3), classical_mds(&d, n, 3));
    }

    // ----- CCA -----

    #[test]
    fn cca_rebuilds_a_sphere_from_a_random_start() {
        let n = 400;
        let p = fibonacci_sphere(n, 1.0);
        let d = distance_matrix(&p, n, 3);
        let init = uniform(n * 3, 9);
        let (t0, c0) = tc(&d, &init, n, 3, 10);
        assert!(t0 < 0.7 && c0 < 0.7, "the start is scrambled: {t0} {c0}");
        let y = cca(&d, n, 3, &init, 40, 1);
        let (t, c) = tc(&d, &y, n, 3, 10);
        assert!(t >= 0.98 && c >= 0.98, "T {t} C {c}");
    }

    #[test]
    fn cca_keeps_an_exact_start() {
        let n = 300;
        let p = fibonacci_sphere(n, 2.0);
        let d = distance_matrix(&p, n, 3);
        let y = cca(&d, n, 3, &p, 20, 2);
        assert!(max_abs_diff(&y, &p) < 1e-9);
    }

    /// Geodesic distances on a spherical cap of polar angle up to 0.75 π: a curved surface no
    /// linear map flattens well, which CCA's local weighting unrolls into the plane.
    #[test]
    fn cca_unfolds_a_spherical_cap_better_than_mds() {
        let s = fibonacci_sphere(900, 1.0);
        let keep: Vec<&[f64]> = s.chunks_exact(3).filter(|r| r[2] > (0.75 * PI).cos()).collect();
        let n = keep.len();
        let mut d = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let dot: f64 = (0..3).map(|c| keep[i][c] * keep[j][c]).sum();
                d[i * n + j] = if i == j { 0.0 } else { dot.clamp(-1.0, 1.0).acos() };
            }
        }
        let m = classical_mds(&d, n, 2);
        let (tm, cm) = tc(&d, &m, n, 2, 10);
        let y = cca(&d, n, 2, &m, 40, 3);
        let (t, c) = tc(&d, &y, n, 2, 10);
        assert!(t >= 0.996 && c >= 0.996, "CCA T {t} C {c}");
        assert!(t > tm + 0.03 && c > cm, "CCA T {t} C {c} vs MDS T {tm} C {cm}");
    }

    /// Euclidean distances of three quarters of a cylinder into 2-D: MDS projects and folds it,
    /// CCA unrolls it.
    #[test]
    fn cca_unrolls_a_three_quarter_cylinder() {
        let n = 500;
        let mut r = rng(10);
        let mut p = Vec::with_capacity(n * 3);
        for _ in 0..n {
            let t = 1.5 * PI * r.random::<f64>();
            let h = 6.0 * r.random::<f64>();
            p.extend([t.cos(), t.sin(), h]);
        }
        let d = distance_matrix(&p, n, 3);
        let m = classical_mds(&d, n, 2);
        let (tm, cm) = tc(&d, &m, n, 2, 10);
        let y = cca(&d, n, 2, &m, 40, 4);
        let (t, c) = tc(&d, &y, n, 2, 10);
        assert!(t >= 0.999 && c >= 0.999, "CCA T {t} C {c}");
        assert!(t > tm && c > cm, "CCA T {t} C {c} vs MDS T {tm} C {cm}");
        assert!(tm < 0.985, "MDS should fold this: T {tm}");
    }

    /// A whole sphere (geodesic distances) into the plane: MDS overlays the two hemispheres,
    /// CCA's shrinking neighbourhood tears the sphere open and spreads it out. The tear costs
    /// continuity, not trustworthiness.
    #[test]
    fn cca_tears_a_sphere_open() {
        let n = 600;
        let s = fibonacci_sphere(n, 1.0);
        let mut d = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let dot: f64 = (0..3).map(|c| s[i * 3 + c] * s[j * 3 + c]).sum();
                d[i * n + j] = if i == j { 0.0 } else { dot.clamp(-1.0, 1.0).acos() };
            }
        }
        let m = classical_mds(&d, n, 2);
        let (tm, _) = tc(&d, &m, n, 2, 10);
        let y = cca(&d, n, 2, &m, 40, 8);
        let (t, c) = tc(&d, &y, n, 2, 10);
        assert!(tm < 0.9, "MDS overlays the hemispheres: T {tm}");
        assert!(t >= 0.99 && c >= 0.9, "CCA T {t} C {c}");
    }

    #[test]
    fn mds_distances_keep_euclidean_distances_of_lower_rank() {
        let n = 200;
        let p = transform(&uniform(n * 3, 21), 3, 1.0, &random_rotation(3, 22), &[0.0; 3]);
        let d = distance_matrix(&p, n, 3);
        for rank in [3, 6] {
            let e = mds_distances(&d, n, rank);
            assert!(max_abs_diff(&e, &d) < 1e-6, "rank {rank}: {}", max_abs_diff(&e, &d));
        }
        // Of lower rank than the data: a projection, so never longer.
        let e = mds_distances(&d, n, 2);
        assert!(e.iter().zip(&d).all(|(a, b)| *a <= b + 1e-9));
        assert!(max_abs_diff(&e, &d) > 1e-3);
        assert_eq!(mds_distances(&d[..10], n, 3), vec![0.0; n * n]);
    }

    /// Distances between sets of unequal extent around points of a sphere, as a learned rho~ is
    /// (the smallest distance between members, closed by shortest paths): `|p_i - p_j| - e_i -
    /// e_j` with random extents e up to about the point spacing, then Floyd–Warshall. Not
    /// Euclidean: CCA of the matrix itself follows its local distortions and tears it, and does
    /// better on its MDS coordinates in twice the output dimension (the pipeline's CCA input).
    #[test]
    fn cca_of_set_gap_distances_is_better_on_their_mds_coordinates() {
        let n = 600;
        let p = fibonacci_sphere(n, 1.0);
        let d = distance_matrix(&p, n, 3);
        let mut r = rng(23);
        let extent: Vec<f64> = (0..n).map(|_| 0.15 * r.random::<f64>()).collect();
        let mut g = d.clone();
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    g[i * n + j] = (d[i * n + j] - extent[i] - extent[j]).max(0.01);
                }
            }
        }
        for k in 0..n {
            for i in 0..n {
                let gik = g[i * n + k];
                for j in 0..n {
                    let via = gik + g[k * n + j];
                    if via < g[i * n + j] {
                        g[i * n + j] = via;
                    }
                }
            }
        }
        let m = classical_mds(&g, n, 3);
        let raw = cca(&g, n, 3, &m, 40, 1);
        let via = cca(&mds_distances(&g, n, 6), n, 3, &m, 40, 1);
        let (tm, cm) = tc(&d, &m, n, 3, 10);
        let (tr, cr) = tc(&d, &raw, n, 3, 10);
        let (tv, cv) = tc(&d, &via, n, 3, 10);
        // Measured: MDS 0.9955 / 0.9906, CCA of the matrix 0.9956 / 0.9837, of its coordinates
        // 0.9953 / 0.9907 (the two-tip cube's rho~: 0.9891 / 0.9869 against 0.9902 / 0.9925).
        assert!(cr < cm - 0.005, "CCA of the matrix tears it: C {cr}, MDS {cm}");
        assert!(
            cv > cr + 0.005 && tv + cv > tr + cr + 0.004,
            "on MDS coordinates T {tv} C {cv}, on the matrix T {tr} C {cr}"
        );
        assert!(tv > tm - 0.001 && cv > cm - 0.001, "on MDS coordinates T {tv} C {cv}, MDS T {tm} C {cm}");
    }

    #[test]
    fn cca_is_deterministic_for_a_seed() {
        let n = 150;
        let d = distance_matrix(&fibonacci_sphere(n, 1.0), n, 3);
        let init = uniform(n * 3, 11);
        let a = cca(&d, n, 3, &init, 10, 5);
        assert_eq!(a, cca(&d, n, 3, &init, 10, 5));
        assert_ne!(a, cca(&d, n, 3, &init, 10, 6));
        // The generic (dim 5) path as well.
        let init5 = uniform(n * 5, 12);
        let b = cca(&d, n, 5, &init5, 5, 5);
        assert_eq!(b, cca(&d, n, 5, &init5, 5, 5));
        assert!(b.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn cca_generic_dimension_matches_fixed() {
        // dim 5 runs the generic kernel; embedding 3-D data with two zero axes must match the
        // fixed dim-3 kernel on the first three axes (the extra axes never move).
        let n = 120;
        let d = distance_matrix(&fibonacci_sphere(n, 1.0), n, 3);
        let init3 = uniform(n * 3, 13);
        let init5: Vec<f64> = init3.chunks_exact(3).flat_map(|r| [r[0], r[1], r[2], 0.0, 0.0]).collect();
        let a = cca(&d, n, 3, &init3, 8, 7);
        let b = cca(&d, n, 5, &init5, 8, 7);
        let b3: Vec<f64> = b.chunks_exact(5).flat_map(|r| [r[0], r[1], r[2]]).collect();
        assert!(max_abs_diff(&a, &b3) < 1e-12);
        assert!(b.chunks_exact(5).all(|r| r[3] == 0.0 && r[4] == 0.0));
    }

    #[test]
    fn cca_degenerate_input() {
        assert!(cca(&[], 0, 3, &[], 10, 0).is_empty());
        assert_eq!(cca(&[0.0], 1, 2, &[1.0, 2.0], 10, 0), vec![1.0, 2.0]);
        let n = 20;
        let init = uniform(n * 2, 14);
        assert_eq!(cca(&vec![0.0; n * n], n, 2, &init, 10, 0), init, "all-zero D");
        let d = distance_matrix(&uniform(n * 2, 15), n, 2);
        assert_eq!(cca(&d, n, 2, &init, 0, 0), init, "no epochs");
        // Wrong init length: starts from MDS.
        let y = cca(&d, n, 2, &[1.0], 5, 0);
        assert_eq!(y.len(), n * 2);
        assert!(y.iter().all(|v| v.is_finite()));
        // Coincident start points and a NaN distance.
        let mut dn = d.clone();
        dn[3] = f64::NAN;
        let y = cca(&dn, n, 2, &vec![0.5; n * 2], 5, 0);
        assert!(y.iter().all(|v| v.is_finite()));
        assert_eq!(cca(&d[1..], n, 2, &init, 5, 0), init, "wrong dist length");
    }

    // ----- alignment -----

    #[test]
    fn align_recovers_a_known_similarity_in_3d_and_6d() {
        for (dim, seed) in [(3usize, 20u64), (6, 21)] {
            let n = 100;
            let src = uniform(n * dim, seed);
            let rot = random_rotation(dim, seed + 100);
            let t: Vec<f64> = (0..dim).map(|c| c as f64 - 1.5).collect();
            let tgt = transform(&src, dim, 2.5, &rot, &t);
            for allow in [false, true] {
                let a = align_similarity(&src, &tgt, n, dim, allow);
                assert!(a.residual_rms < 1e-12, "dim {dim}: residual {}", a.residual_rms);
                assert!((a.scale - 2.5).abs() < 1e-12);
                assert!(max_abs_diff(&a.rotation, &rot) < 1e-12);
                assert!(max_abs_diff(&a.translation, &t) < 1e-12);
                assert!(max_abs_diff(&a.aligned, &tgt) < 1e-12);
                assert!(!a.mirrored);
            }
        }
    }

    #[test]
    fn align_mirror_only_when_allowed() {
        for (dim, seed) in [(3usize, 22u64), (6, 23)] {
            let n = 80;
            let src = uniform(n * dim, seed);
            let mut rot = random_rotation(dim, seed + 100);
            // Flip the first row: det -1.
            rot[..dim].iter_mut().for_each(|v| *v = -*v);
            let t = vec![0.3; dim];
            let tgt = transform(&src, dim, 0.7, &rot, &t);
            let a = align_similarity(&src, &tgt, n, dim, true);
            assert!(a.residual_rms < 1e-12 && a.mirrored, "dim {dim}: {}", a.residual_rms);
            assert!((a.scale - 0.7).abs() < 1e-12);
            assert!(max_abs_diff(&a.rotation, &rot) < 1e-12);
            let p = align_similarity(&src, &tgt, n, dim, false);
            assert!(!p.mirrored && p.residual_rms > 1e-2, "dim {dim}: proper residual {}", p.residual_rms);
            let det = DMatrix::from_row_slice(dim, dim, &p.rotation).determinant();
            assert!((det - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn align_proper_solution_is_least_squares_with_noise() {
        // With noise the residual must be the minimum: perturbing the result makes it worse.
        let (n, dim) = (60, 3);
        let src = uniform(n * dim, 24);
        let rot = random_rotation(dim, 124);
        let noise = uniform(n * dim, 25);
        let tgt: Vec<f64> =
            transform(&src, dim, 1.3, &rot, &[1.0, 2.0, 3.0]).iter().zip(&noise).map(|(a, e)| a + 0.05 * e).collect();
        let a = align_similarity(&src, &tgt, n, dim, false);
        for (ds, dt) in [(1e-3, 0.0), (-1e-3, 0.0), (0.0, 1e-3), (0.0, -1e-3)] {
            let mut t = a.translation.clone();
            t[1] += dt;
            let moved = transform(&src, dim, a.scale + ds, &a.rotation, &t);
            assert!(rms_residual(&moved, &tgt, n) > a.residual_rms);
        }
        let small = random_rotation(dim, 26);
        let tilt: Vec<f64> = (0..9)
            .map(
                |e| if e / 3 == e % 3 { 1.0 } else { 0.0 } + 1e-3 * (small[e] - if e / 3 == e % 3 { 1.0 } else { 0.0 }),
            )
            .collect();
        let q = QR::new(DMatrix::from_row_slice(3, 3, &tilt)).q();
        let r2 = DMatrix::from_row_slice(3, 3, &a.rotation) * q;
        let r2: Vec<f64> = (0..9).map(|e| r2[(e / 3, e % 3)]).collect();
        assert!(rms_residual(&transform(&src, dim, a.scale, &r2, &a.translation), &tgt, n) > a.residual_rms);
    }

    #[test]
    fn align_degenerate_input() {
        let a = align_similarity(&[], &[], 0, 3, true);
        assert_eq!(a.residual_rms, 0.0);
        assert_eq!(a.rotation, vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        let collapsed = [1.0, 1.0, 1.0, 1.0];
        let a = align_similarity(&collapsed, &[0.0, 0.0, 2.0, 2.0], 2, 2, true);
        assert!(a.residual_rms.is_finite() && a.scale.is_finite());
        assert!(max_abs_diff(&a.aligned, &[1.0, 1.0, 1.0, 1.0]) < 1e-15, "onto the centroid");
        let a = align_similarity(&[1.0], &[1.0, 2.0], 1, 2, false);
        assert_eq!(a.residual_rms, f64::INFINITY);
        let single = align_similarity(&[1.0, 2.0], &[5.0, 5.0], 1, 2, true);
        assert!(single.residual_rms < 1e-15);
    }

    #[test]
    fn align_unordered_pairs_recovers_similarity_with_half_the_tips_swapped() {
        let n = 300;
        let src = uniform(n * 6, 30);
        for (mirror, seed) in [(false, 31u64), (true, 32)] {
            let mut rot = random_rotation(6, seed);
            if mirror {
                for c in 0..6 {
                    rot[6 + c] = -rot[6 + c];
                }
            }
            let t = [1.0, -2.0, 0.5, 3.0, 0.0, -1.0];
            let truth = transform(&src, 6, 1.7, &rot, &t);
            let mut r = rng(seed + 1);
            let half: Vec<bool> = (0..n).map(|_| r.random::<bool>()).collect();
            let count = half.iter().filter(|&&s| s).count();
            assert!((100..200).contains(&count) && count != n / 2);
            // The pattern and its complement: one swaps fewer than half the rows, one more.
            for swapped in [half.clone(), half.iter().map(|&s| !s).collect()] {
                let given = reorder(&truth, &swapped);
                let (a, orders) = align_unordered_pairs(&src, &given, n, mirror);
                assert!(a.residual_rms < 1e-9, "mirror {mirror}: residual {}", a.residual_rms);
                assert!((a.scale - 1.7).abs() < 1e-9);
                let fewer = swapped.iter().filter(|&&s| s).count() < n / 2;
                if !mirror || fewer {
                    assert_eq!(orders, swapped);
                    assert!(max_abs_diff(&a.rotation, &rot) < 1e-9);
                    assert_eq!(a.mirrored, mirror);
                    assert!(max_abs_diff(&a.aligned, &truth) < 1e-9);
                } else {
                    // With a mirror allowed, swapping every tip (an improper isometry P of 6-D)
                    // fits as well; the tie goes to fewer swapped rows: the complement, P R.
                    let complement: Vec<bool> = swapped.iter().map(|&s| !s).collect();
                    assert_eq!(orders, complement);
                    let pr: Vec<f64> = (0..36).map(|e| rot[((e / 6 + 3) % 6) * 6 + e % 6]).collect();
                    assert!(max_abs_diff(&a.rotation, &pr) < 1e-9);
                    assert!(!a.mirrored);
                    assert!(max_abs_diff(&a.aligned, &reorder(&truth, &vec![true; n])) < 1e-9);
                }
                // A plain alignment against the given order is far worse.
                assert!(align_similarity(&src, &given, n, 6, mirror).residual_rms > 0.1);
            }
        }
    }

    #[test]
    fn align_unordered_pairs_degenerate_input() {
        let (a, o) = align_unordered_pairs(&[], &[], 0, true);
        assert!(o.is_empty() && a.residual_rms == 0.0);
        let (a, o) = align_unordered_pairs(&[0.0; 6], &[0.0; 5], 1, true);
        assert_eq!(o, vec![false]);
        assert_eq!(a.residual_rms, f64::INFINITY);
        let (a, _) = align_unordered_pairs(&[0.0; 12], &[1.0; 12], 2, false);
        assert!(a.residual_rms.is_finite());
    }

    // ----- trustworthiness and continuity -----

    /// Straight from the definition, with full sorts.
    fn reference_quality(nbr: &[f64], rank: &[f64], n: usize, k: usize) -> f64 {
        let order = |m: &[f64], i: usize| {
            let mut o: Vec<usize> = (0..n).filter(|&j| j != i).collect();
            o.sort_by(|&a, &b| m[i * n + a].total_cmp(&m[i * n + b]).then(a.cmp(&b)));
            o
        };
        let mut sum = 0.0;
        for i in 0..n {
            let on = order(nbr, i);
            let or = order(rank, i);
            for &j in &on[..k] {
                if !or[..k].contains(&j) {
                    let r = or.iter().position(|&x| x == j).map_or(0, |p| p + 1);
                    sum += (r - k) as f64;
                }
            }
        }
        let (nf, kf) = (n as f64, k as f64);
        1.0 - 2.0 / (nf * kf * (2.0 * nf - 3.0 * kf - 1.0)) * sum
    }

    #[test]
    fn trust_and_continuity_are_one_for_an_identical_embedding() {
        let n = 200;
        let d = distance_matrix(&uniform(n * 3, 40), n, 3);
        assert_eq!(trustworthiness(&d, &d, n, 10), 1.0);
        assert_eq!(continuity(&d, &d, n, 10), 1.0);
        // Also under a similarity (only ranks matter).
        let scaled: Vec<f64> = d.iter().map(|v| 3.0 * v).collect();
        assert_eq!(trustworthiness(&d, &scaled, n, 10), 1.0);
    }

    #[test]
    fn trust_and_continuity_hand_computed_line() {
        // Points 0..5 on a line; the embedding swaps the places of points 3 and 4.
        // k = 1, ties by index. Original nearest: 0→1, 1→0, 2→1, 3→2, 4→3.
        // Embedded (positions 0 1 2 4 3): 0→1, 1→0, 2→1, 3→4, 4→2.
        // Trustworthiness intruders: (3: 4, original rank 2), (4: 2, original rank 2);
        // continuity misses: (3: 2, embedded rank 2), (4: 3, embedded rank 2 after 2 on the tie).
        // Both: 1 - 2/(5·1·(10-3-1)) · 2 = 13/15.
        let orig = [0.0, 1.0, 2.0, 3.0, 4.0];
        let emb = [0.0, 1.0, 2.0, 4.0, 3.0];
        let (d, e) = (distance_matrix(&orig, 5, 1), distance_matrix(&emb, 5, 1));
        assert!((trustworthiness(&d, &e, 5, 1) - 13.0 / 15.0).abs() < 1e-15);
        assert!((continuity(&d, &e, 5, 1) - 13.0 / 15.0).abs() < 1e-15);
        assert!((reference_quality(&e, &d, 5, 1) - 13.0 / 15.0).abs() < 1e-15);
    }

    #[test]
    fn trust_and_continuity_match_the_definition() {
        // Coarse integer distances have many ties, so the tie rule is exercised; n = 400 runs
        // the two-thread path.
        let n = 400;
        let round = |m: Vec<f64>| m.into_iter().map(|v| (v * 8.0).round()).collect::<Vec<_>>();
        let d = round(distance_matrix(&uniform(n * 3, 41), n, 3));
        let noisy: Vec<f64> = uniform(n * 3, 41).iter().zip(uniform(n * 3, 42)).map(|(a, b)| a + 0.3 * b).collect();
        let e = round(distance_matrix(&noisy, n, 3));
        for k in [1usize, 7, 20] {
            let t = trustworthiness(&d, &e, n, k);
            let c = continuity(&d, &e, n, k);
            assert!((t - reference_quality(&e, &d, n, k)).abs() < 1e-12, "k {k}: T {t}");
            assert!((c - reference_quality(&d, &e, n, k)).abs() < 1e-12, "k {k}: C {c}");
            assert!(t < 1.0 && c < 1.0 && t > 0.5 && c > 0.5);
        }
    }

    #[test]
    fn trust_and_continuity_of_a_random_embedding_are_one_half() {
        let n = 500;
        let d = distance_matrix(&uniform(n * 3, 43), n, 3);
        let e = distance_matrix(&uniform(n * 2, 44), n, 2);
        let (t, c) = (trustworthiness(&d, &e, n, 10), continuity(&d, &e, n, 10));
        assert!((t - 0.5).abs() < 0.05 && (c - 0.5).abs() < 0.05, "T {t} C {c}");
    }

    #[test]
    fn trust_and_continuity_degenerate_input() {
        assert_eq!(trustworthiness(&[], &[], 0, 5), 1.0);
        assert_eq!(continuity(&[0.0, 1.0, 1.0, 0.0], &[0.0, 2.0, 2.0, 0.0], 2, 5), 1.0);
        let d = distance_matrix(&uniform(30, 45), 10, 3);
        assert_eq!(trustworthiness(&d, &d, 10, 0), 1.0);
        assert_eq!(trustworthiness(&d, &d[1..], 10, 3), 1.0, "wrong size");
        // k too large is clamped to (n - 1) / 2 = 4.
        let e = distance_matrix(&uniform(30, 46), 10, 3);
        assert_eq!(trustworthiness(&d, &e, 10, 50), trustworthiness(&d, &e, 10, 4));
        let t = trustworthiness(&d, &e, 10, 50);
        assert!((0.0..=1.0).contains(&t));
        // All-equal and NaN distances.
        let flat = vec![1.0; 100];
        assert!(trustworthiness(&flat, &e, 10, 3).is_finite());
        let mut nan = e.clone();
        nan[5] = f64::NAN;
        assert!(continuity(&d, &nan, 10, 3).is_finite());
    }

    // ----- TwoNN -----

    #[test]
    fn twonn_finds_two_for_a_tilted_square_and_three_for_a_cube() {
        let n = 2000;
        let mut r = rng(50);
        let mut plane = Vec::with_capacity(n * 3);
        for _ in 0..n {
            let (u, v): (f64, f64) = (r.random(), r.random());
            plane.extend([u + 0.3 * v, v - 0.2 * u, 0.5 * u + 0.7 * v]);
        }
        let d2 = twonn_dimension(&distance_matrix(&plane, n, 3), n);
        assert!((d2 - 2.0).abs() < 0.2, "plane: {d2}");
        let cube = uniform(n * 3, 51);
        let d3 = twonn_dimension(&distance_matrix(&cube, n, 3), n);
        assert!((d3 - 3.0).abs() < 0.3, "cube: {d3}");
        let line = uniform(n, 52);
        let d1 = twonn_dimension(&distance_matrix(&line, n, 1), n);
        assert!((d1 - 1.0).abs() < 0.15, "line: {d1}");
    }

    #[test]
    fn twonn_fit_hand_computed() {
        // N = 30 ratios μ = e^x: x = 0.1, 0.2, .., 2.7 and three outliers e^10, e^11, e^12, given
        // in a scrambled order. The largest 10 % (the outliers) go, and the slope through the
        // origin of y_i = -ln(1 - i/30) against x_i = i/10 over the 27 kept is d.
        let mut xs: Vec<f64> = (1..=27).map(|i| i as f64 / 10.0).chain([10.0, 11.0, 12.0]).collect();
        xs.shuffle(&mut rng(54));
        let mut mu: Vec<f64> = xs.iter().map(|x| x.exp()).collect();
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for i in 1..=27 {
            let x = i as f64 / 10.0;
            sxy += x * -(1.0 - i as f64 / 30.0).ln();
            sxx += x * x;
        }
        let d = twonn_fit(&mut mu);
        assert!((d - sxy / sxx).abs() < 1e-12, "{d} vs {}", sxy / sxx);
    }

    #[test]
    fn twonn_degenerate_input() {
        assert_eq!(twonn_dimension(&[], 0), 0.0);
        assert_eq!(twonn_dimension(&[0.0, 1.0, 1.0, 0.0], 2), 0.0);
        assert_eq!(twonn_dimension(&vec![0.0; 100], 10), 0.0, "all coincident");
        // A regular polygon: every μ is exactly 1, the dimension is undefined.
        let mut ring = vec![0.0; 12 * 12];
        for i in 0..12usize {
            for j in 0..12usize {
                let steps = i.abs_diff(j).min(12 - i.abs_diff(j));
                ring[i * 12 + j] = (PI * steps as f64 / 12.0).sin();
            }
        }
        assert_eq!(twonn_dimension(&ring, 12), 0.0);
        // On a line grid only the two ends have μ = 2: of the 9 kept μ one is 2, so
        // d = -ln(1 - 9/10) / ln 2.
        let grid: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let d = twonn_dimension(&distance_matrix(&grid, 10, 1), 10);
        assert!((d - 10f64.ln() / 2f64.ln()).abs() < 1e-12, "{d}");
        // Duplicated points are skipped, the rest still gives a value.
        let mut pts = uniform(600, 53);
        pts[3] = pts[0];
        pts[4] = pts[1];
        pts[5] = pts[2];
        let d = twonn_dimension(&distance_matrix(&pts, 200, 3), 200);
        assert!(d.is_finite() && d > 1.5);
    }

    #[test]
    fn correlation_dimension_of_planes_and_cubes_even_when_evenly_spaced() {
        // A regular grid (where TwoNN fails) and random points, in 2-D and 3-D.
        let grid2: Vec<f64> = (0..900).flat_map(|i| [(i % 30) as f64, (i / 30) as f64, 0.0]).collect();
        let d = distance_matrix(&grid2, 900, 3);
        let c2 = correlation_dimension(&d, 900, 0.01, 0.1);
        assert!((c2 - 2.0).abs() < 0.3, "{c2}");
        let grid3: Vec<f64> =
            (0..1000).flat_map(|i| [(i % 10) as f64, ((i / 10) % 10) as f64, (i / 100) as f64]).collect();
        let d = distance_matrix(&grid3, 1000, 3);
        let c3 = correlation_dimension(&d, 1000, 0.01, 0.1);
        assert!((c3 - 3.0).abs() < 0.5, "{c3}");
        assert_eq!(correlation_dimension(&[0.0; 4], 2, 0.01, 0.1), 0.0);
    }
}
