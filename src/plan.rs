//! Planning on the learned map (the paper's Algorithm 2) and its execution through a world that
//! only answers sensations.
//!
//! Both variants share the route: a k-nearest-neighbour graph of kernel sets under rho and
//! Dijkstra from the start set to the goal set.
//! - [`PlanVariant::Published`]: for each step, M3 = the member of the next set closest to M1,
//!   M2 = the member of the current set closest to M3, and I configurations interpolated on the
//!   shortest angular way M1 → M2 → M3; M1 ← M3. k and the start member are chosen to minimise the
//!   largest jump between kernel sets, |M2 − M3|.
//! - [`PlanVariant::MemberPath`] (ours): the same route, executed member to member. The members
//!   of the route's sets form a k-NN graph in motor space; Dijkstra with squared distances as
//!   weights (which prefers many short moves to one long swing) goes from the start member to
//!   the goal set, and I configurations are interpolated between successive members. Members are
//!   configurations the agent has felt in contact, so short moves between them stay on the skin;
//!   the published variant's M1 → M2 swing inside one set (two postures touching the same spot)
//!   is what leaves it.
//!
//! Planning reads only the map (members, rho, target sensations); execution sends commands to a
//! [`World`] and reads back sensations. No truth is involved.

use std::num::NonZero;

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;

use crate::body::{Motor, JOINTS};
use crate::config::{PlanSpec, PlanVariant};
use crate::explore::wrap_angle;
use crate::map::{sensation_distance2, KernelMap};
use crate::metric::{chordal, motor_distance, SquareMatrix, CHORDAL};

/// What executes motor commands: the body, in-process or over IPC.
pub trait World {
    /// Executes `q` and returns the sensation (all zeros: no contact).
    fn execute(&mut self, q: &Motor) -> Vec<f32>;
}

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
    pub neighbors: usize,
    pub commands: Vec<Command>,
    /// The largest motor distance between two successive commands.
    pub max_jump: f64,
    /// The largest jump between kernel sets, |M2 − M3| (published variant) or between members.
    pub max_set_jump: f64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    #[error("kernel set {0} does not exist or is empty")]
    BadSet(usize),
    #[error("no route from kernel set {start} to kernel set {goal} in any k-NN graph up to k = {k}")]
    NoRoute { start: usize, goal: usize, k: usize },
}

/// The undirected k-NN graph of kernel sets under rho, as adjacency lists (empty sets excluded).
pub fn knn_graph(rho: &SquareMatrix, k: usize, sizes: &[usize]) -> Vec<Vec<(u32, f32)>> {
    let n = rho.n;
    let mut adjacency: Vec<Vec<(u32, f32)>> = vec![Vec::new(); n];
    for i in 0..n {
        if sizes[i] == 0 {
            continue;
        }
        let mut order: Vec<usize> = (0..n).filter(|&j| j != i && sizes[j] > 0 && rho.get(i, j).is_finite()).collect();
        let kk = k.min(order.len());
        if kk == 0 {
            continue;
        }
        if kk < order.len() {
            order.select_nth_unstable_by(kk - 1, |&a, &b| rho.get(i, a).total_cmp(&rho.get(i, b)).then(a.cmp(&b)));
        }
        for &j in &order[..kk] {
            adjacency[i].push((j as u32, rho.get(i, j)));
            adjacency[j].push((i as u32, rho.get(i, j)));
        }
    }
    for list in adjacency.iter_mut() {
        list.sort_unstable_by_key(|e| e.0);
        list.dedup_by_key(|e| e.0);
    }
    adjacency
}

