//! The member graph of the member-path variant: every member linked to its
//! [`MEMBER_NEIGHBOURS`] nearest members under the learned [`MotorMetric`] (a k-d tree, the
//! queries split over the worker threads; the graph is made symmetric), each hop costing
//! `(h / h0)^6 + 10⁻³` with h² = weighted motor distance² + distance² between the two members'
//! target sensations and h0 = [`HOP_SCALE`] × the median distance between neighbouring members.
//! Many short hops are preferred to one long one, and a route's cost is dominated by its longest
//! hops.
//!
//! The graph also remembers, per hop, what executing it showed ([`HopExperience`]): a hop felt
//! wholly in contact costs [`FELT_HOP_FACTOR`] of its cost from then on, one that lost contact
//! is left out of the searches. The costs are atomics, so an [`Index`](super::Index) shared by
//! reference learns while it plans.

use std::sync::atomic::{AtomicU32, AtomicU8, Ordering};

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;

use super::learned_metric::{member_kernels, neighbours_wanted, MotorMetric};
use crate::map::{sensation_distance2, KernelMap};
use crate::motor::CHORDAL;
use crate::threads::{default_threads, for_each_chunk};

/// The most members of one kernel set the member graph of [`PlanVariant::MemberPath`](crate::config::PlanVariant::MemberPath) is built
/// on (spread by farthest-point selection in motor space; `pipeline::planning_map`).
pub const PLANNING_MEMBERS: usize = 256;

/// Neighbours of a member in the member graph of [`PlanVariant::MemberPath`](crate::config::PlanVariant::MemberPath).
pub const MEMBER_NEIGHBOURS: usize = 8;

/// h0, the hop length at which a hop costs 1 (a thousand times [`HOP_PENALTY`]), in units of
/// the median distance between neighbouring members; the cost grows as (h / h0)^6.
const HOP_SCALE: f32 = 0.8;
/// The cost of a hop of length zero: what one more hop costs.
const HOP_PENALTY: f32 = 1e-3;

/// The share of its cost a hop keeps once it was executed wholly in contact. Measured on the
/// reference cube at 10^7 samples after 400 practice moves (41 pairs, seed 7, practice goals of
/// a first draw): 0.5 keeps 98.4% of commands in contact, 0.25 99.0%, 0.1 99.7% but with moves
/// 80% longer (665 commands against 369 without experience) for the detours to hops already
/// felt.
pub const FELT_HOP_FACTOR: f32 = 0.25;
/// The most a hop costs (beyond 10⁵ h0 they are all alike: never taken while another way exists).
const MAX_HOP_COST: f64 = 1e30;

/// The symmetric k-NN graph of all members under the learned metric, with the hop cost on
/// every edge (see the module doc) and what executing each hop showed.
#[derive(Debug)]
pub(super) struct MemberGraph {
    pub(super) metric: MotorMetric,
    /// The kernel set of each member.
    pub(super) kernel: Vec<u32>,
    /// The neighbours each member was linked to (fewer than [`MEMBER_NEIGHBOURS`] on a small map).
    pub(super) k: usize,
    /// Edges of member i: `edges[offsets[i]..offsets[i + 1]]`, by neighbour.
    offsets: Vec<usize>,
    edges: Vec<Edge>,
    /// What executing each edge's hop showed, over every move executed with this graph
    /// (one entry per edge; see [`HopExperience`]).
    pub(super) experience: Vec<AtomicU8>,
}

/// An edge of the member graph: the neighbour and the hop's cost as experience made it (f32
/// bits: the cost, a quarter of it once felt, +∞ once lost), read by the searches in one pass.
#[derive(Debug)]
struct Edge {
    to: u32,
    cost: AtomicU32,
}

impl Edge {
    fn cost(&self) -> f32 {
        f32::from_bits(self.cost.load(Ordering::Relaxed))
    }
}

/// What the agent felt the last time it executed a hop of the member graph: its every command in
/// contact (the hop is cheaper from then on), or one of them out of contact (the hop is left out
/// of later plans: the world answers the same commands the same way).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub(super) enum HopExperience {
    Untried = 0,
    Felt = 1,
    Lost = 2,
}

/// A k-d tree over members' coordinates, in 12 dimensions or in 10 (one joint left out).
enum MemberTree {
    Full(ImmutableKdTree<f32, u32, CHORDAL, 32>),
    Reduced(ImmutableKdTree<f32, u32, { CHORDAL - 2 }, 32>),
}

