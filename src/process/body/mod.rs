//! `sm-body`: the world as a process. It executes every motor command batch it receives, in
//! order (forward kinematics + skin, `world::Body`), and publishes what the agent may know — one
//! sample batch per command batch: the contacts (motor configuration + sensation) and the count
//! of executed commands — and, on a separate service that only analysis reads, the truth
//! (fingertip positions of the contacts, or of every command of a planned move). It never
//! generates motion itself.
//!
//! Speed: babbling batches are consecutive small steps of a walk, so the body updates each
//! joint's sine and cosine incrementally (a rotation by the step, from short series), resyncs
//! exactly every 64 commands and whenever a step is large, and evaluates exactly (`Body::sense`)
//! every pose that might touch. Which commands touch, and their sensations, therefore do not
//! depend on the approximation: the contacts equal those of `world::explore` for the same walk.
//!
//! Flow control (see `process`): a sample batch is published only within the mapper's credit; every
//! batch is retained until the mapper reports it durable (in a snapshot on disk) and replayed to a
//! restarted mapper; without credit the body takes no new command, so the babbler stops too.
//!
//! The world may change under the agent (`world.rs`): the scenario's scheduled changes at their
//! sample positions, and changes asked for while it runs (`change.rs`, `sm-body change`), at the
//! next batch; the agent is never told.

mod change;
mod executor;
mod step;
mod stream;
mod world;

use crate::config::Config;
use crate::ipc::service::Role;
use crate::process::startup;
use crate::process::{AgentError, CommonOptions};

pub use change::{ask as ask_change, ChangeAnswer};
pub use executor::{Executed, Executor, RESYNC_COMMANDS};
pub use world::WorldState;

/// Options of `sm-body`.
#[derive(Debug, Clone)]
pub struct BodyOptions {
    pub common: CommonOptions,
    /// The most contacts kept for replay (not yet durable at the mapper); past it the body waits.
    pub retain_contacts: usize,
}

impl Default for BodyOptions {
    fn default() -> Self {
        BodyOptions { common: CommonOptions::default(), retain_contacts: 1 << 20 }
    }
}

/// Counters of the body (its status and its report).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct BodyCounters {
    pub samples: u64,
    pub contacts: u64,
    pub command_batches: u64,
    pub sample_batches: u64,
    /// Sample batches made (one per command batch executed), counted apart from the stream's
    /// sequence numbers, which a mapper's position can move.
    pub batches_created: u64,
    pub replayed_batches: u64,
    pub refused_commands: u64,
    /// Command batches of a publisher that is not the agent's planner, refused.
    pub foreign_commands: u64,
    /// Malformed batches, and single commands with a non-finite angle (not executed).
    pub malformed_commands: u64,
    pub command_gaps: u64,
    /// Babbling batches refused because the walk had already been executed past their start.
    pub duplicate_commands: u64,
    pub refused_acks: u64,
    pub failed_sends: u64,
    pub given_up_batches: u64,
    pub mapper_restarts: u64,
    /// Loop turns without work: no command waiting, or no credit from the mapper.
    pub idle_no_commands: u64,
    pub idle_no_credit: u64,
    /// Wall clock (ns since the epoch) of the first and the last babbling batch executed.
    pub babble_start_unix_ns: u64,
    pub babble_end_unix_ns: u64,
}

/// Runs `sm-body` until SIGINT/SIGTERM or the launcher's death.
pub fn run(config: &Config, options: &BodyOptions) -> Result<BodyCounters, AgentError> {
    let (mut rt, mut peers) = startup::join(Role::Body, config, &options.common)?;
    let ports = step::Ports::open(&rt.node)?;
    let mut body =
        stream::BodyState::new(config, &options.common.config_source, options.retain_contacts, rt.incarnation);
    startup::announce_ready(&rt, &format!("incarnation {:016x}", rt.incarnation));
    let stop = loop {
        if let Some(stop) = rt.should_stop() {
            break stop;
        }
        if !body.step(&mut rt, &mut peers, &ports) {
            rt.sleep(std::time::Duration::from_millis(20));
        }
    };
    body.shutdown(&mut rt, stop);
    Ok(body.counters)
}
