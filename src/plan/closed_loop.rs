//! Closed-loop execution of member-path plans ([`Index::execute`]): after every command the
//! sensation is read; when contact is lost the arm moves back the way it came to the member the
//! hop started from, the hop is struck and the route replanned from there by A*, within bounds
//! ([`MAX_RECOVERIES_WITHOUT_PROGRESS`], [`MAX_RECOVERIES`]). Every command sent is returned and
//! counted; what each hop showed goes to the hop memory once the move is over.

use std::collections::HashSet;

use super::execution::{execute, Execution, Observer, World};
use super::interpolation::{distance, interpolated, largest_jump, to_f64};
use super::member_graph::HopExperience;
use super::{Command, Index, Plan};
use crate::config::PlanVariant;

/// The most contact losses [`Index::execute`] recovers from in one move; after that the rest of
/// the route is executed open loop.
pub const MAX_RECOVERIES: usize = 24;

/// The most contact losses [`Index::execute`] recovers from before the move reaches a member
/// closer to the goal (by the cost to go) than any since the first loss; further losses on the
/// way there are gone through. Where every way through a sparse stretch of the map loses contact,
/// trying them all costs more than crossing on the best one.
pub const MAX_RECOVERIES_WITHOUT_PROGRESS: usize = 3;

/// On a move back after a contact loss, the most interpolation steps one command covers. One: the
/// move back steps through the configurations just felt in contact, no coarser than the hop (with
/// three, the largest fingertip step of a closed-loop move grew from ~2.5 to ~5.5 mm on average
/// over 41 cube moves, up to 9 mm, for ~3% fewer commands).
pub const RETREAT_STRIDE: usize = 1;

/// A move executed under monitoring ([`Index::execute`]): every command actually sent and what
/// was observed.
#[derive(Debug, Clone, PartialEq)]
pub struct Monitored {
    /// The move as executed: `commands` holds every command sent, in order — the commands that
    /// found no contact and the moves back included —, `route` the kernel sets they went through.
    pub executed: Plan,
    /// The sensations of `executed.commands`, one for one.
    pub execution: Execution,
    /// Contact losses recovered from (each: a move back to the member the hop started from and a
    /// replanned route).
    pub recoveries: usize,
    /// Commands of those moves back (in `executed.commands`, counted like any other).
    pub retreat_commands: usize,
    /// Hops of the member graph executed (each felt in contact or not; 0 for an open-loop run).
    pub hops: usize,
}

