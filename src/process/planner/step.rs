//! One turn of the planner's loop: take the body's answers, follow the map and its planning index,
//! take the goals, see whether the body is there, drive the closed-loop move, finish the open-loop
//! move that was answered, plan the next goal, practise, babble, publish the status. [`PlannerState::step`] reads top to bottom in that
//! order.

use std::time::Duration;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use super::state::PlannerState;
use crate::agent_log;
use crate::config::Config;
use crate::ipc::service::{self, names, qos, IpcError, Role, Srv, Wakers};
use crate::ipc::wire::{
    state, CommandHeader, Goal, Kind, MotorCommand, PlanResultHeader, PlanStep, SampleHeader, SampleRecord,
};
use crate::process::replica::MapFollower;
use crate::process::{peak_memory_kib, AgentError, Peers, Runtime, Stop, INFO, WARN};

/// The planner's ports: commands out, the body's answers in, goals in, results out, wake-ups out.
pub(super) struct Ports {
    pub(super) commands: Publisher<Srv, [MotorCommand], CommandHeader>,
    samples: Subscriber<Srv, [SampleRecord], SampleHeader>,
    pub(super) goals: Subscriber<Srv, Goal, ()>,
    pub(super) results: Publisher<Srv, [PlanStep], PlanResultHeader>,
    pub(super) wake_body: Wakers,
    pub(super) wake_collect: Wakers,
}

impl Ports {
    /// The ports, and the map follower (opened between the results and the wake-ups).
    pub(super) fn open(
        node: &Node<Srv>,
        config: &Config,
        incarnation: u64,
        batch_steps: usize,
    ) -> Result<(Ports, MapFollower), IpcError> {
        let commands_factory =
            service::open_slices::<MotorCommand, CommandHeader>(node, names::COMMANDS, qos::COMMANDS)?;
        let commands = service::slice_publisher(node, &commands_factory, names::COMMANDS, batch_steps.max(1024), 2)?;
        let samples_factory = service::open_slices::<SampleRecord, SampleHeader>(node, names::SAMPLES, qos::SAMPLES)?;
        let samples = service::subscriber(node, &samples_factory, names::SAMPLES, qos::SAMPLES)?;
        let goals_factory = service::open_single::<Goal>(node, names::GOALS, qos::GOALS)?;
        let goals = service::subscriber(node, &goals_factory, names::GOALS, qos::GOALS)?;
        let results_factory =
            service::open_slices::<PlanStep, PlanResultHeader>(node, names::PLAN_RESULTS, qos::PLAN_RESULTS)?;
        let results = service::slice_publisher(node, &results_factory, names::PLAN_RESULTS, 1024, 2)?;
        let follower = MapFollower::new(node, config, "planner", incarnation, true)?;
        let wake_body = Wakers::new(node, &[Role::Body])?;
        let wake_collect = Wakers::new(node, &[Role::Collect])?;
        let _ = samples.has_samples();
        let _ = goals.has_samples();
        Ok((Ports { commands, samples, goals, results, wake_body, wake_collect }, follower))
    }
}

