//! The online, incremental mapper: kernel sets that grow as sensations arrive
//! (docs/design.md#online-the-mapper).
//!
//! - Contacts arrive in batches with sequence numbers; gaps and duplicates are counted
//!   (`ingest`).
//! - δ = "auto": the first `map.calibration_contacts` contacts are gathered, the batch rule
//!   (farthest-point selection of N targets, δ = their smallest distance) fixes the targets and δ
//!   once, and the gathered contacts are then replayed as members. A numeric δ starts online at
//!   once: a contact farther than δ from every target becomes a target (up to N) (`ingest`).
//! - Membership: within δ/2 of the nearest target (a kiddo k-d tree over the targets, grown
//!   in place: `target_index`). Once all N targets are chosen (with δ = "auto", right after
//!   calibration), the only question left is which target, if any, lies within δ/2;
//!   `ProjectedTargets` (`projected`) answers it exactly and several times faster: the targets'
//!   principal axes are a contraction, so a window on the first axis and a bound on the first
//!   four prune all but a few targets before the full distance is taken.
//! - rho is kept exact for the members kept (`flush`): a new member of set i is compared with
//!   every other set's members (the vectorised kernel of `metric`, `plain`; past 10^5 members
//!   only those the cell index of `map::cells` cannot rule out), and only the entries it lowers
//!   change. Past `map.member_cap`, "keep-first" drops new members and "reservoir" keeps a
//!   uniform sample (`caps`; a replaced member that was the closest pair of some entries has
//!   those entries recomputed, so rho stays exact).
//! - rho~ on demand, updated from the entries lowered since it was last asked for
//!   (`rho_tilde`).
//! - A change feed ([`MapEvent`], `events`) and a versioned snapshot ([`OnlineMapper::save`] /
//!   [`OnlineMapper::load`], `snapshot`) let other processes follow the map and a restarted
//!   mapper resume.
//!
//! This file holds the mapper's state, its errors and counters, and the accessors.

mod caps;
mod events;
mod flush;
mod ingest;
mod net;
mod plain;
mod projected;
mod rho_tilde;
mod snapshot;
mod target_index;

use std::path::PathBuf;

use serde::Serialize;

use crate::config::{CapPolicy, Config, Delta, MAX_FIELDS};
use crate::contacts::Contacts;
use crate::map::cells::CellIndex;
use crate::map::KernelMap;
use crate::metric::{SetColumns, SquareMatrix};
use crate::motor::JOINTS;

pub use events::MapEvent;
pub use net::rho_error_bound;
pub use rho_tilde::{TildeCounts, TILDE_INCREMENTAL_EDGES};
pub use snapshot::{previous_path, SNAPSHOT_VERSION};

use plain::PLAIN_PAIRS_PER_THREAD;
use projected::ProjectedTargets;
use target_index::TargetIndex;

/// What the online mapper refuses: a snapshot it cannot read, a sensation of the wrong width.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a sensorimotor map snapshot")]
    NotASnapshot { path: PathBuf },
    #[error("{path}: snapshot version {found}, this build reads version {expected}")]
    SnapshotVersion { path: PathBuf, found: u32, expected: u32 },
    #[error("{path}: snapshot of another scenario (fingerprint {found:016x}, this scenario {expected:016x})")]
    ScenarioMismatch { path: PathBuf, found: u64, expected: u64 },
    #[error("{path}: truncated or corrupt snapshot")]
    Corrupt { path: PathBuf },
    #[error("a sensation has {got} values, the body has {expected} fields")]
    WrongWidth { got: usize, expected: usize },
}

