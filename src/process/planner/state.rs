//! Everything the planner keeps from one loop turn to the next ([`PlannerState`]): the babbling
//! thread and the batch it could not send yet, the map follower and the planning index, the
//! command stream's position and the body's answers to it, the goals waiting, the planned move
//! waiting for the body (open loop) or being executed closed loop, and the closed loop's thread.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::closed::Moving;
use super::goal::Active;
use super::mover::Mover;
use super::resume::Resume;
use super::{PlannerCounters, PlannerOptions};
use crate::config::Config;
use crate::ipc::wire::{Goal, MotorCommand};
use crate::motor::Motor;
use crate::process::babble::{BabbleThread, BatchInfo};
use crate::process::plan_index::PlanIndex;
use crate::process::replica::MapFollower;

/// Everything the planner keeps from one loop turn to the next.
pub(super) struct PlannerState<'a> {
    pub(super) config: &'a Config,
    pub(super) options: &'a PlannerOptions,
    /// Sensation values per contact.
    pub(super) fields: usize,
    /// The walk, generated ahead (explore mode only).
    pub(super) babbler: Option<BabbleThread>,
    pub(super) follower: MapFollower,
    pub(super) counters: PlannerCounters,
    /// Next command-batch sequence to assign.
    pub(super) sequence: u64,
    /// Command batches answered by the body (the highest answered sequence + 1).
    pub(super) answered: u64,
    pub(super) last_commanded: Option<Motor>,
    /// Goals waiting, with the time each arrived.
    pub(super) queue: VecDeque<(Goal, Instant)>,
    /// An open-loop planned move (published variant) waiting for the body's answer.
    pub(super) active: Option<Active>,
    /// A move executed closed loop on the mover's thread (a goal's, or a practice move).
    pub(super) moving: Option<Moving>,
    /// The closed loop's thread.
    pub(super) mover: Mover,
    pub(super) last_babble: Instant,
    pub(super) body_ready: bool,
    pub(super) result_sequence: u64,
    /// (plan_ns, first_command_ns) of the last planned move.
    pub(super) last_plan: (u64, u64),
    pub(super) warned_refusal: bool,
    /// The planning index in use (shared with the mover's thread).
    pub(super) index: Option<Arc<PlanIndex>>,
    /// A planning index being built in the background.
    pub(super) building: Option<crossbeam_channel::Receiver<PlanIndex>>,
    /// A planning index built, swapped in once no move uses the one in use.
    pub(super) ready: Option<PlanIndex>,
    /// When the last background build ended.
    pub(super) last_build_end: Instant,
    /// The index version on which there was nothing to practise.
    pub(super) nothing_to_practise: Option<u64>,
    pub(super) last_version: u64,
    pub(super) last_change: Instant,
    pub(super) pending_babble: Option<(BatchInfo, Vec<MotorCommand>)>,
    /// Waiting for the positions to babble from (explore mode, before the babbling thread starts).
    pub(super) resume: Option<Resume>,
    /// The body answering this planner (0: none seen yet).
    pub(super) body_incarnation: u64,
}

impl<'a> PlannerState<'a> {
    /// The state at start; starts the babbling thread in explore mode.
    pub(super) fn new(
        config: &'a Config,
        options: &'a PlannerOptions,
        follower: MapFollower,
        mover: Mover,
    ) -> PlannerState<'a> {
        let fields = config.fields();
        PlannerState {
            config,
            options,
            fields,
            babbler: None,
            follower,
            counters: PlannerCounters::default(),
            sequence: 0,
            answered: 0,
            last_commanded: None,
            queue: VecDeque::new(),
            active: None,
            moving: None,
            mover,
            last_babble: Instant::now(),
            body_ready: false,
            result_sequence: 0,
            last_plan: (0, 0),
            warned_refusal: false,
            index: None,
            building: None,
            ready: None,
            last_build_end: Instant::now(),
            nothing_to_practise: None,
            last_version: 0,
            last_change: Instant::now(),
            pending_babble: None,
            resume: options.explore.then(Resume::now),
            body_incarnation: 0,
        }
    }

    /// Command batches sent and not yet answered by the body.
    pub(super) fn outstanding(&self) -> u64 {
        self.sequence - self.answered.min(self.sequence)
    }

    /// Every walk issued (and none left to resume).
    pub(super) fn babbling_done(&self) -> bool {
        self.resume.is_none() && self.babbler.as_ref().is_none_or(|b| b.done()) && self.pending_babble.is_none()
    }

    /// No move uses the arm (neither an open-loop one nor a closed-loop one).
    pub(super) fn arm_free(&self) -> bool {
        self.active.is_none() && self.moving.is_none()
    }

    /// How long a turn without work sleeps (shorter while babbling at a set interval).
    pub(super) fn idle_timeout(&self) -> Duration {
        if self.babbler.as_ref().is_some_and(|b| !b.done()) && !self.options.babble_interval.is_zero() {
            self.options.babble_interval.min(Duration::from_millis(20))
        } else {
            Duration::from_millis(20)
        }
    }
}
