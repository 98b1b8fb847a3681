//! Classical (Torgerson) multidimensional scaling: coordinates whose Euclidean distances best
//! match a distance matrix in the strain sense, from the top eigenpairs of the double-centred
//! squared distances. Large matrices are never double-centred in memory: the operator is applied
//! straight from the distances.

use nalgebra::DMatrix;

use super::distances::distance_matrix;
use super::eigen::{dense_top, top_eigenpairs, SymOp};
use super::rows::par_rows;
use crate::isa::{isa, Isa};

/// Up to this size the double-centred matrix is decomposed densely.
const MDS_DENSE_MAX: usize = 128;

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
            4 => sq_dist_product::<4>(isa(), self.dist, n, self.far, x, &mut y),
            8 => sq_dist_product::<8>(isa(), self.dist, n, self.far, x, &mut y),
            12 => sq_dist_product::<12>(isa(), self.dist, n, self.far, x, &mut y),
            16 => sq_dist_product::<16>(isa(), self.dist, n, self.far, x, &mut y),
            20 => sq_dist_product::<20>(isa(), self.dist, n, self.far, x, &mut y),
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

/// y = D² x for x, y n x P row-major (P a compile-time block width, so the accumulators stay in
/// registers); rows on up to two threads, a few rows at a time so that each row of x read serves
/// them all. Every element is summed over j in order, without fused multiply-adds, so every
/// instruction set gives the same numbers.
fn sq_dist_product<const P: usize>(isa: Isa, dist: &[f64], n: usize, far: f64, x: &[f64], y: &mut [f64]) {
    par_rows(y, P, n * n * P, |first, rows| match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { sq_dist_rows_avx512::<P>(dist, n, far, x, first, rows) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { sq_dist_rows_avx2::<P>(dist, n, far, x, first, rows) },
        _ => sq_dist_rows::<P, 2>(dist, n, far, x, first, rows),
    });
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn sq_dist_rows_avx512<const P: usize>(dist: &[f64], n: usize, far: f64, x: &[f64], first: usize, rows: &mut [f64]) {
    sq_dist_rows::<P, 4>(dist, n, far, x, first, rows)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn sq_dist_rows_avx2<const P: usize>(dist: &[f64], n: usize, far: f64, x: &[f64], first: usize, rows: &mut [f64]) {
    sq_dist_rows::<P, 2>(dist, n, far, x, first, rows)
}

/// Rows `first..` of y = D² x into `rows`, R rows at a time.
#[inline(always)]
fn sq_dist_rows<const P: usize, const R: usize>(
    dist: &[f64],
    n: usize,
    far: f64,
    x: &[f64],
    first: usize,
    rows: &mut [f64],
) {
    let mut blocks = rows.chunks_exact_mut(R * P);
    let mut i = first;
    for out in &mut blocks {
        let d: [&[f64]; R] = std::array::from_fn(|r| &dist[(i + r) * n..(i + r + 1) * n]);
        let mut acc = [[0.0; P]; R];
        for (j, xj) in x[..n * P].chunks_exact(P).enumerate() {
            for r in 0..R {
                let d = d[r][j];
                let d = if d.is_finite() { d } else { far };
                let w = d * d;
                for c in 0..P {
                    acc[r][c] += w * xj[c];
                }
            }
        }
        for (o, a) in out.chunks_exact_mut(P).zip(&acc) {
            o.copy_from_slice(a);
        }
        i += R;
    }
    for out in blocks.into_remainder().chunks_exact_mut(P) {
        let mut acc = [0.0; P];
        for (&d, xj) in dist[i * n..(i + 1) * n].iter().zip(x.chunks_exact(P)) {
            let d = if d.is_finite() { d } else { far };
            let w = d * d;
            for c in 0..P {
                acc[c] += w * xj[c];
            }
        }
        out.copy_from_slice(&acc);
        i += 1;
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::embed::test_support::{max_abs_diff, random_rotation, transform, uniform};
    use crate::eval::align_similarity;

    /// The blocked products of every instruction set against the plain sum over j in order,
    /// bit for bit, with a non-finite distance and a row count no block width divides.
    #[test]
    fn every_instruction_set_gives_the_plain_product() {
        let n = 131;
        let mut d = distance_matrix(&uniform(n * 3, 21), n, 3);
        d[3 * n + 9] = f64::INFINITY;
        let x = uniform(n * 12, 22);
        let far = 2.5;
        let mut plain = vec![0.0; n * 12];
        for i in 0..n {
            for j in 0..n {
                let v = if d[i * n + j].is_finite() { d[i * n + j] } else { far };
                for c in 0..12 {
                    plain[i * 12 + c] += v * v * x[j * 12 + c];
                }
            }
        }
        for level in crate::isa::available() {
            let mut y = vec![0.0; n * 12];
            sq_dist_product::<12>(level, &d, n, far, &x, &mut y);
            assert_eq!(y, plain, "{level:?}");
        }
    }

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
    fn mds_degenerate_input() {
        assert!(classical_mds(&[], 0, 3).is_empty());
        assert_eq!(classical_mds(&[0.0], 1, 3), vec![0.0; 3]);
        let two = classical_mds(&[0.0, 2.0, 2.0, 0.0], 2, 2);
        // Two points 2 apart: ±1 on the first axis (centred), nothing on the second.
        assert!(((two[0] - two[2]).abs() - 2.0).abs() < 1e-12, "{two:?}");
        assert!((two[0] + two[2]).abs() < 1e-12, "centred: {two:?}");
        assert!(two[1] == 0.0 && two[3] == 0.0, "{two:?}");
        for n in [5usize, 200] {
            let zero = classical_mds(&vec![0.0; n * n], n, 3);
            assert!(zero.iter().all(|&v| v == 0.0));
            let mut d = distance_matrix(&uniform(n * 3, 7), n, 3);
            // Non-finite distances count as the largest finite one.
            let far = d.iter().fold(0.0f64, |m, &v| m.max(v));
            let mut d_far = d.clone();
            d_far[1] = far;
            d_far[n] = far;
            d[1] = f64::NAN;
            d[n] = f64::INFINITY;
            let y = classical_mds(&d, n, 3);
            assert!(y.iter().all(|v| v.is_finite()));
            assert_eq!(y, classical_mds(&d_far, n, 3), "n = {n}");
        }
        assert_eq!(classical_mds(&[0.0; 5], 2, 2), vec![0.0; 4], "wrong length");
        assert!(classical_mds(&[0.0; 4], 2, 0).is_empty());
    }

    /// A centred cloud turned onto its principal axes (largest variance first) is its own
    /// classical MDS once each axis follows the sign convention (its largest component positive):
    /// a known answer, computed without MDS, for the dense (n <= 128) and the iterative path.
    #[test]
    fn mds_gives_the_principal_axes_with_fixed_signs() {
        for n in [60usize, 250] {
            let mut p = uniform(n * 3, 8);
            for r in p.chunks_exact_mut(3) {
                r[0] *= 4.0;
                r[1] *= 2.0;
            }
            let mut mean = [0.0; 3];
            for r in p.chunks_exact(3) {
                for c in 0..3 {
                    mean[c] += r[c] / n as f64;
                }
            }
            let x = DMatrix::from_fn(n, 3, |i, c| p[i * 3 + c] - mean[c]);
            let scatter = nalgebra::SymmetricEigen::new(x.tr_mul(&x));
            let mut axes: Vec<usize> = (0..3).collect();
            axes.sort_by(|&a, &b| scatter.eigenvalues[b].total_cmp(&scatter.eigenvalues[a]));
            let mut want = vec![0.0; n * 3];
            for (c, &axis) in axes.iter().enumerate() {
                let col = &x * scatter.eigenvectors.column(axis);
                let big = col.iter().fold(0.0f64, |m, &v| if v.abs() > m.abs() { v } else { m });
                for i in 0..n {
                    want[i * 3 + c] = col[i] * big.signum();
                }
            }
            let d = distance_matrix(&p, n, 3);
            let y = classical_mds(&d, n, 3);
            assert!(max_abs_diff(&y, &want) < 1e-9, "n = {n}: {}", max_abs_diff(&y, &want));
            assert_eq!(y, classical_mds(&d, n, 3), "n = {n}: the same on every call");
        }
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
}