/// Dijkstra's route from `start` to `goal` over an adjacency list, or None.
pub fn route(adjacency: &[Vec<(u32, f32)>], start: usize, goal: usize) -> Option<Vec<usize>> {
    let n = adjacency.len();
    let mut dist = vec![f32::INFINITY; n];
    // Dijkstra with predecessor tracking (a copy of metric::dijkstra that keeps parents).
    let mut parent = vec![usize::MAX; n];
    let mut done = vec![false; n];
    let mut heap = std::collections::BinaryHeap::new();
    dist[start] = 0.0;
    heap.push(std::cmp::Reverse((crate::metric::OrdF32(0.0), start)));
    while let Some(std::cmp::Reverse((crate::metric::OrdF32(d), u))) = heap.pop() {
        if done[u] {
            continue;
        }
        done[u] = true;
        if u == goal {
            break;
        }
        for &(v, w) in &adjacency[u] {
            let v = v as usize;
            let nd = d + w;
            if nd < dist[v] {
                dist[v] = nd;
                parent[v] = u;
                heap.push(std::cmp::Reverse((crate::metric::OrdF32(nd), v)));
            }
        }
    }
    if !dist[goal].is_finite() {
        return None;
    }
    let mut path = vec![goal];
    let mut at = goal;
    while at != start {
        at = parent[at];
        path.push(at);
    }
    path.reverse();
    Some(path)
}

fn to_f64(q: &[f32; JOINTS]) -> Motor {
    q.map(|v| v as f64)
}

fn distance(a: &Motor, b: &Motor) -> f64 {
    motor_distance(&a.map(|v| v as f32), &b.map(|v| v as f32)) as f64
}

/// `count` configurations strictly after `from` up to and including `to`, on the shortest angular way.
fn interpolate(from: &Motor, to: &Motor, count: usize, kernel: usize, out: &mut Vec<Command>) {
    let delta: Motor = std::array::from_fn(|p| wrap_angle(to[p] - from[p]));
    let steps = count + 1;
    for s in 1..=steps {
        let t = s as f64 / steps as f64;
        let q = std::array::from_fn(|p| if s == steps { to[p] } else { wrap_angle(from[p] + t * delta[p]) });
        out.push(Command { q, kernel });
    }
}

fn closest_member(map: &KernelMap, set: usize, to: &Motor) -> Motor {
    let target = to.map(|v| v as f32);
    map.set(set)
        .iter()
        .min_by(|a, b| motor_distance(a, &target).total_cmp(&motor_distance(b, &target)))
        .map(to_f64)
        .unwrap_or(*to)
}

/// Algorithm 2 as published, from `start_q` along `route`.
fn published_commands(map: &KernelMap, route: &[usize], start_q: Motor, interpolation: usize) -> (Vec<Command>, f64) {
    let mut commands = vec![Command { q: start_q, kernel: route[0] }];
    let mut m1 = start_q;
    let mut max_set_jump = 0f64;
    for w in route.windows(2) {
        let (current, next) = (w[0], w[1]);
        let m3 = closest_member(map, next, &m1);
        let m2 = closest_member(map, current, &m3);
        max_set_jump = max_set_jump.max(distance(&m2, &m3));
        interpolate(&m1, &m2, interpolation, current, &mut commands);
        interpolate(&m2, &m3, interpolation, next, &mut commands);
        m1 = m3;
    }
    (commands, max_set_jump)
}

/// Members' neighbours in the member graph of [`PlanVariant::MemberPath`].
pub const MEMBER_NEIGHBOURS: usize = 10;