/// Counters of the mapper.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct OnlineStats {
    pub batches: u64,
    pub contacts: u64,
    /// Sequence numbers skipped (batches that never arrived).
    pub missing_batches: u64,
    pub duplicate_batches: u64,
    pub members: u64,
    /// Contacts farther than δ/2 from every target.
    pub outside_sets: u64,
    /// Contacts the net did not keep: within its spacing of a kept member of their set.
    pub dropped_by_net: u64,
    /// Members the net let go when a set outgrew it (each within the new spacing of one kept).
    pub thinned_by_net: u64,
    /// Contacts past the member cap that were not kept.
    pub dropped_by_cap: u64,
    pub replaced_by_cap: u64,
    pub rho_updates: u64,
    /// Contacts used to fix δ = "auto" (0 with a numeric δ).
    pub calibration_contacts: u64,
}

/// A kernel set as the online mapper keeps it.
#[derive(Debug, Clone, Default)]
struct OnlineSet {
    members: Vec<[f32; JOINTS]>,
    /// The members in chordal coordinates, laid out for the pair kernel.
    columns: SetColumns,
    /// Contacts that fell into this set (kept or not), for the reservoir.
    seen: u64,
    /// Slots written (new or replaced) since the last flush.
    pending: Vec<u32>,
    /// Slots replaced since the last flush (their old member may have been a closest pair).
    replaced: Vec<u32>,
    /// The net's spacing s: a member nearer than s to a kept one is not kept (0 until the set
    /// first outgrows the net).
    spacing: f32,
    /// Per kept member, the net's radius r: every member it stands for (itself, those the net
    /// did not keep near it, those let go that it covered, and theirs) lies within r of it.
    radii: Vec<f32>,
}

/// The online mapper.
pub struct OnlineMapper {
    fields: usize,
    cap_targets: usize,
    delta_config: Delta,
    calibration_size: usize,
    member_cap: Option<usize>,
    cap_policy: CapPolicy,
    /// K of the member net (`map.net_members`), None = every member kept.
    net_members: Option<usize>,
    seed: u64,
    fingerprint: u64,
    delta: Option<f64>,
    calibration: Contacts,
    targets: Vec<f32>,
    target_motor: Vec<[f32; JOINTS]>,
    index: TargetIndex,
    /// Built once the N targets are all chosen.
    projected: Option<ProjectedTargets>,
    sets: Vec<OnlineSet>,
    /// rho between sets, N_max × N_max (rows beyond the current targets unused).
    rho: SquareMatrix,
    /// For each ordered pair (i, j): the index in set i of its member in rho(i, j)'s closest pair.
    closest: Vec<u32>,
    next_sequence: u64,
    /// Counter-based random draws of the reservoir (SplitMix64 of seed and this counter).
    draws: u64,
    stats: OnlineStats,
    events: Vec<MapEvent>,
    record_events: bool,
    /// rho entries (i < j) changed since the last drain, and the flags that keep them unique.
    rho_changed: Vec<(u32, u32)>,
    rho_change_noted: Vec<bool>,
    /// `set_rho` calls that did not lower their entry (tests: without a cap there are none).
    #[cfg(test)]
    updates_not_lowering: u64,
    /// Sets with pending slots since the last flush.
    touched: Vec<u32>,
    /// rho~ as [`OnlineMapper::rho_tilde`] last returned it, the rho entries lowered since, and
    /// whether it must be computed whole (a rho entry rose, a set was added, too many changed).
    tilde: Option<SquareMatrix>,
    tilde_lowered: Vec<(u32, u32)>,
    tilde_stale: bool,
    tilde_counts: TildeCounts,
    /// Every member in cells, for the flush's queries (see `map::cells`).
    cells: CellIndex,
    /// [`PLAIN_PAIRS_PER_THREAD`] unless set otherwise (tests).
    plain_pairs_per_thread: u64,
    /// The most threads a plain pass ran on (tests).
    most_plain_threads: usize,
}

