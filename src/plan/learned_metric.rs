//! The motor metric the member-path variant plans with, learned from the map alone: per-joint
//! weights w_p, the mean sensitivity of the touch to each joint, from local linear models
//! `Δs ≈ J Δq` fitted on members and their kernel sets' target sensations. A joint that does
//! not change the touch gets a weight near zero.

use std::num::NonZero;

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;

use crate::map::KernelMap;
use crate::motor::{wrap_angle, CHORDAL, JOINTS};

/// Places (members spread over the map) where [`MotorMetric::learn`] fits a local model.
const LEARN_SAMPLES: usize = 256;
/// Members each local model is fitted on.
const LEARN_NEIGHBOURS: usize = 16;
/// Rounds of the fit: each finds the neighbours under the weights of the previous one.
const LEARN_ROUNDS: usize = 3;

/// Squared chordal difference of each joint, `2 − 2 cos(a_p − b_p)`.
fn joint_chordal2(a: &[f32; JOINTS], b: &[f32; JOINTS]) -> [f64; JOINTS] {
    std::array::from_fn(|p| 2.0 - 2.0 * ((a[p] - b[p]) as f64).cos())
}

/// The kernel set of every member.
pub(super) fn member_kernels(map: &KernelMap) -> Vec<u32> {
    let mut kernel = vec![0u32; map.members.len()];
    for s in 0..map.len() {
        kernel[map.set_offsets[s]..map.set_offsets[s + 1]].fill(s as u32);
    }
    kernel
}

/// `k` as the count of neighbours a k-d tree query asks for (at least one).
pub(super) fn neighbours_wanted(k: usize) -> NonZero<usize> {
    NonZero::new(k).unwrap_or(NonZero::<usize>::MIN)
}

/// The motor metric the member-path variant plans with, learned from the map:
/// `d² = Σ_p w_p² (2 − 2 cos Δq_p)` with per-joint weights w_p, and the typical distance between
/// neighbouring members under it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorMetric {
    /// w_p: how far the touch moves (sensation distance) per radian of joint p alone.
    pub weights: [f32; JOINTS],
    /// The median distance from a member to its nearest other member under `weights`.
    pub neighbour_distance: f32,
}

impl MotorMetric {
    /// Every joint alike, unit neighbour distance: what is used when the map is too small to learn from.
    pub fn uniform() -> MotorMetric {
        MotorMetric { weights: [1.0; JOINTS], neighbour_distance: 1.0 }
    }

    /// The coordinates in R^12 whose Euclidean distance is this metric: (w_p cos q_p, w_p sin q_p).
    pub fn coords(&self, q: &[f32; JOINTS]) -> [f32; CHORDAL] {
        let mut out = [0f32; CHORDAL];
        for p in 0..JOINTS {
            let (s, c) = q[p].sin_cos();
            out[2 * p] = self.weights[p] * c;
            out[2 * p + 1] = self.weights[p] * s;
        }
        out
    }

    /// The distance between two configurations under this metric.
    pub fn distance(&self, a: &[f32; JOINTS], b: &[f32; JOINTS]) -> f32 {
        let d = joint_chordal2(a, b);
        (0..JOINTS).map(|p| (self.weights[p] as f64).powi(2) * d[p]).sum::<f64>().sqrt() as f32
    }

