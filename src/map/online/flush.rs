//! Keeping rho exact per batch: [`OnlineMapper::flush`] recomputes the entries whose closest pair
//! lost a member to a reservoir replacement, then compares every member written since the last
//! flush with every other set's members (the plain pass of `plain`, or past
//! `map::cells::INDEX_MIN_MEMBERS` members the cell index of `map::cells`); only the entries it
//! lowers change.

use crate::map::cells::Entry;
use crate::metric::closest_pair;
use crate::motor::CHORDAL;

use super::{OnlineMapper, TILDE_INCREMENTAL_EDGES};

impl OnlineMapper {
    pub(super) fn set_rho(&mut self, i: usize, j: usize, d2: f32, a: u32, b: u32) {
        let n = self.rho.n;
        let value = d2.sqrt();
        if !self.tilde_stale {
            if value > self.rho.get(i, j) || self.tilde_lowered.len() >= TILDE_INCREMENTAL_EDGES {
                self.tilde_stale = true;
                self.tilde_lowered.clear();
            } else {
                self.tilde_lowered.push((i as u32, j as u32));
            }
        }
        #[cfg(test)]
        if value >= self.rho.get(i, j) {
            self.updates_not_lowering += 1;
        }
        self.cells.rho_changed(i, j, self.rho.get(i, j), value);
        self.rho.set_sym(i, j, value);
        self.closest[i * n + j] = a;
        self.closest[j * n + i] = b;
        self.stats.rho_updates += 1;
        if self.record_events {
            self.note_rho_change(i, j);
        }
    }

    /// Brings rho up to date with the members written since the last flush: entries whose
    /// closest pair used a replaced member are recomputed, then every written member is compared
    /// with every other set (only entries it lowers change). rho is then exactly the minimum
    /// over the current members, whatever the batch boundaries.
    pub(super) fn flush(&mut self) {
        let n = self.rho.n;
        let sets = self.sets.len();
        let touched = std::mem::take(&mut self.touched);
        for &i in &touched {
            let i = i as usize;
            let mut replaced = std::mem::take(&mut self.sets[i].replaced);
            replaced.sort_unstable();
            replaced.dedup();
            for j in 0..sets {
                if j != i && replaced.binary_search(&self.closest[i * n + j]).is_ok() {
                    let (d2, a, b) = closest_pair(&self.sets[i].columns, None, &self.sets[j].columns);
                    self.set_rho(i, j, d2, a, b);
                }
            }
        }
        // Every written member against every set, in one pass over each set's members.
        let mut queries: Vec<[f32; CHORDAL]> = Vec::new();
        let mut owner: Vec<(u32, u32)> = Vec::new(); // (set, slot), grouped by set
        for &i in &touched {
            let mut pending = std::mem::take(&mut self.sets[i as usize].pending);
            pending.sort_unstable();
            pending.dedup();
            for slot in pending {
                queries.push(self.sets[i as usize].columns.rows()[slot as usize]);
                owner.push((i, slot));
            }
        }
        if queries.is_empty() {
            return;
        }
        if std::env::var_os("SM_NO_CELLS").is_none() && self.cells.wants_build(self.members()) {
            let entries = self
                .sets
                .iter()
                .enumerate()
                .flat_map(|(i, s)| {
                    s.columns.rows().iter().enumerate().map(move |(slot, x)| Entry {
                        set: i as u32,
                        slot: slot as u32,
                        x: *x,
                    })
                })
                .collect();
            self.cells.build(entries, n, sets, &self.rho);
        } else if self.cells.is_built() {
            self.cells.upsert_all(owner.iter().zip(&queries).map(|(&(set, slot), x)| Entry { set, slot, x: *x }));
            self.cells.refresh_if_needed(&self.rho);
        }
        if !self.cells.is_built() {
            self.flush_plain(&queries, &owner);
            return;
        }
        // A set with an undefined rho to a set that has members (its first members are in this
        // batch) would list every member as a candidate: its queries take the plain pass.
        let mut fresh = vec![false; sets];
        let mut r = 0;
        while r < owner.len() {
            let i = owner[r].0 as usize;
            fresh[i] = (0..sets).any(|j| j != i && !self.sets[j].members.is_empty() && !self.rho.get(i, j).is_finite());
            while r < owner.len() && owner[r].0 as usize == i {
                r += 1;
            }
        }
        let (mut plain_q, mut plain_o, mut cell_q, mut cell_o) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (q, o) in queries.iter().zip(&owner) {
            if fresh[o.0 as usize] {
                plain_q.push(*q);
                plain_o.push(*o);
            } else {
                cell_q.push(*q);
                cell_o.push(*o);
            }
        }
        if !plain_q.is_empty() {
            self.flush_plain(&plain_q, &plain_o);
        }
        if !cell_q.is_empty() {
            self.flush_through_cells(&cell_q, &cell_o);
        }
    }

