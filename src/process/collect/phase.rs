//! Where the run stands ([`Phase`]) and how each loop turn moves it on: the growth milestones
//! pulled while the agent explores, the final map, the task sent to the planner once it has that
//! map, its result, and the truth of the planned move.

use std::time::{Duration, Instant};

use super::counter;
use super::step::{CollectState, Ports};
use crate::agent_log;
use crate::ipc::service::{self, names, qos, Role};
use crate::ipc::wire::{self, goal, plan_status, Goal, Kind, Status};
use crate::pipeline;
use crate::process::{AgentError, Runtime, INFO, WARN};

/// Where the run stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Phase {
    Exploring,
    FinalSnapshot,
    WaitPlanner,
    /// `planner_restarts`: the planner's restarts when the goal was sent (a new planner never
    /// got it: the task is sent again).
    Planning {
        request_id: u64,
        sent: Instant,
        planner_restarts: u64,
    },
    PlanTruth {
        until: Instant,
    },
    Done,
}

impl CollectState<'_> {
    /// Moves the run on from its phase; false once the loop is over.
    pub(super) fn advance(
        &mut self,
        rt: &Runtime,
        ports: &mut Ports,
        mapper_status: Option<&Status>,
        planner_status: Option<&Status>,
    ) -> Result<bool, AgentError> {
        match self.phase {
            Phase::Exploring => self.follow_growth(ports, mapper_status),
            Phase::FinalSnapshot => self.take_final_map(ports),
            Phase::WaitPlanner => return self.send_task(rt, ports, planner_status),
            Phase::Planning { planner_restarts, .. } if self.lives.restarts(Role::Planner) != planner_restarts => {
                agent_log!(WARN, "collect", "the planner restarted before it answered: sending the task again");
                self.phase = Phase::WaitPlanner;
            }
            Phase::Planning { request_id, sent, .. } => self.take_result(rt, ports, request_id, sent),
            Phase::PlanTruth { until } => {
                let key = self.result.as_ref().map(|(h, _)| (h.request_id, h.command_sequence));
                if key.is_some_and(|k| self.plan_truth.contains_key(&k)) || Instant::now() > until {
                    self.phase = Phase::Done;
                }
            }
            Phase::Done => return Ok(false),
        }
        Ok(true)
    }

    /// The mapper's records of its map at each growth milestone, pulled in order; once the
    /// exploration is ingested and the milestones are in, the final map is asked for.
    fn follow_growth(&mut self, ports: &mut Ports, mapper_status: Option<&Status>) {
        if self.live_pending {
            return; // a live snapshot is on its way (`live`)
        }
        let follower = &mut ports.follower;
        let recorded = counter(mapper_status, "growth_recorded") as usize;
        let complete = counter(mapper_status, "exploration_complete") == 1 && counter(mapper_status, "pending") == 0;
        if self.growth_pending && !follower.loading() {
            self.growth_pending = false;
            if let Some(h) = follower.last_snapshot().copied() {
                let map = follower.replica().to_kernel_map();
                if h.request_id == wire::GROWTH_SNAPSHOT | self.next_milestone as u64 && map.len() >= 2 {
                    self.growth.push(pipeline::growth_point_in_world(
                        self.config,
                        &self.world,
                        &map,
                        &follower.replica().rho(),
                        h.samples,
                        h.contacts as usize,
                        self.options.threads,
                    ));
                }
            }
            self.next_milestone += 1;
        } else if self.growth_pending && follower.stalled_for() > Duration::from_secs(2) {
            // Not recorded (fewer than two sets then): skip it.
            follower.cancel();
            self.growth_pending = false;
            self.next_milestone += 1;
        }
        if !self.growth_pending && self.next_milestone < recorded.min(self.milestones.len().saturating_sub(1)) {
            follower.request_id(wire::GROWTH_SNAPSHOT | self.next_milestone as u64);
            self.growth_pending = true;
        } else if complete
            && !self.growth_pending
            && self.next_milestone >= recorded.min(self.milestones.len().saturating_sub(1))
        {
            self.explore_done_at = Some(Instant::now());
            follower.request();
            self.phase = Phase::FinalSnapshot;
        }
    }

    /// The final map: the snapshot taken once the exploration is complete (asked again until then).
    fn take_final_map(&mut self, ports: &mut Ports) {
        let follower = &mut ports.follower;
        if !follower.loading() {
            if let Some(h) = follower.last_snapshot().copied() {
                if h.exploration_complete == 1 {
                    let map = follower.replica().to_kernel_map();
                    let rho = follower.replica().rho();
                    agent_log!(
                        INFO,
                        "collect",
                        "map: {} kernel sets, {} members, delta {:.4}",
                        map.len(),
                        map.members.len(),
                        map.delta
                    );
                    self.final_map = Some((map, rho, h));
                    self.phase = if self.options.plan { Phase::WaitPlanner } else { Phase::Done };
                } else {
                    follower.request();
                }
            }
        }
    }

    /// Once the planner has the final map: subscribes to the truth, then (next turn) sends the
    /// task, the two farthest targets. False if there is no final map (the loop is over).
    fn send_task(
        &mut self,
        rt: &Runtime,
        ports: &mut Ports,
        planner_status: Option<&Status>,
    ) -> Result<bool, AgentError> {
        let Some((map, _, _)) = self.final_map.as_ref() else { return Ok(false) };
        // The planner has the final map, and (within 20 s) its planning index for it.
        let synced = counter(planner_status, "map_synced") == 1
            && counter(planner_status, "map_kernel_sets") == map.len() as u64
            && counter(planner_status, "map_members") == map.members.len() as u64
            && (counter(planner_status, "index_current") == 1
                || self.explore_done_at.is_some_and(|t| t.elapsed() > Duration::from_secs(20)));
        if synced && map.len() >= 2 && ports.truth.is_none() {
            let t = service::subscriber(&rt.node, &ports.truth_factory, names::TRUTH, qos::TRUTH)?;
            let _ = t.has_samples();
            ports.truth = Some(t);
        } else if synced && map.len() >= 2 {
            let (start, target) = pipeline::farthest_targets(&self.body, map);
            let request_id = rt.incarnation ^ 0x5a5a;
            let g = Goal {
                envelope: rt.envelope(Kind::Goal, 0),
                request_id,
                kind: goal::SET,
                start_set: start as u32,
                goal_set: target as u32,
                ..Default::default()
            };
            if service::send_single(&ports.goals, g) {
                ports.wake_planner.notify();
                agent_log!(INFO, "collect", "task: kernel set {start} -> {target} (the two farthest targets)");
                let planner_restarts = self.lives.restarts(Role::Planner);
                self.phase = Phase::Planning { request_id, sent: Instant::now(), planner_restarts };
            }
        } else if map.len() < 2 {
            self.phase = Phase::Done;
        }
        Ok(true)
    }

    /// The planner's result for our request; then the truth of the move, unless there was none.
    fn take_result(&mut self, rt: &Runtime, ports: &Ports, request_id: u64, sent: Instant) {
        while let Ok(Some(sample)) = ports.results.receive() {
            let h = *sample.user_header();
            if h.envelope.check(Kind::PlanResult, rt.fingerprint).is_ok() && h.request_id == request_id {
                self.result = Some((h, sample.payload().to_vec()));
            }
        }
        if let Some((h, _)) = self.result.as_ref() {
            self.phase = if h.status == plan_status::NO_PLAN || h.status == plan_status::NO_FEEDBACK {
                Phase::Done
            } else {
                Phase::PlanTruth { until: Instant::now() + Duration::from_secs(2) }
            };
        } else if sent.elapsed() > self.options.plan_timeout {
            agent_log!(WARN, "collect", "no plan result after {:?}", self.options.plan_timeout);
            self.phase = Phase::Done;
        }
    }
}
