//! Moves executed closed loop ([`Moving`]): a goal's member-path plan or a practice move, run by
//! the mover's thread (`mover`), each command it asks for sent to the body as a batch of one and
//! the body's answer handed back; once the thread is done, a goal's result describes the
//! commands actually executed, moves back included (`result::publish_closed_loop`), and a
//! practice move is counted. A goal's first command is the plan's first (the member the chain
//! starts from, where `Index::execute` begins): the loop sends it at once, before the thread asks
//! for it, so that the goal's first command does not wait for the thread to be scheduled.

use std::time::{Duration, Instant};

use super::mover::{Finished, Said};
use super::result::publish_closed_loop;
use super::state::PlannerState;
use super::step::Ports;
use crate::agent_log;
use crate::ipc::service;
use crate::ipc::wire::{CommandHeader, Goal, Kind, MotorCommand, Origin};
use crate::motor::Motor;
use crate::process::{Runtime, DEBUG, WARN};

/// How long a turn waits for the mover's thread to say what it sends next (it answers within
/// microseconds, a replanned route within milliseconds); the loop goes on with its other work
/// in between.
const MOVER_WAIT: Duration = Duration::from_millis(5);

/// A goal's move, as its result will describe it.
pub(super) struct GoalMove {
    pub(super) goal: Goal,
    pub(super) start: usize,
    pub(super) target: usize,
    /// When the goal arrived.
    pub(super) received: Instant,
    pub(super) plan_ns: u64,
    /// Goal received -> first command sent (0 until it is).
    pub(super) first_command_ns: u64,
    pub(super) first_sent: Option<Instant>,
    pub(super) map_kernel_sets: usize,
    pub(super) map_members: usize,
    pub(super) planned_commands: usize,
    /// Of `plan_ns`: goal received -> taken up (the loop busy with other work), and taking up
    /// the planning index (a swap; the first goal's build).
    pub(super) waited_ns: u64,
    pub(super) index_ns: u64,
}

/// A move executed closed loop.
pub(super) struct Moving {
    /// None: a practice move.
    pub(super) goal: Option<GoalMove>,
    /// The command batch of one waiting for the body's answer, and when it went out.
    pub(super) waiting: Option<(u64, Instant)>,
    /// A command sent ahead of the thread's asking (a goal's first), and its answer if the body
    /// gave it before the thread asked.
    pub(super) ahead: Option<Motor>,
    pub(super) early: Option<Vec<f32>>,
    /// The last command batch of the move.
    pub(super) last_sequence: u64,
    /// The version of the planning index the move runs on.
    pub(super) index_version: u64,
}

impl Moving {
    /// A move on index `index_version`, its first batch the next to go out (`sequence`).
    pub(super) fn new(goal: Option<GoalMove>, sequence: u64, index_version: u64) -> Moving {
        Moving { goal, waiting: None, ahead: None, early: None, last_sequence: sequence, index_version }
    }
}

