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

/// The contacts whose nearest target is one chosen target, stored together (their sensations
/// copied row by row, so a new target reads contiguous memory) and sorted by their distance to
/// the target, farthest first (ties: the lowest contact index first). A new target x that lies
/// d_xt from this target can only take members farther than d_xt / 2 from it (triangle
/// inequality): a prefix. A member taken is marked and left in place until a quarter of the
/// cluster is marked, then the cluster is compacted, in order, and its storage shrunk: every
/// contact's sensation is stored once (about as much memory again as the contacts' sensations).
#[derive(Default)]
struct Cluster {
    index: Vec<u32>,
    /// Each member's distance to the cluster's target, non-increasing.
    distance: Vec<f32>,
    /// Each member's sensation, `fields` values a member.
    rows: Vec<f32>,
    /// Whether each member still belongs here.
    alive: Vec<bool>,
    /// The first member still here (the farthest), `index.len()` if none.
    head: usize,
    taken: usize,
}

/// Members moving to the cluster of a new target, in the order they were found: each contact's
/// index, its distance to the new target, and where its row is (cluster, position).
#[derive(Default)]
struct Incoming {
    index: Vec<u32>,
    distance: Vec<f32>,
    from: Vec<(u32, u32)>,
}

impl Cluster {
    /// A cluster of `index` (contacts at `distance` from the target), sorted; `row(m)` is the
    /// sensation of the m-th.
    fn new<'a>(index: &[u32], distance: &[f32], fields: usize, row: impl Fn(usize) -> &'a [f32]) -> Cluster {
        let mut order: Vec<u32> = (0..index.len() as u32).collect();
        order.sort_unstable_by(|&a, &b| {
            let (a, b) = (a as usize, b as usize);
            distance[b].total_cmp(&distance[a]).then(index[a].cmp(&index[b]))
        });
        let mut rows = Vec::with_capacity(order.len() * fields);
        for &m in &order {
            rows.extend_from_slice(row(m as usize));
        }
        Cluster {
            index: order.iter().map(|&m| index[m as usize]).collect(),
            distance: order.iter().map(|&m| distance[m as usize]).collect(),
            rows,
            alive: vec![true; order.len()],
            head: 0,
            taken: 0,
        }
    }

    /// The farthest member (distance, contact index), or (0, u32::MAX) if none.
    fn far(&self) -> (f32, u32) {
        if self.head < self.index.len() {
            (self.distance[self.head], self.index[self.head])
        } else {
            (0.0, u32::MAX)
        }
    }

    /// Marks as taken, and lists in `to`, the members nearer to `x` than to this cluster's
    /// target (cluster `me`), which lies `d_xt` from x. Returns whether any was taken.
    fn give_up(&mut self, me: usize, x: &[f32], d_xt: f32, fields: usize, to: &mut Incoming) -> bool {
        let before = self.taken;
        for m in self.head..self.index.len() {
            let current = self.distance[m];
            if d_xt >= 2.0 * current {
                break;
            }
            if !self.alive[m] {
                continue;
            }
            let d = sensation_distance2(x, &self.rows[m * fields..(m + 1) * fields]).sqrt();
            if d < current {
                to.index.push(self.index[m]);
                to.distance.push(d);
                to.from.push((me as u32, m as u32));
                self.alive[m] = false;
                self.taken += 1;
            }
        }
        while self.head < self.index.len() && !self.alive[self.head] {
            self.head += 1;
        }
        self.taken > before
    }

    /// Compacts the cluster once a quarter of it was taken (after the rows taken were copied).
    fn tidy(&mut self, fields: usize) {
        if self.taken * 4 > self.index.len() {
            self.compact(fields);
        }
    }

    fn compact(&mut self, fields: usize) {
        let mut kept = 0;
        for m in 0..self.index.len() {
            if self.alive[m] {
                self.index[kept] = self.index[m];
                self.distance[kept] = self.distance[m];
                self.rows.copy_within(m * fields..(m + 1) * fields, kept * fields);
                kept += 1;
            }
        }
        self.index.truncate(kept);
        self.distance.truncate(kept);
        self.rows.truncate(kept * fields);
        // The storage shrinks with the cluster: every contact is stored once, and its copy moves.
        self.index.shrink_to_fit();
        self.distance.shrink_to_fit();
        self.rows.shrink_to_fit();
        self.alive = vec![true; kept];
        self.head = 0;
        self.taken = 0;
    }
}