impl PlannerState<'_> {
    /// One loop turn; true if there was work (the loop then does not sleep).
    pub(super) fn step(&mut self, rt: &mut Runtime, peers: &mut Peers, ports: &Ports) -> Result<bool, AgentError> {
        let mut busy = self.take_answers(rt, ports);
        busy |= self.follow_map();
        self.take_goals(rt, ports);
        self.watch_body(rt, peers);
        self.resume_babbling(peers)?;
        let outstanding = self.outstanding();
        busy |= self.drive_move(rt, ports);
        busy |= self.finish_active(rt, ports);
        busy |= self.next_goal(rt, ports, outstanding);
        busy |= self.practise(outstanding);
        busy |= self.babble(rt, ports);
        self.publish_status(rt, peers);
        Ok(busy)
    }

    /// The body's answers: credits, and the sensations of a planned move. True if any answered
    /// this planner's commands.
    fn take_answers(&mut self, rt: &Runtime, ports: &Ports) -> bool {
        let mut busy = false;
        while let Ok(Some(sample)) = ports.samples.receive() {
            let h = *sample.user_header();
            if let Err(e) = h.envelope.check(Kind::Samples, rt.fingerprint) {
                self.counters.refused_samples += 1;
                if !self.warned_refusal {
                    self.warned_refusal = true;
                    agent_log!(WARN, "planner", "refused a sample batch: {e}");
                }
                continue;
            }
            if h.command_incarnation != rt.incarnation {
                continue;
            }
            busy = true;
            if h.command_sequence + 1 > self.answered {
                self.counters.answered_batches += h.command_sequence + 1 - self.answered;
                self.answered = h.command_sequence + 1;
            }
            if self.moving.as_ref().is_some_and(|m| m.waiting.is_some_and(|(s, _)| s == h.command_sequence)) {
                // The closed-loop move's command (a batch of one): its contact, if any.
                let sensation = sample.payload().iter().find(|r| r.index == 0 && h.executed > 0).map(|r| {
                    let mut s = r.sensation[..self.fields].to_vec();
                    crate::map::perceive(&mut s, self.config.map.sensation_exponent);
                    s
                });
                self.answer_move(h.command_sequence, sensation);
            }
            if let Some(a) = self.active.as_mut() {
                if h.command_sequence == a.command_sequence && a.feedback.is_none() {
                    let records = sample.payload();
                    // As the agent perceives them (`map.sensation_exponent`), as its map holds them.
                    a.feedback = Some(
                        records
                            .iter()
                            .filter(|r| (r.index as u64) < h.executed)
                            .map(|r| {
                                let mut s = r.sensation[..self.fields].to_vec();
                                crate::map::perceive(&mut s, self.config.map.sensation_exponent);
                                (r.index, s)
                            })
                            .collect(),
                    );
                }
            }
        }
        busy
    }

    /// Is the body there to take commands? (Its status, history 1.)
    fn watch_body(&mut self, rt: &Runtime, peers: &mut Peers) {
        peers.poll_mismatch(rt.fingerprint);
        self.notice_body_restart(peers);
        if !self.body_ready {
            self.body_ready = peers
                .get(Role::Body, Duration::from_secs(2))
                .is_some_and(|s| s.state != state::STARTING && s.state != state::STOPPING);
        }
    }

    fn publish_status(&self, rt: &mut Runtime, peers: &Peers) {
        let outstanding = self.outstanding();
        let babbling_done = self.babbling_done();
        let replica = self.follower.replica();
        let c = &self.counters;
        let follower = &self.follower;
        rt.publish_status(
            if !self.body_ready {
                state::READY
            } else if babbling_done && outstanding == 0 && self.arm_free() && self.queue.is_empty() {
                state::DONE
            } else {
                state::RUNNING
            },
            &[
                ("babble_samples", c.babble_samples),
                ("babble_batches", c.babble_batches),
                ("walks_issued", self.babbler.as_ref().map_or(0, |b| b.walks_done())),
                ("babble_position", self.babbler.as_ref().map_or(0, |b| b.issued)),
                ("resumed_at", c.resumed_at),
                ("body_restarts", c.body_restarts),
                ("command_batches", c.command_batches),
                ("commands_outstanding", outstanding),
                ("goals", c.goals),
                ("plans", c.plans),
                ("reached", c.reached),
                ("no_plan", c.no_plan),
                ("no_feedback", c.no_feedback),
                ("refused_goals", c.refused_goals),
                ("refused_samples", c.refused_samples),
                ("failed_sends", c.failed_sends),
                ("last_plan_ns", self.last_plan.0),
                ("index_builds", c.index_builds),
                ("stale_plans", c.stale_plans),
                ("hops_adopted", c.hops_adopted),
                ("closed_loop_moves", c.closed_loop_moves),
                ("plan_commands", c.plan_commands),
                ("plan_commands_lost", c.plan_commands_out_of_contact),
                ("recoveries", c.recoveries),
                ("retreat_commands", c.retreat_commands),
                ("practice_moves", c.practice_moves),
                ("practice_commands", c.practice_commands),
                ("practice_out_of_contact", c.practice_out_of_contact),
                ("practice_reached", c.practice_reached),
                ("hops_remembered", c.hops_remembered),
                ("babble_ns", c.babble_ns),
                ("map_ns", c.map_ns),
                ("last_index_build_ns", c.last_index_build_ns),
                ("index_current", self.index.as_ref().is_some_and(|i| i.version == follower.replica().version) as u64),
                ("last_first_command_ns", self.last_plan.1),
                ("map_synced", follower.synced() as u64),
                ("map_kernel_sets", replica.len() as u64),
                ("map_members", replica.members() as u64),
                ("map_feed_batches", follower.counters.feed_batches),
                ("map_feed_gaps", follower.counters.feed_gaps),
                ("map_resyncs", follower.counters.resyncs),
                ("map_snapshots", follower.counters.snapshots),
                ("map_malformed", follower.counters.malformed),
                ("refused_peers", peers.refused),
                ("peak_memory_kib", peak_memory_kib()),
            ],
            Duration::from_millis(100),
            false,
        );
    }

    /// The last status (stopping) and the log line of the stop.
    pub(super) fn shutdown(&self, rt: &mut Runtime, stop: Stop) {
        let c = &self.counters;
        rt.publish_status(
            state::STOPPING,
            &[("babble_samples", c.babble_samples), ("plans", c.plans)],
            Duration::ZERO,
            true,
        );
        agent_log!(
            INFO,
            "planner",
            "stopping ({}): {} babbling samples, {} plans ({} reached)",
            if stop == Stop::Signal { "signal" } else { "launcher gone" },
            c.babble_samples,
            c.plans,
            c.reached
        );
    }
}