impl MemberGraph {
    /// Learns the metric and links every member to its nearest ones; None below two members.
    pub(super) fn new(map: &KernelMap) -> Option<MemberGraph> {
        let n = map.members.len();
        if n < 2 {
            return None;
        }
        let metric = MotorMetric::learn(map);
        let kernel = member_kernels(map);
        let k = MEMBER_NEIGHBOURS.min(n - 1);
        let nearest = all_nearest(map, &metric, k);
        // Symmetric adjacency: i ~ j if either is among the other's k nearest.
        let mut degree = vec![0usize; n + 1];
        for (i, row) in nearest.chunks(k).enumerate() {
            for &j in row.iter().filter(|&&j| j != u32::MAX) {
                degree[i] += 1;
                degree[j as usize] += 1;
            }
        }
        let mut offsets = vec![0usize; n + 1];
        for i in 0..n {
            offsets[i + 1] = offsets[i] + degree[i];
        }
        let mut fill = offsets.clone();
        let mut edges = vec![(u32::MAX, 0f32); offsets[n]];
        for (i, row) in nearest.chunks(k).enumerate() {
            for &j in row.iter().filter(|&&j| j != u32::MAX) {
                edges[fill[i]] = (j, 0.0);
                fill[i] += 1;
                edges[fill[j as usize]] = (i as u32, 0.0);
                fill[j as usize] += 1;
            }
        }
        let mut graph =
            MemberGraph { metric, kernel, k, offsets: vec![0; n + 1], edges: Vec::new(), experience: Vec::new() };
        // Each member's neighbours once, by neighbour; then every hop's cost, on the threads.
        let mut hops: Vec<(u32, u32, f32)> = Vec::with_capacity(edges.len());
        for i in 0..n {
            let list = &mut edges[offsets[i]..offsets[i + 1]];
            list.sort_unstable_by_key(|e| e.0);
            let mut last = u32::MAX;
            for &(j, _) in list.iter() {
                if j != last {
                    hops.push((i as u32, j, 0.0));
                    last = j;
                }
            }
            graph.offsets[i + 1] = hops.len();
        }
        for_each_chunk("plan-hops", default_threads(), &mut hops, 4096, |_, chunk| {
            for (i, j, cost) in chunk.iter_mut() {
                *cost = graph.hop_cost(map, *i as usize, *j as usize);
            }
        });
        graph.edges = hops.iter().map(|&(_, to, cost)| Edge { to, cost: AtomicU32::new(cost.to_bits()) }).collect();
        graph.experience = (0..graph.edges.len()).map(|_| AtomicU8::new(HopExperience::Untried as u8)).collect();
        Some(graph)
    }

    #[cfg(test)]
    fn edges(&self, i: usize) -> Vec<(u32, f32)> {
        self.edges[self.offsets[i]..self.offsets[i + 1]].iter().map(|e| (e.to, e.cost())).collect()
    }

    /// The hops from member `i` with their cost as experience made it: a hop felt in contact
    /// costs [`FELT_HOP_FACTOR`] of its cost, one that lost contact is left out.
    pub(super) fn hops(&self, i: usize) -> impl Iterator<Item = (u32, f32)> + '_ {
        self.edges[self.offsets[i]..self.offsets[i + 1]]
            .iter()
            .map(|e| (e.to, e.cost()))
            .filter(|e| e.1 != f32::INFINITY)
    }

    /// Records what executing the hop between members `u` and `v` showed (both directions; a
    /// loss is never overwritten).
    pub(super) fn remember(&self, u: usize, v: usize, what: HopExperience) {
        for (a, b) in [(u, v), (v, u)] {
            let range = self.offsets[a]..self.offsets[a + 1];
            if let Ok(at) = self.edges[range.clone()].binary_search_by_key(&(b as u32), |e| e.to) {
                let (slot, edge) = (&self.experience[range.start + at], &self.edges[range.start + at]);
                let before = slot.load(Ordering::Relaxed);
                let cost = match (before, what) {
                    (x, _) if x == HopExperience::Lost as u8 => continue,
                    (_, HopExperience::Lost) => f32::INFINITY,
                    (x, HopExperience::Felt) if x == HopExperience::Untried as u8 => edge.cost() * FELT_HOP_FACTOR,
                    _ => continue,
                };
                slot.store(what as u8, Ordering::Relaxed);
                edge.cost.store(cost.to_bits(), Ordering::Relaxed);
            }
        }
    }

    /// Every hop executed so far, in both directions, with what it showed.
    pub(super) fn tried(&self) -> impl Iterator<Item = (usize, usize, HopExperience)> + '_ {
        (0..self.kernel.len()).flat_map(move |u| {
            (self.offsets[u]..self.offsets[u + 1]).filter_map(move |e| {
                match self.experience[e].load(Ordering::Relaxed) {
                    1 => Some((u, self.edges[e].to as usize, HopExperience::Felt)),
                    2 => Some((u, self.edges[e].to as usize, HopExperience::Lost)),
                    _ => None,
                }
            })
        })
    }

    /// The cost of the hop between members `u` and `v` (see the module doc).
    fn hop_cost(&self, map: &KernelMap, u: usize, v: usize) -> f32 {
        let motor = self.metric.distance(&map.members[u], &map.members[v]);
        let sensation2 = sensation_distance2(map.target(self.kernel[u] as usize), map.target(self.kernel[v] as usize));
        let scale = HOP_SCALE * self.metric.neighbour_distance;
        let h2 = ((motor * motor + sensation2) / (scale * scale)) as f64;
        // Capped so that a path of such hops still sums to a finite cost.
        (h2 * h2 * h2).min(MAX_HOP_COST) as f32 + HOP_PENALTY
    }
}

