//! Planning on the learned map (the paper's Algorithm 2, and our member-path variant) and its
//! execution through a world that only answers sensations.
//!
//! - [`PlanVariant::Published`]: a k-nearest-neighbour graph of kernel sets under rho, Dijkstra
//!   from the start set to the goal set; then, for each step, M3 = the member of the next set
//!   closest to M1, M2 = the member of the current set closest to M3, and I configurations
//!   interpolated on the shortest angular way M1 → M2 → M3; M1 ← M3. k and the start member are
//!   chosen to minimise the largest jump between kernel sets, |M2 − M3|. Executed open loop.
//! - [`PlanVariant::MemberPath`] (ours): a route from member to member. Members are
//!   configurations the agent has felt in contact; the straight motor interpolation between two
//!   of them bends the fingertip off the chord by about L·Δq²/8 (L the lever arm), and the chord
//!   itself cuts under a curved skin or across an edge, so a long hop leaves the 3 mm skin. The
//!   variant therefore
//!   1. learns a motor metric from the map ([`MotorMetric::learn`]): per-joint weights w_p, the
//!      mean sensitivity of the touch to each joint, fitted on members and their sets' target
//!      sensations. A joint that does not change the touch (q6 turns the fingertip about its own
//!      axis) gets a weight near zero, the wrist joints small ones;
//!   2. links every member to its [`MEMBER_NEIGHBOURS`] nearest members under that metric (a k-d
//!      tree, queries split over the cores; symmetric graph), each hop costing
//!      `(h / h0)^6 + 10⁻³` with h² = weighted motor distance² + distance² between the two
//!      members' target sensations and h0 = 0.8 × the median distance between neighbouring
//!      members: many short hops are preferred to one long one, hops that change the touch a
//!      lot are avoided even where the motor distance is short, and the route's cost is
//!      dominated by its longest hops;
//!   3. runs Dijkstra from the goal set over the whole graph (the cost to go of every member)
//!      and starts from the member of the start set with the cheapest cost to go, following it;
//!      I configurations are interpolated between successive members;
//!   4. executes closed loop ([`Index::execute`]): when a command comes back without contact, the
//!      arm moves back the way it came to the member the hop started from (configurations just
//!      felt in contact, at most [`RETREAT_STRIDE`] interpolation steps per command), the hop is
//!      struck from the graph and the route is replanned from there by A* (the cost to go
//!      without the struck hops is an exact lower bound, so replanning touches few members). At
//!      most [`MAX_RECOVERIES_WITHOUT_PROGRESS`] times before the move gets closer to the goal
//!      than it has been (where every way through a sparse stretch of the map loses contact,
//!      crossing on the best one costs less than trying them all), [`MAX_RECOVERIES`] in all. Every
//!      command sent — the one that found no contact and the moves back included — is returned
//!      and counted;
//!   5. remembers, per hop of the member graph, what executing it showed (`plan.remember_hops`):
//!      a hop felt wholly in contact costs [`FELT_HOP_FACTOR`] of its cost in later moves, one
//!      that lost contact is left out of them. [`Index::practice`] runs moves between random
//!      kernel sets to learn this before a move that counts (`plan.practice_moves`: goal
//!      babbling); [`Index::remember_open_loop`] learns it from an open-loop execution's answers.
//!
//! Planning reads only the map (members, rho, target sensations); execution sends commands to a
//! [`World`] and reads back sensations. No truth is involved.
//!
//! [`Index`] holds what planning needs for one version of the map (the learned metric and the
//! member graph, or the kernel-set graphs of every k tried), so that a goal costs only the
//! searches; [`plan`] builds one for a single call. [`execute`] runs any plan open loop (the
//! multi-process planner replays the body's answers through it).
//!
//! The files, one concept each:
//! - this one: the shared types ([`Command`], [`Plan`], [`PlanError`]) and [`Index`], the entry
//!   point that builds what a variant needs and dispatches a goal to it;
//! - `interpolation`: commands between configurations on the shortest angular way;
//! - `published`: Algorithm 2 as published (k-NN graphs of kernel sets, Dijkstra, M1/M2/M3);
//! - `learned_metric`: [`MotorMetric`], the per-joint sensitivity of the touch;
//! - `member_graph`: the k-NN graph of members, its hop costs and its hop memory;
//! - `radix_heap` and `search`: Dijkstra's cost to go from the goal set, and A* to replan;
//! - `chain`: a chain of members as a plan, and a plan back as its chain;
//! - `execution`: the [`World`] and open-loop [`execute`]; `closed_loop`: [`Index::execute`];
//! - `practice`: [`Index::practice`] and [`Index::remember_open_loop`], learning what hops show.

use std::borrow::Cow;

use crate::config::{PlanSpec, PlanVariant};
use crate::map::KernelMap;
use crate::metric::SquareMatrix;
use crate::motor::Motor;