/// Our variant: Dijkstra over the k-NN graph of every member of the map in motor space, weights
/// = squared motor distance, from all members of the start set at once to the nearest member of
/// the goal set; the route is the sequence of kernel sets the chain passes through.
fn member_path(map: &KernelMap, start: usize, goal: usize, interpolation: usize) -> Option<Plan> {
    let n = map.members.len();
    if n < 2 {
        return None;
    }
    let points: Vec<[f32; CHORDAL]> = map.members.iter().map(chordal).collect();
    let mut kernel = vec![0usize; n];
    for s in 0..map.len() {
        kernel[map.set_offsets[s]..map.set_offsets[s + 1]].fill(s);
    }
    let k = MEMBER_NEIGHBOURS.min(n - 1);
    let tree: ImmutableKdTree<f32, u64, CHORDAL, 32> = ImmutableKdTree::new_from_slice(&points);
    let mut adjacency: Vec<Vec<(u32, f32)>> = vec![Vec::with_capacity(2 * k); n];
    for (i, p) in points.iter().enumerate() {
        for nb in tree.nearest_n::<SquaredEuclidean>(p, NonZero::new(k + 1).unwrap_or(NonZero::<usize>::MIN)) {
            let j = nb.item as usize;
            if j != i {
                adjacency[i].push((j as u32, nb.distance));
                adjacency[j].push((i as u32, nb.distance));
            }
        }
    }
    // Multi-source Dijkstra with parents.
    let mut dist = vec![f32::INFINITY; n];
    let mut parent = vec![u32::MAX; n];
    let mut heap = std::collections::BinaryHeap::new();
    for i in map.set_offsets[start]..map.set_offsets[start + 1] {
        dist[i] = 0.0;
        heap.push(std::cmp::Reverse((crate::metric::OrdF32(0.0), i as u32)));
    }
    let mut end = None;
    while let Some(std::cmp::Reverse((crate::metric::OrdF32(d), u))) = heap.pop() {
        let u = u as usize;
        if d > dist[u] {
            continue;
        }
        if kernel[u] == goal {
            end = Some(u);
            break;
        }
        for &(v, w) in &adjacency[u] {
            let nd = d + w;
            if nd < dist[v as usize] {
                dist[v as usize] = nd;
                parent[v as usize] = u as u32;
                heap.push(std::cmp::Reverse((crate::metric::OrdF32(nd), v)));
            }
        }
    }
    let end = end?;
    let mut chain = vec![end];
    while parent[*chain.last()?] != u32::MAX {
        chain.push(parent[*chain.last()?] as usize);
    }
    chain.reverse();
    let motor = |i: usize| to_f64(&map.members[i]);
    let mut commands = vec![Command { q: motor(chain[0]), kernel: kernel[chain[0]] }];
    let mut max_set_jump = 0f64;
    let mut route = vec![kernel[chain[0]]];
    for w in chain.windows(2) {
        max_set_jump = max_set_jump.max(distance(&motor(w[0]), &motor(w[1])));
        interpolate(&motor(w[0]), &motor(w[1]), interpolation, kernel[w[1]], &mut commands);
        if route.last() != Some(&kernel[w[1]]) {
            route.push(kernel[w[1]]);
        }
    }
    let max_jump = commands.windows(2).map(|w| distance(&w[0].q, &w[1].q)).fold(0.0, f64::max);
    Some(Plan { route, route_rho: 0.0, neighbors: k, commands, max_jump, max_set_jump })
}

/// The k values tried when choosing k: a few up to `max_k`.
fn k_candidates(max_k: usize) -> Vec<usize> {
    let mut ks: Vec<usize> = [2, 3, 4, 6, 8, 10, 12, 16, 24, 32].into_iter().filter(|&k| k <= max_k).collect();
    if !ks.contains(&max_k) {
        ks.push(max_k);
    }
    ks
}

