//! The result of a goal: a closed-loop move ([`publish_closed_loop`]: every command executed,
//! moves back included, as `plan::Index::execute` returned them), or an open-loop one (published
//! variant) the body answered (or did not answer in time) replayed through `plan::execute` over
//! the sensations the body sent back, published with its timings; a goal that could not be
//! planned gets a "no plan" result.

use std::collections::VecDeque;

use iceoryx2::port::publisher::Publisher;

use super::closed::GoalMove;
use super::goal::Active;
use super::state::PlannerState;
use super::step::Ports;
use super::PlannerCounters;
use crate::agent_log;
use crate::config::{Config, PlanVariant};
use crate::ipc::service::{self, Srv};
use crate::ipc::wire::{self, plan_status, Goal, Kind, PlanResultHeader, PlanStep};
use crate::motor::Motor;
use crate::plan::{self, Monitored, Plan, World};
use crate::process::{Runtime, INFO, WARN};

/// The sensations the body sent back, replayed command by command to `plan::execute`.
struct Replay {
    sensations: VecDeque<Vec<f32>>,
    fields: usize,
}

impl World for Replay {
    fn execute(&mut self, _q: &Motor) -> Vec<f32> {
        self.sensations.pop_front().unwrap_or_else(|| vec![0.0; self.fields])
    }
}

fn variant_code(v: PlanVariant) -> u32 {
    match v {
        PlanVariant::Published => 1,
        PlanVariant::MemberPath => 2,
    }
}

impl PlannerState<'_> {
    /// A planned move finished (or timed out)? Its result goes out and what the body's answers
    /// showed of each hop is remembered. True if one did.
    pub(super) fn finish_active(&mut self, rt: &Runtime, ports: &Ports) -> bool {
        let Some(a) = self.active.as_ref() else { return false };
        let timed_out = a.sent.elapsed() > self.options.feedback_timeout;
        if !(a.feedback.is_some() || timed_out) {
            return false;
        }
        let Some(a) = self.active.take() else { return false };
        let version = a.index_version;
        if let Some((plan, contact)) = finish_plan(
            rt,
            a,
            self.fields,
            self.config,
            &ports.results,
            &mut self.result_sequence,
            &mut self.counters,
            &mut self.last_plan,
        ) {
            // What the body's answers showed of each hop, for the next goals planned on
            // the same index (`plan.remember_hops`).
            if let Some(ix) = self.index.as_ref().filter(|i| i.version == version) {
                self.counters.hops_remembered += ix.remember_open_loop(&plan, &contact) as u64;
            }
        }
        ports.wake_collect.notify();
        true
    }
}

pub(super) fn publish_no_plan(
    rt: &Runtime,
    g: &Goal,
    results: &Publisher<Srv, [PlanStep], PlanResultHeader>,
    result_sequence: &mut u64,
    c: &mut PlannerCounters,
) {
    let h = PlanResultHeader {
        envelope: rt.envelope(Kind::PlanResult, *result_sequence),
        request_id: g.request_id,
        status: plan_status::NO_PLAN,
        start_set: g.start_set,
        goal_set: g.goal_set,
        ..Default::default()
    };
    *result_sequence += 1;
    c.no_plan += 1;
    if !service::send_slice(results, h, &[]) {
        c.failed_sends += 1;
    }
}

/// Publishes the result of a goal's closed-loop move: the commands `run` executed (the last of
/// them in command batch `last_batch`, (incarnation, sequence)) and what the body answered.
/// `answered`: false if the planner gave up waiting for the body (the result then says no
/// feedback).
#[allow(clippy::too_many_arguments)]
pub(super) fn publish_closed_loop(
    rt: &Runtime,
    config: &Config,
    g: &GoalMove,
    run: &Monitored,
    answered: bool,
    last_batch: (u64, u64),
    results: &Publisher<Srv, [PlanStep], PlanResultHeader>,
    result_sequence: &mut u64,
    c: &mut PlannerCounters,
) {
    let (executed, execution) = (&run.executed, &run.execution);
    let status = match (answered, execution.reached) {
        (false, _) => plan_status::NO_FEEDBACK,
        (true, true) => plan_status::REACHED,
        (true, false) => plan_status::NOT_REACHED,
    };
    let header = PlanResultHeader {
        envelope: rt.envelope(Kind::PlanResult, *result_sequence),
        request_id: g.goal.request_id,
        status,
        start_set: g.start as u32,
        goal_set: g.target as u32,
        variant: variant_code(config.plan.variant),
        neighbors: executed.neighbors as u32,
        route_sets: executed.route.len() as u32,
        route_rho: executed.route_rho,
        max_motor_jump: executed.max_jump,
        contact_fraction: execution.contact_fraction,
        final_sensation_distance: execution.final_sensation_distance,
        map_kernel_sets: g.map_kernel_sets as u32,
        map_members: g.map_members as u64,
        recoveries: run.recoveries as u32,
        plan_ns: g.plan_ns,
        first_command_ns: g.first_command_ns,
        execute_ns: g.first_sent.map_or(0, |t| t.elapsed().as_nanos() as u64),
        command_incarnation: last_batch.0,
        command_sequence: last_batch.1,
    };
    *result_sequence += 1;
    c.plans += 1;
    match status {
        plan_status::REACHED => c.reached += 1,
        plan_status::NO_FEEDBACK => c.no_feedback += 1,
        _ => {}
    }
    let steps: Vec<PlanStep> = executed
        .commands
        .iter()
        .zip(&execution.contact)
        .zip(&execution.goal_distance)
        .map(|((cmd, &contact), &d)| PlanStep {
            kernel: cmd.kernel as u32,
            q: cmd.q,
            contact: contact as u32,
            goal_distance: d as f32,
            ..Default::default()
        })
        .collect();
    agent_log!(
        INFO,
        "planner",
        "goal {}: {} -> {}, {} commands ({} planned, {} recoveries, {} moving back), {:.0}% in contact, final distance {:.4} ({}), planned in {:.1} ms (taken up after {:.1} ms, index {:.1} ms), first command after {:.1} ms",
        g.goal.request_id,
        g.start,
        g.target,
        steps.len(),
        g.planned_commands,
        run.recoveries,
        run.retreat_commands,
        100.0 * execution.contact_fraction,
        execution.final_sensation_distance,
        match status {
            plan_status::REACHED => "reached",
            plan_status::NO_FEEDBACK => "given up",
            _ => "not reached",
        },
        g.plan_ns as f64 / 1e6,
        g.waited_ns as f64 / 1e6,
        g.index_ns as f64 / 1e6,
        g.first_command_ns as f64 / 1e6
    );
    if !service::send_slice(results, header, &steps) {
        c.failed_sends += 1;
    }
}

