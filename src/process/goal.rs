//! `sm-goal`: gives goals to a running agent's planner and prints the results: one goal (a
//! kernel-set id, or a target sensation), or a series of random set-to-set goals with the latency
//! table (goal received → first command sent, planning time).

use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::config::{Config, MAX_FIELDS};
use crate::ipc::service::{self, names, qos, Agent, Role, Wakers};
use crate::ipc::wire::{self, goal, plan_status, Goal, Kind, PlanResultHeader, PlanStep, Status};
use crate::process::{quiet_iceoryx, role_status, AgentError, CommonOptions, Latencies};

/// What to ask.
#[derive(Debug, Clone)]
pub enum GoalSpec {
    Set {
        start: Option<u32>,
        goal: u32,
    },
    Sensation {
        start: Option<u32>,
        sensation: Vec<f32>,
    },
    /// `count` random goals between random sets.
    Random {
        count: usize,
        seed: u64,
    },
}

/// One answered goal: the result's header and every command executed.
#[derive(Debug, Clone)]
pub struct Answer {
    pub header: PlanResultHeader,
    pub steps: Vec<PlanStep>,
    pub round_trip: Duration,
}

/// Sends goals and waits for each result (at most `timeout` each).
pub fn run(
    config: &Config,
    common: &CommonOptions,
    spec: &GoalSpec,
    timeout: Duration,
) -> Result<Vec<Answer>, AgentError> {
    // A goal the body cannot feel is bad usage, refused before joining the agent.
    if let GoalSpec::Sensation { sensation, .. } = spec {
        if sensation.len() != config.fields() || sensation.len() > MAX_FIELDS {
            return Err(AgentError::SensationLength {
                given: sensation.len(),
                fields: config.fields(),
                config: common.config_source.clone(),
            });
        }
    }
    quiet_iceoryx();
    let agent = Agent::new(&common.agent, common.iceoryx_config.as_deref())?;
    let node = agent.node("sm-goal")?;
    let fingerprint = config.fingerprint();
    // Refuse to talk to a planner of another scenario.
    let status_factory = service::open_single::<Status>(&node, &names::status(Role::Planner), qos::STATUS)?;
    let status = service::subscriber(&node, &status_factory, &names::status(Role::Planner), qos::STATUS)?;
    let p = role_status::of_this_scenario(&status, "planner", &agent.name, fingerprint, common)?;
    let sets = p.counter("map_kernel_sets").unwrap_or(0) as u32;
    let goals_factory = service::open_single::<Goal>(&node, names::GOALS, qos::GOALS)?;
    let goals = service::single_publisher(&node, &goals_factory, names::GOALS)?;
    let results_factory =
        service::open_slices::<PlanStep, PlanResultHeader>(&node, names::PLAN_RESULTS, qos::PLAN_RESULTS)?;
    let results = service::subscriber(&node, &results_factory, names::PLAN_RESULTS, qos::PLAN_RESULTS)?;
    let wake = Wakers::new(&node, &[Role::Planner])?;
    let _ = results.has_samples();
    while let Ok(Some(_)) = results.receive() {}
    let incarnation = wire::new_incarnation();

    let mut list: Vec<Goal> = Vec::new();
    let base = |i: u64| Goal {
        envelope: wire::Envelope::new(Kind::Goal, fingerprint, incarnation, i),
        request_id: incarnation.wrapping_add(i),
        ..Default::default()
    };
    match spec {
        GoalSpec::Set { start, goal: g } => {
            list.push(Goal { kind: goal::SET, start_set: start.unwrap_or(goal::FROM_CURRENT), goal_set: *g, ..base(0) })
        }
        GoalSpec::Sensation { start, sensation } => {
            let mut g = Goal {
                kind: goal::SENSATION,
                start_set: start.unwrap_or(goal::FROM_CURRENT),
                fields: sensation.len() as u32,
                ..base(0)
            };
            g.sensation[..sensation.len()].copy_from_slice(sensation);
            list.push(g);
        }
        GoalSpec::Random { count, seed } => {
            if sets < 2 {
                return Err(AgentError::TooFewKernelSets { kernel_sets: sets });
            }
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(*seed);
            for i in 0..*count {
                let a = rng.random_range(0..sets);
                let mut b = rng.random_range(0..sets);
                if b == a {
                    b = (a + 1) % sets;
                }
                list.push(Goal { kind: goal::SET, start_set: a, goal_set: b, ..base(i as u64) });
            }
        }
    }
    let mut answers = Vec::new();
    for g in list {
        let sent = Instant::now();
        if !service::send_single(&goals, g) {
            return Err(AgentError::GoalNotSent);
        }
        wake.notify();
        let answer = loop {
            if node.wait(Duration::from_millis(1)).is_err() {
                return Err(AgentError::Interrupted);
            }
            if let Ok(Some(s)) = results.receive() {
                let h = *s.user_header();
                if h.envelope.check(Kind::PlanResult, fingerprint).is_ok() && h.request_id == g.request_id {
                    break Some(Answer { header: h, steps: s.payload().to_vec(), round_trip: sent.elapsed() });
                }
            }
            if sent.elapsed() > timeout {
                break None;
            }
        };
        match answer {
            Some(a) => answers.push(a),
            None => return Err(AgentError::NoResult { request_id: g.request_id, timeout }),
        }
    }
    Ok(answers)
}