impl OnlineMapper {
    pub fn new(config: &Config) -> Result<OnlineMapper, MapError> {
        let fields = config.fields().min(MAX_FIELDS);
        let n = config.map.targets;
        Ok(OnlineMapper {
            fields,
            cap_targets: n,
            delta_config: config.map.delta,
            calibration_size: config.map.calibration_contacts,
            member_cap: config.map.member_cap,
            cap_policy: config.map.cap_policy,
            net_members: config.map.net_members,
            seed: config.seed,
            fingerprint: config.fingerprint(),
            delta: match config.map.delta {
                Delta::Fixed(d) => Some(d),
                Delta::Auto => None,
            },
            calibration: Contacts::new(fields),
            targets: Vec::new(),
            target_motor: Vec::new(),
            index: TargetIndex::new(fields),
            projected: None,
            sets: Vec::new(),
            rho: SquareMatrix { n: 0, values: Vec::new() },
            closest: Vec::new(),
            next_sequence: 0,
            draws: 0,
            stats: OnlineStats::default(),
            events: Vec::new(),
            record_events: true,
            rho_changed: Vec::new(),
            rho_change_noted: Vec::new(),
            #[cfg(test)]
            updates_not_lowering: 0,
            touched: Vec::new(),
            tilde: None,
            tilde_lowered: Vec::new(),
            tilde_stale: true,
            tilde_counts: TildeCounts::default(),
            cells: CellIndex::default(),
            plain_pairs_per_thread: PLAIN_PAIRS_PER_THREAD,
            most_plain_threads: 0,
        })
    }

    pub fn stats(&self) -> OnlineStats {
        self.stats.clone()
    }

    pub fn delta(&self) -> Option<f64> {
        self.delta
    }

    pub fn len(&self) -> usize {
        self.target_motor.len()
    }

    pub fn is_empty(&self) -> bool {
        self.target_motor.is_empty()
    }

    pub fn members(&self) -> usize {
        self.sets.iter().map(|s| s.members.len()).sum()
    }

    /// The sequence number expected next.
    pub fn next_sequence(&self) -> u64 {
        self.next_sequence
    }

    /// How δ was fixed, for metrics.json.
    pub fn delta_rule(&self) -> String {
        match self.delta_config {
            Delta::Fixed(_) => "config".into(),
            Delta::Auto => format!(
                "auto: the smallest distance between the farthest-point targets of the first {} contacts (map.calibration_contacts)",
                self.stats.calibration_contacts
            ),
        }
    }

    /// rho over the current sets (N × N).
    pub fn rho(&self) -> SquareMatrix {
        let n = self.len();
        let mut out = SquareMatrix::filled(n, f32::INFINITY);
        for i in 0..n {
            out.values[i * n..(i + 1) * n].copy_from_slice(&self.rho.values[i * self.rho.n..i * self.rho.n + n]);
        }
        out
    }

    /// The current map in the batch layout.
    pub fn to_kernel_map(&self) -> KernelMap {
        let sets: Vec<Vec<[f32; JOINTS]>> = self.sets.iter().map(|s| s.members.clone()).collect();
        KernelMap::from_sets(
            self.fields,
            self.delta.unwrap_or(f64::NAN),
            self.targets.clone(),
            self.target_motor.clone(),
            &sets,
        )
    }
}

/// Scenarios, explorations and runs for the tests of the online mapper's files.
#[cfg(test)]
pub(crate) mod testing {
    use std::path::Path;
    use std::sync::atomic::AtomicU64;

    use super::{MapEvent, OnlineMapper};
    use crate::config::Config;
    use crate::contacts::Contacts;
    use crate::world::Body;

    /// The default scenario with every member kept (`map.net_members = 0`: rho exact) and `sets`
    /// (`key=value`) applied.
    pub fn scenario(sets: &[&str]) -> Config {
        let sets: Vec<String> =
            std::iter::once("map.net_members=0").chain(sets.iter().copied()).map(String::from).collect();
        Config::from_toml_str("", Path::new("test.toml"), &sets).unwrap()
    }

