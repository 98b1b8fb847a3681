//! The planner's map and its planning index: polling the map follower, noting when the map
//! changed, building the next index beside the one in use (a background thread) and swapping it
//! in when it is ready and no move runs on the old one; the new index takes over what the old
//! one learned of its hops. A goal plans on the index in use whatever its age; only the first
//! goal, when there is no index yet, waits for one.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::state::PlannerState;
use crate::agent_log;
use crate::process::plan_index::{planning_map, PlanIndex};
use crate::process::DEBUG;

/// How long the map must stay unchanged before the next index is built at once.
const SETTLED: Duration = Duration::from_millis(200);

/// While the map keeps changing, the least pause between the end of one background build and
/// the start of the next (at least as long as the last build took, so that building takes at
/// most about half of one core from the mapper and the body while the agent babbles).
const MIN_REBUILD_PAUSE: Duration = Duration::from_secs(1);

/// The niceness of a background build.
const BUILD_NICE: i32 = 10;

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
        if let Some(built) = self.building.as_ref().and_then(|rx| rx.try_recv().ok()) {
            self.building = None;
            self.last_build_end = Instant::now();
            self.counters.index_builds += 1;
            self.counters.last_index_build_ns = built.build_ns;
            self.ready = Some(built);
        }
        if self.arm_free() {
            self.swap_ready();
        }
        if self.building.is_none()
            && self.ready.is_none()
            && self.follower.synced()
            && !self.follower.replica().is_empty()
            && self.index.as_ref().is_none_or(|i| i.version != version)
            && self.rebuild_due()
        {
            self.start_build();
        }
        busy
    }

    /// Is the next build due? While the agent babbles and no goal came yet, never (the cores
    /// are the babbling's; the first goal builds its index). Otherwise at once without an index
    /// or once the map has settled; while it keeps changing, after a pause as long as the last
    /// build (at least [`MIN_REBUILD_PAUSE`]).
    fn rebuild_due(&self) -> bool {
        let babbling = self.babbler.as_ref().is_some_and(|b| !b.done());
        if babbling && self.counters.goals == 0 {
            return false;
        }
        let pause = Duration::from_nanos(self.counters.last_index_build_ns).max(MIN_REBUILD_PAUSE);
        self.index.is_none() || self.last_change.elapsed() > SETTLED || self.last_build_end.elapsed() > pause
    }

    /// Builds the index of the current map copy on a thread of its own.
    fn start_build(&mut self) {
        let (tx, rx) = crossbeam_channel::bounded(1);
        let replica = self.follower.replica();
        let (map, rho, version) = (replica.to_kernel_map(), replica.rho(), replica.version);
        let config = self.config.clone();
        let spawned = std::thread::Builder::new().name("plan-index".into()).spawn(move || {
            // Below the loop, the mover, the body and the mapper: a build takes what they leave
            // (its worker threads inherit the niceness).
            crate::process::mapper::lower_this_thread_priority(BUILD_NICE);
            let _ = tx.send(PlanIndex::build(planning_map(&config, map), rho, &config.plan, version));
        });
        if spawned.is_ok() {
            self.building = Some(rx);
        }
    }

    /// The index built, if one is ready, in place of the one in use (whose hop experience it
    /// takes over). Only between moves: a move ends on the index it started on.
    fn swap_ready(&mut self) {
        let Some(built) = self.ready.take() else { return };
        if let Some(old) = self.index.as_ref() {
            let adopted = built.adopt_experience(old);
            self.counters.hops_adopted += adopted as u64;
            agent_log!(
                DEBUG,
                "planner",
                "planning index of map version {} in use ({} members, built in {:.0} ms, {adopted} hops' experience taken over)",
                built.version,
                built.map().members.len(),
                built.build_ns as f64 / 1e6
            );
        }
        self.index = Some(Arc::new(built));
    }

    /// A planning index for a goal: the one in use (or a newer one ready), whatever its age;
    /// without any (the first goal), the build in flight, or one built now.
    pub(super) fn index_for_goal(&mut self) {
        self.swap_ready();
        if self.index.is_some() {
            return;
        }
        let built = match self.building.take() {
            Some(rx) => rx.recv().ok(),
            None => None,
        };
        let built = built.unwrap_or_else(|| {
            let replica = self.follower.replica();
            let map = planning_map(self.config, replica.to_kernel_map());
            PlanIndex::build(map, replica.rho(), &self.config.plan, replica.version)
        });
        self.last_build_end = Instant::now();
        self.counters.index_builds += 1;
        self.counters.last_index_build_ns = built.build_ns;
        self.index = Some(Arc::new(built));
    }
}