impl Index<'_> {
    /// Executes `plan` (made by this index, towards kernel set `goal`) in `world`.
    ///
    /// Member-path plans run closed loop: after every command the sensation is read; when it is
    /// the zero vector (contact lost), the next commands move the arm back the way it came to the
    /// member the hop started from (at most [`RETREAT_STRIDE`] interpolation steps each), that
    /// hop is struck from the member graph and the route is replanned from there. After
    /// [`MAX_RECOVERIES_WITHOUT_PROGRESS`] recoveries without getting closer to the goal, losses
    /// are gone through until it does; after [`MAX_RECOVERIES`] in all, the current route is
    /// followed to its end open loop; if no route remains, the move stops at that member. Published plans (and plans this index did
    /// not make) run open loop, as [`execute`].
    pub fn execute(&self, plan: &Plan, goal: usize, world: &mut dyn World) -> Monitored {
        let map = &*self.map;
        let graph = self.members.as_ref().filter(|_| self.spec.variant == PlanVariant::MemberPath && goal < map.len());
        let Some((graph, mut chain, first)) = graph.and_then(|g| {
            let chain = self.chain_of(plan)?;
            let first = *chain.first()?;
            Some((g, chain, first))
        }) else {
            return Monitored {
                executed: plan.clone(),
                execution: execute(plan, map, goal, world),
                recoveries: 0,
                retreat_commands: 0,
                hops: 0,
            };
        };
        let steps = self.spec.interpolation + 1;
        let motor = |i: usize| to_f64(&map.members[i]);
        let kernel = |i: usize| graph.kernel[i] as usize;
        let mut observer = Observer::new(map, goal);
        let mut banned = HashSet::new();
        let mut recoveries = 0;
        let mut retreat_commands = 0;
        let mut to_go: Option<Vec<f32>> = None;
        let mut max_set_jump = 0f64;
        let (mut without_progress, mut closest) = (0usize, f32::INFINITY);
        observer.send(world, Command { q: motor(first), kernel: kernel(first) });
        // What each hop showed, recorded in the graph once the move is over (the searches of
        // this move keep the costs they started with).
        let mut felt: Vec<(usize, usize, HopExperience)> = Vec::new();
        let mut hop = 0;
        'route: while hop + 1 < chain.len() && world.answers() {
            let (from, to) = (chain[hop], chain[hop + 1]);
            max_set_jump = max_set_jump.max(distance(&motor(from), &motor(to)));
            let mut lost = false;
            for s in 1..=steps {
                let contact = observer
                    .send(world, Command { q: interpolated(&motor(from), &motor(to), s, steps), kernel: kernel(to) });
                if !world.answers() {
                    // No answer came: nothing was felt, nothing more is sent.
                    break 'route;
                }
                lost |= !contact;
                if contact || recoveries >= MAX_RECOVERIES || without_progress >= MAX_RECOVERIES_WITHOUT_PROGRESS {
                    continue;
                }
                felt.push((from, to, HopExperience::Lost));
                recoveries += 1;
                without_progress += 1;
                banned.insert((from as u32, to as u32));
                banned.insert((to as u32, from as u32));
                // Back the way it came (configurations just felt in contact), at most
                // RETREAT_STRIDE interpolation steps per command, to the hop's first member.
                let mut back = s;
                while back > 0 {
                    back = back.saturating_sub(RETREAT_STRIDE);
                    let q = if back == 0 { motor(from) } else { interpolated(&motor(from), &motor(to), back, steps) };
                    observer.send(world, Command { q, kernel: kernel(from) });
                    retreat_commands += 1;
                }
                let to_go = to_go.get_or_insert_with(|| graph.cost_to_go(map, goal).0);
                closest = closest.min(to_go[from]);
                match graph.replan(from, goal, to_go, &banned) {
                    Some(replanned) => {
                        chain = replanned;
                        hop = 0;
                        continue 'route;
                    }
                    None => break 'route,
                }
            }
            felt.push((from, to, if lost { HopExperience::Lost } else { HopExperience::Felt }));
            // Progress: a member closer to the goal (by the cost to go) than any reached since the
            // first loss.
            if to_go.as_ref().is_some_and(|t| t[to] < closest) {
                closest = to_go.as_ref().map_or(closest, |t| t[to]);
                without_progress = 0;
            }
            hop += 1;
        }
        let hops = felt.len();
        if self.spec.remember_hops && world.answers() {
            for (u, v, what) in felt {
                graph.remember(u, v, what);
            }
        }
        let commands = std::mem::take(&mut observer.commands);
        let mut route: Vec<usize> = Vec::new();
        for c in &commands {
            if route.last() != Some(&c.kernel) {
                route.push(c.kernel);
            }
        }
        let executed = Plan {
            route_rho: self.route_rho(&route),
            route,
            neighbors: graph.k,
            max_jump: largest_jump(&commands),
            max_set_jump,
            commands,
        };
        Monitored { executed, execution: observer.finish(), recoveries, retreat_commands, hops }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PlanSpec;
    use crate::map::KernelMap;
    use crate::motor::Motor;
    use crate::plan::fixtures::{chain_map, out_of_contact, spec, Line, Ridge};

    /// `Line`, except that the first `losses` commands strictly between q1 = 0.45 and 0.55 that
    /// are not members find no contact; records every command it receives.
    struct Gap {
        losses: usize,
        received: Vec<Motor>,
    }
    impl World for Gap {
        fn execute(&mut self, q: &Motor) -> Vec<f32> {
            self.received.push(*q);
            if self.losses > 0 && q[0] > 0.45 && q[0] < 0.55 {
                self.losses -= 1;
                return vec![0.0, 0.0];
            }
            Line.execute(q)
        }
    }

    #[test]
    fn a_lost_contact_is_recovered_from_and_every_command_is_returned() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        let index = Index::new(&map, &rho, &spec(PlanVariant::MemberPath, 3));
        let p = index.plan(0, 5, 1).unwrap();
        let mut world = Gap { losses: 1, received: Vec::new() };
        let run = index.execute(&p, 5, &mut world);
        let sent: Vec<Motor> = run.executed.commands.iter().map(|c| c.q).collect();
        assert_eq!(sent, world.received);
        assert_eq!(run.execution.contact.len(), sent.len());
        assert_eq!(run.execution.contact.iter().filter(|&&c| !c).count(), 1);
        assert_eq!(run.recoveries, 1);
        assert!(run.retreat_commands >= 1);
        // The command after the loss moves back towards the hop's first member, and the move ends on it.
        let lost = run.execution.contact.iter().position(|&c| !c).unwrap();
        let back = lost + run.retreat_commands;
        assert!(map.members.contains(&sent[back].map(|v| v as f32)), "{:?}", sent[back]);
        assert!(distance(&sent[lost + 1], &sent[back]) < distance(&sent[lost], &sent[back]));
        assert!(run.execution.reached);
        assert_eq!(run.executed.route.last(), Some(&5));
        assert!(sent.len() > p.commands.len());
    }

    #[test]
    fn remembered_hops_shape_the_next_moves() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        let runs = |remember: bool| {
            let index =
                Index::new(&map, &rho, &PlanSpec { remember_hops: remember, ..spec(PlanVariant::MemberPath, 3) });
            let first = index.execute(&index.plan(0, 5, 1).unwrap(), 5, &mut Ridge);
            let second = index.execute(&index.plan(0, 5, 1).unwrap(), 5, &mut Ridge);
            (first, second)
        };
        let (first, second) = runs(true);
        assert!(out_of_contact(&first) >= 1, "the first move should meet the ridge");
        assert!(first.execution.reached && second.execution.reached);
        // The second move plans around every hop the first lost contact on, over hops it felt.
        assert_eq!(out_of_contact(&second), 0);
        assert_eq!(second.recoveries, 0);
        // Without memory the second move is the first again.
        let (first, second) = runs(false);
        assert_eq!(first, second);
        assert!(out_of_contact(&second) >= 1);
    }

    #[test]
    fn without_losses_the_closed_loop_runs_the_plan_as_planned() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        for variant in [PlanVariant::Published, PlanVariant::MemberPath] {
            let index = Index::new(&map, &rho, &spec(variant, 3));
            let p = index.plan(0, 5, 3).unwrap();
            let run = index.execute(&p, 5, &mut Line);
            assert_eq!(run.executed.commands, p.commands, "{variant:?}");
            assert_eq!(run.execution, execute(&p, &map, 5, &mut Line));
            assert_eq!(run.recoveries, 0);
            assert!(run.execution.reached && run.execution.contact.iter().all(|&c| c), "{variant:?}");
        }
    }

    #[test]
    fn published_plans_run_open_loop_through_a_loss() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        let index = Index::new(&map, &rho, &spec(PlanVariant::Published, 3));
        let p = index.plan(0, 5, 3).unwrap();
        let mut world = Gap { losses: 1, received: Vec::new() };
        let run = index.execute(&p, 5, &mut world);
        assert_eq!(out_of_contact(&run), 1, "the plan should cross the gap");
        // No move back, no replanning: the commands sent are the plan's.
        assert_eq!((run.recoveries, run.retreat_commands), (0, 0));
        assert_eq!(world.received, p.commands.iter().map(|c| c.q).collect::<Vec<_>>());
        assert_eq!(run.executed, p);
    }

    #[test]
    fn recoveries_are_bounded() {
        // Contact only at the members themselves: every hop loses it at its first step.
        struct MembersOnly(KernelMap);
        impl World for MembersOnly {
            fn execute(&mut self, q: &Motor) -> Vec<f32> {
                if self.0.members.contains(&q.map(|v| v as f32)) {
                    Line.execute(q)
                } else {
                    vec![0.0, 0.0]
                }
            }
        }
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        let index = Index::new(&map, &rho, &spec(PlanVariant::MemberPath, 3));
        let p = index.plan(0, 5, 1).unwrap();
        let run = index.execute(&p, 5, &mut MembersOnly(map.clone()));
        assert!(run.recoveries <= MAX_RECOVERIES);
        assert_eq!(run.execution.contact.len(), run.executed.commands.len());
        // After MAX_RECOVERIES_WITHOUT_PROGRESS losses in a row the next hop is gone through
        // (whole hops out of contact) and the move gets on to the goal.
        assert!(run.recoveries >= MAX_RECOVERIES_WITHOUT_PROGRESS);
        assert!(run.execution.contact.windows(3).any(|w| w.iter().all(|&c| !c)));
        assert!(run.execution.reached);
        let last = run.executed.commands.last().unwrap();
        assert!(map.set(5).contains(&last.q.map(|v| v as f32)));
    }
}
