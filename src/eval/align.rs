//! Alignment of an embedding onto the truth: Umeyama's least-squares similarity (rotation,
//! uniform scale, translation; Horn's solution in 3-D), optionally allowing a mirror image, and
//! its two-fingertip variant, where the truth's two tips of every row are unordered.

use nalgebra::{DMatrix, SVD};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::embed::test_support::{max_abs_diff, random_rotation, rng, transform, uniform};
    use nalgebra::QR;
    use rand::Rng;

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
}
