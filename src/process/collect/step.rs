//! One turn of the collector's loop: take the truth of planned moves, bring the map's copy up to
//! date, give up on a silent peer, show the progress line, move the run's phase on, publish the
//! status. [`CollectState::step`] reads top to bottom in that order.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::phase::Phase;
use super::progress::Progress;
use super::CollectOptions;
use crate::agent_log;
use crate::config::Config;
use crate::ipc::service::{self, names, qos, Role, Srv, Wakers};
use crate::ipc::wire::{
    self, state, Goal, Kind, Origin, PlanResultHeader, PlanStep, TruthHeader, TruthRecord, WorldChange,
};
use crate::map::KernelMap;
use crate::metric;
use crate::pipeline::GrowthPoint;
use crate::process::body::WorldState;
use crate::process::lives::Lives;
use crate::process::replica::MapFollower;
use crate::process::{AgentError, Peers, Runtime, Seen, SequenceTracker, INFO, WARN};
use crate::world::{Body, BodySchedule};

/// The collector's ports: the truth (subscribed to right before the planned move: the babbling's
/// truth is not needed here), the planner's results in, goals out, wake-ups out, and the map (a
/// follower of the mapper's snapshots).
pub(super) struct Ports {
    pub(super) truth_factory: PortFactory<Srv, [TruthRecord], TruthHeader>,
    pub(super) truth: Option<Subscriber<Srv, [TruthRecord], TruthHeader>>,
    pub(super) results: Subscriber<Srv, [PlanStep], PlanResultHeader>,
    pub(super) goals: Publisher<Srv, Goal, ()>,
    pub(super) wake_planner: Wakers,
    pub(super) follower: MapFollower,
    /// Changes of the world asked for at run time (the body's truth follows them).
    pub(super) world_changes: Subscriber<Srv, WorldChange, ()>,
}

impl Ports {
    pub(super) fn open(node: &Node<Srv>, config: &Config, incarnation: u64) -> Result<Ports, AgentError> {
        let truth_factory = service::open_slices::<TruthRecord, TruthHeader>(node, names::TRUTH, qos::TRUTH)?;
        let results_factory =
            service::open_slices::<PlanStep, PlanResultHeader>(node, names::PLAN_RESULTS, qos::PLAN_RESULTS)?;
        let results = service::subscriber(node, &results_factory, names::PLAN_RESULTS, qos::PLAN_RESULTS)?;
        let goals_factory = service::open_single::<Goal>(node, names::GOALS, qos::GOALS)?;
        let goals = service::single_publisher(node, &goals_factory, names::GOALS)?;
        let wake_planner = Wakers::new(node, &[Role::Planner])?;
        let follower = MapFollower::new(node, config, "collect", incarnation, false)?;
        let changes_factory = service::open_single::<WorldChange>(node, names::WORLD_CHANGES, qos::WORLD_CHANGES)?;
        let world_changes = service::subscriber(node, &changes_factory, names::WORLD_CHANGES, qos::WORLD_CHANGES)?;
        let _ = results.has_samples();
        let _ = world_changes.has_samples();
        Ok(Ports { truth_factory, truth: None, results, goals, wake_planner, follower, world_changes })
    }
}

/// Everything the collector keeps from one loop turn to the next, and what the evaluation at the
/// end needs of it.
pub(super) struct CollectState<'a> {
    pub(super) config: &'a Config,
    pub(super) options: &'a CollectOptions,
    pub(super) started: Instant,
    /// The body in force at each sample (the scenario's scheduled changes): a growth point is
    /// measured against the body of its milestone.
    pub(super) world: BodySchedule,
    /// The body as it is at the end (the task and the evaluation use its truth): the last
    /// scheduled body, changed by what was asked for at run time.
    pub(super) body: Body,
    pub(super) world_now: WorldState,
    pub(super) total: u64,
    pub(super) milestones: Vec<u64>,
    /// The next growth milestone to pull from the mapper, and whether its snapshot is on its way.
    pub(super) next_milestone: usize,
    pub(super) growth_pending: bool,
    pub(super) growth: Vec<GrowthPoint>,
    pub(super) phase: Phase,
    pub(super) truth_tracker: SequenceTracker,
    /// The truth of planned moves by (request id, command sequence).
    pub(super) plan_truth: BTreeMap<(u64, u64), Vec<TruthRecord>>,
    pub(super) final_map: Option<(KernelMap, metric::SquareMatrix, wire::SnapshotHeader)>,
    pub(super) result: Option<(PlanResultHeader, Vec<PlanStep>)>,
    pub(super) timings: BTreeMap<String, f64>,
    pub(super) progress: Progress,
    pub(super) explore_done_at: Option<Instant>,
    /// When the live growth files were last written, and how often they were.
    pub(super) last_live: Option<Instant>,
    pub(super) live_pending: bool,
    pub(super) live_refreshes: u64,
    pub(super) lives: Lives,
}

