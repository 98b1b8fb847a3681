//! Kernel sets (the paper's Algorithm 1, Eq. 10–13): target sensations by farthest-point
//! selection, the sets S^(i) of contact sensations within δ/2 of target i, and the kernel sets
//! K^(i) of their motor configurations.
//!
//! Farthest-point selection keeps every contact's nearest target and distance; a new target can
//! only take contacts from clusters whose target lies within twice the cluster's radius
//! (triangle inequality), so late selections touch a small part of the data. The nearest-target
//! assignment it maintains is exact, which gives S^(i) for free.
//!
//! The online, incremental mapper lives in [`online`].

mod cells;
pub mod online;

use crate::config::Delta;
use crate::contacts::Contacts;
use crate::motor::{Posture, JOINTS};

/// The agent's perception of a sensation: each value s becomes s^γ (γ = `map.sensation_exponent`,
/// in (0, 1]; 1 leaves the sensation as it is). Zero stays zero, so "no touch" is still the zero
/// vector, and the order of values within a field is kept. Every agent-side distance between
/// sensations (targets, δ, S^(i), the planner's goal test) is taken between perceived sensations.
///
/// Why: with two fingertips a field feels the nearer tip (Eq. 8), so most fields feel a tip far
/// away, with values of a few hundredths. Between raw values those fields hardly count, and the
/// farther tip's position is under-resolved: on the two-tip cube sensations within δ/2 of one
/// target came from tip pairs up to 85 mm apart (one tip mirrored across the cube), a set that
/// joins two far regions and short-cuts rho~. A compressive exponent (Stevens' power law) gives
/// weak fields their share: with γ = 0.2 the sets' spread is 7–16 mm (max ~60) instead of up to
/// 85, and rho~ itself ranks neighbours at T 0.991 instead of 0.983.
pub fn perceive(sensation: &mut [f32], exponent: f64) {
    if exponent == 1.0 {
        return;
    }
    let g = exponent as f32;
    for v in sensation {
        *v = if *v > 0.0 { v.powf(g) } else { 0.0 };
    }
}

/// The inverse of [`perceive`]: the sensation a perceived one came from.
pub fn unperceive(perceived: &mut [f32], exponent: f64) {
    if exponent == 1.0 {
        return;
    }
    let g = (1.0 / exponent) as f32;
    for v in perceived {
        *v = if *v > 0.0 { v.powf(g) } else { 0.0 };
    }
}

/// Squared Euclidean distance between two sensations.
#[inline]
pub fn sensation_distance2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// The learned map: target sensations and their kernel sets, members stored set by set.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KernelMap {
    /// S, values per sensation.
    pub fields: usize,
    /// δ in force (Eq. 10–11).
    pub delta: f64,
    /// N target sensations, `fields` values each.
    pub targets: Vec<f32>,
    /// The motor configuration of the contact each target was taken from.
    pub target_motor: Vec<[f32; JOINTS]>,
    /// Members of set i: `members[set_offsets[i]..set_offsets[i + 1]]`.
    pub set_offsets: Vec<usize>,
    /// Motor configurations of the members, rad (K^(i), Eq. 12).
    pub members: Vec<[f32; JOINTS]>,
}

impl KernelMap {
    /// Number of kernel sets.
    pub fn len(&self) -> usize {
        self.target_motor.len()
    }

    pub fn is_empty(&self) -> bool {
        self.target_motor.is_empty()
    }

    pub fn target(&self, i: usize) -> &[f32] {
        &self.targets[i * self.fields..(i + 1) * self.fields]
    }

    pub fn set(&self, i: usize) -> &[[f32; JOINTS]] {
        &self.members[self.set_offsets[i]..self.set_offsets[i + 1]]
    }

    pub fn set_size(&self, i: usize) -> usize {
        self.set_offsets[i + 1] - self.set_offsets[i]
    }

    /// Builds the set-by-set layout from per-set member lists.
    pub fn from_sets(
        fields: usize,
        delta: f64,
        targets: Vec<f32>,
        target_motor: Vec<[f32; JOINTS]>,
        sets: &[Vec<[f32; JOINTS]>],
    ) -> KernelMap {
        let mut set_offsets = Vec::with_capacity(sets.len() + 1);
        let mut members = Vec::with_capacity(sets.iter().map(Vec::len).sum());
        set_offsets.push(0);
        for s in sets {
            members.extend_from_slice(s);
            set_offsets.push(members.len());
        }
        KernelMap { fields, delta, targets, target_motor, set_offsets, members }
    }

