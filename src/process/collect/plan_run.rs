//! The planned move as the report sees it: the planner's result and the body's truth of its
//! commands as a `pipeline::PlanRun`, and the result's status by name.

use crate::config::{Config, PlanVariant};
use crate::ipc::wire::{plan_status, PlanResultHeader, PlanStep, TruthRecord};
use crate::motor::JOINTS;
use crate::pipeline::PlanRun;
use crate::plan::{Command, Execution, Plan};
use crate::report::PlanMetrics;
use crate::world::{Body, Tips};

pub(super) fn plan_status_name(s: u32) -> &'static str {
    match s {
        plan_status::REACHED => "reached",
        plan_status::NOT_REACHED => "not reached",
        plan_status::NO_PLAN => "no plan",
        plan_status::NO_FEEDBACK => "no feedback",
        _ => "?",
    }
}

/// The planned move as `pipeline::PlanRun`, with the truth the body published (or, for commands
/// whose truth did not arrive, the body model's).
pub(super) fn plan_run_of(
    config: &Config,
    body: &Body,
    h: &PlanResultHeader,
    steps: &[PlanStep],
    truth: Option<&Vec<TruthRecord>>,
) -> PlanRun {
    let commands: Vec<Command> = steps.iter().map(|s| Command { q: s.q, kernel: s.kernel as usize }).collect();
    let mut route: Vec<usize> = Vec::new();
    for c in &commands {
        if route.last() != Some(&c.kernel) {
            route.push(c.kernel);
        }
    }
    let plan = Plan {
        route,
        route_rho: h.route_rho,
        neighbors: h.neighbors as usize,
        commands,
        max_jump: h.max_motor_jump,
        max_set_jump: 0.0,
    };
    let execution = Execution {
        sensations: Vec::new(),
        contact: steps.iter().map(|s| s.contact != 0).collect(),
        goal_distance: steps.iter().map(|s| s.goal_distance as f64).collect(),
        contact_fraction: h.contact_fraction,
        final_sensation_distance: h.final_sensation_distance,
        reached: h.status == plan_status::REACHED,
    };
    let tips: Vec<Tips> = steps
        .iter()
        .enumerate()
        .map(|(k, s)| {
            match truth
                .and_then(|t| t.get(k))
                .filter(|r| r.index as usize == k && r.tips as usize == body.fingertip_count())
            {
                Some(r) => Tips { count: r.tips as usize, tip_in_base: r.tip_mm },
                None => body.tips(&s.q),
            }
        })
        .collect();
    let max_step_mm = crate::pipeline::largest_step_mm(&tips);
    let metrics = PlanMetrics {
        variant: match config.plan.variant {
            PlanVariant::Published => "published",
            PlanVariant::MemberPath => "member-path",
        }
        .into(),
        start_kernel: h.start_set as usize,
        goal_kernel: h.goal_set as usize,
        neighbors: h.neighbors as usize,
        steps: steps.len(),
        planned_steps: steps.len(),
        kernel_path_length: plan.route.len(),
        kernel_path_rho: h.route_rho,
        contact_fraction: h.contact_fraction,
        commands_out_of_contact: steps.iter().filter(|s| s.contact == 0).count(),
        max_step_mm,
        max_motor_jump: h.max_motor_jump,
        final_sensation_distance: h.final_sensation_distance,
        reached: h.status == plan_status::REACHED,
        recoveries: h.recoveries as usize,
        retreat_commands: 0,
        ..PlanMetrics::default()
    };
    let _ = JOINTS;
    PlanRun { plan, execution, tips, metrics }
}
