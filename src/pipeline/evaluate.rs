//! The evaluation stage: rho~ embedded (classical MDS, CCA of its MDS coordinates, CCA of rho~
//! itself), each embedding aligned over the true fingertip positions and measured, the best by
//! trustworthiness + continuity reported; and the evaluation's choice of task (the two targets
//! farthest apart). The truth is read from the body here, for measures only.

use std::collections::BTreeMap;
use std::time::Instant;

use crate::config::Config;
use crate::embed;
use crate::eval;
use crate::map::KernelMap;
use crate::metric::Metric;
use crate::report::{EmbeddingMetrics, EmbeddingQuality};
use crate::world::Body;

/// The embeddings of rho~ and their evaluation against the truth.
#[derive(Debug, Clone)]
pub struct Evaluation {
    pub metrics: EmbeddingMetrics,
    /// The reported embedding, aligned over the truth (n × truth dim; NaN if not alignable).
    pub aligned: Vec<f64>,
    /// True fingertip positions of the targets (n × 3 per tip, tips in the order matched).
    pub truth: Vec<f64>,
    pub intrinsic_dimension: f64,
    pub intrinsic_dimension_truth: f64,
}

/// The targets' truth: their fingertips, n × (3 · tips).
pub fn target_truth(body: &Body, map: &KernelMap) -> Vec<f64> {
    map.target_motor
        .iter()
        .flat_map(|q| {
            let tips = body.tips(&q.map(|v| v as f64));
            tips.tips().iter().flatten().copied().collect::<Vec<f64>>()
        })
        .collect()
}

/// How well the map's kernel sets still fit the body as it is (`metrics.json` `world`): of the
/// targets' motor configurations, the fraction that touches the body now, and the fraction whose
/// sensation now (as perceived) lies within δ/2 of the target's, i.e. that would still join its
/// own set. Both are 1 in a world that never changed; after a change they say how much of the map
/// describes a body that is gone (the truth columns alone cannot: a moved body leaves where a
/// configuration puts the fingertip unchanged).
pub fn world_fit(config: &Config, body: &Body, map: &KernelMap) -> serde_json::Value {
    let n = map.len();
    let mut sensation = vec![0f32; body.fields()];
    let (mut touching, mut alike) = (0usize, 0usize);
    for (i, q) in map.target_motor.iter().enumerate() {
        if !body.sense(&q.map(|v| v as f64), &mut sensation) {
            continue;
        }
        touching += 1;
        crate::map::perceive(&mut sensation, config.map.sensation_exponent);
        let d2: f64 = sensation.iter().zip(map.target(i)).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum();
        if d2.sqrt() <= map.delta / 2.0 {
            alike += 1;
        }
    }
    let fraction = |k: usize| if n == 0 { f64::NAN } else { k as f64 / n as f64 };
    serde_json::json!({
        "changes": config.changes.len(),
        "targets_touching": fraction(touching),
        "targets_felt_alike": fraction(alike),
    })
}

/// CCA's input space: rho~'s classical MDS in this many times the output dimension (6 for one
/// tip, 12 for two). CCA reduces points of an input space, and rho~ is far from Euclidean: about
/// half the eigenvalues of its double-centred matrix are negative, the most negative a tenth of
/// the largest, as large as the 4th–8th positive ones. CCA of rho~ itself follows that local
/// distortion and lost to MDS everywhere (two-tip cube 0.9891 / 0.9869 against MDS 0.9897 /
/// 0.9926); of these coordinates it gives 0.9902 / 0.9925, and the two-tip sphere 0.9941 /
/// 0.9933 (MDS 0.9934 / 0.9931). (Measured on the walks before the random-number change of
/// `rng`; on the present ones: two-tip cube 0.9894 / 0.9923 against MDS 0.9888 / 0.9921.) Exactly the signal rank (the eigenvalue gap after 3 components
/// for one tip, after 8 for two: the tips' midpoint and the symmetric square of their offset)
/// keeps too little local detail (two-tip cube 0.9898 with 9); 16 gives 0.9904 at twice the MDS
/// cost. CCA of rho~ itself is computed as well and wins once rho~ is cleaner: on the two-tip
/// cube with perceived sensations (`map.sensation_exponent = 0.2`) it gives 0.9926 / 0.9936
/// against 0.9889 / 0.9912 for CCA of these coordinates.
pub const CCA_INPUT_DIMS_PER_OUTPUT: usize = 2;

