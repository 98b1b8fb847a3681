//! Intrinsic dimension of a point set from its distance matrix: TwoNN (Facco et al. 2017) and
//! the correlation dimension (Grassberger & Procaccia).

/// Fraction of the largest μ discarded by TwoNN.
const TWONN_DISCARD: f64 = 0.1;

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

/// Intrinsic dimension by TwoNN (Facco et al. 2017) from an n x n distance matrix.
///
/// μ_i = r2/r1 with r1 <= r2 the distances to i's two nearest neighbours (points with r1 == 0
/// or a non-finite r2 are skipped). The μ are sorted, the largest 10 % discarded, and d is
/// Facco's least-squares slope through the origin of -ln(1 - F(μ)) against ln μ, with the
/// empirical F(μ_(i)) = i / N over all N usable points (unlike the plain MLE N'/Σ ln μ this is not
/// biased by the discarding). Returns 0 when it is undefined: n < 3, fewer than 2 usable points,
/// or every kept μ equal to 1.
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
    use crate::embed::distance_matrix;
    use crate::embed::test_support::{rng, uniform};
    use rand::seq::SliceRandom;
    use rand::Rng;
    use std::f64::consts::PI;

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