    /// The queries of [`OnlineMapper::flush`] through the cell index (`map::cells`): every pair
    /// of a new member and a kept member of another set nearer than their sets' rho, then, per
    /// set pair, the nearest such pair (ties to the lowest slots) lowers rho. Both orders of a
    /// pair of new members meet in the same entry, so the result is the exact minimum over the
    /// members, whatever the batch.
    fn flush_through_cells(&mut self, queries: &[[f32; CHORDAL]], owner: &[(u32, u32)]) {
        let set_of: Vec<u32> = owner.iter().map(|o| o.0).collect();
        let mut found = Vec::new();
        self.cells.candidates(queries, &set_of, &self.rho, &mut found);
        // (lower set, higher set, d², slot in the lower, slot in the higher), best first.
        let mut pairs: Vec<(u32, u32, f32, u32, u32)> = found
            .into_iter()
            .map(|(r, j, d, b)| {
                let (i, a) = owner[r as usize];
                if i < j {
                    (i, j, d, a, b)
                } else {
                    (j, i, d, b, a)
                }
            })
            .collect();
        pairs.sort_unstable_by(|x, y| {
            (x.0, x.1).cmp(&(y.0, y.1)).then(x.2.total_cmp(&y.2)).then((x.3, x.4).cmp(&(y.3, y.4)))
        });
        pairs.dedup_by_key(|x| (x.0, x.1));
        for (i, j, d, a, b) in pairs {
            let (i, j) = (i as usize, j as usize);
            if d.sqrt() < self.rho.get(i, j) {
                self.set_rho(i, j, d, a, b);
            }
        }
    }

    /// Lets the flush's queries run on `threads` threads (default 1): the plain pass's sets, the
    /// cell index's two passes (`map::cells`, past `map::cells::INDEX_MIN_MEMBERS` members) and
    /// the refresh of its bounds. The map, the change feed and the snapshot are the same whatever
    /// the number (tested).
    pub fn set_threads(&mut self, threads: usize) {
        self.cells.threads = threads.max(1);
    }