/// MDS of rho~ and CCA of its MDS coordinates in [`CCA_INPUT_DIMS_PER_OUTPUT`] × dim (started
/// from the MDS), aligned over the truth and measured (trustworthiness, continuity at k = 10,
/// Horn/Umeyama residual); the better of the two by T + C is reported.
pub fn evaluate(
    config: &Config,
    body: &Body,
    map: &KernelMap,
    metric: &Metric,
    timer_out: &mut BTreeMap<String, f64>,
) -> Evaluation {
    evaluate_rho_tilde(config, body.fingertip_count(), &metric.rho_tilde.to_f64(), target_truth(body, map), timer_out)
}

/// [`evaluate`] from rho~ (n × n) and the targets' truth (n × 3 · `tips`, as [`target_truth`]
/// gives it): the embedding stage alone, for re-running it on a saved map.
pub fn evaluate_rho_tilde(
    config: &Config,
    tips: usize,
    rho_tilde: &[f64],
    truth: Vec<f64>,
    timer_out: &mut BTreeMap<String, f64>,
) -> Evaluation {
    let truth_dim = 3 * tips;
    let n = truth.len() / truth_dim.max(1);
    let dim = config.embed.dim;
    let rho_tilde = &rho_tilde[..(n * n).min(rho_tilde.len())];
    let truth_distances =
        if tips == 1 { embed::distance_matrix(&truth, n, 3) } else { embed::unordered_pair_distance_matrix(&truth, n) };
    let t = Instant::now();
    let mds = embed::classical_mds(rho_tilde, n, dim);
    timer_out.insert("mds".into(), t.elapsed().as_secs_f64());
    let t = Instant::now();
    // CCA reduces points, so it is given rho~'s MDS coordinates in twice the output dimension.
    let cca_input = embed::mds_distances(rho_tilde, n, CCA_INPUT_DIMS_PER_OUTPUT * dim);
    let cca = embed::cca(&cca_input, n, dim, &mds, config.embed.cca_epochs, config.seed);
    timer_out.insert("cca".into(), t.elapsed().as_secs_f64());
    // And CCA of rho~ itself (the paper's step 5): see [`CCA_INPUT_DIMS_PER_OUTPUT`].
    let t = Instant::now();
    let cca_rho = embed::cca(rho_tilde, n, dim, &mds, config.embed.cca_epochs, config.seed);
    timer_out.insert("cca_rho_tilde".into(), t.elapsed().as_secs_f64());
    let t = Instant::now();
    let measure = |points: &[f64]| measure_embedding(config, tips, points, &truth, &truth_distances);
    // The best by T + C; on a tie the earlier (MDS, then CCA of its coordinates).
    let mut candidates = vec![("mds", measure(&mds)), ("cca", measure(&cca)), ("cca-rho~", measure(&cca_rho))];
    let score = |q: &EmbeddingQuality| q.trustworthiness + q.continuity;
    let mut best_at = 0;
    for (i, c) in candidates.iter().enumerate() {
        if score(&c.1 .0) > score(&candidates[best_at].1 .0) {
            best_at = i;
        }
    }
    let (q_mds, q_cca, q_cca_rho) =
        (candidates[0].1 .0.clone(), candidates[1].1 .0.clone(), candidates[2].1 .0.clone());
    let (method, (best, aligned, matched_truth)) = candidates.swap_remove(best_at);
    let metrics = EmbeddingMetrics {
        dim,
        method: method.into(),
        trustworthiness: best.trustworthiness,
        continuity: best.continuity,
        residual_rms_over_size: best.residual_rms_over_size,
        mds: q_mds,
        cca: q_cca,
        cca_rho_tilde: q_cca_rho,
    };
    let intrinsic_dimension = eval::correlation_dimension(rho_tilde, n, 0.01, 0.1);
    let intrinsic_dimension_truth = eval::correlation_dimension(&truth_distances, n, 0.01, 0.1);
    timer_out.insert("evaluate".into(), t.elapsed().as_secs_f64());
    Evaluation { metrics, aligned, truth: matched_truth, intrinsic_dimension, intrinsic_dimension_truth }
}

