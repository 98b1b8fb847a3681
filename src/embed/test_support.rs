//! Test data shared by the embedding and evaluation tests: seeded uniform clouds, points on a
//! sphere, random rotations and similarity transforms.

use nalgebra::{DMatrix, QR};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::f64::consts::PI;

pub(crate) fn rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

/// `n` values uniform in [-0.5, 0.5).
pub(crate) fn uniform(n: usize, seed: u64) -> Vec<f64> {
    let mut r = rng(seed);
    (0..n).map(|_| r.random::<f64>() - 0.5).collect()
}

/// n points evenly spread on a sphere of radius r (Fibonacci lattice).
pub(crate) fn fibonacci_sphere(n: usize, r: f64) -> Vec<f64> {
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
pub(crate) fn random_rotation(dim: usize, seed: u64) -> Vec<f64> {
    let mut r = rng(seed);
    let m = DMatrix::from_fn(dim, dim, |_, _| r.random::<f64>() - 0.5);
    let mut q = QR::new(m).q();
    if q.determinant() < 0.0 {
        q.column_mut(0).neg_mut();
    }
    (0..dim * dim).map(|e| q[(e / dim, e % dim)]).collect()
}

/// s R x + t for every row x of `points` (rows of `dim`; `rot` dim x dim row-major).
pub(crate) fn transform(points: &[f64], dim: usize, s: f64, rot: &[f64], t: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; points.len()];
    for (o, p) in out.chunks_exact_mut(dim).zip(points.chunks_exact(dim)) {
        for (r, (oc, tc)) in o.iter_mut().zip(t).enumerate() {
            let row = &rot[r * dim..(r + 1) * dim];
            *oc = s * row.iter().zip(p).map(|(a, b)| a * b).sum::<f64>() + tc;
        }
    }
    out
}

pub(crate) fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}
