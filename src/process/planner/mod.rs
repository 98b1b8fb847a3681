//! `sm-planner`: the agent's motion. In explore mode it babbles (Eq. 9, `babble::BabbleThread`:
//! the walk generated ahead on a thread of its own); it keeps its own copy of the map from the
//! mapper's change feed ([`MapFollower`](crate::process::replica::MapFollower)); on a goal (a kernel-set id or a target sensation, from
//! the run script's evaluation side or from `sm-goal`) it plans with Algorithm 2 on the current map
//! — which may still be growing — through a planning index (`plan::Index`, the same plans as
//! `plan::plan`, rebuilt beside the one in use and swapped in when ready: a goal never waits for
//! a build but the first), executes a member-path plan closed loop (`plan::Index::execute` on the
//! mover's thread, one command per round trip to the body, moves back included) and a published
//! one open loop (`plan::execute` over the sensations the body sent back), and publishes the
//! result. While it has no goal it practises (`plan.practice_moves`). It never reads truth.
//!
//! Commands are credited: at most `flow::COMMAND_WINDOW` batches are sent and not yet answered by
//! a sample batch, so the body's queue never overflows and, if the body (or, behind it, the mapper)
//! stops, the planner stops sending and waits, still answering signals and goals.
//!
//! The loop: [`run`] joins the agent, opens the ports (`step::Ports`), makes the state
//! (`state::PlannerState`) and turns `PlannerState::step` until told to stop. A turn takes the
//! body's answers, follows the map and its planning index (`index`), takes the goals, drives the
//! closed-loop move (`closed`, `mover`), finishes the open-loop move that was answered (`result`),
//! plans and starts the next goal (`goal`), practises (`practice`), babbles (`babbling`) and
//! publishes the status.

mod babbling;
mod closed;
mod goal;
mod index;
mod mover;
mod practice;
mod result;
mod resume;
mod state;
mod step;

use std::time::Duration;

use crate::config::Config;
use crate::ipc::service::Role;
use crate::process::startup;
use crate::process::{AgentError, CommonOptions};

/// Options of `sm-planner`.
#[derive(Debug, Clone)]
pub struct PlannerOptions {
    pub common: CommonOptions,
    /// Babble the scenario's exploration (Eq. 9) at start.
    pub explore: bool,
    /// Commands per babbling batch.
    pub batch_steps: usize,
    /// Pause between babbling batches (0: as fast as the credits allow; > 0 for light load).
    pub babble_interval: Duration,
    /// How long a planned move may wait for the body's answer.
    pub feedback_timeout: Duration,
    /// How long a goal may wait for a map.
    pub map_timeout: Duration,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        PlannerOptions {
            common: CommonOptions::default(),
            explore: true,
            batch_steps: 16_384,
            babble_interval: Duration::ZERO,
            feedback_timeout: Duration::from_secs(10),
            map_timeout: Duration::from_secs(30),
        }
    }
}

/// Counters of the planner.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PlannerCounters {
    /// Hops of the member graph whose outcome the body's answers recorded (`plan.remember_hops`).
    pub hops_remembered: u64,
    pub babble_batches: u64,
    pub babble_samples: u64,
    pub command_batches: u64,
    pub answered_batches: u64,
    pub goals: u64,
    pub refused_goals: u64,
    pub plans: u64,
    pub reached: u64,
    pub no_plan: u64,
    pub no_feedback: u64,
    pub refused_samples: u64,
    pub failed_sends: u64,
    pub index_builds: u64,
    pub last_index_build_ns: u64,
    /// Goals planned on an index older than the map (never waiting for a build).
    pub stale_plans: u64,
    /// Hops of an index's experience taken over by the index of the next map version.
    pub hops_adopted: u64,
    /// Goals' moves executed closed loop, their commands, losses of contact recovered from and
    /// the commands of the moves back.
    pub closed_loop_moves: u64,
    pub plan_commands: u64,
    pub plan_commands_out_of_contact: u64,
    pub recoveries: u64,
    pub retreat_commands: u64,
    /// Practice moves (`plan.practice_moves`), their commands, those out of contact, and the
    /// moves that reached their goal.
    pub practice_moves: u64,
    pub practice_commands: u64,
    pub practice_out_of_contact: u64,
    pub practice_reached: u64,
    /// Time spent generating babbling batches and following the map.
    pub babble_ns: u64,
    pub map_ns: u64,
    /// The sample position the babbling went on from (0: the start of the exploration).
    pub resumed_at: u64,
    /// Bodies that replaced the one answering (the babbling then went on from the positions).
    pub body_restarts: u64,
}

/// Runs `sm-planner` until SIGINT/SIGTERM or the launcher's death.
pub fn run(config: &Config, options: &PlannerOptions) -> Result<PlannerCounters, AgentError> {
    let (mut rt, mut peers) = startup::join(Role::Planner, config, &options.common)?;
    let (ports, follower) = step::Ports::open(&rt.node, config, rt.incarnation, options.batch_steps)?;
    let mover = mover::Mover::spawn(config.fields(), config.seed ^ crate::plan::PRACTICE_SEED)
        .map_err(|source| AgentError::Thread { thread: "plan-move", source })?;
    let mut planner = state::PlannerState::new(config, options, follower, mover);
    startup::announce_ready(&rt, if options.explore { "explore mode" } else { "goals only" });
    let stop = loop {
        if let Some(stop) = rt.should_stop() {
            break stop;
        }
        if !planner.step(&mut rt, &mut peers, &ports)? {
            rt.sleep(planner.idle_timeout());
        }
    };
    planner.shutdown(&mut rt, stop);
    Ok(planner.counters)
}
