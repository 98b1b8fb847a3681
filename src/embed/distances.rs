//! Distance matrices of point sets: Euclidean, and the order-free distance between rows of two
//! 3-D points (two alike fingertips).
//!
//! A distance matrix is n x n row-major, exactly symmetric with a zero diagonal; rows are computed
//! on worker threads (see `rows`), each row by one call, so the result does not depend on
//! the thread count.

use super::rows::par_rows;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::embed::test_support::{max_abs_diff, uniform};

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
            let row = &mut swapped[i * 6..i * 6 + 6];
            let (first, second) = row.split_at_mut(3);
            first.swap_with_slice(second);
        }
        let a = unordered_pair_distance_matrix(&q, n);
        let b = unordered_pair_distance_matrix(&swapped, n);
        assert!(max_abs_diff(&a, &b) < 1e-15);
        let e = distance_matrix(&q, n, 6);
        assert!(a.iter().zip(&e).all(|(u, o)| *u <= o + 1e-12), "never above the ordered distance");
        assert!(a.iter().zip(&e).any(|(u, o)| u < o));
    }
}
