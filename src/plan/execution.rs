//! Execution through a [`World`] that only answers sensations: the [`Observer`] sends commands
//! and keeps what came back (contact, distance to the goal's target sensation), and [`execute`]
//! runs a plan open loop through it (the multi-process planner replays the body's answers
//! through it). No truth is involved.

use super::{Command, Plan};
use crate::map::{sensation_distance2, KernelMap};
use crate::motor::Motor;

/// What executes motor commands: the body, in-process or over IPC.
pub trait World {
    /// Executes `q` and returns the sensation (all zeros: no contact).
    fn execute(&mut self, q: &Motor) -> Vec<f32>;

    /// False once the world no longer answers (a body gone silent): the last sensation was not
    /// felt, and a closed-loop move ends there ([`Index::execute`](super::Index::execute)).
    fn answers(&self) -> bool {
        true
    }
}

/// What execution observed, command by command.
#[derive(Debug, Clone, PartialEq)]
pub struct Execution {
    pub sensations: Vec<Vec<f32>>,
    pub contact: Vec<bool>,
    /// Distance of each sensation to the goal's target sensation.
    pub goal_distance: Vec<f64>,
    pub contact_fraction: f64,
    pub final_sensation_distance: f64,
    /// The final sensation lies within δ/2 of the goal's target sensation.
    pub reached: bool,
}

/// Sends commands and keeps what came back.
pub(super) struct Observer<'m> {
    map: &'m KernelMap,
    /// None if the goal is not a kernel set of the map (then nothing is ever reached).
    goal_sensation: Option<&'m [f32]>,
    /// The commands sent, in order.
    pub(super) commands: Vec<Command>,
    execution: Execution,
}

impl<'m> Observer<'m> {
    /// An observer of a move towards kernel set `goal` of `map`.
    pub(super) fn new(map: &'m KernelMap, goal: usize) -> Observer<'m> {
        let execution = Execution {
            sensations: Vec::new(),
            contact: Vec::new(),
            goal_distance: Vec::new(),
            contact_fraction: 0.0,
            final_sensation_distance: f64::INFINITY,
            reached: false,
        };
        let goal_sensation = (goal < map.len()).then(|| map.target(goal));
        Observer { map, goal_sensation, commands: Vec::new(), execution }
    }

    /// Executes `c`; true if the sensation shows contact.
    pub(super) fn send(&mut self, world: &mut dyn World, c: Command) -> bool {
        let s = world.execute(&c.q);
        let contact = s.iter().any(|&v| v != 0.0);
        self.execution.contact.push(contact);
        self.execution
            .goal_distance
            .push(self.goal_sensation.map_or(f64::INFINITY, |g| (sensation_distance2(&s, g) as f64).sqrt()));
        self.execution.sensations.push(s);
        self.commands.push(c);
        contact
    }

    /// What was observed, with the summary figures filled in.
    pub(super) fn finish(mut self) -> Execution {
        let ex = &mut self.execution;
        let n = ex.contact.len().max(1);
        ex.contact_fraction = ex.contact.iter().filter(|&&c| c).count() as f64 / n as f64;
        ex.final_sensation_distance = ex.goal_distance.last().copied().unwrap_or(f64::INFINITY);
        ex.reached = ex.final_sensation_distance <= self.map.delta / 2.0;
        self.execution
    }
}

/// Executes every command of `plan` in `world`, open loop, and watches the sensations.
pub fn execute(plan: &Plan, map: &KernelMap, goal: usize, world: &mut dyn World) -> Execution {
    let mut observer = Observer::new(map, goal);
    for c in &plan.commands {
        observer.send(world, *c);
    }
    observer.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::fixtures::{chain_map, Line};

    #[test]
    fn open_loop_execution_watches_every_command() {
        let map = chain_map();
        // Set 1's member, out of contact (q2 too large), then set 5's member (the goal's target).
        let commands = [[0.2, 0.0], [0.2, 0.5], [1.0, 0.0]]
            .map(|[q1, q2]| Command { q: [q1, q2, 0.0, 0.0, 0.0, 0.0], kernel: 0 })
            .to_vec();
        let plan = Plan { route: vec![0], route_rho: 0.0, neighbors: 1, commands, max_jump: 0.0, max_set_jump: 0.0 };
        let ex = execute(&plan, &map, 5, &mut Line);
        assert_eq!(ex.contact, vec![true, false, true]);
        assert_eq!(ex.sensations[1], vec![0.0, 0.0]);
        // Set i's target is (i + 1, 1): from (2, 1) to (6, 1) is 4.
        assert!((ex.goal_distance[0] - 4.0).abs() < 1e-6, "{:?}", ex.goal_distance);
        assert!((ex.contact_fraction - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(ex.final_sensation_distance, ex.goal_distance[2]);
        assert!(ex.final_sensation_distance < 1e-5 && ex.reached);
        // A goal that is no kernel set is never reached.
        let ex = execute(&plan, &map, 9, &mut Line);
        assert!(ex.goal_distance.iter().all(|d| d.is_infinite()) && !ex.reached);
    }
}