#[allow(clippy::too_many_arguments)]
/// Publishes the result of an open-loop planned move; returns the plan and the contact flag of each of its
/// commands when the body answered.
fn finish_plan(
    rt: &Runtime,
    a: Active,
    fields: usize,
    config: &Config,
    results: &Publisher<Srv, [PlanStep], PlanResultHeader>,
    result_sequence: &mut u64,
    c: &mut PlannerCounters,
    last_plan: &mut (u64, u64),
) -> Option<(Plan, Vec<bool>)> {
    let execute_ns = a.sent.elapsed().as_nanos() as u64;
    let n = a.plan.commands.len();
    let mut header = PlanResultHeader {
        envelope: rt.envelope(Kind::PlanResult, *result_sequence),
        request_id: a.goal.request_id,
        status: plan_status::NO_FEEDBACK,
        start_set: a.start as u32,
        goal_set: a.target as u32,
        variant: variant_code(config.plan.variant),
        neighbors: a.plan.neighbors as u32,
        route_sets: a.plan.route.len() as u32,
        route_rho: a.plan.route_rho,
        max_motor_jump: a.plan.max_jump,
        map_kernel_sets: a.map.len() as u32,
        map_members: a.map.members.len() as u64,
        plan_ns: a.plan_ns,
        first_command_ns: a.first_command_ns,
        execute_ns,
        command_incarnation: rt.incarnation,
        command_sequence: a.command_sequence,
        ..Default::default()
    };
    *result_sequence += 1;
    c.plans += 1;
    *last_plan = (a.plan_ns, a.first_command_ns);
    let mut contact_flags = None;
    let mut steps: Vec<PlanStep> = a
        .plan
        .commands
        .iter()
        .map(|cmd| PlanStep { kernel: cmd.kernel as u32, q: cmd.q, ..Default::default() })
        .collect();
    match a.feedback {
        Some(contacts) => {
            let mut sensations: Vec<Vec<f32>> = vec![vec![0.0; fields]; n];
            for (index, s) in contacts {
                if let Some(slot) = sensations.get_mut(index as usize) {
                    *slot = s;
                }
            }
            let execution =
                plan::execute(&a.plan, &a.map, a.target, &mut Replay { sensations: sensations.into(), fields });
            for (k, step) in steps.iter_mut().enumerate() {
                step.contact = execution.contact[k] as u32;
                step.goal_distance = execution.goal_distance[k] as f32;
            }
            header.contact_fraction = execution.contact_fraction;
            contact_flags = Some(execution.contact.clone());
            header.final_sensation_distance = execution.final_sensation_distance;
            header.status = if execution.reached { plan_status::REACHED } else { plan_status::NOT_REACHED };
            if execution.reached {
                c.reached += 1;
            }
            agent_log!(
                INFO,
                "planner",
                "goal {}: {} -> {}, {} commands, {:.0}% in contact, final distance {:.4} ({}), planned in {:.1} ms, first command after {:.1} ms",
                a.goal.request_id,
                a.start,
                a.target,
                n,
                100.0 * execution.contact_fraction,
                execution.final_sensation_distance,
                if execution.reached { "reached" } else { "not reached" },
                a.plan_ns as f64 / 1e6,
                a.first_command_ns as f64 / 1e6
            );
        }
        None => {
            c.no_feedback += 1;
            agent_log!(WARN, "planner", "goal {}: the body did not answer the planned move in time", a.goal.request_id);
        }
    }
    if !service::send_slice(results, header, &steps) {
        c.failed_sends += 1;
    }
    let _ = wire::now_unix_ns();
    contact_flags.map(|flags| (a.plan, flags))
}