impl PlannerState<'_> {
    /// The body's answer to the move's command waiting for it (`sensation`: the contact's, as
    /// the agent perceives it, or None without contact).
    pub(super) fn answer_move(&mut self, command_sequence: u64, sensation: Option<Vec<f32>>) {
        let Some(m) = self.moving.as_mut() else { return };
        if m.waiting.is_some_and(|(s, _)| s == command_sequence) {
            m.waiting = None;
            let sensation = sensation.unwrap_or_else(|| vec![0.0; self.fields]);
            if m.ahead.is_some() {
                m.early = Some(sensation);
            } else {
                self.mover.answer(Some(sensation));
            }
        }
    }

    /// No answer is coming for the command waiting (the body restarted, or took too long): the
    /// thread ends the move without sending more.
    pub(super) fn give_up_move(&mut self, why: &str) {
        let Some(m) = self.moving.as_mut() else { return };
        if m.waiting.take().is_some() {
            agent_log!(WARN, "planner", "a closed-loop move is given up: {why}");
            self.mover.answer(None);
        }
    }

    /// Sends `q`, the move's next command, to the body as a batch of one. False if it could not
    /// be sent.
    pub(super) fn send_move_command(&mut self, rt: &Runtime, ports: &Ports, q: Motor) -> bool {
        let Some(m) = self.moving.as_mut() else { return false };
        let header = CommandHeader {
            envelope: rt.envelope(Kind::Commands, self.sequence),
            origin: Origin::Plan as u32,
            _reserved: 0,
            request_id: m.goal.as_ref().map_or(0, |g| g.goal.request_id),
            walk: 0,
            first_step: 0,
            count: 1,
        };
        if !service::send_slice(&ports.commands, header, &[MotorCommand { q }]) {
            self.counters.failed_sends += 1;
            agent_log!(WARN, "planner", "a command of a closed-loop move could not be sent");
            return false;
        }
        ports.wake_body.notify();
        m.waiting = Some((self.sequence, Instant::now()));
        m.last_sequence = self.sequence;
        if let Some(g) = m.goal.as_mut().filter(|g| g.first_sent.is_none()) {
            g.first_command_ns = g.received.elapsed().as_nanos() as u64;
            g.first_sent = Some(Instant::now());
        }
        self.sequence += 1;
        self.counters.command_batches += 1;
        self.last_commanded = Some(q);
        true
    }

    /// The closed-loop move: the next command the thread asks for goes to the body, or, once
    /// it is done, the move's result. True if there was work.
    pub(super) fn drive_move(&mut self, rt: &Runtime, ports: &Ports) -> bool {
        let Some(m) = self.moving.as_ref() else { return false };
        if let Some((_, since)) = m.waiting {
            if since.elapsed() > self.options.feedback_timeout {
                self.give_up_move("the body did not answer in time");
                return true;
            }
            if m.ahead.is_none() {
                return false;
            }
        }
        match self.mover.next(MOVER_WAIT) {
            None => true,
            Some(Said::Command(q)) => {
                let Some(m) = self.moving.as_mut() else { return true };
                if m.ahead.take() == Some(q) {
                    // Already sent: its answer, if the body gave it.
                    if let Some(s) = m.early.take() {
                        self.mover.answer(Some(s));
                    }
                } else if !self.send_move_command(rt, ports, q) {
                    self.mover.answer(None);
                }
                true
            }
            Some(Said::Done(finished)) => {
                let Some(m) = self.moving.take() else { return true };
                self.finish_move(rt, ports, m, finished);
                true
            }
        }
    }

    fn finish_move(&mut self, rt: &Runtime, ports: &Ports, m: Moving, finished: Finished) {
        match (m.goal, finished) {
            (Some(g), Finished::Goal { run, answered }) => {
                let c = &mut self.counters;
                c.closed_loop_moves += 1;
                c.plan_commands += run.executed.commands.len() as u64;
                c.plan_commands_out_of_contact += run.execution.contact.iter().filter(|&&c| !c).count() as u64;
                c.recoveries += run.recoveries as u64;
                c.retreat_commands += run.retreat_commands as u64;
                c.hops_remembered += run.hops as u64;
                self.last_plan = (g.plan_ns, g.first_command_ns);
                publish_closed_loop(
                    rt,
                    self.config,
                    &g,
                    &run,
                    answered,
                    (rt.incarnation, m.last_sequence),
                    &ports.results,
                    &mut self.result_sequence,
                    &mut self.counters,
                );
                ports.wake_collect.notify();
            }
            (None, Finished::Practice { practised, answered }) => match practised {
                None => self.nothing_to_practise = Some(m.index_version),
                Some((start, goal, run)) => {
                    let c = &mut self.counters;
                    c.practice_moves += 1;
                    if let Some(run) = run.as_ref() {
                        c.practice_commands += run.execution.contact.len() as u64;
                        c.practice_out_of_contact += run.execution.contact.iter().filter(|&&c| !c).count() as u64;
                        c.practice_reached += run.execution.reached as u64;
                        c.hops_remembered += run.hops as u64;
                    }
                    agent_log!(
                        DEBUG,
                        "planner",
                        "practice move {}: {start} -> {goal}, {} commands{}",
                        c.practice_moves,
                        run.as_ref().map_or(0, |r| r.executed.commands.len()),
                        if answered { "" } else { " (given up)" }
                    );
                }
            },
            _ => agent_log!(WARN, "planner", "the mover's thread finished another job than the one given"),
        }
    }
}