    /// The scenario's exploration on two threads.
    pub fn contacts(config: &Config) -> Contacts {
        crate::world::explore(&Body::new(config), config.seed, &config.explore, 2, &AtomicU64::new(0))
    }

    /// Feeds `c` to a new mapper (set up by `setup`) on `threads` threads, in batches of `batch`
    /// contacts with its change feed on, and returns it with its snapshot's bytes (written in
    /// `dir`) and its events.
    pub fn fed_on_threads(
        config: &Config,
        c: &Contacts,
        dir: &Path,
        threads: usize,
        batch: usize,
        setup: impl FnOnce(&mut OnlineMapper),
    ) -> (OnlineMapper, Vec<u8>, Vec<MapEvent>) {
        let mut m = OnlineMapper::new(config).unwrap();
        setup(&mut m);
        m.set_threads(threads);
        m.set_record_events(true);
        m.ingest_contacts(c, batch).unwrap();
        let path = dir.join(format!("t{threads}.snapshot"));
        m.save(&path).unwrap();
        let events = m.drain_events();
        (m, std::fs::read(&path).unwrap(), events)
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{contacts, scenario};
    use super::*;
    use crate::map::sensation_distance2;
    use std::path::Path;

    #[test]
    fn online_rho_equals_batch_rho_of_the_same_members() {
        for sets in [
            vec!["explore.walks=4", "explore.steps=50000", "map.targets=120", "map.calibration_contacts=400"],
            vec!["explore.walks=4", "explore.steps=50000", "map.targets=150", "map.delta=0.15"],
            vec![
                "explore.walks=4",
                "explore.steps=50000",
                "map.targets=100",
                "map.calibration_contacts=300",
                "map.member_cap=5",
            ],
            vec![
                "explore.walks=4",
                "explore.steps=50000",
                "map.targets=100",
                "map.calibration_contacts=300",
                "map.member_cap=5",
                "map.cap_policy=\"keep-first\"",
            ],
        ] {
            let config = scenario(&sets);
            let c = contacts(&config);
            let mut m = OnlineMapper::new(&config).unwrap();
            m.ingest_contacts(&c, 97).unwrap();
            // The same through the cell index (map::cells) from 300 members on: the same rho.
            let mut indexed = OnlineMapper::new(&config).unwrap();
            indexed.set_cell_index_min_members(300);
            indexed.ingest_contacts(&c, 97).unwrap();
            assert!(indexed.cells.is_built() || indexed.members() < 300, "{sets:?}");
            assert_eq!(indexed.rho(), m.rho(), "{sets:?}: rho through the cell index");
            assert_eq!(indexed.to_kernel_map(), m.to_kernel_map());
            let map = m.to_kernel_map();
            assert!(map.len() > 20, "{sets:?}: {} sets", map.len());
            let brute = crate::metric::rho_brute_force(&map);
            let online = m.rho();
            for i in 0..map.len() {
                for j in 0..map.len() {
                    assert!(
                        (online.get(i, j) - brute.get(i, j)).abs() < 1e-5 || online.get(i, j) == brute.get(i, j),
                        "{sets:?} rho({i},{j})"
                    );
                }
            }
            // Targets ≥ δ apart; with a cap, no set is larger than it.
            for i in 0..map.len() {
                for j in i + 1..map.len() {
                    assert!(sensation_distance2(map.target(i), map.target(j)).sqrt() as f64 >= map.delta - 1e-6);
                }
                if let Some(cap) = config.map.member_cap {
                    assert!(map.set_size(i) <= cap);
                }
            }
            // Every kept member came from a contact within δ/2 of its set's target.
            for i in 0..map.len() {
                for q in map.set(i) {
                    let k = c.motor.iter().position(|x| x == q).unwrap();
                    let d = sensation_distance2(map.target(i), c.sensation_of(k)).sqrt() as f64;
                    assert!(d <= map.delta / 2.0 + 1e-6);
                }
            }
        }
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        /// Contacts with random motor configurations and sensations on a curve in R^3 (so that
        /// sets have several members), fed in batches of random sizes.
        fn run(
            seed: u64,
            n: usize,
            delta: f64,
            cap: Option<usize>,
            policy: &str,
            batch: usize,
            cells: bool,
        ) -> (OnlineMapper, Contacts) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
            let mut c = Contacts::new(3);
            for i in 0..n {
                let t: f32 = rng.random_range(0.0..6.0);
                let s = [t.cos() * 0.5 + 0.5, t.sin() * 0.5 + 0.5, rng.random_range(0.0..0.05)];
                let q = std::array::from_fn(|p| (t + p as f32 * 0.3 + rng.random_range(-0.3..0.3)).sin() * 3.0);
                c.push(q, &s, i as u64);
            }
            let mut sets = vec![
                "map.targets=60".to_string(),
                format!("map.delta={delta}"),
                format!("map.cap_policy=\"{policy}\""),
                format!("seed={seed}"),
                "body.fields=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]".to_string(),
                "map.net_members=0".to_string(),
            ];
            if let Some(cap) = cap {
                sets.push(format!("map.member_cap={cap}"));
            }
            let config = Config::from_toml_str("", Path::new("prop.toml"), &sets).unwrap();
            let mut m = OnlineMapper::new(&config).unwrap();
            if cells {
                m.set_cell_index_min_members(16);
            }
            m.ingest_contacts(&c, batch).unwrap();
            (m, c)
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(24))]
            #[test]
            fn invariants_hold(seed in 0u64..1000, n in 50usize..600, delta in 0.05f64..0.4, cap in prop::option::of(1usize..8), keep_first in any::<bool>(), batch in 1usize..200, cells in any::<bool>()) {
                let policy = if keep_first { "keep-first" } else { "reservoir" };
                let (m, c) = run(seed, n, delta, cap, policy, batch, cells);
                let map = m.to_kernel_map();
                // Targets pairwise at least δ apart.
                for i in 0..map.len() {
                    for j in i + 1..map.len() {
                        prop_assert!(sensation_distance2(map.target(i), map.target(j)).sqrt() as f64 >= delta - 1e-6);
                    }
                }
                // Every member comes from a contact within δ/2 of its set's target.
                for i in 0..map.len() {
                    if let Some(cap) = cap {
                        prop_assert!(map.set_size(i) <= cap);
                    }
                    for q in map.set(i) {
                        let k = c.motor.iter().position(|x| x == q).unwrap();
                        prop_assert!(sensation_distance2(map.target(i), c.sensation_of(k)).sqrt() as f64 <= delta / 2.0 + 1e-6);
                    }
                }
                // rho symmetric and equal to brute force; rho~ a metric equal to all-pairs shortest paths.
                let rho = m.rho();
                let brute = crate::metric::rho_brute_force(&map);
                for i in 0..map.len() {
                    for j in 0..map.len() {
                        prop_assert_eq!(rho.get(i, j), rho.get(j, i));
                        let (a, b) = (rho.get(i, j), brute.get(i, j));
                        prop_assert!(a == b || (a - b).abs() < 1e-5, "rho({},{}) {} vs {}", i, j, a, b);
                    }
                }
                let tilde = crate::metric::shortest_paths(&rho, 2);
                let fw = crate::metric::floyd_warshall(&rho);
                for a in 0..map.len() {
                    for b in 0..map.len() {
                        let x = tilde.get(a, b);
                        prop_assert!(x == fw.get(a, b) || (x - fw.get(a, b)).abs() < 1e-4);
                        for k in 0..map.len() {
                            if tilde.get(a, k).is_finite() && tilde.get(k, b).is_finite() {
                                prop_assert!(x <= tilde.get(a, k) + tilde.get(k, b) + 1e-4);
                            }
                        }
                    }
                }
            }
        }
    }
}
