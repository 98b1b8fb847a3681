//! The planner's map and its planning index: polling the map follower, noting when the map
//! changed, taking an index built in the background, starting the next background build once the
//! map has settled, and — for a goal — an index current enough to plan on (built on the spot if
//! need be).

use std::time::{Duration, Instant};

use super::state::PlannerState;
use crate::process::plan_index::PlanIndex;

/// How long a goal may be planned on an index older than the map (the map keeps growing from
/// every contact, including the planned moves' own; rebuilding the member graph costs ~1 s at
/// 3·10^4 members).
const INDEX_STALENESS: Duration = Duration::from_secs(2);

impl PlannerState<'_> {
    /// The map, and its planning index. True if the map copy changed.
    pub(super) fn follow_map(&mut self) -> bool {
        let mut busy = false;
        let t_poll = Instant::now();
        if self.follower.poll() {
            busy = true;
        }
        self.counters.map_ns += t_poll.elapsed().as_nanos() as u64;
        let version = self.follower.replica().version;
        if version != self.last_version {
            self.last_version = version;
            self.last_change = Instant::now();
        }
        if self.index.as_ref().is_some_and(|i| i.version != version) && self.diverged_since.is_none() {
            self.diverged_since = Some(Instant::now());
        }
        if let Some(rx) = self.building.as_ref() {
            if let Ok(built) = rx.try_recv() {
                self.building = None;
                self.counters.index_builds += 1;
                self.counters.last_index_build_ns = built.build_ns;
                self.diverged_since = (built.version != version).then(Instant::now);
                self.index = Some(built);
            }
        }
        // Rebuild in the background once the map has settled, when babbling does not need the
        // cores (a goal during babbling builds it on the spot).
        let babbling = self.babbler.as_ref().is_some_and(|b| !b.done());
        if !babbling
            && self.building.is_none()
            && self.follower.synced()
            && !self.follower.replica().is_empty()
            && self.index.as_ref().is_none_or(|i| i.version != version)
            && self.last_change.elapsed() > Duration::from_millis(200)
        {
            let (tx, rx) = crossbeam_channel::bounded(1);
            let (map, rho, spec) =
                (self.follower.replica().to_kernel_map(), self.follower.replica().rho(), self.config.plan);
            let spawned = std::thread::Builder::new().name("plan-index".into()).spawn(move || {
                let _ = tx.send(PlanIndex::build(map, rho, &spec, version));
            });
            if spawned.is_ok() {
                self.building = Some(rx);
            }
        }
        busy
    }

    /// The planning index for a goal on map `version`: current, or younger than the staleness
    /// bound; otherwise (re)built now (waiting for a build in flight if there is one).
    pub(super) fn index_for_goal(&mut self, version: u64) {
        let replica = self.follower.replica();
        let fresh_enough = self.index.as_ref().is_some_and(|i| {
            i.version == version || self.diverged_since.is_some_and(|t| t.elapsed() < INDEX_STALENESS)
        });
        if !fresh_enough {
            let built = match self.building.take() {
                Some(rx) => rx.recv().ok().filter(|i: &PlanIndex| i.version == version),
                None => None,
            };
            let built = built.unwrap_or_else(|| {
                PlanIndex::build(replica.to_kernel_map(), replica.rho(), &self.config.plan, version)
            });
            self.counters.index_builds += 1;
            self.counters.last_index_build_ns = built.build_ns;
            self.index = Some(built);
            self.diverged_since = None;
        }
    }
}
