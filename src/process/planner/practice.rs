//! Practice in the process set: while the arm is free — no goal waiting, no move running, the
//! babbling over (or none) — the planner practises `plan.practice_moves` moves between random
//! kernel sets on the planning index in use, closed loop on the mover's thread, as `sm-batch`
//! does before its move (`plan::Index::practice_move`, goals drawn from the scenario's seed):
//! what their hops showed is remembered on the index, and taken over by the next one. One
//! practice move at a time: a goal that arrives waits for the practice move under way to end.

use super::closed::Moving;
use super::mover::Job;
use super::state::PlannerState;
use crate::ipc::service::flow;

impl PlannerState<'_> {
    /// The next practice move, if one is due and the arm is free. True if one started.
    pub(super) fn practise(&mut self, outstanding: u64) -> bool {
        let due = (self.counters.practice_moves as usize) < self.config.plan.practice_moves;
        if !(due
            && self.arm_free()
            && self.queue.is_empty()
            && self.body_ready
            && outstanding < flow::COMMAND_WINDOW
            && self.babbling_done())
        {
            return false;
        }
        let Some(ix) = self.index.clone() else { return false };
        let index_version = ix.version;
        if self.nothing_to_practise == Some(index_version) || !self.mover.start(Job::Practice { index: ix }) {
            return false;
        }
        self.moving = Some(Moving::new(None, self.sequence, index_version));
        true
    }
}