impl<'a> CollectState<'a> {
    pub(super) fn new(config: &'a Config, options: &'a CollectOptions, started: Instant) -> CollectState<'a> {
        CollectState {
            config,
            options,
            started,
            world: BodySchedule::new(config),
            body: BodySchedule::new(config).last().clone(),
            world_now: {
                let mut w = WorldState::new(config, std::path::Path::new(&options.common.config_source));
                w.advance_to(u64::MAX);
                w
            },
            total: config.explore.samples(),
            milestones: config.explore.growth_milestones(),
            next_milestone: 0,
            growth_pending: false,
            growth: Vec::new(),
            phase: Phase::Exploring,
            truth_tracker: SequenceTracker::default(),
            plan_truth: BTreeMap::new(),
            final_map: None,
            result: None,
            timings: BTreeMap::new(),
            progress: Progress::new(options.progress),
            explore_done_at: None,
            last_live: None,
            live_pending: false,
            live_refreshes: 0,
            lives: Lives::default(),
        }
    }

    /// One loop turn; false once the loop is over (the map taken and the planned move done, or
    /// not to be done).
    pub(super) fn step(&mut self, rt: &mut Runtime, peers: &mut Peers, ports: &mut Ports) -> Result<bool, AgentError> {
        peers.poll_mismatch(rt.fingerprint);
        self.take_truth(rt, ports);
        self.take_world_changes(rt, ports);
        ports.follower.poll();
        let body_status = peers.get_any(Role::Body).copied();
        let mapper_status = peers.get_any(Role::Mapper).copied();
        let planner_status = peers.get_any(Role::Planner).copied();
        self.lives.see([body_status.as_ref(), mapper_status.as_ref(), planner_status.as_ref()]);
        self.check_peers(rt, peers)?;
        self.progress.show(&rt.agent.name, self.total, body_status.as_ref(), mapper_status.as_ref(), self.phase);
        if !self.advance(rt, ports, mapper_status.as_ref(), planner_status.as_ref())? {
            return Ok(false);
        }
        self.refresh_live(ports)?;
        rt.publish_status(
            state::RUNNING,
            &[
                ("growth_points", self.growth.len() as u64),
                ("truth_gaps", self.truth_tracker.gaps),
                ("live_refreshes", self.live_refreshes),
            ],
            Duration::from_millis(100),
            false,
        );
        Ok(true)
    }

    /// Truth of planned moves (babbling truth is only counted).
    fn take_truth(&mut self, rt: &Runtime, ports: &Ports) {
        while let Some(Ok(Some(sample))) = ports.truth.as_ref().map(|t| t.receive()) {
            let h = *sample.user_header();
            if h.envelope.check(Kind::Truth, rt.fingerprint).is_err() {
                continue;
            }
            if let Seen::AfterGap { missing } = self.truth_tracker.see(&h.envelope) {
                agent_log!(WARN, "collect", "{missing} truth batches lost (this reader fell behind)");
            }
            if h.origin == Origin::Plan as u32 {
                self.plan_truth.insert((h.request_id, h.command_sequence), sample.payload().to_vec());
            }
        }
    }

    /// A change of the world asked for at run time: the body applies it at its next batch, the
    /// truth of the end is the body's after it (after every scheduled change: when a runtime
    /// change and a scheduled one set the same key, the body's order is the order of the run).
    fn take_world_changes(&mut self, rt: &Runtime, ports: &Ports) {
        while let Ok(Some(sample)) = ports.world_changes.receive() {
            let change = sample.payload();
            let Some(text) = change.text().filter(|_| change.envelope.check(Kind::WorldChange, rt.fingerprint).is_ok())
            else {
                continue;
            };
            match self.world_now.ask_text(text) {
                Ok(()) => {
                    self.world_now.apply_pending();
                    self.body = self.world_now.body().clone();
                    agent_log!(INFO, "collect", "the world changed at run time: {text}");
                }
                Err(e) => agent_log!(WARN, "collect", "a change of the world the body will refuse: {e}"),
            }
        }
    }

    /// Nothing waits forever on a process that died: a role with no live process (its node) for
    /// `gone_after`, or a peer silent (no status) for `peer_timeout`, ends the run.
    fn check_peers(&mut self, rt: &Runtime, peers: &Peers) -> Result<(), AgentError> {
        if self.phase != Phase::Done {
            // Without the planned move, the planner is not needed (a replay runs none).
            let roles: &[Role] = if self.options.plan {
                &[Role::Body, Role::Mapper, Role::Planner]
            } else {
                &[Role::Body, Role::Mapper]
            };
            if let Some((role, gone_for)) = self.lives.gone(&rt.agent, roles, self.options.gone_after) {
                self.progress.end_line();
                return Err(AgentError::PeerGone { role: role.name(), gone_for });
            }
            for &role in roles {
                let silent = peers.get(role, self.options.peer_timeout).is_none();
                if silent && self.started.elapsed() > self.options.peer_timeout {
                    self.progress.end_line();
                    return Err(AgentError::PeerSilent { role: role.name(), silent_for: self.options.peer_timeout });
                }
            }
        }
        Ok(())
    }
}
