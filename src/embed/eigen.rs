//! The top eigenpairs of a symmetric operator: a dense decomposition for small matrices, and block
//! power (subspace) iteration with Rayleigh-Ritz for operators that are only ever applied, with a
//! shifted restart when large negative eigenvalues crowd the wanted positive ones out.
//!
//! Deterministic: the start block comes from a fixed seed and ties are broken by index.

use nalgebra::{DMatrix, SymmetricEigen, QR};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Seed of the (deterministic) start block of the subspace iteration.
const MDS_START_SEED: u64 = 0x6d64_735f_7374_6172;
/// Stop when every wanted Ritz pair has residual |B v - θ v| <= tol * max |θ|.
const MDS_TOL: f64 = 1e-9;
const MDS_MAX_ITER: usize = 300;

/// A symmetric n x n operator, applied to a block of column vectors.
pub(super) trait SymOp {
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

/// The k algebraically largest eigenpairs of the symmetric operator `op` by subspace iteration,
/// eigenvalues descending, the eigenvectors as the columns of an n x k matrix.
pub(super) fn top_eigenpairs<O: SymOp>(op: &O, k: usize) -> (Vec<f64>, DMatrix<f64>) {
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

/// The k algebraically largest eigenpairs of a dense symmetric matrix, as [`top_eigenpairs`]
/// (zeros if the decomposition fails).
pub(super) fn dense_top(b: &DMatrix<f64>, k: usize) -> (Vec<f64>, DMatrix<f64>) {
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

/// What one run of [`subspace_iteration`] found.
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::embed::test_support::rng;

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
}