mod chain;
mod closed_loop;
mod execution;
mod interpolation;
mod learned_metric;
mod member_graph;
mod practice;
mod published;
mod radix_heap;
mod search;

pub use closed_loop::{Monitored, MAX_RECOVERIES, MAX_RECOVERIES_WITHOUT_PROGRESS, RETREAT_STRIDE};
pub use execution::{execute, Execution, World};
pub use learned_metric::MotorMetric;
pub use member_graph::{FELT_HOP_FACTOR, MEMBER_NEIGHBOURS, PLANNING_MEMBERS};
pub use practice::{MemberLookup, Practice, PracticeDraw, PracticeMove, PRACTICE_SEED};
pub use published::{knn_graph, route};

use member_graph::MemberGraph;
use published::{k_candidates, Adjacency};

/// One planned motor command and the kernel set it belongs to on the route.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub q: Motor,
    pub kernel: usize,
}

/// A plan: the route of kernel sets and the commands.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub route: Vec<usize>,
    /// Sum of rho along the route.
    pub route_rho: f64,
    /// k of the graph searched: kernel sets (published) or members (member-path).
    pub neighbors: usize,
    pub commands: Vec<Command>,
    /// The largest motor distance between two successive commands.
    pub max_jump: f64,
    /// The largest jump between kernel sets, |M2 − M3| (published variant) or between members.
    pub max_set_jump: f64,
}

/// Why no plan was made.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum PlanError {
    #[error("kernel set {0} does not exist or is empty")]
    BadSet(usize),
    #[error("no route from kernel set {start} to kernel set {goal} in any k-NN graph up to k = {k}")]
    NoRoute { start: usize, goal: usize, k: usize },
}

/// What planning needs for one version of the map, built once: the learned metric and the
/// member graph (member-path), or the k-NN graphs of kernel sets for every k tried (published).
#[derive(Debug)]
pub struct Index<'a> {
    map: Cow<'a, KernelMap>,
    rho: Cow<'a, SquareMatrix>,
    spec: PlanSpec,
    /// Published: (k, the k-NN graph of kernel sets under rho).
    set_graphs: Vec<(usize, Adjacency)>,
    /// Member-path: None when the map has fewer than two members.
    members: Option<MemberGraph>,
}

impl<'a> Index<'a> {
    /// Builds what `spec.variant` needs, borrowing the map and rho.
    pub fn new(map: &'a KernelMap, rho: &'a SquareMatrix, spec: &PlanSpec) -> Index<'a> {
        Index::build(Cow::Borrowed(map), Cow::Borrowed(rho), spec)
    }

    /// Builds what `spec.variant` needs, owning the map and rho (an index that can move to
    /// another thread or outlive them).
    pub fn owned(map: KernelMap, rho: SquareMatrix, spec: &PlanSpec) -> Index<'static> {
        Index::build(Cow::Owned(map), Cow::Owned(rho), spec)
    }

    fn build(map: Cow<'a, KernelMap>, rho: Cow<'a, SquareMatrix>, spec: &PlanSpec) -> Index<'a> {
        let mut index = Index { map, rho, spec: *spec, set_graphs: Vec::new(), members: None };
        match spec.variant {
            PlanVariant::MemberPath => index.members = MemberGraph::new(&index.map),
            PlanVariant::Published => {
                let sizes: Vec<usize> = (0..index.map.len()).map(|i| index.map.set_size(i)).collect();
                index.set_graphs =
                    k_candidates(spec.neighbors).into_iter().map(|k| (k, knn_graph(&index.rho, k, &sizes))).collect();
            }
        }
        index
    }

    /// The map planned on.
    pub fn map(&self) -> &KernelMap {
        &self.map
    }

    /// The motor metric learned for the member-path variant (None for the published variant).
    pub fn motor_metric(&self) -> Option<MotorMetric> {
        self.members.as_ref().map(|g| g.metric)
    }

    /// Plans from kernel set `start` to kernel set `goal`. Published: the start member and k are
    /// chosen to minimise the largest jump between kernel sets (up to `starts` members of the
    /// start set tried). Member-path: the cheapest chain from any member of the start set to any
    /// member of the goal set (`starts` is not used).
    pub fn plan(&self, start: usize, goal: usize, starts: usize) -> Result<Plan, PlanError> {
        let map = &*self.map;
        for s in [start, goal] {
            if s >= map.len() || map.set_size(s) == 0 {
                return Err(PlanError::BadSet(s));
            }
        }
        match self.spec.variant {
            PlanVariant::MemberPath => {
                let no_route = PlanError::NoRoute { start, goal, k: MEMBER_NEIGHBOURS };
                let graph = self.members.as_ref().ok_or(no_route.clone())?;
                let (_, next, first) = graph.cost_to_go_until(map, goal, Some(start));
                let chain = MemberGraph::follow(first.ok_or(no_route)?, &next);
                Ok(self.chain_plan(graph, &chain))
            }
            PlanVariant::Published => self.published(start, goal, starts),
        }
    }

    /// Sum of rho along a route of kernel sets.
    fn route_rho(&self, route: &[usize]) -> f64 {
        route.windows(2).map(|w| self.rho.get(w[0], w[1]) as f64).sum()
    }

    /// The member graph, when this index remembers what its hops showed (member-path variant with
    /// `plan.remember_hops`).
    fn memory(&self) -> Option<&MemberGraph> {
        self.members.as_ref().filter(|_| self.spec.variant == PlanVariant::MemberPath && self.spec.remember_hops)
    }
}

