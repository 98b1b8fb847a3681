//! A planning index for the planner process: what `plan::plan` rebuilds at every call — the
//! k-nearest-neighbour graph of all members in motor space (member-path variant, ~1 s for 3·10^4
//! members) and the k-NN graphs of kernel sets for every k tried (published variant) — built once
//! per version of the map, so that a goal costs only the Dijkstra searches and the commands.
//!
//! It computes exactly what `plan::plan` computes (same graphs, same tie-breaking, same commands):
//! the test `same_plans_as_plan_plan` checks it on both variants. A change of `plan.rs` that this
//! module does not follow fails that test. (The clean form of this is a `plan::Index` in `plan.rs`
//! itself; see the report of the agent work.)

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::num::NonZero;

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;

use crate::body::{Motor, JOINTS};
use crate::config::{PlanSpec, PlanVariant};
use crate::explore::wrap_angle;
use crate::map::KernelMap;
use crate::metric::{chordal, motor_distance, OrdF32, SquareMatrix, CHORDAL};
use crate::plan::{self, Command, Plan, PlanError, MEMBER_NEIGHBOURS};

type Adjacency = Vec<Vec<(u32, f32)>>;

/// The map and its planning graphs, for one version of the map.
pub struct PlanIndex {
    pub map: KernelMap,
    pub rho: SquareMatrix,
    /// The replica version this index was built from.
    pub version: u64,
    spec: PlanSpec,
    sizes: Vec<usize>,
    /// Member-path: each member's kernel set and the member k-NN graph.
    kernel: Vec<usize>,
    members: Option<Adjacency>,
    /// Published: the set k-NN graph of each k tried.
    set_graphs: Vec<(usize, Adjacency)>,
}

/// The k values tried when choosing k (as `plan::plan`).
fn k_candidates(max_k: usize) -> Vec<usize> {
    let mut ks: Vec<usize> = [2, 3, 4, 6, 8, 10, 12, 16, 24, 32].into_iter().filter(|&k| k <= max_k).collect();
    if !ks.contains(&max_k) {
        ks.push(max_k);
    }
    ks
}

fn to_f64(q: &[f32; JOINTS]) -> Motor {
    q.map(|v| v as f64)
}

fn distance(a: &Motor, b: &Motor) -> f64 {
    motor_distance(&a.map(|v| v as f32), &b.map(|v| v as f32)) as f64
}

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
    map.set(set).iter().min_by(|a, b| motor_distance(a, &target).total_cmp(&motor_distance(b, &target))).map(to_f64).unwrap_or(*to)
}

impl PlanIndex {
    /// Builds the graphs the variant of `spec` needs.
    pub fn build(map: KernelMap, rho: SquareMatrix, spec: &PlanSpec, version: u64) -> PlanIndex {
        let sizes: Vec<usize> = (0..map.len()).map(|i| map.set_size(i)).collect();
        let mut kernel = vec![0usize; map.members.len()];
        for s in 0..map.len() {
            kernel[map.set_offsets[s]..map.set_offsets[s + 1]].fill(s);
        }
        let mut index = PlanIndex { map, rho, version, spec: *spec, sizes, kernel, members: None, set_graphs: Vec::new() };
        match spec.variant {
            PlanVariant::MemberPath => index.members = index.member_graph(),
            PlanVariant::Published => index.set_graphs = k_candidates(spec.neighbors).into_iter().map(|k| (k, plan::knn_graph(&index.rho, k, &index.sizes))).collect(),
        }
        index
    }

    fn member_graph(&self) -> Option<Adjacency> {
        let n = self.map.members.len();
        if n < 2 {
            return None;
        }
        let points: Vec<[f32; CHORDAL]> = self.map.members.iter().map(chordal).collect();
        let k = MEMBER_NEIGHBOURS.min(n - 1);
        let tree: ImmutableKdTree<f32, u64, CHORDAL, 32> = ImmutableKdTree::new_from_slice(&points);
        let mut adjacency: Adjacency = vec![Vec::with_capacity(2 * k); n];
        for (i, p) in points.iter().enumerate() {
            for nb in tree.nearest_n::<SquaredEuclidean>(p, NonZero::new(k + 1).unwrap_or(NonZero::<usize>::MIN)) {
                let j = nb.item as usize;
                if j != i {
                    adjacency[i].push((j as u32, nb.distance));
                    adjacency[j].push((i as u32, nb.distance));
                }
            }
        }
        Some(adjacency)
    }