    /// Learns the weights from the map alone: members are configurations, their kernel sets'
    /// targets are (within δ/2) their sensations. Around members spread over the map, a local
    /// linear model `Δs ≈ J Δq` is fitted by least squares (ridge 1%) on the member's nearest
    /// members; w_p² is the mean over those places of |J e_p|², how much the touch changes when
    /// joint p alone moves. The neighbours are found again under the new weights, for a few rounds
    /// (the neighbourhoods shrink along the joints that matter).
    pub fn learn(map: &KernelMap) -> MotorMetric {
        let n = map.members.len();
        let mut metric = MotorMetric::uniform();
        if n < 3 {
            return metric;
        }
        let kernel = member_kernels(map);
        let samples: Vec<usize> = (0..LEARN_SAMPLES.min(n)).map(|s| s * n / LEARN_SAMPLES.min(n)).collect();
        for round in 0..=LEARN_ROUNDS {
            let points: Vec<[f32; CHORDAL]> = map.members.iter().map(|q| metric.coords(q)).collect();
            let tree: ImmutableKdTree<f32, u32, CHORDAL, 32> = ImmutableKdTree::new_from_slice(&points);
            let mut nearest = Vec::with_capacity(samples.len());
            let mut sensitivity = [0f64; JOINTS];
            let mut places = 0usize;
            for &i in &samples {
                let found = tree.nearest_n::<SquaredEuclidean>(&points[i], neighbours_wanted(LEARN_NEIGHBOURS + 1));
                let others: Vec<usize> =
                    found.iter().map(|nb| nb.item as usize).filter(|&j| j != i).take(LEARN_NEIGHBOURS).collect();
                if let Some(&j) = others.first() {
                    nearest.push(metric.distance(&map.members[i], &map.members[j]));
                }
                if round < LEARN_ROUNDS {
                    if let Some(columns) = local_sensitivity(map, &kernel, i, &others) {
                        for p in 0..JOINTS {
                            sensitivity[p] += columns[p];
                        }
                        places += 1;
                    }
                }
            }
            nearest.retain(|d| *d > 0.0 && d.is_finite());
            nearest.sort_unstable_by(f32::total_cmp);
            if let Some(&median) = nearest.get(nearest.len() / 2) {
                metric.neighbour_distance = median;
            }
            let largest = sensitivity.iter().copied().fold(0f64, f64::max);
            // The last round only measures the neighbour distance under the final weights.
            if round == LEARN_ROUNDS || places == 0 || !(largest > 0.0 && largest.is_finite()) {
                break;
            }
            metric.weights = sensitivity.map(|v| (v.max(largest * 1e-4) / places as f64).sqrt() as f32);
        }
        metric
    }
}

/// |J e_p|² for each joint p of the local linear model `s_j − s_i ≈ J (q_j − q_i)` fitted on the
/// members `others` around member `i` (targets standing for sensations), or None if singular.
fn local_sensitivity(map: &KernelMap, kernel: &[u32], i: usize, others: &[usize]) -> Option<[f64; JOINTS]> {
    if others.len() < JOINTS {
        return None;
    }
    let mut xtx = [[0f64; JOINTS]; JOINTS];
    let mut xty = vec![[0f64; JOINTS]; map.fields];
    let si = map.target(kernel[i] as usize);
    for &j in others {
        let dq: [f64; JOINTS] = std::array::from_fn(|p| wrap_angle((map.members[j][p] - map.members[i][p]) as f64));
        for a in 0..JOINTS {
            for b in 0..JOINTS {
                xtx[a][b] += dq[a] * dq[b];
            }
        }
        for (row, (&sj, &s0)) in xty.iter_mut().zip(map.target(kernel[j] as usize).iter().zip(si)) {
            let ds = (sj - s0) as f64;
            for a in 0..JOINTS {
                row[a] += dq[a] * ds;
            }
        }
    }
    // Ridge: 1% of the mean spread of the joints. It keeps a joint the neighbourhood hardly
    // varies from taking a large weight on little evidence (and defines one that never moves).
    let ridge = 1e-2 * (0..JOINTS).map(|p| xtx[p][p]).sum::<f64>() / JOINTS as f64;
    for (p, row) in xtx.iter_mut().enumerate() {
        row[p] += ridge;
    }
    let mut columns = [0f64; JOINTS];
    for row in &xty {
        let j_row = solve_linear(xtx, *row)?;
        for p in 0..JOINTS {
            columns[p] += j_row[p] * j_row[p];
        }
    }
    Some(columns)
}

