//! The member net of `map.net_members` = K: each kernel set keeps at most K members, chosen
//! online so that they cover every member that arrived.
//!
//! A set's net has a spacing s (0 until the set first holds more than K members), and each kept
//! member k a radius r_k: every member k stands for lies within r_k of it. A new member nearer
//! than s to a kept one is not kept, the nearest kept one k standing for it (r_k grows to their
//! distance if it was smaller). When a kept member makes K + 1, the set is thinned: s becomes the
//! larger of 2s and the smallest distance between two kept members, the members are gone through
//! in slot order and one, m, is let go when a member kept before it lies within s; the nearest
//! such k then stands for m and all m stood for (r_k ≥ d(k, m) + r_m). So every member that ever
//! arrived lies within R = max r_k of a kept one (the set's net radius).
//!
//! rho is never recomputed for the net: an entry keeps the smallest distance over every pair of
//! members that were kept together when the later of the two arrived (a member let go leaves its
//! pairs behind; a set is thinned only after a flush, so that this does not depend on how the
//! batches were grouped into flushes). That value lies
//! between the exact rho over every member that arrived and rho over the members kept now, which
//! exceeds the exact rho by at most R_i + R_j (a closest pair of arrived members lies within R_i
//! and R_j of kept ones). [`OnlineMapper::rho_error_bound`] states the largest such bound.

use crate::metric::{nearest_members, SetColumns};
use crate::motor::{chordal, chordal_distance2, CHORDAL};

use super::{MapEvent, OnlineMapper};

/// [`OnlineMapper::rho_error_bound`] of a mapper with `member_cap` and the largest net radius
/// `net_radius` (what a reader of the mapper's status knows).
pub fn rho_error_bound(member_cap: Option<usize>, net_radius: f64) -> Option<f64> {
    member_cap.is_none().then_some(2.0 * net_radius)
}

impl OnlineMapper {
    /// Whether the net keeps a new member of `set` at chordal point `c`; a member it does not
    /// keep is counted and widens the set's radius.
    pub(super) fn net_admits(&mut self, set: usize, c: &[f32; CHORDAL]) -> bool {
        let s = &mut self.sets[set];
        if s.spacing <= 0.0 || s.columns.is_empty() {
            return true;
        }
        let mut nearest = [(s.spacing * s.spacing, u32::MAX)];
        nearest_members(std::slice::from_ref(c), &s.columns, &mut nearest);
        if nearest[0].1 == u32::MAX {
            return true;
        }
        let (d2, k) = nearest[0];
        s.radii[k as usize] = s.radii[k as usize].max(d2.max(0.0).sqrt());
        self.stats.dropped_by_net += 1;
        false
    }

    /// After a member joined `set`: thins it if it now holds more than K members.
    pub(super) fn net_thin_if_full(&mut self, set: usize) {
        let Some(k) = self.net_members else { return };
        if self.sets[set].members.len() <= k {
            return;
        }
        // rho first takes every pair the members kept so far make, so that which pairs enter it
        // follows from the order of arrival alone, not from when flushes happen.
        self.flush();
        let rows = self.sets[set].columns.rows().to_vec();
        let mut smallest2 = f32::INFINITY;
        for a in 0..rows.len() {
            for b in a + 1..rows.len() {
                smallest2 = smallest2.min(chordal_distance2(&rows[a], &rows[b]));
            }
        }
        let mut spacing = (2.0 * self.sets[set].spacing).max(smallest2.sqrt()).max(f32::MIN_POSITIVE);
        let (dropped, radii) = loop {
            let (mut kept, mut dropped, mut radii) = (Vec::new(), Vec::new(), self.sets[set].radii.clone());
            for (m, row) in rows.iter().enumerate() {
                let nearest = kept
                    .iter()
                    .map(|&k: &usize| (chordal_distance2(row, &rows[k]), k))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                match nearest {
                    Some((d2, k)) if d2 <= spacing * spacing => {
                        radii[k] = radii[k].max(d2.max(0.0).sqrt() + radii[m]);
                        dropped.push(m);
                    }
                    _ => kept.push(m),
                }
            }
            if kept.len() <= k {
                break (dropped, radii);
            }
            spacing *= 2.0;
        };
        let s = &mut self.sets[set];
        s.spacing = spacing;
        s.radii = radii;
        self.stats.thinned_by_net += dropped.len() as u64;
        for &slot in dropped.iter().rev() {
            self.remove_member(set, slot as u32);
        }
        let rows: Vec<[f32; CHORDAL]> = self.sets[set].members.iter().map(chordal).collect();
        self.sets[set].columns = SetColumns::new(rows);
        if self.cells.is_built() {
            // Its entries name slots that moved: built again from the members at the next flush.
            self.cells.clear();
        }
    }

