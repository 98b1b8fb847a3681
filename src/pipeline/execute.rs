//! One planned move executed through the body: the body as the planner's world ([`BodyWorld`]),
//! the map the planner sees ([`planning_map`]), and [`plan_and_execute`], which plans, executes
//! and measures the move against the truth of every command.

use crate::config::Config;
use crate::map::{self, KernelMap};
use crate::metric::Metric;
use crate::motor::Motor;
use crate::plan::{self, Execution, Plan, World};
use crate::report::PlanMetrics;
use crate::world::{Body, Tips};

/// The body as the planner's world, in process: it returns the sensation as the agent perceives
/// it (`map.sensation_exponent`, [`map::perceive`]), as the map was built from.
pub struct BodyWorld<'a> {
    pub body: &'a Body,
    pub sensation_exponent: f64,
}

impl<'a> BodyWorld<'a> {
    pub fn new(config: &Config, body: &'a Body) -> BodyWorld<'a> {
        BodyWorld { body, sensation_exponent: config.map.sensation_exponent }
    }
}

impl World for BodyWorld<'_> {
    fn execute(&mut self, q: &Motor) -> Vec<f32> {
        let mut s = vec![0f32; self.body.fields()];
        self.body.sense(q, &mut s);
        map::perceive(&mut s, self.sensation_exponent);
        s
    }
}

/// A plan executed through the body, with the truth of every command (for evaluation).
#[derive(Debug, Clone)]
pub struct PlanRun {
    /// The move as executed: every command sent to the body, in order (for the member-path
    /// variant, the moves back after a lost contact included).
    pub plan: Plan,
    /// The sensations of `plan.commands`, one for one.
    pub execution: Execution,
    pub tips: Vec<Tips>,
    pub metrics: PlanMetrics,
}