    /// Lets the flush index the members once the map holds `members` (default
    /// `map::cells::INDEX_MIN_MEMBERS`; the result is the same either way, only the cost
    /// differs). For tests and measurements.
    #[doc(hidden)]
    pub fn set_cell_index_min_members(&mut self, members: usize) {
        self.cells.min_members = members.max(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::online::testing::{contacts, fed_on_threads, scenario};

    /// The cell index's passes give the same candidates and choose the same cells at every
    /// instruction level, also for queries within rounding of a member or of a bound (the
    /// AVX-512 passes filter by dot products first: they must drop nothing the exact test keeps).
    #[test]
    fn cell_index_passes_agree_across_instruction_sets() {
        use crate::isa::Isa;
        // One group of cells partly filled (parts of it without cells), then several groups.
        for (steps, groups) in [(50_000, 1..2), (1_400_000, 3..usize::MAX)] {
            let config = scenario(&[
                "explore.walks=4",
                &format!("explore.steps={steps}"),
                "map.targets=120",
                "map.calibration_contacts=400",
            ]);
            let mut m = OnlineMapper::new(&config).unwrap();
            m.set_cell_index_min_members(300);
            m.ingest_contacts(&contacts(&config), 97).unwrap();
            assert!(
                groups.contains(&m.cells.group_count()) && (steps > 50_000 || m.cells.cell_count() < 32),
                "{} cells",
                m.cells.cell_count()
            );
            // Queries: every 7th member as it is (distance 0 to it) and moved by 1e-4 and by -3e-5 on
            // one coordinate (pairs within the filters' rounding margin), asked for another set.
            let mut queries = Vec::new();
            let mut set_of = Vec::new();
            for (i, s) in m.sets.iter().enumerate() {
                for row in s.columns.rows().iter().step_by(7) {
                    for shift in [0.0f32, 1e-4, -3e-5] {
                        let mut q = *row;
                        q[(i + queries.len()) % CHORDAL] += shift;
                        queries.push(q);
                        set_of.push(((i + 1) % m.sets.len()) as u32);
                    }
                }
            }
            let rho = m.rho.clone();
            let mut run = |isa| {
                let mut out = Vec::new();
                m.cells.candidates_on(isa, &queries, &set_of, &rho, &mut out);
                out.sort_by_key(|a| (a.0, a.1, a.3));
                let visits = m.cells.last_visits();
                let picks: Vec<(usize, usize)> = queries.iter().map(|q| m.cells.pick_on(isa, q)).collect();
                (out, visits, picks)
            };
            let portable = run(Isa::Portable);
            assert!(!portable.0.is_empty(), "some queries lie nearer than their sets' rho");
            for isa in crate::isa::available().into_iter().filter(|&isa| isa != Isa::Portable) {
                assert_eq!(run(isa), portable, "{isa:?}");
            }
        }
    }

    #[test]
    fn cell_index_candidates_are_the_same_on_any_number_of_threads() {
        let config =
            scenario(&["explore.walks=4", "explore.steps=700000", "map.targets=120", "map.calibration_contacts=400"]);
        let mut m = OnlineMapper::new(&config).unwrap();
        m.set_cell_index_min_members(300);
        m.ingest_contacts(&contacts(&config), 97).unwrap();
        // Every 3rd member, moved by 1e-3 on one coordinate and asked for another set: enough
        // queries for three threads, some nearer than their sets' rho.
        let (mut queries, mut set_of) = (Vec::new(), Vec::new());
        for (i, s) in m.sets.iter().enumerate() {
            for row in s.columns.rows().iter().step_by(3) {
                let mut q = *row;
                q[queries.len() % CHORDAL] += 1e-3;
                queries.push(q);
                set_of.push(((i + 1) % m.sets.len()) as u32);
            }
        }
        assert!(queries.len() >= 3 * crate::map::cells::MIN_QUERIES_PER_THREAD, "{} queries", queries.len());
        let rho = m.rho.clone();
        for isa in crate::isa::available() {
            let mut run = |threads| {
                m.cells.threads = threads;
                m.cells.most_threads = 0;
                let mut out = Vec::new();
                m.cells.candidates_on(isa, &queries, &set_of, &rho, &mut out);
                assert_eq!(m.cells.most_threads, threads);
                (out, m.cells.last_visits_in_order())
            };
            let one = run(1);
            assert!(one.0.len() > 10, "{} candidates", one.0.len());
            // The same candidates and visits in the same order (neither sorted here).
            assert_eq!(run(2), one, "{isa:?}");
            assert_eq!(run(3), one, "{isa:?}");
        }
    }

    #[test]
    fn bound_refresh_on_threads_gives_the_same_bounds() {
        // More than two tiles of sets (map::cells::REFRESH_TILE = 128), the last one partial,
        // and several blocks of 64 cells and several groups in each row.
        let config =
            scenario(&["explore.walks=4", "explore.steps=2000000", "map.targets=333", "map.calibration_contacts=1200"]);
        let mut m = OnlineMapper::new(&config).unwrap();
        m.set_cell_index_min_members(300);
        m.ingest_contacts(&contacts(&config), 5000).unwrap();
        assert!(
            m.cells.is_built() && m.sets.len() > 2 * 128 && !m.sets.len().is_multiple_of(128),
            "{} sets",
            m.sets.len()
        );
        assert!(m.cells.cell_count() > 2 * 64 && m.cells.group_count() > 2, "{} cells", m.cells.cell_count());
        let rho = m.rho.clone();
        let mut run = |threads, used| {
            m.cells.threads = threads;
            m.cells.most_refresh_threads = 0;
            m.cells.refresh_bounds(&rho);
            assert_eq!(m.cells.most_refresh_threads, used, "{threads} threads asked");
            m.cells.bounds()
        };
        let one = run(1, 1);
        // Every cell here holds sets other than i, at a rho above 0: no bound is left at 0.
        assert!(one.0.iter().all(|&b| b > 0.0) && one.1.iter().all(|&b| b > 0.0), "bounds left at 0");
        // (7 threads for 3 tiles: 3 run.)
        assert!(run(2, 2) == one && run(3, 3) == one && run(7, 3) == one, "the bounds differ");
    }

    #[test]
    fn pass_2_runs_of_cells_cover_every_cell_once() {
        use crate::map::cells::runs_of_cells;
        let mut rng = crate::rng::WalkRng::seed_from_u64(7);
        for cells in [1usize, 2, 3, 17, 500] {
            for threads in [2usize, 3, 8, 600] {
                // Visits per cell: none, all in one cell, or random with empty cells.
                for kind in 0..3 {
                    let mut start = vec![0u32; cells + 1];
                    for c in 0..cells {
                        let visits = match kind {
                            0 => 0,
                            1 => (c == cells / 2) as u32 * 1000,
                            _ => ((rng.next_u64() % 4) as u32).saturating_sub(1) * 7,
                        };
                        start[c + 1] = start[c] + visits;
                    }
                    let bounds = runs_of_cells(&start, threads);
                    assert_eq!(bounds.len(), threads + 1);
                    assert_eq!((bounds[0], bounds[threads]), (0, cells));
                    assert!(bounds.windows(2).all(|w| w[0] <= w[1]), "{bounds:?}");
                    // No run holds much more than its share of the visits.
                    let total = start[cells] as u64;
                    let most = (0..cells).map(|c| (start[c + 1] - start[c]) as u64).max().unwrap_or(0);
                    for t in 0..threads {
                        let held = (start[bounds[t + 1]] - start[bounds[t]]) as u64;
                        assert!(held <= total / threads as u64 + most + 1, "run {t} holds {held} of {total}");
                    }
                }
            }
        }
    }

    #[test]
    fn flush_on_threads_gives_the_same_snapshot() {
        // (Several groups of cells of up to 128 members by the end.)
        let config =
            scenario(&["explore.walks=4", "explore.steps=1400000", "map.targets=120", "map.calibration_contacts=400"]);
        let c = contacts(&config);
        let dir = std::env::temp_dir().join(format!("sm-threads-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let snapshot = |threads: usize| {
            // Batches large enough that their queries go to several threads.
            let (m, bytes, events) =
                fed_on_threads(&config, &c, &dir, threads, 4000, |m| m.set_cell_index_min_members(300));
            assert!(m.cells.is_built() && m.cells.group_count() > 1, "{} cells", m.cells.cell_count());
            assert_eq!(m.cells.most_threads, threads, "the most threads the index's passes ran on");
            (bytes, events, m.stats().rho_updates)
        };
        let one = snapshot(1);
        assert!(one.2 > 0);
        // The same snapshot bytes and the same change feed, event for event.
        assert!(snapshot(2) == one && snapshot(3) == one, "the snapshots or the change feeds differ");
        std::fs::remove_dir_all(&dir).ok();
    }
}