/// Plans from kernel set `start` to kernel set `goal`. The start member and k are chosen to
/// minimise the largest jump between kernel sets (up to `starts` members of the start set tried).
pub fn plan(map: &KernelMap, rho: &SquareMatrix, start: usize, goal: usize, spec: &PlanSpec, starts: usize) -> Result<Plan, PlanError> {
    for s in [start, goal] {
        if s >= map.len() || map.set_size(s) == 0 {
            return Err(PlanError::BadSet(s));
        }
    }
    let sizes: Vec<usize> = (0..map.len()).map(|i| map.set_size(i)).collect();
    let start_members: Vec<Motor> = {
        let set = map.set(start);
        let stride = set.len().div_ceil(starts.max(1)).max(1);
        set.iter().step_by(stride).map(to_f64).collect()
    };
    if spec.variant == PlanVariant::MemberPath {
        let mut p = member_path(map, start, goal, spec.interpolation).ok_or(PlanError::NoRoute { start, goal, k: MEMBER_NEIGHBOURS })?;
        p.route_rho = p.route.windows(2).map(|w| rho.get(w[0], w[1]) as f64).sum();
        return Ok(p);
    }
    let mut best: Option<Plan> = None;
    for k in k_candidates(spec.neighbors) {
        let adjacency = knn_graph(rho, k, &sizes);
        let Some(route) = route(&adjacency, start, goal) else { continue };
        let route_rho: f64 = route.windows(2).map(|w| rho.get(w[0], w[1]) as f64).sum();
        for &q0 in &start_members {
            let (commands, max_set_jump) = published_commands(map, &route, q0, spec.interpolation);
            let max_jump = commands.windows(2).map(|w| distance(&w[0].q, &w[1].q)).fold(0.0, f64::max);
            let candidate = Plan { route: route.clone(), route_rho, neighbors: k, commands, max_jump, max_set_jump };
            let better = match &best {
                None => true,
                Some(b) => (candidate.max_set_jump, candidate.commands.len()) < (b.max_set_jump, b.commands.len()),
            };
            if better {
                best = Some(candidate);
            }
        }
    }
    best.ok_or(PlanError::NoRoute { start, goal, k: spec.neighbors })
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

/// Executes every command of `plan` in `world` and watches the sensations.
pub fn execute(plan: &Plan, map: &KernelMap, goal: usize, world: &mut dyn World) -> Execution {
    let goal_sensation = map.target(goal);
    let mut ex = Execution {
        sensations: Vec::with_capacity(plan.commands.len()),
        contact: Vec::with_capacity(plan.commands.len()),
        goal_distance: Vec::with_capacity(plan.commands.len()),
        contact_fraction: 0.0,
        final_sensation_distance: f64::INFINITY,
        reached: false,
    };
    for c in &plan.commands {
        let s = world.execute(&c.q);
        ex.contact.push(s.iter().any(|&v| v != 0.0));
        ex.goal_distance.push((sensation_distance2(&s, goal_sensation) as f64).sqrt());
        ex.sensations.push(s);
    }
    let n = ex.contact.len().max(1);
    ex.contact_fraction = ex.contact.iter().filter(|&&c| c).count() as f64 / n as f64;
    ex.final_sensation_distance = ex.goal_distance.last().copied().unwrap_or(f64::INFINITY);
    ex.reached = ex.final_sensation_distance <= map.delta / 2.0;
    ex
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain of 6 sets along q1, 3 members each (q2 varies inside a set).
    fn chain_map() -> KernelMap {
        let sets: Vec<Vec<[f32; JOINTS]>> = (0..6)
            .map(|i| (0..3).map(|m| [i as f32 * 0.2, m as f32 * 0.05, 0.0, 0.0, 0.0, 0.0]).collect())
            .collect();
        let targets: Vec<f32> = (0..6).flat_map(|i| [i as f32 + 1.0, 1.0]).collect();
        KernelMap::from_sets(2, 1.0, targets, sets.iter().map(|s| s[0]).collect(), &sets)
    }

    struct Line;
    impl World for Line {
        fn execute(&mut self, q: &Motor) -> Vec<f32> {
            // The sensation of set i is (i + 1, 1); contact only while q2 stays small.
            if q[1].abs() < 0.2 {
                vec![(q[0] / 0.2) as f32 + 1.0, 1.0]
            } else {
                vec![0.0, 0.0]
            }
        }
    }

    #[test]
    fn routes_follow_the_chain_and_reach_the_goal() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        for variant in [PlanVariant::Published, PlanVariant::MemberPath] {
            let spec = PlanSpec { neighbors: 2, interpolation: 3, variant };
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
    fn interpolation_takes_the_short_way_round() {
        let mut out = Vec::new();
        interpolate(&[3.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[-3.0, 0.0, 0.0, 0.0, 0.0, 0.0], 3, 0, &mut out);
        assert_eq!(out.len(), 4);
        for c in &out[..3] {
            assert!(c.q[0].abs() > 2.9, "went through 0: {}", c.q[0]);
        }
        assert_eq!(out[3].q[0], -3.0);
    }

    #[test]
    fn bad_sets_are_refused() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        let spec = PlanSpec { neighbors: 2, interpolation: 1, variant: PlanVariant::Published };
        assert_eq!(plan(&map, &rho, 0, 9, &spec, 1), Err(PlanError::BadSet(9)));
    }
}
