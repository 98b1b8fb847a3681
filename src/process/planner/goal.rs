//! Goals: taking them from the goal service (checked, queued), and planning the next one when the
//! arm is free — the start (a kernel set, or the one nearest the last command), the target (a set,
//! or the one nearest a sensation), Algorithm 2 on the planning index in use, whatever its age —
//! then executing it: a member-path plan closed loop on the mover's thread (`closed::Moving`), a
//! published plan open loop, its commands sent in one batch as the planned move ([`Active`]) that
//! waits for the body's answer.

use std::time::Instant;

use super::closed::{GoalMove, Moving};
use super::mover::Job;
use super::result::publish_no_plan;
use super::state::PlannerState;
use super::step::Ports;
use crate::agent_log;
use crate::config::PlanVariant;
use crate::ipc::service::{self, flow};
use crate::ipc::wire::{goal, CommandHeader, Goal, Kind, MotorCommand, Origin};
use crate::map::KernelMap;
use crate::motor::{motor_distance, Motor};
use crate::plan::Plan;
use crate::process::{Runtime, DEBUG, WARN};

/// An open-loop planned move waiting for the body's answer.
pub(super) struct Active {
    pub(super) goal: Goal,
    pub(super) map: KernelMap,
    pub(super) plan: Plan,
    pub(super) start: usize,
    pub(super) target: usize,
    pub(super) command_sequence: u64,
    pub(super) plan_ns: u64,
    pub(super) first_command_ns: u64,
    pub(super) sent: Instant,
    /// The body's answer: (index, sensation) of each contact.
    pub(super) feedback: Option<Vec<(u32, Vec<f32>)>>,
    /// The version of the planning index that made `plan`.
    pub(super) index_version: u64,
}