/// The largest fingertip step (mm) between consecutive configurations (two tips: the larger).
pub fn largest_step_mm(tips: &[Tips]) -> f64 {
    tips.windows(2)
        .map(|w| {
            w[0].tips()
                .iter()
                .zip(w[1].tips())
                .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

/// The map the planner sees, or the map itself when no set is over its cap. Published variant:
/// the members rho was computed over (at most `map.rho_members` per set). Member-path variant: at
/// most [`plan::PLANNING_MEMBERS`] per set (or `map.rho_members` if more), spread the same way —
/// the longer the exploration, the denser the member graph and the shorter its hops.
pub fn planning_map<'m>(config: &Config, map: &'m KernelMap) -> std::borrow::Cow<'m, KernelMap> {
    let cap = match config.plan.variant {
        crate::config::PlanVariant::Published => config.map.rho_members,
        crate::config::PlanVariant::MemberPath => config.map.rho_members.map(|c| c.max(plan::PLANNING_MEMBERS)),
    };
    match cap {
        Some(cap) if (0..map.len()).any(|i| map.set_size(i) > cap) => std::borrow::Cow::Owned(map.spread_capped(cap)),
        _ => std::borrow::Cow::Borrowed(map),
    }
}

/// Plans from kernel set `start` to `goal` and executes the plan through the body. The planner
/// sees [`planning_map`].
pub fn plan_and_execute(
    config: &Config,
    body: &Body,
    map: &KernelMap,
    metric: &Metric,
    start: usize,
    goal: usize,
) -> Result<PlanRun, plan::PlanError> {
    let map = planning_map(config, map);
    let index = plan::Index::new(&map, &metric.rho, &config.plan);
    plan_and_execute_with(config, body, &index, start, goal)
}

/// Mixed into the scenario's seed for the practice moves' goals (`plan.practice_moves`).
const PRACTICE_SEED: u64 = 0x7072_6163_7469_6365;

/// Plans from kernel set `start` to `goal` with a planning index built once (see
/// [`plan::Index`]) and executes the plan through the body with [`plan::Index::execute`]: closed
/// loop for the member-path variant (retreat and replan on a lost contact), open loop for the
/// published one. First, `plan.practice_moves` practice moves between random kernel sets
/// ([`plan::Index::practice`]): the reported move plans on what their hops showed. Everything
/// reported describes the commands of the reported move; the practice is summed up in
/// `practice_*`.
pub fn plan_and_execute_with(
    config: &Config,
    body: &Body,
    index: &plan::Index,
    start: usize,
    goal: usize,
) -> Result<PlanRun, plan::PlanError> {
    let practice =
        index.practice(config.plan.practice_moves, config.seed ^ PRACTICE_SEED, &mut BodyWorld::new(config, body));
    let planned = index.plan(start, goal, 16)?;
    let monitored = index.execute(&planned, goal, &mut BodyWorld::new(config, body));
    let (plan, execution) = (monitored.executed, monitored.execution);
    let tips: Vec<Tips> = plan.commands.iter().map(|c| body.tips(&c.q)).collect();
    let metrics = PlanMetrics {
        variant: match config.plan.variant {
            crate::config::PlanVariant::Published => "published",
            crate::config::PlanVariant::MemberPath => "member-path",
        }
        .into(),
        start_kernel: start,
        goal_kernel: goal,
        neighbors: plan.neighbors,
        steps: plan.commands.len(),
        planned_steps: planned.commands.len(),
        kernel_path_length: plan.route.len(),
        kernel_path_rho: plan.route_rho,
        contact_fraction: execution.contact_fraction,
        commands_out_of_contact: execution.contact.iter().filter(|&&c| !c).count(),
        max_step_mm: largest_step_mm(&tips),
        max_motor_jump: plan.max_jump,
        final_sensation_distance: execution.final_sensation_distance,
        reached: execution.reached,
        recoveries: monitored.recoveries,
        retreat_commands: monitored.retreat_commands,
        practice_moves: practice.moves,
        practice_commands: practice.commands,
        practice_out_of_contact: practice.out_of_contact,
        practice_hops_felt: practice.hops_felt,
        practice_hops_lost: practice.hops_lost,
    };
    Ok(PlanRun { plan, execution, tips, metrics })
}

#[cfg(test)]
mod tests {
    use std::path::Path;
    use std::sync::atomic::AtomicU64;

    use super::*;
    use crate::config::PlanVariant;
    use crate::metric;
    use crate::pipeline::farthest_targets;
    use crate::world;

    /// A small map of `scenario` (~150 kernel sets) and its rho.
    fn small(scenario: &str, variant: &str) -> (Config, Body, KernelMap, Metric) {
        let sets: Vec<String> = [
            "explore.walks=4",
            "explore.steps=50000",
            "map.targets=150",
            "map.rho_members=8",
            &format!("plan.variant=\"{variant}\""),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config").join(scenario);
        let config = Config::load(&path, &sets).unwrap();
        let body = Body::new(&config);
        let contacts = world::explore(&body, config.seed, &config.explore, 2, &AtomicU64::new(0));
        let map = map::build_kernel_sets(&contacts, config.map.targets, config.map.delta);
        let metric = metric::compute(&map, config.map.rho_members, 2);
        (config, body, map, metric)
    }

    /// What is reported describes the commands executed, the moves back included: each
    /// command's contact is what the body feels there, and the measures are computed over them.
    #[test]
    fn the_reported_move_is_the_executed_one() {
        for scenario in ["sphere-one-finger.toml", "cube-one-finger.toml"] {
            for variant in ["member-path", "published"] {
                let (config, body, map, metric) = small(scenario, variant);
                let (start, goal) = farthest_targets(&body, &map);
                let run = plan_and_execute(&config, &body, &map, &metric, start, goal).unwrap();
                let m = &run.metrics;
                let n = run.plan.commands.len();
                assert_eq!((m.steps, run.execution.contact.len(), run.tips.len()), (n, n, n), "{scenario} {variant}");
                for (c, &contact) in run.plan.commands.iter().zip(&run.execution.contact) {
                    let mut s = vec![0f32; body.fields()];
                    assert_eq!(body.sense(&c.q, &mut s), contact);
                }
                let touching = run.execution.contact.iter().filter(|&&c| c).count();
                assert_eq!(m.contact_fraction, touching as f64 / n as f64);
                assert_eq!(m.commands_out_of_contact, n - touching);
                assert_eq!(m.max_step_mm, largest_step_mm(&run.tips));
                assert_eq!(m.reached, run.execution.reached);
                if config.plan.variant == PlanVariant::Published {
                    assert_eq!(
                        (m.recoveries, m.retreat_commands, m.planned_steps),
                        (0, 0, n),
                        "{scenario}: the published variant runs open loop"
                    );
                } else if m.recoveries == 0 {
                    assert_eq!((m.retreat_commands, m.planned_steps), (0, n), "{scenario}");
                } else {
                    // Each recovery follows a command without contact and moves back at least once.
                    assert!(m.retreat_commands >= m.recoveries && m.retreat_commands < n, "{scenario} {m:?}");
                    assert!(run.execution.contact.iter().filter(|&&c| !c).count() >= m.recoveries, "{scenario}");
                }
            }
        }
    }

    /// The published variant plans over the members rho was computed over; the member-path
    /// variant over up to `plan::PLANNING_MEMBERS` per set, a superset of them.
    #[test]
    fn each_variant_plans_over_its_members() {
        let (config, _, map, _) = small("cube-one-finger.toml", "published");
        let sizes = |m: &KernelMap| (0..m.len()).map(|i| m.set_size(i)).collect::<Vec<_>>();
        let published = planning_map(&config, &map);
        assert!(sizes(&published).iter().zip(sizes(&map)).all(|(&p, s)| p == s.min(8)));
        assert!(sizes(&map).iter().any(|&s| s > 8), "the test needs sets over the rho cap");
        let mut member_path = config.clone();
        member_path.plan.variant = PlanVariant::MemberPath;
        let planned = planning_map(&member_path, &map);
        assert!(sizes(&planned).iter().zip(sizes(&map)).all(|(&p, s)| p == s.min(crate::plan::PLANNING_MEMBERS)));
        for i in 0..map.len() {
            assert!(published.set(i).iter().all(|q| planned.set(i).contains(q)), "set {i}");
        }
    }
}
