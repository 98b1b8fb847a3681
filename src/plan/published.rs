//! Algorithm 2 as published (Marcel, Argentieri, Gas): the undirected k-NN graph of kernel sets
//! under rho, Dijkstra's route of kernel sets from the start set to the goal set, and the
//! commands along it — for each step M3 = the member of the next set closest to M1, M2 = the
//! member of the current set closest to M3, I configurations interpolated M1 → M2 → M3, M1 ← M3.
//! [`Index`] keeps one graph for each k of [`k_candidates`]; k and the start member are chosen
//! to minimise the largest jump between kernel sets, |M2 − M3|. Executed open loop.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::interpolation::{distance, interpolate, largest_jump, to_f64};
use super::{Command, Index, Plan, PlanError};
use crate::map::KernelMap;
use crate::metric::{OrdF32, SquareMatrix};
use crate::motor::{motor_distance, Motor};

/// Adjacency lists: (neighbour, edge weight) for each node.
pub(super) type Adjacency = Vec<Vec<(u32, f32)>>;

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
    let mut parent = vec![usize::MAX; n];
    let mut done = vec![false; n];
    let mut heap = BinaryHeap::new();
    dist[start] = 0.0;
    heap.push(Reverse((OrdF32(0.0), start)));
    while let Some(Reverse((OrdF32(d), u))) = heap.pop() {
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
                heap.push(Reverse((OrdF32(nd), v)));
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

/// The member of `set` closest to `to` in motor space (`to` itself if the set is empty).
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

/// The k values tried when choosing k: a few up to `max_k`.
pub(super) fn k_candidates(max_k: usize) -> Vec<usize> {
    let mut ks: Vec<usize> = [2, 3, 4, 6, 8, 10, 12, 16, 24, 32].into_iter().filter(|&k| k <= max_k).collect();
    if !ks.contains(&max_k) {
        ks.push(max_k);
    }
    ks
}

impl Index<'_> {
    /// Algorithm 2 as published: on every k-NN graph of [`Index`], Dijkstra's route of kernel sets
    /// from `start` to `goal`, executed from up to `starts` members of the start set; the plan
    /// with the smallest largest jump between kernel sets (then the fewest commands).
    pub(super) fn published(&self, start: usize, goal: usize, starts: usize) -> Result<Plan, PlanError> {
        let map = &*self.map;
        let start_members: Vec<Motor> = {
            let set = map.set(start);
            let stride = set.len().div_ceil(starts.max(1)).max(1);
            set.iter().step_by(stride).map(to_f64).collect()
        };
        let mut best: Option<Plan> = None;
        for (k, adjacency) in &self.set_graphs {
            let Some(route) = route(adjacency, start, goal) else { continue };
            let route_rho = self.route_rho(&route);
            for &q0 in &start_members {
                let (commands, max_set_jump) = published_commands(map, &route, q0, self.spec.interpolation);
                let max_jump = largest_jump(&commands);
                let candidate =
                    Plan { route: route.clone(), route_rho, neighbors: *k, commands, max_jump, max_set_jump };
                let better = match &best {
                    None => true,
                    Some(b) => (candidate.max_set_jump, candidate.commands.len()) < (b.max_set_jump, b.commands.len()),
                };
                if better {
                    best = Some(candidate);
                }
            }
        }
        best.ok_or(PlanError::NoRoute { start, goal, k: self.spec.neighbors })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_k_tried_end_at_the_largest() {
        assert_eq!(k_candidates(5), vec![2, 3, 4, 5]);
        assert_eq!(k_candidates(8), vec![2, 3, 4, 6, 8]);
        assert_eq!(k_candidates(40), vec![2, 3, 4, 6, 8, 10, 12, 16, 24, 32, 40]);
    }

    #[test]
    fn dijkstra_takes_the_cheaper_way_not_the_fewer_hops() {
        // 0 - 1 - 2 - 3 costs 3, 0 - 3 costs 5; node 4 is unreachable.
        let mut adjacency: Vec<Vec<(u32, f32)>> = vec![Vec::new(); 5];
        for (a, b, w) in [(0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0), (0, 3, 5.0)] {
            adjacency[a].push((b as u32, w));
            adjacency[b].push((a as u32, w));
        }
        assert_eq!(route(&adjacency, 0, 3), Some(vec![0, 1, 2, 3]));
        assert_eq!(route(&adjacency, 3, 0), Some(vec![3, 2, 1, 0]));
        assert_eq!(route(&adjacency, 2, 2), Some(vec![2]));
        assert_eq!(route(&adjacency, 0, 4), None);
    }

    #[test]
    fn the_set_graph_links_nearest_sets_both_ways_and_skips_empty_ones() {
        // Sets on a line at 0, 1, 2, 3, 4 (rho = the gap); set 2 is empty.
        let mut rho = SquareMatrix::filled(5, 0.0);
        for i in 0..5 {
            for j in 0..i {
                rho.set_sym(i, j, (i - j) as f32);
            }
        }
        let graph = knn_graph(&rho, 1, &[3, 3, 0, 3, 3]);
        let neighbours = |i: usize| graph[i].iter().map(|e| e.0).collect::<Vec<_>>();
        // 0 -> 1, 1 -> 0, 3 -> 4, 4 -> 3: set 2 is neither linked from nor to.
        assert_eq!(
            [neighbours(0), neighbours(1), neighbours(2), neighbours(3), neighbours(4)],
            [vec![1], vec![0], vec![], vec![4], vec![3]]
        );
        assert_eq!(graph[3], vec![(4, 1.0)]);
        // k = 2: set 1's nearest are 0 and 3 (2 is empty); 4's are 3 and 1, so 1 lists 4 too.
        let graph = knn_graph(&rho, 2, &[3, 3, 0, 3, 3]);
        assert_eq!(graph[1], vec![(0, 1.0), (3, 2.0), (4, 3.0)]);
        assert!(graph[4].contains(&(1, 3.0)));
    }
}
