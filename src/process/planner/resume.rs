//! Where the babbling goes on. A planner that starts, or whose body was restarted, babbles from
//! the walk position the agent already has: the body's (the babbling it executed) or the
//! mapper's (the babbling its map holds), whichever is further. A planner that restarts therefore
//! does not start again from walk 0, and a body that restarts gets again what died with the one
//! before it (executed but not yet in the map), so the map ends as the uninterrupted run's.
//!
//! Both positions are read from statuses published after the planner started waiting, so they
//! count everything that reached those processes before: the body's with no command waiting in
//! its queue (a planner that died may have left some), the mapper's with nothing received and not
//! yet ingested. Should a position still be behind, the body and the mapper each refuse babbling
//! before their own position (counted as duplicates): a command is executed once, a sample
//! ingested once.

use std::time::{Duration, Instant};

use super::state::PlannerState;
use crate::agent_log;
use crate::ipc::service::Role;
use crate::ipc::wire::{self, state, Status};
use crate::process::babble::BabbleThread;
use crate::process::{AgentError, Peers, INFO, WARN};

/// How long the planner waits for the mapper's position before going on with the body's alone.
const MAPPER_WAIT: Duration = Duration::from_secs(2);

/// Waiting for the positions to babble from.
#[derive(Debug, Clone, Copy)]
pub(super) struct Resume {
    since: Instant,
    since_unix_ns: u64,
}

impl Resume {
    pub(super) fn now() -> Resume {
        Resume { since: Instant::now(), since_unix_ns: wire::now_unix_ns() }
    }

    /// `role`'s status, if published after the wait began.
    fn fresh<'p>(&self, peers: &'p Peers, role: Role) -> Option<&'p Status> {
        peers.get_any(role).filter(|s| s.envelope.sent_unix_ns > self.since_unix_ns)
    }
}

impl PlannerState<'_> {
    /// Starts the babbling thread once the positions are known (explore mode).
    pub(super) fn resume_babbling(&mut self, peers: &Peers) -> Result<(), AgentError> {
        let Some(r) = self.resume else { return Ok(()) };
        let Some(body) = r.fresh(peers, Role::Body) else { return Ok(()) };
        if body.state == state::STARTING || body.state == state::STOPPING || body.counter("commands_waiting") != Some(0)
        {
            return Ok(());
        }
        let mapper = r.fresh(peers, Role::Mapper).filter(|s| s.counter("pending") == Some(0));
        if mapper.is_none() && r.since.elapsed() < MAPPER_WAIT {
            return Ok(());
        }
        let at_body = body.counter("babble_position").unwrap_or(0);
        let at_mapper = mapper.and_then(|s| s.counter("babble_position")).unwrap_or(0);
        let from = at_body.max(at_mapper);
        if mapper.is_none() {
            agent_log!(WARN, "planner", "no word from the mapper: babbling from the body's position");
        }
        if from > 0 {
            let steps = self.config.explore.steps.max(1);
            agent_log!(
                INFO,
                "planner",
                "babbling goes on at sample {from} (walk {}, step {}; body at {at_body}, map at {at_mapper})",
                from / steps,
                from % steps
            );
        }
        let batch_steps = self.options.batch_steps;
        let milestones = self.config.explore.growth_milestones();
        self.babbler = Some(
            BabbleThread::spawn(self.config, batch_steps, &milestones, 8, from)
                .map_err(|source| AgentError::Thread { thread: "babbling", source })?,
        );
        self.counters.resumed_at = from;
        self.resume = None;
        Ok(())
    }

    /// A new body (another incarnation than the one answering so far): what was sent to the one
    /// before is not coming back; the babbling goes on from the positions again.
    pub(super) fn notice_body_restart(&mut self, peers: &Peers) {
        let Some(s) = peers.get_any(Role::Body) else { return };
        let incarnation = s.envelope.incarnation;
        if s.state == state::STOPPING || incarnation == self.body_incarnation {
            return;
        }
        let first = self.body_incarnation == 0;
        self.body_incarnation = incarnation;
        if first {
            return;
        }
        self.counters.body_restarts += 1;
        agent_log!(
            WARN,
            "planner",
            "the body restarted ({incarnation:016x}): {} command batches unanswered are dropped",
            self.outstanding()
        );
        self.answered = self.sequence;
        self.give_up_move("the body restarted");
        if self.options.explore {
            self.babbler = None;
            self.pending_babble = None;
            self.resume = Some(Resume::now());
        }
    }
}