    /// Removes the member in `slot` of `set`, the set's last member taking its slot, and renames
    /// that slot wherever it is noted (pending, replaced, the closest pairs of the set's row).
    fn remove_member(&mut self, set: usize, slot: u32) {
        let n = self.rho.n;
        let s = &mut self.sets[set];
        let last = (s.members.len() - 1) as u32;
        s.members.swap_remove(slot as usize);
        s.radii.swap_remove(slot as usize);
        let rename = |v: &mut Vec<u32>| {
            v.retain(|&x| x != slot);
            for x in v.iter_mut() {
                if *x == last {
                    *x = slot;
                }
            }
        };
        rename(&mut s.pending);
        rename(&mut s.replaced);
        for c in &mut self.closest[set * n..set * n + n] {
            if *c == slot {
                *c = u32::MAX;
            } else if *c == last {
                *c = slot;
            }
        }
        if self.record_events {
            self.events.push(MapEvent::RemovedMember { set: set as u32, slot });
        }
    }

    /// The largest net radius over the sets (0 without a net).
    pub fn net_radius(&self) -> f32 {
        self.sets.iter().flat_map(|s| s.radii.iter().copied()).fold(0.0, f32::max)
    }

    /// How far the mapper's rho may exceed the exact rho over every member that arrived: R_i +
    /// R_j at most, so twice the largest net radius (0 without a net); None with a member cap
    /// (dropping or replacing members past it bounds nothing).
    pub fn rho_error_bound(&self) -> Option<f64> {
        rho_error_bound(self.member_cap, self.net_radius() as f64)
    }

    /// Each set's net radius R: every member that arrived lies within R of a kept one.
    pub fn net_radii(&self) -> Vec<f32> {
        self.sets.iter().map(|s| s.radii.iter().copied().fold(0.0, f32::max)).collect()
    }

    /// The counters with the net's figures, for metrics.json's `online` section.
    pub fn report_json(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self.stats()).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.insert("net_members".into(), serde_json::json!(self.net_members.unwrap_or(0)));
            o.insert("net_radius".into(), serde_json::json!(self.net_radius()));
            o.insert("rho_error_bound".into(), serde_json::json!(self.rho_error_bound()));
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::contacts::Contacts;
    use crate::map::online::testing::{contacts, scenario};
    use crate::motor::JOINTS;

    /// `c` fed to a new mapper of `config` in batches of `batch`, flushed every `flush_every`.
    fn fed(config: &crate::config::Config, c: &Contacts, batch: usize, flush_every: usize) -> OnlineMapper {
        let mut m = OnlineMapper::new(config).unwrap();
        for (k, start) in (0..c.len()).step_by(batch).enumerate() {
            let end = (start + batch).min(c.len());
            m.ingest_batch_deferred(k as u64, &c.motor[start..end], &c.sensation[start * c.fields..end * c.fields])
                .unwrap();
            if k % flush_every == flush_every - 1 {
                m.flush_pending();
            }
        }
        m.flush_pending();
        m.finish_calibration();
        m
    }

    fn distance(a: &[f32; JOINTS], b: &[f32; JOINTS]) -> f32 {
        chordal_distance2(&chordal(a), &chordal(b)).sqrt()
    }

