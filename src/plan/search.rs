//! The searches over the member graph: Dijkstra's cost to go from the goal set (every member's
//! cheapest cost to a member of the goal set and its next member on the way, stopped early once
//! the start set is settled when only a plan is wanted), and A* to replan around struck hops,
//! guided by the cost to go computed without them (an exact lower bound, so replanning touches
//! few members).

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashSet};

use super::member_graph::MemberGraph;
use super::radix_heap::RadixHeap;
use crate::map::KernelMap;
use crate::metric::OrdF32;

impl MemberGraph {
    /// The cost of the cheapest chain from every member to a member of set `goal` (∞ where none),
    /// and each member's next member on it (u32::MAX at the goal or where none).
    pub(super) fn cost_to_go(&self, map: &KernelMap, goal: usize) -> (Vec<f32>, Vec<u32>) {
        let (dist, next, _) = self.cost_to_go_until(map, goal, None);
        (dist, next)
    }

    /// As [`MemberGraph::cost_to_go`], but with `until = Some(set)` it stops as soon as the
    /// cheapest member of that set is settled, and returns it: the costs and next members are
    /// then final for it and for every member of its chain (about half the work on average, which
    /// is what a goal waits for before its first command).
    pub(super) fn cost_to_go_until(
        &self,
        map: &KernelMap,
        goal: usize,
        until: Option<usize>,
    ) -> (Vec<f32>, Vec<u32>, Option<usize>) {
        let n = self.kernel.len();
        let mut dist = vec![f32::INFINITY; n];
        let mut next = vec![u32::MAX; n];
        let goal_members = map.set_offsets[goal]..map.set_offsets[goal + 1];
        dist[goal_members.clone()].fill(0.0);
        let mut heap = RadixHeap::default();
        for i in goal_members {
            heap.push(0.0, i as u32);
        }
        while let Some((d, u)) = heap.pop() {
            let u = u as usize;
            if d > dist[u] {
                continue;
            }
            if until == Some(self.kernel[u] as usize) {
                return (dist, next, Some(u));
            }
            for (v, cost) in self.hops(u) {
                let nd = d + cost;
                if nd < dist[v as usize] {
                    dist[v as usize] = nd;
                    next[v as usize] = u as u32;
                    heap.push(nd, v);
                }
            }
        }
        (dist, next, None)
    }

    /// The chain from `from` that follows `next` to the goal.
    pub(super) fn follow(from: usize, next: &[u32]) -> Vec<usize> {
        let mut chain = vec![from];
        while let Some(&at) = chain.last() {
            match next[at] {
                u32::MAX => break,
                v if chain.len() <= next.len() => chain.push(v as usize),
                _ => break,
            }
        }
        chain
    }

    /// The cheapest chain from member `from` to a member of set `goal` avoiding the hops in
    /// `banned`: A* guided by `to_go`, the cost to go computed without them (a lower bound).
    pub(super) fn replan(
        &self,
        from: usize,
        goal: usize,
        to_go: &[f32],
        banned: &HashSet<(u32, u32)>,
    ) -> Option<Vec<usize>> {
        let n = self.kernel.len();
        let mut g = vec![f32::INFINITY; n];
        let mut parent = vec![u32::MAX; n];
        let mut heap = BinaryHeap::new();
        g[from] = 0.0;
        heap.push(Reverse((OrdF32(to_go[from]), from as u32)));
        let mut end = None;
        while let Some(Reverse((OrdF32(f), u))) = heap.pop() {
            let u = u as usize;
            if f > g[u] + to_go[u] {
                continue;
            }
            if self.kernel[u] as usize == goal {
                end = Some(u);
                break;
            }
            for (v, cost) in self.hops(u) {
                let vi = v as usize;
                if !to_go[vi].is_finite() || banned.contains(&(u as u32, v)) {
                    continue;
                }
                let ng = g[u] + cost;
                if ng < g[vi] {
                    g[vi] = ng;
                    parent[vi] = u as u32;
                    heap.push(Reverse((OrdF32(ng + to_go[vi]), v)));
                }
            }
        }
        let mut chain = vec![end?];
        while let Some(&at) = chain.last() {
            match parent[at] {
                u32::MAX => break,
                p => chain.push(p as usize),
            }
        }
        chain.reverse();
        Some(chain)
    }
}