/// An embedding (n × `embed.dim`) measured against the truth (n × 3 · `tips`) and its distances:
/// trustworthiness and continuity at k = 10, and aligned over the truth (similarity, mirror
/// allowed; two tips: each pair's order matched). Gives the quality, the aligned embedding and
/// the truth in the order matched.
pub fn measure_embedding(
    config: &Config,
    tips: usize,
    points: &[f64],
    truth: &[f64],
    truth_distances: &[f64],
) -> (EmbeddingQuality, Vec<f64>, Vec<f64>) {
    let truth_dim = 3 * tips;
    let n = truth.len() / truth_dim.max(1);
    let dim = config.embed.dim;
    let k = 10;
    let d = embed::distance_matrix(points, n, dim);
    let trust = eval::trustworthiness(truth_distances, &d, n, k);
    let cont = eval::continuity(truth_distances, &d, n, k);
    // Align in the truth's dimension (pad with zeros if the embedding has fewer).
    if dim > truth_dim {
        return (
            EmbeddingQuality {
                trustworthiness: trust,
                continuity: cont,
                residual_rms_over_size: f64::NAN,
                mirrored: false,
            },
            vec![f64::NAN; n * truth_dim],
            truth.to_vec(),
        );
    }
    let padded: Vec<f64> =
        (0..n).flat_map(|i| (0..truth_dim).map(move |c| if c < dim { points[i * dim + c] } else { 0.0 })).collect();
    let (alignment, matched_truth) = if tips == 1 {
        (eval::align_similarity(&padded, truth, n, truth_dim, true), truth.to_vec())
    } else {
        let (a, swapped) = eval::align_unordered_pairs(&padded, truth, n, true);
        let matched: Vec<f64> = (0..n)
            .flat_map(|i| {
                let row = &truth[i * 6..i * 6 + 6];
                if swapped[i] {
                    [row[3], row[4], row[5], row[0], row[1], row[2]]
                } else {
                    [row[0], row[1], row[2], row[3], row[4], row[5]]
                }
            })
            .collect();
        (a, matched)
    };
    (
        EmbeddingQuality {
            trustworthiness: trust,
            continuity: cont,
            residual_rms_over_size: alignment.residual_rms / config.body.size_mm,
            mirrored: alignment.mirrored,
        },
        alignment.aligned,
        matched_truth,
    )
}

/// The evaluation's choice of task: the two targets whose fingertips lie farthest apart (two
/// tips: by the unordered-pair distance).
pub fn farthest_targets(body: &Body, map: &KernelMap) -> (usize, usize) {
    let n = map.len();
    let truth = target_truth(body, map);
    let d = if body.fingertip_count() == 1 {
        embed::distance_matrix(&truth, n, 3)
    } else {
        embed::unordered_pair_distance_matrix(&truth, n)
    };
    let mut best = (0, 0, -1.0);
    for i in 0..n {
        for j in i + 1..n {
            if d[i * n + j] > best.2 && map.set_size(i) > 0 && map.set_size(j) > 0 {
                best = (i, j, d[i * n + j]);
            }
        }
    }
    (best.0, best.1)
}