    /// The same map with at most `cap` members per set, spread by farthest-point selection in
    /// motor space (the members rho was computed over, with `map.rho_members`).
    pub fn spread_capped(&self, cap: usize) -> KernelMap {
        let sets: Vec<Vec<[f32; JOINTS]>> = (0..self.len())
            .map(|i| {
                let set = self.set(i);
                let coords: Vec<_> = set.iter().map(crate::motor::chordal).collect();
                crate::metric::spread_indices(&coords, cap).into_iter().map(|m| set[m]).collect()
            })
            .collect();
        KernelMap::from_sets(self.fields, self.delta, self.targets.clone(), self.target_motor.clone(), &sets)
    }

    /// The kernel set whose target sensation is nearest to `sensation`, and the distance.
    pub fn nearest_target(&self, sensation: &[f32]) -> Option<(usize, f32)> {
        (0..self.len())
            .map(|i| (i, sensation_distance2(self.target(i), sensation)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, d2)| (i, d2.sqrt()))
    }
}

impl crate::metric::MemberSets for KernelMap {
    fn len(&self) -> usize {
        KernelMap::len(self)
    }
    fn set(&self, i: usize) -> &[Posture] {
        KernelMap::set(self, i)
    }
}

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

/// Greedy farthest-point selection in sensation space (DESIGN §3 step 2), starting from the first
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

/// The whole of Algorithm 1's set construction: targets, δ, S^(i), K^(i).
pub fn build_kernel_sets(contacts: &Contacts, targets: usize, delta: Delta) -> KernelMap {
    let sel = farthest_point_selection(contacts, targets, delta);
    let delta = match delta {
        Delta::Fixed(d) => d,
        Delta::Auto => smallest_pairwise_distance(contacts, &sel.chosen),
    };
    kernel_sets_from_selection(contacts, &sel, delta)
}

/// S^(i) = contacts within δ/2 of target i (Eq. 10); their motor configurations form K^(i).
pub fn kernel_sets_from_selection(contacts: &Contacts, sel: &Selection, delta: f64) -> KernelMap {
    let n_targets = sel.chosen.len();
    let mut sets: Vec<Vec<[f32; JOINTS]>> = vec![Vec::new(); n_targets];
    let half = (delta / 2.0) as f32;
    for i in 0..contacts.len() {
        if sel.nearest_distance[i] <= half {
            sets[sel.nearest[i] as usize].push(contacts.motor[i]);
        }
    }
    let mut targets = Vec::with_capacity(n_targets * contacts.fields);
    for &c in &sel.chosen {
        targets.extend_from_slice(contacts.sensation_of(c));
    }
    let target_motor = sel.chosen.iter().map(|&c| contacts.motor[c]).collect();
    KernelMap::from_sets(contacts.fields, delta, targets, target_motor, &sets)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_contacts(n: usize, fields: usize, seed: u64) -> Contacts {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut c = Contacts::new(fields);
        for i in 0..n {
            let s: Vec<f32> = (0..fields).map(|_| rng.random::<f32>()).collect();
            let q = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
            c.push(q, &s, i as u64);
        }
        c
    }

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
    fn perception_keeps_zero_and_order_and_inverts() {
        let raw = [0.0f32, 1e-4, 0.01, 0.3, 1.0];
        let mut p = raw;
        perceive(&mut p, 1.0);
        assert_eq!(p, raw);
        perceive(&mut p, 0.2);
        assert_eq!(p[0], 0.0);
        assert!(p.windows(2).all(|w| w[0] < w[1]) && p[4] == 1.0);
        assert!((p[2] - 0.01f32.powf(0.2)).abs() < 1e-6);
        unperceive(&mut p, 0.2);
        for (a, b) in p.iter().zip(raw) {
            assert!((a - b).abs() <= 1e-5 * b.max(1e-3), "{a} {b}");
        }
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

    #[test]
    fn targets_are_delta_apart_and_members_within_half_delta() {
        let c = random_contacts(3000, 5, 9);
        for delta in [Delta::Auto, Delta::Fixed(0.6)] {
            let map = build_kernel_sets(&c, 150, delta);
            for i in 0..map.len() {
                for j in i + 1..map.len() {
                    assert!(sensation_distance2(map.target(i), map.target(j)).sqrt() as f64 >= map.delta - 1e-6);
                }
            }
            // Every contact within δ/2 of a target is a member of that target's set, and only those.
            let mut expected = 0;
            for i in 0..c.len() {
                for t in 0..map.len() {
                    if (sensation_distance2(map.target(t), c.sensation_of(i)).sqrt() as f64) <= map.delta / 2.0 {
                        expected += 1;
                        assert!(map.set(t).contains(&c.motor[i]));
                    }
                }
            }
            assert_eq!(map.members.len(), expected);
            if let Delta::Fixed(d) = delta {
                assert_eq!(map.delta, d);
                assert!(map.len() < 150, "with δ = 0.6 the cap should not be reached");
            } else {
                assert_eq!(map.len(), 150);
            }
        }
    }
}
