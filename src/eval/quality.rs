//! Neighbourhood preservation of an embedding (Venna & Kaski 2001): trustworthiness (no false
//! neighbours brought in) and continuity (no true neighbours lost), from two distance matrices.

use crate::threads::{default_threads, for_each_chunk};

/// At most this many threads (the target machine has two cores).
const MAX_THREADS: usize = 2;
/// Below this many inner-loop operations the scoring stays on the calling thread.
const PAR_MIN_WORK: usize = 1 << 18;

fn thread_count(work: usize) -> usize {
    if work < PAR_MIN_WORK {
        return 1;
    }
    default_threads().min(MAX_THREADS)
}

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
    let score = |first: usize, out: &mut [u64]| {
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
    };
    let threads = thread_count(n * n * 3).min(n);
    if threads <= 1 {
        score(0, &mut per_point);
    } else {
        // A few blocks of points per thread, for load balance.
        let per = n.div_ceil((threads * 4).min(n));
        for_each_chunk("quality", threads, &mut per_point, per, |block, out| score(block * per, out));
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::embed::distance_matrix;
    use crate::embed::test_support::uniform;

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
}