/// Solves `m x = rhs` by Gaussian elimination with partial pivoting; None if singular.
fn solve_linear<const N: usize>(mut m: [[f64; N]; N], mut rhs: [f64; N]) -> Option<[f64; N]> {
    let scale = m.iter().flatten().fold(0f64, |a, &v| a.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    for c in 0..N {
        let pivot = (c..N).max_by(|&a, &b| m[a][c].abs().total_cmp(&m[b][c].abs()))?;
        if m[pivot][c].abs() <= scale * 1e-12 {
            return None;
        }
        m.swap(c, pivot);
        rhs.swap(c, pivot);
        let (pivot_row, pivot_rhs) = (m[c], rhs[c]);
        for r in (0..N).filter(|&r| r != c) {
            let f = m[r][c] / pivot_row[c];
            for (x, &p) in m[r][c..].iter_mut().zip(&pivot_row[c..]) {
                *x -= f * p;
            }
            rhs[r] -= f * pivot_rhs;
        }
    }
    let x: [f64; N] = std::array::from_fn(|c| rhs[c] / m[c][c]);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Members with random joints; the sensation depends on q1 and q2 only.
    fn two_joint_map(n: usize) -> KernelMap {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut sets = Vec::new();
        let mut targets = Vec::new();
        for _ in 0..n {
            let q: [f32; JOINTS] = std::array::from_fn(|p| {
                if p < 2 {
                    (uniform() - 0.5) as f32
                } else {
                    ((uniform() * 2.0 - 1.0) * std::f64::consts::PI) as f32
                }
            });
            targets.extend([2.0 * q[0], q[1], 0.5 * (q[0] + q[1])]);
            sets.push(vec![q]);
        }
        KernelMap::from_sets(3, 0.01, targets, sets.iter().map(|s| s[0]).collect(), &sets)
    }

    #[test]
    fn the_learned_metric_ignores_joints_the_touch_does_not_depend_on() {
        let metric = MotorMetric::learn(&two_joint_map(600));
        let w = metric.weights;
        let relevant = w[0].min(w[1]);
        assert!(w[2..].iter().all(|&x| x < 0.15 * relevant), "{w:?}");
        // |∂s/∂q1| = √(4 + 0.25) > |∂s/∂q2| = √(1 + 0.25).
        assert!(w[0] > 1.2 * w[1], "{w:?}");
        assert!(metric.neighbour_distance > 0.0 && metric.neighbour_distance.is_finite());
        // Too small a map to learn from: every joint alike.
        assert_eq!(MotorMetric::learn(&two_joint_map(2)), MotorMetric::uniform());
    }

    #[test]
    fn the_metric_is_the_distance_of_its_coordinates() {
        let metric = MotorMetric { weights: [2.0, 0.5, 0.0, 1.0, 1.0, 3.0], neighbour_distance: 1.0 };
        let (a, b) = ([0.1, -2.0, 3.0, 0.0, 1.5, -3.1], [3.0, 2.5, -1.0, 0.2, 1.4, 3.1]);
        let (ca, cb) = (metric.coords(&a), metric.coords(&b));
        let euclidean = ca.iter().zip(&cb).map(|(x, y)| (x - y) * (x - y)).sum::<f32>().sqrt();
        assert!((metric.distance(&a, &b) - euclidean).abs() < 1e-5, "{} vs {euclidean}", metric.distance(&a, &b));
        // A joint of weight zero does not count; a full turn is no distance.
        let mut c = a;
        c[2] += 1.0;
        c[4] += std::f32::consts::TAU;
        assert!(metric.distance(&a, &c) < 1e-5, "{}", metric.distance(&a, &c));
    }

    #[test]
    fn linear_solves() {
        assert_eq!(
            solve_linear([[2.0, 1.0], [1.0, 3.0]], [3.0, 5.0]).map(|x| x.map(|v| (v * 1e9).round() / 1e9)),
            Some([0.8, 1.4])
        );
        assert_eq!(solve_linear([[1.0, 2.0], [2.0, 4.0]], [1.0, 2.0]), None);
        assert_eq!(solve_linear([[0.0; 2]; 2], [1.0, 2.0]), None);
    }
}