    /// The net against the exact mapper fed the same contacts: at most K members a set, every
    /// member that arrived within the set's radius of a kept one, and exact rho ≤ the net's rho
    /// ≤ exact rho + R_i + R_j. Returns how many sets were thinned.
    fn check_net(exact: &OnlineMapper, net: &OnlineMapper, k: usize) -> usize {
        let (all, kept) = (exact.to_kernel_map(), net.to_kernel_map());
        assert_eq!(all.targets, kept.targets);
        let radii = net.net_radii();
        let mut thinned = 0;
        for i in 0..all.len() {
            assert!(kept.set_size(i) <= k, "set {i}: {} members", kept.set_size(i));
            thinned += usize::from(kept.set_size(i) < all.set_size(i));
            for q in all.set(i) {
                let near = kept.set(i).iter().map(|p| distance(p, q)).fold(f32::INFINITY, f32::min);
                assert!(near <= radii[i] + 1e-4, "set {i}: a member {near} from the kept ones, radius {}", radii[i]);
            }
        }
        let (exact_rho, rho) = (exact.rho(), net.rho());
        for i in 0..all.len() {
            for j in 0..all.len() {
                let (a, b) = (exact_rho.get(i, j), rho.get(i, j));
                if i == j || !a.is_finite() {
                    continue;
                }
                let slack = 1e-4 * (1.0 + a);
                assert!(b >= a - slack && b <= a + radii[i] + radii[j] + slack, "rho({i}, {j}): exact {a}, net {b}");
            }
        }
        assert!(net.rho_error_bound().is_some_and(|e| e >= 2.0 * radii.iter().copied().fold(0.0, f32::max) as f64));
        thinned
    }

    #[test]
    fn the_net_covers_the_sets_and_bounds_rho_on_the_sphere() {
        let base = ["explore.walks=4", "explore.steps=50000", "map.targets=100", "map.calibration_contacts=300"];
        let c = contacts(&scenario(&base));
        let exact = fed(&scenario(&base), &c, 64, 1);
        for k in [2usize, 5, 16] {
            let config = scenario(&[&base[..], &[&format!("map.net_members={k}")]].concat());
            let net = fed(&config, &c, 64, 1);
            let thinned = check_net(&exact, &net, k);
            if k <= 5 {
                assert!(thinned > 10, "K {k}: only {thinned} sets thinned");
                assert!(net.stats().thinned_by_net > 0 && net.stats().dropped_by_net > 0);
            }
        }
    }

    #[test]
    fn the_net_map_does_not_depend_on_batches_flushes_or_threads() {
        let sets = [
            "explore.walks=4",
            "explore.steps=50000",
            "map.targets=100",
            "map.calibration_contacts=300",
            "map.net_members=4",
        ];
        let config = scenario(&sets);
        let c = contacts(&config);
        let one = fed(&config, &c, 64, 1);
        let mut other = OnlineMapper::new(&config).unwrap();
        other.set_threads(2);
        other.plain_pairs_per_thread = 1;
        for (k, start) in (0..c.len()).step_by(7).enumerate() {
            let end = (start + 7).min(c.len());
            other
                .ingest_batch_deferred(k as u64, &c.motor[start..end], &c.sensation[start * c.fields..end * c.fields])
                .unwrap();
            if k % 5 == 4 {
                other.flush_pending();
            }
        }
        other.flush_pending();
        assert_eq!(one.to_kernel_map(), other.to_kernel_map());
        assert_eq!(one.rho().values, other.rho().values);
        assert_eq!(one.net_radii(), other.net_radii());
    }

    /// Contacts around a few sensations, at motor configurations spread or clustered.
    fn synthetic() -> impl Strategy<Value = Contacts> {
        (1usize..5, 20usize..300, any::<u64>()).prop_map(|(centres, n, seed)| {
            use rand::{Rng, SeedableRng};
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let fields = 20;
            let centre: Vec<Vec<f32>> =
                (0..centres).map(|_| (0..fields).map(|_| rng.random_range(0.0..1.0)).collect()).collect();
            let mut c = Contacts::new(fields);
            for i in 0..n {
                let s: Vec<f32> = centre[i % centres].iter().map(|v| v + rng.random_range(-0.05..0.05)).collect();
                let spread = if i % 3 == 0 { 3.0 } else { 0.3 };
                let q: [f32; JOINTS] = std::array::from_fn(|_| rng.random_range(-spread..spread));
                c.push(q, &s, i as u64);
            }
            c
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, rng_seed: proptest::test_runner::RngSeed::Fixed(20), ..ProptestConfig::default() })]

        /// Any contacts, any net size, any batches: the net keeps its promises.
        #[test]
        fn the_net_keeps_its_bound_on_any_contacts(c in synthetic(), k in 1usize..8, batch in 1usize..40) {
            let base = ["map.targets=8", "map.delta=0.6"];
            let exact = fed(&scenario(&base), &c, batch, 1);
            let net = fed(&scenario(&[&base[..], &[&format!("map.net_members={k}")]].concat()), &c, batch, 3);
            check_net(&exact, &net, k);
        }
    }
}