/// The `k` nearest other members of every member under `metric` (u32::MAX where fewer), row by
/// row, the rows split over the worker threads ([`default_threads`]). A joint whose weight is under a tenth of the
/// largest is left out of the search (the distances it would add are that small).
fn all_nearest(map: &KernelMap, metric: &MotorMetric, k: usize) -> Vec<u32> {
    let n = map.members.len();
    let (least, weakest) =
        metric.weights.iter().enumerate().fold((0, f32::INFINITY), |b, (p, &w)| if w < b.1 { (p, w) } else { b });
    let largest = metric.weights.iter().copied().fold(0f32, f32::max);
    let points: Vec<[f32; CHORDAL]> = map.members.iter().map(|q| metric.coords(q)).collect();
    let tree = if weakest < 0.1 * largest {
        let reduced: Vec<[f32; CHORDAL - 2]> = points.iter().map(|p| drop_joint(p, least)).collect();
        MemberTree::Reduced(ImmutableKdTree::new_from_slice(&reduced))
    } else {
        MemberTree::Full(ImmutableKdTree::new_from_slice(&points))
    };
    let mut out = vec![u32::MAX; n * k];
    let query = |i: usize, row: &mut [u32]| {
        let found = match &tree {
            MemberTree::Full(t) => t.nearest_n::<SquaredEuclidean>(&points[i], neighbours_wanted(k + 1)),
            MemberTree::Reduced(t) => {
                t.nearest_n::<SquaredEuclidean>(&drop_joint(&points[i], least), neighbours_wanted(k + 1))
            }
        };
        for (slot, nb) in row.iter_mut().zip(found.iter().filter(|nb| nb.item as usize != i)) {
            *slot = nb.item;
        }
    };
    for_each_chunk("plan-neighbours", default_threads(), &mut out, k, query);
    out
}

/// The coordinates without joint `p`'s two.
fn drop_joint(point: &[f32; CHORDAL], p: usize) -> [f32; CHORDAL - 2] {
    let mut out = [0f32; CHORDAL - 2];
    let mut at = 0;
    for (d, &x) in point.iter().enumerate() {
        if d / 2 != p {
            out[at] = x;
            at += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::fixtures::chain_map;

    #[test]
    fn two_short_hops_cost_less_than_one_long() {
        let map = chain_map();
        let graph = MemberGraph::new(&map).unwrap();
        // Members 0, 3, 6: the first members of sets 0, 1, 2, evenly spaced along q1.
        let (long, short) = (graph.hop_cost(&map, 0, 6), graph.hop_cost(&map, 0, 3) + graph.hop_cost(&map, 3, 6));
        assert!(long > short, "{long} vs {short}");
        assert_eq!(graph.hop_cost(&map, 0, 0), HOP_PENALTY);
        // The graph is symmetric.
        for i in 0..map.members.len() {
            for (j, c) in graph.edges(i) {
                assert!(graph.edges(j as usize).iter().any(|&(back, cb)| back as usize == i && cb == c));
            }
        }
    }

    #[test]
    fn a_felt_hop_gets_cheaper_and_a_lost_one_is_left_out_for_good() {
        let map = chain_map();
        let graph = MemberGraph::new(&map).unwrap();
        let cost = |u: usize, v: usize| graph.hops(u).find(|e| e.0 as usize == v).map(|e| e.1);
        let (u, v) = (0, graph.edges(0)[0].0 as usize);
        let w = graph.edges(0)[1].0 as usize;
        let (before, other) = (cost(u, v).unwrap(), cost(u, w).unwrap());
        graph.remember(u, v, HopExperience::Felt);
        assert_eq!((cost(u, v), cost(v, u)), (Some(before * FELT_HOP_FACTOR), Some(before * FELT_HOP_FACTOR)));
        // Felt again: no cheaper.
        graph.remember(v, u, HopExperience::Felt);
        assert_eq!(cost(u, v), Some(before * FELT_HOP_FACTOR));
        graph.remember(u, v, HopExperience::Lost);
        assert_eq!((cost(u, v), cost(v, u)), (None, None));
        // A loss is never overwritten, and the other hops keep their cost.
        graph.remember(u, v, HopExperience::Felt);
        assert_eq!(cost(u, v), None);
        assert_eq!(cost(u, w), Some(other));
        assert_eq!(
            graph.experience.iter().filter(|x| x.load(Ordering::Relaxed) == HopExperience::Lost as u8).count(),
            2
        );
    }
}
