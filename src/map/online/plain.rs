//! The flush's plain pass: the batch's new members against every set's members, one pass over
//! each set (one set in L1 for all the queries), the sets split among threads by their members.
//! Below `map::cells::INDEX_MIN_MEMBERS` members it is the whole flush.

use crate::metric::{nearest_members, SquareMatrix};
use crate::motor::CHORDAL;

use super::{OnlineMapper, OnlineSet};

/// Query × member pairs a thread of [`OnlineMapper::flush`]'s plain pass takes at least (fewer:
/// fewer threads; ~1 ms of work on one core).
pub(super) const PLAIN_PAIRS_PER_THREAD: u64 = 4_000_000;

/// One set pair the plain pass may lower: the best query of set `i` (slot `a`) against its
/// nearest member of set `j` (slot `b`), `d2` apart.
#[derive(Debug, Clone, Copy)]
struct PlainHit {
    j: u32,
    i: u32,
    d2: f32,
    a: u32,
    b: u32,
}

/// The plain pass over the sets `over` (see [`OnlineMapper::flush_plain`]): for each set j in
/// order, each query's nearest member of j within its set's rho to j (widened by a few ulps so
/// that rounding cannot hide a pair that lowers it; rho is read, not written), and of those the
/// best query of each set (ties to the first), in the queries' order. A query's own set is
/// skipped with a bound of 0.
fn plain_hits(
    sets: &[OnlineSet],
    rho: &SquareMatrix,
    queries: &[[f32; CHORDAL]],
    owner: &[(u32, u32)],
    groups: &[(u32, usize, usize)],
    over: std::ops::Range<usize>,
) -> Vec<PlainHit> {
    let mut nearest = vec![(f32::INFINITY, u32::MAX); queries.len()];
    let mut hit_queries: Vec<usize> = Vec::new();
    let mut out = Vec::new();
    for j in over {
        if sets[j].members.is_empty() {
            continue;
        }
        // (rho is symmetric: row j, read in the queries' order, is read in order.)
        let row_j = rho.row(j);
        for &(i, from, to) in groups {
            let r = row_j[i as usize];
            let bound = if i as usize == j { 0.0 } else { r * r * (1.0 + 4.0 * f32::EPSILON) };
            nearest[from..to].fill((bound, u32::MAX));
        }
        nearest_members(queries, &sets[j].columns, &mut nearest);
        // The best query of each set i (queries are grouped by set), over the few queries that
        // found a member nearer than their bound (in order: ties to the first).
        hit_queries.clear();
        hit_queries.extend(nearest.iter().enumerate().filter(|(_, o)| o.1 != u32::MAX).map(|(r, _)| r));
        let mut h = 0;
        while h < hit_queries.len() {
            let i = owner[hit_queries[h]].0;
            let mut best = (f32::INFINITY, u32::MAX, u32::MAX);
            while h < hit_queries.len() && owner[hit_queries[h]].0 == i {
                let r = hit_queries[h];
                if nearest[r].0 < best.0 {
                    best = (nearest[r].0, owner[r].1, nearest[r].1);
                }
                h += 1;
            }
            // (A query's own set has a bound of 0: no hit.)
            if best.1 != u32::MAX {
                out.push(PlainHit { j: j as u32, i, d2: best.0, a: best.1, b: best.2 });
            }
        }
    }
    out
}