/// Greedy farthest-point selection in sensation space (docs/design.md#batch-algorithm-1, step 2), starting from the first
/// contact. With `Delta::Auto`, N targets are chosen; with `Delta::Fixed(δ)`, targets are taken
/// farthest-first until N are chosen or the next would lie closer than δ. Ties go to the lowest
/// contact index, so the result is deterministic.
pub fn farthest_point_selection(contacts: &Contacts, targets: usize, delta: Delta) -> Selection {
    let n = contacts.len();
    let fields = contacts.fields;
    let mut sel = Selection {
        chosen: Vec::new(),
        selection_distance: Vec::new(),
        nearest: vec![0; n],
        nearest_distance: vec![f32::INFINITY; n],
    };
    if n == 0 || targets == 0 {
        return sel;
    }
    let mut clusters: Vec<Cluster> = Vec::with_capacity(targets);
    // The chosen targets' sensations, row by row.
    let mut chosen_rows: Vec<f32> = Vec::with_capacity(targets * fields);

    let mut next = 0usize;
    let mut next_distance = f32::INFINITY;
    loop {
        let c = sel.chosen.len();
        sel.chosen.push(next);
        sel.selection_distance.push(next_distance);
        let x = contacts.sensation_of(next);
        chosen_rows.extend_from_slice(x);
        if c == 0 {
            let index: Vec<u32> = (0..n as u32).collect();
            let distance: Vec<f32> = (0..n).map(|i| sensation_distance2(x, contacts.sensation_of(i)).sqrt()).collect();
            clusters.push(Cluster::new(&index, &distance, fields, |m| contacts.sensation_of(m)));
        } else {
            let mut incoming = Incoming::default();
            let mut touched = Vec::new();
            for (t, other) in clusters.iter_mut().enumerate() {
                // Only clusters whose target lies within twice their radius can lose members to x.
                let radius = other.far().0;
                if radius <= 0.0 {
                    continue;
                }
                let d_xt = sensation_distance2(x, &chosen_rows[t * fields..(t + 1) * fields]).sqrt();
                if d_xt >= 2.0 * radius {
                    continue;
                }
                if other.give_up(t, x, d_xt, fields, &mut incoming) {
                    touched.push(t);
                }
            }
            let cluster = Cluster::new(&incoming.index, &incoming.distance, fields, |m| {
                let (t, at) = (incoming.from[m].0 as usize, incoming.from[m].1 as usize);
                &clusters[t].rows[at * fields..(at + 1) * fields]
            });
            for t in touched {
                clusters[t].tidy(fields);
            }
            clusters.push(cluster);
        }

        if sel.chosen.len() >= targets {
            break;
        }
        // The next target: the contact farthest from every target (ties: lowest index).
        let best = clusters
            .iter()
            .map(Cluster::far)
            .filter(|(d, _)| *d > 0.0)
            .max_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
        let Some((d, i)) = best else { break };
        if let Delta::Fixed(delta) = delta {
            if (d as f64) < delta {
                break;
            }
        }
        next = i as usize;
        next_distance = d;
    }
    for (c, cluster) in clusters.iter().enumerate() {
        for m in (0..cluster.index.len()).filter(|&m| cluster.alive[m]) {
            sel.nearest[cluster.index[m] as usize] = c as u32;
            sel.nearest_distance[cluster.index[m] as usize] = cluster.distance[m];
        }
    }
    sel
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
        for (n, fields, k) in [(500, 3, 40), (2000, 8, 100), (300, 20, 300), (3000, 20, 200)] {
            let mut c = random_contacts(n, fields, n as u64);
            // Repeated sensations: ties between contacts and between targets.
            for i in (0..n).step_by(7) {
                let j = (i * 31) % n;
                let row = c.sensation_of(j).to_vec();
                c.sensation[i * fields..(i + 1) * fields].copy_from_slice(&row);
            }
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
                // The first of the nearest targets, at the very same distance.
                let d_best = sensation_distance2(c.sensation_of(sel.chosen[best]), c.sensation_of(i)).sqrt();
                assert_eq!((sel.nearest[i] as usize, sel.nearest_distance[i].to_bits()), (best, d_best.to_bits()));
            }
        }
    }
}