/// Plans from kernel set `start` to kernel set `goal` (see [`Index::plan`]), building the
/// [`Index`] for this one call.
pub fn plan(
    map: &KernelMap,
    rho: &SquareMatrix,
    start: usize,
    goal: usize,
    spec: &PlanSpec,
    starts: usize,
) -> Result<Plan, PlanError> {
    for s in [start, goal] {
        if s >= map.len() || map.set_size(s) == 0 {
            return Err(PlanError::BadSet(s));
        }
    }
    Index::new(map, rho, spec).plan(start, goal, starts)
}

#[cfg(test)]
mod fixtures;

#[cfg(test)]
mod tests {
    use super::fixtures::{chain_map, spec, Line};
    use super::*;

    #[test]
    fn routes_follow_the_chain_and_reach_the_goal() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        for variant in [PlanVariant::Published, PlanVariant::MemberPath] {
            let spec = PlanSpec { neighbors: 2, interpolation: 3, variant, remember_hops: false, practice_moves: 0 };
            let p = plan(&map, &rho, 0, 5, &spec, 3).unwrap();
            // With k = 2 a set links to its two neighbours on each side: the route may skip one set
            // (the chordal distance is shorter than two half steps) but never two.
            assert_eq!((p.route[0], *p.route.last().unwrap()), (0, 5), "{variant:?}");
            assert!(p.route.windows(2).all(|w| w[1] > w[0] && w[1] - w[0] <= 2), "{:?}", p.route);
            let last = p.commands.last().unwrap();
            assert_eq!(last.kernel, 5);
            assert!(map.set(5).contains(&last.q.map(|v| v as f32)));
            let ex = execute(&p, &map, 5, &mut Line);
            assert!(ex.reached, "{variant:?} final distance {}", ex.final_sensation_distance);
            assert_eq!(ex.contact_fraction, 1.0);
            // Successive commands never jump more than two sets apart.
            assert!(p.max_jump <= 0.41, "{variant:?} {}", p.max_jump);
        }
    }

    #[test]
    fn bad_sets_are_refused() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        for variant in [PlanVariant::Published, PlanVariant::MemberPath] {
            assert_eq!(plan(&map, &rho, 0, 9, &spec(variant, 1), 1), Err(PlanError::BadSet(9)));
            assert_eq!(Index::new(&map, &rho, &spec(variant, 1)).plan(7, 0, 1), Err(PlanError::BadSet(7)));
        }
    }

    #[test]
    fn an_index_plans_as_plan_does_and_can_own_its_map() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        let member = |set: usize, c: &Command| c.kernel == set && map.set(set).contains(&c.q.map(|v| v as f32));
        for variant in [PlanVariant::Published, PlanVariant::MemberPath] {
            let owned = Index::owned(map.clone(), rho.clone(), &spec(variant, 3));
            assert_eq!(owned.map(), &map);
            assert_eq!(owned.motor_metric().is_some(), variant == PlanVariant::MemberPath);
            for (s, g) in [(0, 5), (5, 0), (2, 2), (1, 4)] {
                let p = owned.plan(s, g, 3).unwrap();
                assert_eq!(Ok(&p), plan(&map, &rho, s, g, &spec(variant, 3), 3).as_ref(), "{variant:?} {s} -> {g}");
                // A plan starts on a member of the start set and ends on one of the goal set.
                assert!(member(s, &p.commands[0]) && member(g, p.commands.last().unwrap()), "{variant:?} {s} -> {g}");
                assert_eq!((p.route[0], *p.route.last().unwrap()), (s, g));
                let rho_sum: f64 = p.route.windows(2).map(|w| rho.get(w[0], w[1]) as f64).sum();
                assert_eq!(p.route_rho, rho_sum);
            }
        }
        // Start and goal in one set: a single command, a member of it.
        let p = plan(&map, &rho, 2, 2, &spec(PlanVariant::MemberPath, 3), 3).unwrap();
        assert_eq!((p.commands.len(), p.route.clone()), (1, vec![2]));
    }
}