impl OnlineMapper {
    /// The queries of [`OnlineMapper::flush`] (grouped by set) in one pass over each set's members.
    ///
    /// With [`OnlineMapper::set_threads`] > 1 (and at least [`PLAIN_PAIRS_PER_THREAD`] query ×
    /// member pairs a thread) the sets are split into runs of about as many members, each run on
    /// a named scoped thread. Every thread bounds its queries by rho as it stood when this pass
    /// began (after the flush recomputed the entries of replaced members, which may rise), and
    /// the hits are then applied in set order with the exact test against rho as it stands. rho
    /// only falls during the pass, so a bound is never tighter than the one a set-by-set pass
    /// would use, a looser one only lets through pairs that the strict test refuses, and each
    /// query's nearest member below its bound does not depend on the bound: the map and the
    /// change feed are the same on any number of threads (tested), and the same as setting rho
    /// set by set.
    pub(super) fn flush_plain(&mut self, queries: &[[f32; CHORDAL]], owner: &[(u32, u32)]) {
        let sets = self.sets.len();
        // (set, first query, end) of each run of queries of one set.
        let mut groups: Vec<(u32, usize, usize)> = Vec::new();
        for (r, &(i, _)) in owner.iter().enumerate() {
            match groups.last_mut() {
                Some(g) if g.0 == i => g.2 = r + 1,
                _ => groups.push((i, r, r + 1)),
            }
        }
        // Members before each set (prefix sums), to split the sets into runs of equal work.
        let mut start = vec![0u32; sets + 1];
        for j in 0..sets {
            start[j + 1] = start[j] + self.sets[j].members.len() as u32;
        }
        let pairs = queries.len() as u64 * start[sets] as u64;
        let threads = self.cells.threads.min((pairs / self.plain_pairs_per_thread) as usize).max(1);
        // (One thread: every set on the caller's thread.)
        let runs = crate::map::cells::runs_of_cells(&start, threads);
        let (all_sets, rho) = (&self.sets, &self.rho);
        let hits = crate::threads::on_threads("sm-map-plain", threads, |t| {
            plain_hits(all_sets, rho, queries, owner, &groups, runs[t]..runs[t + 1])
        });
        self.most_plain_threads = self.most_plain_threads.max(threads);
        for h in hits.into_iter().flatten() {
            let (i, j) = (h.i as usize, h.j as usize);
            if h.d2.sqrt() < self.rho.get(j, i) {
                self.set_rho(i, j, h.d2, h.a, h.b);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::online::testing::{contacts, fed_on_threads, scenario};
    use crate::map::online::MapEvent;

    #[test]
    fn plain_pass_on_threads_gives_the_same_snapshot() {
        // No cell index: every flush takes the plain pass, split by sets among the threads.
        let config =
            scenario(&["explore.walks=4", "explore.steps=300000", "map.targets=120", "map.calibration_contacts=400"]);
        let c = contacts(&config);
        let dir = std::env::temp_dir().join(format!("sm-plain-threads-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let snapshot = |threads: usize| {
            let (m, bytes, events) = fed_on_threads(&config, &c, &dir, threads, 1000, |m| {
                m.set_cell_index_min_members(usize::MAX);
                m.plain_pairs_per_thread = 1000;
            });
            assert!(!m.cells.is_built());
            assert_eq!(m.most_plain_threads, threads, "the most threads a plain pass ran on");
            assert_eq!(m.updates_not_lowering, 0, "an update that did not lower rho");
            (bytes, events, m.stats().rho_updates, m.rho())
        };
        let one = snapshot(1);
        assert!(one.2 > 0);
        // No cap, so no entry rises: every update lowers its entry strictly (as setting rho set
        // by set does; a pass that let equal pairs through would not), and the feed carries
        // each changed entry once, with its value now.
        let mut seen = std::collections::HashSet::new();
        for e in &one.1 {
            if let MapEvent::Rho { i, j, value } = *e {
                assert!(seen.insert((i, j)) && i < j, "rho({i}, {j}) twice or unordered");
                assert_eq!(value, one.3.get(i as usize, j as usize));
            }
        }
        assert!(!seen.is_empty() && seen.len() as u64 <= one.2);
        // Exact: the rho of the members, by brute force.
        let mut m = OnlineMapper::new(&config).unwrap();
        m.set_cell_index_min_members(usize::MAX);
        m.ingest_contacts(&c, 1000).unwrap();
        let brute = crate::metric::rho_brute_force(&m.to_kernel_map());
        assert_eq!(brute.n, one.3.n);
        for (b, o) in brute.values.iter().zip(&one.3.values) {
            assert!(b == o || (b - o).abs() < 1e-5, "rho {o} against {b} by brute force");
        }
        // The same snapshot bytes and the same change feed, event for event.
        assert!(snapshot(2) == one && snapshot(3) == one, "the snapshots or the change feeds differ");
        std::fs::remove_dir_all(&dir).ok();
    }
}
