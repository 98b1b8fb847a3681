//! Curvilinear Component Analysis (Demartines & Hérault 1997): a seeded stochastic refinement of
//! an embedding that matches the short input distances first, so it can unroll curved surfaces
//! that a linear projection (MDS) folds.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

use super::mds::classical_mds;
use crate::isa::{isa, Isa};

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
        1 => cca_fixed::<1>(isa(), dist, n, &mut y, epochs, &sched, &mut rng),
        2 => cca_fixed::<2>(isa(), dist, n, &mut y, epochs, &sched, &mut rng),
        3 => cca_fixed::<3>(isa(), dist, n, &mut y, epochs, &sched, &mut rng),
        4 => cca_fixed::<4>(isa(), dist, n, &mut y, epochs, &sched, &mut rng),
        6 => cca_fixed::<6>(isa(), dist, n, &mut y, epochs, &sched, &mut rng),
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

/// Output points in blocks of [`LANES`], coordinate by coordinate, so that one visit moves
/// [`LANES`] points per vector instruction.
const LANES: usize = 8;
type Block<const D: usize> = [[f64; LANES]; D];

fn cca_fixed<const D: usize>(
    isa: Isa,
    dist: &[f64],
    n: usize,
    flat: &mut [f64],
    epochs: usize,
    sched: &Schedule,
    rng: &mut Xoshiro256PlusPlus,
) {
    let mut blocks: Vec<Block<D>> = vec![[[0.0; LANES]; D]; n.div_ceil(LANES)];
    for (j, p) in flat.chunks_exact(D).enumerate() {
        for c in 0..D {
            blocks[j / LANES][c][j % LANES] = p[c];
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    let mut step = 0;
    for _ in 0..epochs {
        order.shuffle(rng);
        for &i in &order {
            let (alpha, lambda2) = sched.at(step);
            step += 1;
            let yi: [f64; D] = std::array::from_fn(|c| blocks[i / LANES][c][i % LANES]);
            let row = &dist[i * n..(i + 1) * n];
            match isa {
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => unsafe { visit_avx512(&mut blocks, row, yi, alpha, lambda2) },
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => unsafe { visit_avx2(&mut blocks, row, yi, alpha, lambda2) },
                _ => visit(&mut blocks, row, yi, alpha, lambda2),
            }
        }
    }
    for (j, dst) in flat.chunks_exact_mut(D).enumerate() {
        for c in 0..D {
            dst[c] = blocks[j / LANES][c][j % LANES];
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn visit_avx512<const D: usize>(blocks: &mut [Block<D>], row: &[f64], yi: [f64; D], alpha: f64, lambda2: f64) {
    visit(blocks, row, yi, alpha, lambda2)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn visit_avx2<const D: usize>(blocks: &mut [Block<D>], row: &[f64], yi: [f64; D], alpha: f64, lambda2: f64) {
    visit(blocks, row, yi, alpha, lambda2)
}

/// One visit of point i (at `yi`, its row of D `row`): every other point j within λ moves by
/// `α (D_ij - d_ij) / d_ij · (y_j - y_i)`, lane by lane, in the order of operations of the scalar
/// rule (no fused multiply-adds), so every instruction set gives the same numbers.
#[inline(always)]
fn visit<const D: usize>(blocks: &mut [Block<D>], row: &[f64], yi: [f64; D], alpha: f64, lambda2: f64) {
    for (b, block) in blocks.iter_mut().enumerate() {
        // Lanes past the last point read NaN: they never move.
        let mut dij = [f64::NAN; LANES];
        let part = &row[b * LANES..row.len().min((b + 1) * LANES)];
        dij[..part.len()].copy_from_slice(part);
        let mut diff = [[0.0; LANES]; D];
        let mut s = [0.0; LANES];
        for c in 0..D {
            for l in 0..LANES {
                diff[c][l] = block[c][l] - yi[c];
                s[l] += diff[c][l] * diff[c][l];
            }
        }
        let mut g = [0.0; LANES];
        let mut moves = [false; LANES];
        for l in 0..LANES {
            // Also skips j == i (s == 0), coincident points and NaN/inf D.
            moves[l] = ((s[l] <= lambda2) | s[l].is_nan()) & (s[l] != 0.0) & (dij[l].abs() < f64::INFINITY);
            let d = s[l].sqrt();
            g[l] = alpha * (dij[l] - d) / d;
        }
        for c in 0..D {
            for l in 0..LANES {
                let moved = block[c][l] + g[l] * diff[c][l];
                block[c][l] = if moves[l] { moved } else { block[c][l] };
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::embed::distance_matrix;
    use crate::embed::mds_distances;
    use crate::embed::test_support::{fibonacci_sphere, max_abs_diff, rng, uniform};
    use crate::eval::{continuity, trustworthiness};
    use rand::Rng;
    use std::f64::consts::PI;

    fn tc(original: &[f64], points: &[f64], n: usize, dim: usize, k: usize) -> (f64, f64) {
        let e = distance_matrix(points, n, dim);
        (trustworthiness(original, &e, n, k), continuity(original, &e, n, k))
    }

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
        // dim 5 runs the generic (scalar) kernel; embedding 3-D data with two zero axes must
        // match the fixed dim-3 (vector) kernel on the first three axes, bit for bit (the extra
        // axes never move).
        let n = 120;
        let d = distance_matrix(&fibonacci_sphere(n, 1.0), n, 3);
        let init3 = uniform(n * 3, 13);
        let init5: Vec<f64> = init3.chunks_exact(3).flat_map(|r| [r[0], r[1], r[2], 0.0, 0.0]).collect();
        let a = cca(&d, n, 3, &init3, 8, 7);
        let b = cca(&d, n, 5, &init5, 8, 7);
        let b3: Vec<f64> = b.chunks_exact(5).flat_map(|r| [r[0], r[1], r[2]]).collect();
        assert_eq!(a, b3);
        assert!(b.chunks_exact(5).all(|r| r[3] == 0.0 && r[4] == 0.0));
        // An n that is not a multiple of the lanes, with a NaN distance.
        let n = 61;
        let mut d = distance_matrix(&fibonacci_sphere(n, 1.0), n, 3);
        d[5 * n + 7] = f64::NAN;
        let init3 = uniform(n * 3, 17);
        let init5: Vec<f64> = init3.chunks_exact(3).flat_map(|r| [r[0], r[1], r[2], 0.0, 0.0]).collect();
        let b: Vec<f64> = cca(&d, n, 5, &init5, 8, 7).chunks_exact(5).flat_map(|r| [r[0], r[1], r[2]]).collect();
        assert_eq!(cca(&d, n, 3, &init3, 8, 7), b);
    }

    #[test]
    fn every_instruction_set_moves_the_points_alike() {
        let n = 77;
        let d = distance_matrix(&fibonacci_sphere(n, 1.0), n, 3);
        let init = uniform(n * 3, 19);
        let sched = Schedule::new(6 * n, 2.0, 0.1);
        let run = |level: Isa| {
            let mut y = init.clone();
            cca_fixed::<3>(level, &d, n, &mut y, 6, &sched, &mut Xoshiro256PlusPlus::seed_from_u64(3));
            y
        };
        let portable = run(Isa::Portable);
        assert_ne!(portable, init);
        for level in crate::isa::available() {
            assert_eq!(run(level), portable, "{level:?}");
        }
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
}
