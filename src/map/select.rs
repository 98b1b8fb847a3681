//! Farthest-point selection of the target sensations (the paper's Algorithm 1, step 2;
//! docs/design.md#batch-algorithm-1), keeping every contact's nearest target, and δ = "auto" (the targets' smallest distance).
//!
//! A new target can only take contacts from clusters whose target lies within twice the
//! cluster's radius (triangle inequality), so late selections touch a small part of the data.
//! The nearest-target assignment it maintains is exact, which gives S^(i) for free.

use crate::config::Delta;
use crate::contacts::Contacts;

use super::sensation_distance2;

/// Targets chosen by farthest-point selection, with each contact's nearest target.
#[derive(Debug, Clone)]
pub struct Selection {
    /// Indices of the chosen contacts, in selection order.
    pub chosen: Vec<usize>,
    /// The distance of each chosen target to the earlier ones at the time it was chosen
    /// (non-increasing; the first is +∞).
    pub selection_distance: Vec<f32>,
    /// For each contact, the index (into `chosen`) of its nearest target.
    pub nearest: Vec<u32>,
    /// For each contact, the distance to that target.
    pub nearest_distance: Vec<f32>,
}

/// Greedy farthest-point selection in sensation space (docs/design.md#batch-algorithm-1, step 2), starting from the first
/// contact. With `Delta::Auto`, N targets are chosen; with `Delta::Fixed(δ)`, targets are taken
/// farthest-first until N are chosen or the next would lie closer than δ. Ties go to the lowest
/// contact index, so the result is deterministic.
pub fn farthest_point_selection(contacts: &Contacts, targets: usize, delta: Delta) -> Selection {
    let n = contacts.len();
    let mut sel = Selection {
        chosen: Vec::new(),
        selection_distance: Vec::new(),
        nearest: vec![0; n],
        nearest_distance: vec![f32::INFINITY; n],
    };
    if n == 0 || targets == 0 {
        return sel;
    }
    // Cluster c: the contacts whose nearest target is chosen[c]; its farthest member and radius.
    let mut clusters: Vec<Vec<u32>> = Vec::with_capacity(targets);
    let mut far: Vec<(f32, u32)> = Vec::with_capacity(targets);
    let s = |i: usize| contacts.sensation_of(i);

    let mut next = 0usize;
    let mut next_distance = f32::INFINITY;
    loop {
        let c = sel.chosen.len();
        sel.chosen.push(next);
        sel.selection_distance.push(next_distance);
        let x = s(next);
        let mut cluster = Vec::new();
        if c == 0 {
            cluster.reserve(n);
            for i in 0..n {
                sel.nearest_distance[i] = sensation_distance2(x, s(i)).sqrt();
                cluster.push(i as u32);
            }
        } else {
            // Only clusters whose target lies within twice their radius can lose members to x.
            for t in 0..c {
                let radius = far[t].0;
                if radius <= 0.0 {
                    continue;
                }
                let d_xt = sensation_distance2(x, s(sel.chosen[t])).sqrt();
                if d_xt >= 2.0 * radius {
                    continue;
                }
                let mut kept = Vec::with_capacity(clusters[t].len());
                let mut changed = false;
                for &i in &clusters[t] {
                    let i = i as usize;
                    let current = sel.nearest_distance[i];
                    if d_xt < 2.0 * current {
                        let d = sensation_distance2(x, s(i)).sqrt();
                        if d < current {
                            sel.nearest_distance[i] = d;
                            sel.nearest[i] = c as u32;
                            cluster.push(i as u32);
                            changed = true;
                            continue;
                        }
                    }
                    kept.push(i as u32);
                }
                if changed {
                    clusters[t] = kept;
                    far[t] = farthest(&clusters[t], &sel.nearest_distance);
                }
            }
            cluster.sort_unstable();
        }
        far.push(farthest(&cluster, &sel.nearest_distance));
        clusters.push(cluster);

        if sel.chosen.len() >= targets {
            break;
        }
        // The next target: the contact farthest from every target (ties: lowest index).
        let best = far.iter().filter(|(d, _)| *d > 0.0).max_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
        let Some(&(d, i)) = best else { break };
        if let Delta::Fixed(delta) = delta {
            if (d as f64) < delta {
                break;
            }
        }
        next = i as usize;
        next_distance = d;
    }
    sel
}

fn farthest(cluster: &[u32], distance: &[f32]) -> (f32, u32) {
    let mut best = (0.0f32, u32::MAX);
    for &i in cluster {
        let d = distance[i as usize];
        if d > best.0 || (d == best.0 && i < best.1) {
            best = (d, i);
        }
    }
    best
}

/// The smallest distance between two of the given sensations (brute force over pairs).
pub fn smallest_pairwise_distance(contacts: &Contacts, chosen: &[usize]) -> f64 {
    let mut best = f32::INFINITY;
    for (a, &i) in chosen.iter().enumerate() {
        for &j in &chosen[a + 1..] {
            best = best.min(sensation_distance2(contacts.sensation_of(i), contacts.sensation_of(j)));
        }
    }
    (best as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::testing::random_contacts;

    /// Plain O(N·n) farthest-point selection, the reference.
    fn naive_fps(c: &Contacts, targets: usize) -> Vec<usize> {
        let mut chosen = vec![0usize];
        let mut d: Vec<f32> =
            (0..c.len()).map(|i| sensation_distance2(c.sensation_of(0), c.sensation_of(i)).sqrt()).collect();
        while chosen.len() < targets {
            let mut best = (0.0f32, usize::MAX);
            for (i, &v) in d.iter().enumerate() {
                if v > best.0 {
                    best = (v, i);
                }
            }
            if best.1 == usize::MAX {
                break;
            }
            chosen.push(best.1);
            for i in 0..c.len() {
                d[i] = d[i].min(sensation_distance2(c.sensation_of(best.1), c.sensation_of(i)).sqrt());
            }
        }
        chosen
    }

    #[test]
    fn pruned_selection_equals_naive() {
        for (n, fields, k) in [(500, 3, 40), (2000, 8, 100), (300, 20, 300)] {
            let c = random_contacts(n, fields, n as u64);
            let sel = farthest_point_selection(&c, k, Delta::Auto);
            assert_eq!(sel.chosen, naive_fps(&c, k), "n={n} fields={fields}");
            // The nearest assignment is exact.
            for i in 0..n {
                let (best, _) = sel
                    .chosen
                    .iter()
                    .enumerate()
                    .map(|(t, &ct)| (t, sensation_distance2(c.sensation_of(ct), c.sensation_of(i))))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .unwrap();
                let d_best = sensation_distance2(c.sensation_of(sel.chosen[best]), c.sensation_of(i)).sqrt();
                assert!((sel.nearest_distance[i] - d_best).abs() < 1e-5);
            }
        }
    }
}