/// A readable line per answer, and the latency table of a series.
pub fn report(answers: &[Answer]) -> String {
    let mut out = String::new();
    let name = |s: u32| match s {
        plan_status::REACHED => "reached",
        plan_status::NOT_REACHED => "NOT reached",
        plan_status::NO_PLAN => "no plan",
        plan_status::NO_FEEDBACK => "no feedback",
        _ => "?",
    };
    if answers.len() == 1 {
        let h = &answers[0].header;
        out.push_str(&format!(
            "goal {}: {} -> {} over {} kernel sets, {:.0}% in contact, largest motor jump {:.3}, final sensation distance {:.4}: {}\n  planned in {:.2} ms, first command after {:.2} ms, executed in {:.2} ms (map: {} sets, {} members)\n",
            h.request_id, h.start_set, h.goal_set, h.route_sets, 100.0 * h.contact_fraction, h.max_motor_jump, h.final_sensation_distance, name(h.status),
            h.plan_ns as f64 / 1e6, h.first_command_ns as f64 / 1e6, h.execute_ns as f64 / 1e6, h.map_kernel_sets, h.map_members
        ));
        return out;
    }
    let mut first = Latencies::default();
    let mut plan = Latencies::default();
    for a in answers {
        first.add(a.header.first_command_ns);
        plan.add(a.header.plan_ns);
    }
    let reached = answers.iter().filter(|a| a.header.status == plan_status::REACHED).count();
    let contact: f64 = answers.iter().map(|a| a.header.contact_fraction).sum::<f64>() / answers.len().max(1) as f64;
    let sets = answers.first().map_or(0, |a| a.header.map_kernel_sets);
    let members = answers.first().map_or(0, |a| a.header.map_members);
    let moved: Vec<f64> = answers.iter().filter(|a| !a.steps.is_empty()).map(|a| a.header.contact_fraction).collect();
    let worst = moved.iter().copied().fold(f64::INFINITY, f64::min);
    let commands: usize = answers.iter().map(|a| a.steps.len()).sum();
    out.push_str(&format!(
        "{} goals on a map of {sets} kernel sets, {members} members: {reached} reached, mean contact fraction {:.3}, worst {:.3}, {} at 0.95 or more; {commands} commands\n",
        answers.len(),
        contact,
        if moved.is_empty() { 0.0 } else { worst },
        moved.iter().filter(|&&c| c >= 0.95).count()
    ));
    if answers.len() >= 8 {
        // The planner remembers what its hops felt (`plan.remember_hops`): later goals on the
        // same map keep contact more.
        let quarter = answers.len() / 4;
        let mean = |a: &[Answer]| a.iter().map(|a| a.header.contact_fraction).sum::<f64>() / a.len() as f64;
        out.push_str(&format!(
            "mean contact fraction, first {quarter} goals {:.3}, last {quarter} {:.3}\n",
            mean(&answers[..quarter]),
            mean(&answers[answers.len() - quarter..])
        ));
    }
    out.push_str("                          p50 ms    p99 ms    max ms\n");
    out.push_str(&format!(
        "goal -> first command  {:>8.2}  {:>8.2}  {:>8.2}\n",
        first.quantile(0.5) as f64 / 1e6,
        first.quantile(0.99) as f64 / 1e6,
        first.quantile(1.0) as f64 / 1e6
    ));
    out.push_str(&format!(
        "planning               {:>8.2}  {:>8.2}  {:>8.2}\n",
        plan.quantile(0.5) as f64 / 1e6,
        plan.quantile(0.99) as f64 / 1e6,
        plan.quantile(1.0) as f64 / 1e6
    ));
    out
}