/// The kernel set whose members lie nearest (motor distance) to `q`.
fn nearest_set(map: &KernelMap, q: &Motor) -> Option<usize> {
    let q32 = q.map(|v| v as f32);
    (0..map.len())
        .filter(|&i| map.set_size(i) > 0)
        .map(|i| (i, map.set(i).iter().map(|m| motor_distance(m, &q32)).fold(f32::INFINITY, f32::min)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

impl PlannerState<'_> {
    /// Goals.
    pub(super) fn take_goals(&mut self, rt: &Runtime, ports: &Ports) {
        while let Ok(Some(sample)) = ports.goals.receive() {
            let g = *sample.payload();
            match g.envelope.check(Kind::Goal, rt.fingerprint) {
                Ok(())
                    if (g.kind == goal::SET || g.kind == goal::SENSATION)
                        && (g.kind != goal::SENSATION || g.fields as usize == self.fields) =>
                {
                    self.counters.goals += 1;
                    self.queue.push_back((g, Instant::now()));
                }
                Ok(()) => {
                    self.counters.refused_goals += 1;
                    agent_log!(WARN, "planner", "refused a malformed goal (kind {}, {} fields)", g.kind, g.fields);
                }
                Err(e) => {
                    self.counters.refused_goals += 1;
                    agent_log!(WARN, "planner", "refused a goal: {e}");
                }
            }
        }
    }

    /// Next goal: planned and sent when no move uses the arm, the credits allow and the body is
    /// there; a goal without a map waits (up to `map_timeout`). True if a goal was taken.
    pub(super) fn next_goal(&mut self, rt: &Runtime, ports: &Ports, outstanding: u64) -> bool {
        if !(self.arm_free() && outstanding < flow::COMMAND_WINDOW && self.body_ready) {
            return false;
        }
        let Some((g, received)) = self.queue.front().copied() else { return false };
        let replica = self.follower.replica();
        if !self.follower.synced() || replica.is_empty() {
            if received.elapsed() > self.options.map_timeout {
                self.queue.pop_front();
                agent_log!(WARN, "planner", "goal {}: no map after {:?}", g.request_id, self.options.map_timeout);
                publish_no_plan(rt, &g, &ports.results, &mut self.result_sequence, &mut self.counters);
                ports.wake_collect.notify();
            }
            return false;
        }
        self.queue.pop_front();
        let version = replica.version;
        let waited_ns = received.elapsed().as_nanos() as u64;
        self.index_for_goal();
        let index_ns = received.elapsed().as_nanos() as u64 - waited_ns;
        let Some(ix) = self.index.clone() else { return true };
        if ix.version != version {
            self.counters.stale_plans += 1;
        }
        let map = ix.map();
        let start = match g.start_set {
            goal::FROM_CURRENT => self.last_commanded.and_then(|q| nearest_set(map, &q)),
            s => Some(s as usize),
        };
        let target = match g.kind {
            goal::SENSATION => {
                let mut s = g.sensation[..self.fields].to_vec();
                crate::map::perceive(&mut s, self.config.map.sensation_exponent);
                map.nearest_target(&s).map(|(i, _)| i)
            }
            _ => Some(g.goal_set as usize),
        };
        let planned = match (start, target) {
            (Some(s), Some(t)) => ix.plan(s, t, 16).map(|p| (s, t, p)).map_err(|e| e.to_string()),
            _ => Err("no start (no command sent yet) or no goal set".to_string()),
        };
        let plan_ns = received.elapsed().as_nanos() as u64;
        match planned {
            Ok((s, t, p)) if self.config.plan.variant == PlanVariant::MemberPath => {
                let goal_move = GoalMove {
                    goal: g,
                    start: s,
                    target: t,
                    received,
                    plan_ns,
                    first_command_ns: 0,
                    first_sent: None,
                    map_kernel_sets: map.len(),
                    map_members: map.members.len(),
                    planned_commands: p.commands.len(),
                    waited_ns,
                    index_ns,
                };
                let index_version = ix.version;
                let first = p.commands.first().map(|c| c.q);
                if self.mover.start(Job::Goal { index: ix, plan: p, goal: t }) {
                    self.moving = Some(Moving::new(Some(goal_move), self.sequence, index_version));
                    // The first command (where `Index::execute` starts), at once.
                    if let Some(q) = first {
                        if self.send_move_command(rt, ports, q) {
                            if let Some(m) = self.moving.as_mut() {
                                m.ahead = Some(q);
                            }
                        }
                    }
                } else {
                    agent_log!(WARN, "planner", "goal {}: the mover's thread is busy", g.request_id);
                    publish_no_plan(rt, &g, &ports.results, &mut self.result_sequence, &mut self.counters);
                    ports.wake_collect.notify();
                }
            }
            Ok((s, t, p)) => {
                let header = CommandHeader {
                    envelope: rt.envelope(Kind::Commands, self.sequence),
                    origin: Origin::Plan as u32,
                    _reserved: 0,
                    request_id: g.request_id,
                    walk: 0,
                    first_step: 0,
                    count: p.commands.len() as u64,
                };
                let cmds: Vec<MotorCommand> = p.commands.iter().map(|c| MotorCommand { q: c.q }).collect();
                if service::send_slice(&ports.commands, header, &cmds) {
                    let first_command_ns = received.elapsed().as_nanos() as u64;
                    ports.wake_body.notify();
                    self.last_commanded = p.commands.last().map(|c| c.q);
                    self.counters.command_batches += 1;
                    agent_log!(
                        DEBUG,
                        "planner",
                        "goal {}: {s} -> {t}, {} commands, planned in {:.2} ms",
                        g.request_id,
                        p.commands.len(),
                        plan_ns as f64 / 1e6
                    );
                    self.active = Some(Active {
                        goal: g,
                        map: map.clone(),
                        plan: p,
                        start: s,
                        target: t,
                        command_sequence: self.sequence,
                        plan_ns,
                        first_command_ns,
                        sent: Instant::now(),
                        feedback: None,
                        index_version: ix.version,
                    });
                    self.sequence += 1;
                } else {
                    self.counters.failed_sends += 1;
                    publish_no_plan(rt, &g, &ports.results, &mut self.result_sequence, &mut self.counters);
                }
            }
            Err(e) => {
                agent_log!(WARN, "planner", "goal {}: {e}", g.request_id);
                publish_no_plan(rt, &g, &ports.results, &mut self.result_sequence, &mut self.counters);
                ports.wake_collect.notify();
            }
        }
        true
    }
}