    /// Plans from kernel set `start` to kernel set `goal`, as `plan::plan(map, rho, start, goal,
    /// spec, starts)` would.
    pub fn plan(&self, start: usize, goal: usize, starts: usize) -> Result<Plan, PlanError> {
        let map = &self.map;
        for s in [start, goal] {
            if s >= map.len() || map.set_size(s) == 0 {
                return Err(PlanError::BadSet(s));
            }
        }
        match self.spec.variant {
            PlanVariant::MemberPath => {
                let mut p = self.member_path(start, goal).ok_or(PlanError::NoRoute { start, goal, k: MEMBER_NEIGHBOURS })?;
                p.route_rho = p.route.windows(2).map(|w| self.rho.get(w[0], w[1]) as f64).sum();
                Ok(p)
            }
            PlanVariant::Published => {
                let start_members: Vec<Motor> = {
                    let set = map.set(start);
                    let stride = set.len().div_ceil(starts.max(1)).max(1);
                    set.iter().step_by(stride).map(to_f64).collect()
                };
                let mut best: Option<Plan> = None;
                for (k, adjacency) in &self.set_graphs {
                    let Some(route) = plan::route(adjacency, start, goal) else { continue };
                    let route_rho: f64 = route.windows(2).map(|w| self.rho.get(w[0], w[1]) as f64).sum();
                    for &q0 in &start_members {
                        let (commands, max_set_jump) = self.published_commands(&route, q0);
                        let max_jump = commands.windows(2).map(|w| distance(&w[0].q, &w[1].q)).fold(0.0, f64::max);
                        let candidate = Plan { route: route.clone(), route_rho, neighbors: *k, commands, max_jump, max_set_jump };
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
    }

    fn published_commands(&self, route: &[usize], start_q: Motor) -> (Vec<Command>, f64) {
        let mut commands = vec![Command { q: start_q, kernel: route[0] }];
        let mut m1 = start_q;
        let mut max_set_jump = 0f64;
        for w in route.windows(2) {
            let (current, next) = (w[0], w[1]);
            let m3 = closest_member(&self.map, next, &m1);
            let m2 = closest_member(&self.map, current, &m3);
            max_set_jump = max_set_jump.max(distance(&m2, &m3));
            interpolate(&m1, &m2, self.spec.interpolation, current, &mut commands);
            interpolate(&m2, &m3, self.spec.interpolation, next, &mut commands);
            m1 = m3;
        }
        (commands, max_set_jump)
    }

    fn member_path(&self, start: usize, goal: usize) -> Option<Plan> {
        let adjacency = self.members.as_ref()?;
        let map = &self.map;
        let n = map.members.len();
        let kernel = &self.kernel;
        let mut dist = vec![f32::INFINITY; n];
        let mut parent = vec![u32::MAX; n];
        let mut heap = BinaryHeap::new();
        for i in map.set_offsets[start]..map.set_offsets[start + 1] {
            dist[i] = 0.0;
            heap.push(Reverse((OrdF32(0.0), i as u32)));
        }
        let mut end = None;
        while let Some(Reverse((OrdF32(d), u))) = heap.pop() {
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
                    heap.push(Reverse((OrdF32(nd), v)));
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
            interpolate(&motor(w[0]), &motor(w[1]), self.spec.interpolation, kernel[w[1]], &mut commands);
            if route.last() != Some(&kernel[w[1]]) {
                route.push(kernel[w[1]]);
            }
        }
        let max_jump = commands.windows(2).map(|w| distance(&w[0].q, &w[1].q)).fold(0.0, f64::max);
        Some(Plan { route, route_rho: 0.0, neighbors: MEMBER_NEIGHBOURS.min(n - 1), commands, max_jump, max_set_jump })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::map::online::OnlineMapper;
    use std::path::Path;

    #[test]
    fn same_plans_as_plan_plan() {
        let sets: Vec<String> = ["explore.walks=4", "explore.steps=50000", "map.targets=120", "map.calibration_contacts=400"].iter().map(|s| s.to_string()).collect();
        let config = Config::from_toml_str("", Path::new("test.toml"), &sets).unwrap();
        let c = crate::explore::explore(&crate::body::Body::new(&config), 1, &config.explore, 2, &std::sync::atomic::AtomicU64::new(0));
        let mut m = OnlineMapper::new(&config).unwrap();
        m.ingest_contacts(&c, 64).unwrap();
        m.finish_calibration();
        let (map, rho) = (m.to_kernel_map(), m.rho());
        for variant in [PlanVariant::MemberPath, PlanVariant::Published] {
            let spec = PlanSpec { variant, ..config.plan };
            let index = PlanIndex::build(map.clone(), rho.clone(), &spec, 0);
            for (s, g) in [(0, map.len() - 1), (3, 40), (17, 5), (8, 8), (2, map.len() + 3)] {
                assert_eq!(index.plan(s, g, 16), plan::plan(&map, &rho, s, g, &spec, 16), "{variant:?} {s} -> {g}");
            }
        }
    }
}
