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

use std::borrow::Cow;
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashSet};
use std::num::NonZero;
use std::sync::atomic::{AtomicU32, AtomicU8, Ordering};

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::config::{PlanSpec, PlanVariant};
use crate::map::{sensation_distance2, KernelMap};
use crate::metric::{OrdF32, SquareMatrix};
use crate::motor::{motor_distance, wrap_angle, Motor, CHORDAL, JOINTS};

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

/// Adjacency lists: (neighbour, edge weight) for each node.
type Adjacency = Vec<Vec<(u32, f32)>>;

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

/// A member's configuration as a command.
pub(crate) fn to_f64(q: &[f32; JOINTS]) -> Motor {
    q.map(|v| v as f64)
}

/// The motor distance (chordal, unweighted) between two commands.
pub(crate) fn distance(a: &Motor, b: &Motor) -> f64 {
    motor_distance(&a.map(|v| v as f32), &b.map(|v| v as f32)) as f64
}

/// The largest motor distance between two successive commands.
fn largest_jump(commands: &[Command]) -> f64 {
    commands.windows(2).map(|w| distance(&w[0].q, &w[1].q)).fold(0.0, f64::max)
}

/// `count` configurations strictly after `from` up to and including `to`, on the shortest angular way.
pub(crate) fn interpolate(from: &Motor, to: &Motor, count: usize, kernel: usize, out: &mut Vec<Command>) {
    let steps = count + 1;
    out.extend((1..=steps).map(|s| Command { q: interpolated(from, to, s, steps), kernel }));
}

/// Configuration `s` of `steps` on the shortest angular way from `from` to `to` (`to` itself at
/// `s = steps`).
fn interpolated(from: &Motor, to: &Motor, s: usize, steps: usize) -> Motor {
    if s >= steps {
        return *to;
    }
    let t = s as f64 / steps as f64;
    std::array::from_fn(|p| wrap_angle(from[p] + t * wrap_angle(to[p] - from[p])))
}

/// The member of `set` closest to `to` in motor space (`to` itself if the set is empty).
pub(crate) fn closest_member(map: &KernelMap, set: usize, to: &Motor) -> Motor {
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
pub(crate) fn k_candidates(max_k: usize) -> Vec<usize> {
    let mut ks: Vec<usize> = [2, 3, 4, 6, 8, 10, 12, 16, 24, 32].into_iter().filter(|&k| k <= max_k).collect();
    if !ks.contains(&max_k) {
        ks.push(max_k);
    }
    ks
}

/// The most members of one kernel set the member graph of [`PlanVariant::MemberPath`] is built
/// on (spread by farthest-point selection in motor space; `pipeline::planning_map`).
pub const PLANNING_MEMBERS: usize = 256;

/// Neighbours of a member in the member graph of [`PlanVariant::MemberPath`].
pub const MEMBER_NEIGHBOURS: usize = 8;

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

/// Places (members spread over the map) where [`MotorMetric::learn`] fits a local model.
const LEARN_SAMPLES: usize = 256;
/// Members each local model is fitted on.
const LEARN_NEIGHBOURS: usize = 16;
/// Rounds of the fit: each finds the neighbours under the weights of the previous one.
const LEARN_ROUNDS: usize = 3;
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

/// Squared chordal difference of each joint, `2 − 2 cos(a_p − b_p)`.
fn joint_chordal2(a: &[f32; JOINTS], b: &[f32; JOINTS]) -> [f64; JOINTS] {
    std::array::from_fn(|p| 2.0 - 2.0 * ((a[p] - b[p]) as f64).cos())
}

/// The kernel set of every member.
fn member_kernels(map: &KernelMap) -> Vec<u32> {
    let mut kernel = vec![0u32; map.members.len()];
    for s in 0..map.len() {
        kernel[map.set_offsets[s]..map.set_offsets[s + 1]].fill(s as u32);
    }
    kernel
}

fn neighbours_wanted(k: usize) -> NonZero<usize> {
    NonZero::new(k).unwrap_or(NonZero::<usize>::MIN)
}

/// The motor metric the member-path variant plans with, learned from the map:
/// `d² = Σ_p w_p² (2 − 2 cos Δq_p)` with per-joint weights w_p, and the typical distance between
/// neighbouring members under it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorMetric {
    /// w_p: how far the touch moves (sensation distance) per radian of joint p alone.
    pub weights: [f32; JOINTS],
    /// The median distance from a member to its nearest other member under `weights`.
    pub neighbour_distance: f32,
}

impl MotorMetric {
    /// Every joint alike, unit neighbour distance: what is used when the map is too small to learn from.
    pub fn uniform() -> MotorMetric {
        MotorMetric { weights: [1.0; JOINTS], neighbour_distance: 1.0 }
    }

    /// The coordinates in R^12 whose Euclidean distance is this metric: (w_p cos q_p, w_p sin q_p).
    pub fn coords(&self, q: &[f32; JOINTS]) -> [f32; CHORDAL] {
        let mut out = [0f32; CHORDAL];
        for p in 0..JOINTS {
            let (s, c) = q[p].sin_cos();
            out[2 * p] = self.weights[p] * c;
            out[2 * p + 1] = self.weights[p] * s;
        }
        out
    }

    /// The distance between two configurations under this metric.
    pub fn distance(&self, a: &[f32; JOINTS], b: &[f32; JOINTS]) -> f32 {
        let d = joint_chordal2(a, b);
        (0..JOINTS).map(|p| (self.weights[p] as f64).powi(2) * d[p]).sum::<f64>().sqrt() as f32
    }

    /// Learns the weights from the map alone: members are configurations, their kernel sets'
    /// targets are (within δ/2) their sensations. Around members spread over the map, a local
    /// linear model `Δs ≈ J Δq` is fitted by least squares (ridge 1%) on the member's nearest
    /// members; w_p² is the mean over those places of |J e_p|², how much the touch changes when
    /// joint p alone moves. The neighbours are found again under the new weights, for a few rounds
    /// (the neighbourhoods shrink along the joints that matter).
    pub fn learn(map: &KernelMap) -> MotorMetric {
        let n = map.members.len();
        let mut metric = MotorMetric::uniform();
        if n < 3 {
            return metric;
        }
        let kernel = member_kernels(map);
        let samples: Vec<usize> = (0..LEARN_SAMPLES.min(n)).map(|s| s * n / LEARN_SAMPLES.min(n)).collect();
        for round in 0..=LEARN_ROUNDS {
            let points: Vec<[f32; CHORDAL]> = map.members.iter().map(|q| metric.coords(q)).collect();
            let tree: ImmutableKdTree<f32, u32, CHORDAL, 32> = ImmutableKdTree::new_from_slice(&points);
            let mut nearest = Vec::with_capacity(samples.len());
            let mut sensitivity = [0f64; JOINTS];
            let mut places = 0usize;
            for &i in &samples {
                let found = tree.nearest_n::<SquaredEuclidean>(&points[i], neighbours_wanted(LEARN_NEIGHBOURS + 1));
                let others: Vec<usize> =
                    found.iter().map(|nb| nb.item as usize).filter(|&j| j != i).take(LEARN_NEIGHBOURS).collect();
                if let Some(&j) = others.first() {
                    nearest.push(metric.distance(&map.members[i], &map.members[j]));
                }
                if round < LEARN_ROUNDS {
                    if let Some(columns) = local_sensitivity(map, &kernel, i, &others) {
                        for p in 0..JOINTS {
                            sensitivity[p] += columns[p];
                        }
                        places += 1;
                    }
                }
            }
            nearest.retain(|d| *d > 0.0 && d.is_finite());
            nearest.sort_unstable_by(f32::total_cmp);
            if let Some(&median) = nearest.get(nearest.len() / 2) {
                metric.neighbour_distance = median;
            }
            let largest = sensitivity.iter().copied().fold(0f64, f64::max);
            // The last round only measures the neighbour distance under the final weights.
            if round == LEARN_ROUNDS || places == 0 || !(largest > 0.0 && largest.is_finite()) {
                break;
            }
            metric.weights = sensitivity.map(|v| (v.max(largest * 1e-4) / places as f64).sqrt() as f32);
        }
        metric
    }
}

/// |J e_p|² for each joint p of the local linear model `s_j − s_i ≈ J (q_j − q_i)` fitted on the
/// members `others` around member `i` (targets standing for sensations), or None if singular.
fn local_sensitivity(map: &KernelMap, kernel: &[u32], i: usize, others: &[usize]) -> Option<[f64; JOINTS]> {
    if others.len() < JOINTS {
        return None;
    }
    let mut xtx = [[0f64; JOINTS]; JOINTS];
    let mut xty = vec![[0f64; JOINTS]; map.fields];
    let si = map.target(kernel[i] as usize);
    for &j in others {
        let dq: [f64; JOINTS] = std::array::from_fn(|p| wrap_angle((map.members[j][p] - map.members[i][p]) as f64));
        for a in 0..JOINTS {
            for b in 0..JOINTS {
                xtx[a][b] += dq[a] * dq[b];
            }
        }
        for (row, (&sj, &s0)) in xty.iter_mut().zip(map.target(kernel[j] as usize).iter().zip(si)) {
            let ds = (sj - s0) as f64;
            for a in 0..JOINTS {
                row[a] += dq[a] * ds;
            }
        }
    }
    // Ridge: 1% of the mean spread of the joints. It keeps a joint the neighbourhood hardly
    // varies from taking a large weight on little evidence (and defines one that never moves).
    let ridge = 1e-2 * (0..JOINTS).map(|p| xtx[p][p]).sum::<f64>() / JOINTS as f64;
    for (p, row) in xtx.iter_mut().enumerate() {
        row[p] += ridge;
    }
    let mut columns = [0f64; JOINTS];
    for row in &xty {
        let j_row = solve_linear(xtx, *row)?;
        for p in 0..JOINTS {
            columns[p] += j_row[p] * j_row[p];
        }
    }
    Some(columns)
}

/// Solves `m x = rhs` by Gaussian elimination with partial pivoting; None if singular.
fn solve_linear<const N: usize>(mut m: [[f64; N]; N], mut rhs: [f64; N]) -> Option<[f64; N]> {
    let scale = m.iter().flatten().fold(0f64, |a, &v| a.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    for c in 0..N {
        let pivot = (c..N).max_by(|&a, &b| m[a][c].abs().total_cmp(&m[b][c].abs()))?;
        if m[pivot][c].abs() <= scale * 1e-12 {
            return None;
        }
        m.swap(c, pivot);
        rhs.swap(c, pivot);
        let (pivot_row, pivot_rhs) = (m[c], rhs[c]);
        for r in (0..N).filter(|&r| r != c) {
            let f = m[r][c] / pivot_row[c];
            for (x, &p) in m[r][c..].iter_mut().zip(&pivot_row[c..]) {
                *x -= f * p;
            }
            rhs[r] -= f * pivot_rhs;
        }
    }
    let x: [f64; N] = std::array::from_fn(|c| rhs[c] / m[c][c]);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The symmetric k-NN graph of all members under the learned metric, with the hop cost on
/// every edge (see the module doc).
#[derive(Debug)]
struct MemberGraph {
    metric: MotorMetric,
    /// The kernel set of each member.
    kernel: Vec<u32>,
    k: usize,
    /// Edges of member i: `edges[offsets[i]..offsets[i + 1]]`, by neighbour.
    offsets: Vec<usize>,
    edges: Vec<Edge>,
    /// What executing each edge's hop showed, over every move executed with this graph
    /// (one entry per edge; see [`HopExperience`]).
    experience: Vec<AtomicU8>,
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
enum HopExperience {
    Untried = 0,
    Felt = 1,
    Lost = 2,
}

/// A monotone priority queue for Dijkstra's costs (a radix heap, Ahuja, Mehlhorn, Orlin & Tarjan
/// 1990): the bit patterns of non-negative finite f32 order as their values, and Dijkstra never
/// pushes a key below the last one popped, so entries sit in 33 buckets by the highest bit in
/// which they differ from it; a pop empties the lowest non-empty bucket into lower ones. Against
/// `BinaryHeap`, whose pops were 39% of a practice run's time, it touches each entry O(32) times
/// at most, in sequential memory. Entries of equal cost leave in no particular order.
#[derive(Debug)]
struct RadixHeap {
    last: u32,
    len: usize,
    buckets: [Vec<(u32, u32)>; 33],
}

impl Default for RadixHeap {
    fn default() -> RadixHeap {
        RadixHeap { last: 0, len: 0, buckets: std::array::from_fn(|_| Vec::new()) }
    }
}

impl RadixHeap {
    fn bucket(&self, key: u32) -> usize {
        (u32::BITS - (key ^ self.last).leading_zeros()) as usize
    }

    /// Pushes `item` at `cost` (≥ 0, and not below the cost last popped).
    fn push(&mut self, cost: f32, item: u32) {
        debug_assert!(cost >= 0.0 && cost.to_bits() >= self.last, "radix heap: {cost} pushed below the last pop");
        let key = cost.to_bits().max(self.last);
        let b = self.bucket(key);
        self.buckets[b].push((key, item));
        self.len += 1;
    }

    /// The entry of least cost, or None when empty.
    fn pop(&mut self) -> Option<(f32, u32)> {
        if self.len == 0 {
            return None;
        }
        if self.buckets[0].is_empty() {
            let i = (1..self.buckets.len()).find(|&i| !self.buckets[i].is_empty())?;
            let mut moved = std::mem::take(&mut self.buckets[i]);
            self.last = moved.iter().map(|e| e.0).min()?;
            for &e in &moved {
                let b = self.bucket(e.0);
                self.buckets[b].push(e);
            }
            // Every entry went to a lower bucket: keep the allocation.
            moved.clear();
            self.buckets[i] = moved;
        }
        self.len -= 1;
        self.buckets[0].pop().map(|(key, item)| (f32::from_bits(key), item))
    }
}

/// A k-d tree over members' coordinates, in 12 dimensions or in 10 (one joint left out).
enum MemberTree {
    Full(ImmutableKdTree<f32, u32, CHORDAL, 32>),
    Reduced(ImmutableKdTree<f32, u32, { CHORDAL - 2 }, 32>),
}

impl MemberGraph {
    fn new(map: &KernelMap) -> Option<MemberGraph> {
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
        let mut graph = MemberGraph {
            metric,
            kernel,
            k,
            offsets: vec![0; n + 1],
            edges: Vec::with_capacity(edges.len()),
            experience: Vec::new(),
        };
        for i in 0..n {
            let list = &mut edges[offsets[i]..offsets[i + 1]];
            list.sort_unstable_by_key(|e| e.0);
            let mut last = u32::MAX;
            for &(j, _) in list.iter() {
                if j != last {
                    let cost = graph.hop_cost(map, i, j as usize);
                    graph.edges.push(Edge { to: j, cost: AtomicU32::new(cost.to_bits()) });
                    last = j;
                }
            }
            graph.offsets[i + 1] = graph.edges.len();
        }
        graph.experience = (0..graph.edges.len()).map(|_| AtomicU8::new(HopExperience::Untried as u8)).collect();
        Some(graph)
    }

    #[cfg(test)]
    fn edges(&self, i: usize) -> Vec<(u32, f32)> {
        self.edges[self.offsets[i]..self.offsets[i + 1]].iter().map(|e| (e.to, e.cost())).collect()
    }

    /// The hops from member `i` with their cost as experience made it: a hop felt in contact
    /// costs [`FELT_HOP_FACTOR`] of its cost, one that lost contact is left out.
    fn hops(&self, i: usize) -> impl Iterator<Item = (u32, f32)> + '_ {
        self.edges[self.offsets[i]..self.offsets[i + 1]]
            .iter()
            .map(|e| (e.to, e.cost()))
            .filter(|e| e.1 != f32::INFINITY)
    }

    /// Records what executing the hop between members `u` and `v` showed (both directions; a
    /// loss is never overwritten).
    fn remember(&self, u: usize, v: usize, what: HopExperience) {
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

    /// The cost of the hop between members `u` and `v` (see the module doc).
    fn hop_cost(&self, map: &KernelMap, u: usize, v: usize) -> f32 {
        let motor = self.metric.distance(&map.members[u], &map.members[v]);
        let sensation2 = sensation_distance2(map.target(self.kernel[u] as usize), map.target(self.kernel[v] as usize));
        let scale = HOP_SCALE * self.metric.neighbour_distance;
        let h2 = ((motor * motor + sensation2) / (scale * scale)) as f64;
        // Capped so that a path of such hops still sums to a finite cost.
        (h2 * h2 * h2).min(MAX_HOP_COST) as f32 + HOP_PENALTY
    }

    /// The cost of the cheapest chain from every member to a member of set `goal` (∞ where none),
    /// and each member's next member on it (u32::MAX at the goal or where none).
    fn cost_to_go(&self, map: &KernelMap, goal: usize) -> (Vec<f32>, Vec<u32>) {
        let (dist, next, _) = self.cost_to_go_until(map, goal, None);
        (dist, next)
    }

    /// As [`MemberGraph::cost_to_go`], but with `until = Some(set)` it stops as soon as the
    /// cheapest member of that set is settled, and returns it: the costs and next members are
    /// then final for it and for every member of its chain (about half the work on average, which
    /// is what a goal waits for before its first command).
    fn cost_to_go_until(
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
    fn follow(from: usize, next: &[u32]) -> Vec<usize> {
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
    fn replan(&self, from: usize, goal: usize, to_go: &[f32], banned: &HashSet<(u32, u32)>) -> Option<Vec<usize>> {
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

/// The `k` nearest other members of every member under `metric` (u32::MAX where fewer), row by
/// row, the rows split over the available cores. A joint whose weight is under a tenth of the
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
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get());
    crate::metric::parallel_rows(k, threads, &mut out, query);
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

    fn published(&self, start: usize, goal: usize, starts: usize) -> Result<Plan, PlanError> {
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

    fn route_rho(&self, route: &[usize]) -> f64 {
        route.windows(2).map(|w| self.rho.get(w[0], w[1]) as f64).sum()
    }

    /// The plan of a chain of members: I configurations interpolated between successive ones.
    fn chain_plan(&self, graph: &MemberGraph, chain: &[usize]) -> Plan {
        let map = &*self.map;
        let motor = |i: usize| to_f64(&map.members[i]);
        let kernel = |i: usize| graph.kernel[i] as usize;
        let mut commands = Vec::with_capacity(1 + chain.len().saturating_sub(1) * (self.spec.interpolation + 1));
        let mut route = Vec::new();
        if let Some(&first) = chain.first() {
            commands.push(Command { q: motor(first), kernel: kernel(first) });
            route.push(kernel(first));
        }
        let mut max_set_jump = 0f64;
        for w in chain.windows(2) {
            max_set_jump = max_set_jump.max(distance(&motor(w[0]), &motor(w[1])));
            interpolate(&motor(w[0]), &motor(w[1]), self.spec.interpolation, kernel(w[1]), &mut commands);
            if route.last() != Some(&kernel(w[1])) {
                route.push(kernel(w[1]));
            }
        }
        let route_rho = self.route_rho(&route);
        let max_jump = largest_jump(&commands);
        Plan { route, route_rho, neighbors: graph.k, commands, max_jump, max_set_jump }
    }

    /// The members a member-path plan of this index goes through, or None if `plan` is not one.
    fn chain_of(&self, plan: &Plan) -> Option<Vec<usize>> {
        let stride = self.spec.interpolation + 1;
        if plan.commands.is_empty() || !(plan.commands.len() - 1).is_multiple_of(stride) {
            return None;
        }
        let map = &*self.map;
        plan.commands
            .iter()
            .step_by(stride)
            .map(|c| {
                let set = c.kernel;
                (set < map.len()).then_some(())?;
                let offset = map.set_offsets[set];
                map.set(set).iter().position(|m| to_f64(m) == c.q).map(|i| offset + i)
            })
            .collect()
    }

    /// The member graph, when this index remembers what its hops showed (member-path variant with
    /// `plan.remember_hops`).
    fn memory(&self) -> Option<&MemberGraph> {
        self.members.as_ref().filter(|_| self.spec.variant == PlanVariant::MemberPath && self.spec.remember_hops)
    }

    /// Practice ("goal babbling"): `moves` moves between kernel sets drawn at random (a
    /// xoshiro256++ stream from `seed`), each planned and executed closed loop in `world` as
    /// [`Index::plan`] and [`Index::execute`] do, so that what their hops showed is remembered
    /// for the moves that follow (`plan.remember_hops`). Member-path only (nothing is done for
    /// the published variant or without `remember_hops`). The agent picks the goals from its own
    /// map; nothing but its commands and sensations is involved.
    pub fn practice(&self, moves: usize, seed: u64, world: &mut dyn World) -> Practice {
        let mut out = Practice::default();
        let Some(graph) = self.memory() else {
            return out;
        };
        let map = &*self.map;
        let usable: Vec<usize> = (0..map.len()).filter(|&i| map.set_size(i) > 0).collect();
        if usable.len() < 2 {
            return out;
        }
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        while out.moves < moves {
            let (start, goal) = (usable[rng.random_range(0..usable.len())], usable[rng.random_range(0..usable.len())]);
            if start == goal {
                continue;
            }
            out.moves += 1;
            let Ok(planned) = self.plan(start, goal, 1) else { continue };
            let run = self.execute(&planned, goal, world);
            out.commands += run.execution.contact.len();
            out.out_of_contact += run.execution.contact.iter().filter(|&&c| !c).count();
            out.reached += run.execution.reached as usize;
        }
        for seen in &graph.experience {
            match seen.load(Ordering::Relaxed) {
                x if x == HopExperience::Felt as u8 => out.hops_felt += 1,
                x if x == HopExperience::Lost as u8 => out.hops_lost += 1,
                _ => {}
            }
        }
        // Each hop is stored in both directions.
        out.hops_felt /= 2;
        out.hops_lost /= 2;
        out
    }

    /// Records what an open-loop execution of `plan` (a member-path plan of this index) showed:
    /// each hop whose commands all came back in contact as felt, each with one that did not as
    /// lost (`contact`: one flag per command of `plan`). Returns the hops recorded (0 for a plan
    /// this index did not make, the published variant, or without `plan.remember_hops`). The
    /// planner process, which executes open loop, learns this way from the body's answers.
    pub fn remember_open_loop(&self, plan: &Plan, contact: &[bool]) -> usize {
        let Some(graph) = self.memory() else {
            return 0;
        };
        let Some(chain) = self.chain_of(plan) else { return 0 };
        if contact.len() != plan.commands.len() {
            return 0;
        }
        let stride = self.spec.interpolation + 1;
        let mut recorded = 0;
        for (h, w) in chain.windows(2).enumerate() {
            let felt = contact[1 + h * stride..1 + (h + 1) * stride].iter().all(|&c| c);
            graph.remember(w[0], w[1], if felt { HopExperience::Felt } else { HopExperience::Lost });
            recorded += 1;
        }
        recorded
    }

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
        'route: while hop + 1 < chain.len() {
            let (from, to) = (chain[hop], chain[hop + 1]);
            max_set_jump = max_set_jump.max(distance(&motor(from), &motor(to)));
            let mut lost = false;
            for s in 1..=steps {
                let contact = observer
                    .send(world, Command { q: interpolated(&motor(from), &motor(to), s, steps), kernel: kernel(to) });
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
        if self.spec.remember_hops {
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
        Monitored { executed, execution: observer.finish(), recoveries, retreat_commands }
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
}

/// What [`Index::practice`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Practice {
    pub moves: usize,
    /// Commands sent over all the practice moves.
    pub commands: usize,
    pub out_of_contact: usize,
    /// Practice moves that ended within δ/2 of their goal's sensation.
    pub reached: usize,
    /// Hops of the member graph known, after practice, to keep contact / to lose it.
    pub hops_felt: usize,
    pub hops_lost: usize,
}

/// Sends commands and keeps what came back.
struct Observer<'m> {
    map: &'m KernelMap,
    /// None if the goal is not a kernel set of the map (then nothing is ever reached).
    goal_sensation: Option<&'m [f32]>,
    commands: Vec<Command>,
    execution: Execution,
}

impl<'m> Observer<'m> {
    fn new(map: &'m KernelMap, goal: usize) -> Observer<'m> {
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
    fn send(&mut self, world: &mut dyn World, c: Command) -> bool {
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

    fn finish(mut self) -> Execution {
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

    /// A chain of 6 sets along q1, 3 members each (q2 varies inside a set).
    fn chain_map() -> KernelMap {
        let sets: Vec<Vec<[f32; JOINTS]>> =
            (0..6).map(|i| (0..3).map(|m| [i as f32 * 0.2, m as f32 * 0.05, 0.0, 0.0, 0.0, 0.0]).collect()).collect();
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

    fn spec(variant: PlanVariant, interpolation: usize) -> PlanSpec {
        PlanSpec { neighbors: 2, interpolation, variant, remember_hops: false, practice_moves: 0 }
    }

    /// [`spec`] with `remember_hops` on.
    fn remembering(variant: PlanVariant) -> PlanSpec {
        PlanSpec { remember_hops: true, ..spec(variant, 3) }
    }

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
    fn the_radix_heap_pops_in_cost_order() {
        let mut heap = RadixHeap::default();
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut popped = Vec::new();
        let mut last = 0f32;
        // Dijkstra-like: every push at or above the last pop.
        for round in 0..2000u32 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let cost = last + (state >> 40) as f32 * 1e-4;
            heap.push(cost, round);
            if round % 3 == 2 {
                let (c, _) = heap.pop().unwrap();
                assert!(c >= last, "{c} popped after {last}");
                last = c;
                popped.push(c);
            }
        }
        while let Some((c, _)) = heap.pop() {
            assert!(c >= last);
            last = c;
            popped.push(c);
        }
        assert_eq!(popped.len(), 2000);
        assert!(heap.pop().is_none());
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
        for variant in [PlanVariant::Published, PlanVariant::MemberPath] {
            assert_eq!(plan(&map, &rho, 0, 9, &spec(variant, 1), 1), Err(PlanError::BadSet(9)));
            assert_eq!(Index::new(&map, &rho, &spec(variant, 1)).plan(7, 0, 1), Err(PlanError::BadSet(7)));
        }
    }

    #[test]
    fn an_index_plans_as_plan_does_and_can_own_its_map() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        for variant in [PlanVariant::Published, PlanVariant::MemberPath] {
            let owned = Index::owned(map.clone(), rho.clone(), &spec(variant, 3));
            for (s, g) in [(0, 5), (5, 0), (2, 2), (1, 4)] {
                assert_eq!(owned.plan(s, g, 3), plan(&map, &rho, s, g, &spec(variant, 3), 3), "{variant:?} {s} -> {g}");
            }
        }
        // Start and goal in one set: a single command, a member of it.
        let p = plan(&map, &rho, 2, 2, &spec(PlanVariant::MemberPath, 3), 3).unwrap();
        assert_eq!((p.commands.len(), p.route.clone()), (1, vec![2]));
    }

    /// Members with random joints; the sensation depends on q1 and q2 only.
    fn two_joint_map(n: usize) -> KernelMap {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut sets = Vec::new();
        let mut targets = Vec::new();
        for _ in 0..n {
            let q: [f32; JOINTS] = std::array::from_fn(|p| {
                if p < 2 {
                    (uniform() - 0.5) as f32
                } else {
                    ((uniform() * 2.0 - 1.0) * std::f64::consts::PI) as f32
                }
            });
            targets.extend([2.0 * q[0], q[1], 0.5 * (q[0] + q[1])]);
            sets.push(vec![q]);
        }
        KernelMap::from_sets(3, 0.01, targets, sets.iter().map(|s| s[0]).collect(), &sets)
    }

    #[test]
    fn the_learned_metric_ignores_joints_the_touch_does_not_depend_on() {
        let metric = MotorMetric::learn(&two_joint_map(600));
        let w = metric.weights;
        let relevant = w[0].min(w[1]);
        assert!(w[2..].iter().all(|&x| x < 0.15 * relevant), "{w:?}");
        // |∂s/∂q1| = √(4 + 0.25) > |∂s/∂q2| = √(1 + 0.25).
        assert!(w[0] > 1.2 * w[1], "{w:?}");
        assert!(metric.neighbour_distance > 0.0 && metric.neighbour_distance.is_finite());
        // Too small a map to learn from: every joint alike.
        assert_eq!(MotorMetric::learn(&two_joint_map(2)), MotorMetric::uniform());
    }

    #[test]
    fn two_short_hops_cost_less_than_one_long() {
        let map = chain_map();
        let graph = MemberGraph::new(&map).unwrap();
        // Members 0, 3, 6: the first members of sets 0, 1, 2, evenly spaced along q1.
        let (long, short) = (graph.hop_cost(&map, 0, 6), graph.hop_cost(&map, 0, 3) + graph.hop_cost(&map, 3, 6));
        assert!(long > short, "{long} vs {short}");
        assert!(graph.hop_cost(&map, 0, 0) >= HOP_PENALTY);
        // The graph is symmetric.
        for i in 0..map.members.len() {
            for (j, c) in graph.edges(i) {
                assert!(graph.edges(j as usize).iter().any(|&(back, cb)| back as usize == i && cb == c));
            }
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

    /// `Line`, except that between q1 = 0.45 and 0.55 contact holds only for q2 ≥ 0.08: of the
    /// hops from set 2 to set 3, only those between their third members (q2 = 0.1) keep it.
    struct Ridge;
    impl World for Ridge {
        fn execute(&mut self, q: &Motor) -> Vec<f32> {
            if q[0] > 0.45 && q[0] < 0.55 && q[1] < 0.08 {
                return vec![0.0, 0.0];
            }
            Line.execute(q)
        }
    }

    fn out_of_contact(run: &Monitored) -> usize {
        run.execution.contact.iter().filter(|&&c| !c).count()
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
    fn open_loop_answers_are_remembered_too() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        let index = Index::new(&map, &rho, &remembering(PlanVariant::MemberPath));
        let first = index.plan(0, 5, 1).unwrap();
        let ex = execute(&first, &map, 5, &mut Ridge);
        assert!(ex.contact.iter().any(|&c| !c), "the first plan should meet the ridge");
        // Answers that do not match the plan are not recorded, nor by an index that forgets.
        assert_eq!(index.remember_open_loop(&first, &ex.contact[1..]), 0);
        assert_eq!(
            Index::new(&map, &rho, &spec(PlanVariant::MemberPath, 3)).remember_open_loop(&first, &ex.contact),
            0
        );
        // Goal after goal, open loop: no plan goes over a hop already lost, and the planner ends
        // up on the one way over the ridge that keeps contact.
        let hops = |p: &Plan| index.chain_of(p).unwrap().windows(2).map(|w| (w[0], w[1])).collect::<Vec<_>>();
        let mut lost: Vec<(usize, usize)> = Vec::new();
        let (mut p, mut ex) = (first, ex);
        for _ in 0..12 {
            assert_eq!(index.remember_open_loop(&p, &ex.contact), hops(&p).len());
            for (h, &(u, v)) in hops(&p).iter().enumerate() {
                if ex.contact[1 + h * 4..1 + (h + 1) * 4].iter().any(|&c| !c) {
                    lost.extend([(u, v), (v, u)]);
                }
            }
            p = index.plan(0, 5, 1).unwrap();
            assert!(hops(&p).iter().all(|h| !lost.contains(h)), "a lost hop planned again");
            ex = execute(&p, &map, 5, &mut Ridge);
            if ex.contact.iter().all(|&c| c) {
                break;
            }
        }
        assert!(ex.contact.iter().all(|&c| c) && ex.reached);
    }

    #[test]
    fn practice_is_seeded_and_remembers_what_it_felt() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        let practised = |seed: u64| {
            let index = Index::new(&map, &rho, &remembering(PlanVariant::MemberPath));
            let practice = index.practice(12, seed, &mut Ridge);
            let after = index.execute(&index.plan(0, 5, 1).unwrap(), 5, &mut Ridge);
            (practice, after)
        };
        let (practice, after) = practised(3);
        assert_eq!(practice.moves, 12);
        assert!(practice.commands > 0 && practice.hops_felt > 0);
        assert!(practice.reached <= practice.moves);
        assert_eq!(practised(3), (practice, after.clone()));
        // Nothing is practised without memory, nor for the published variant.
        for spec in [spec(PlanVariant::MemberPath, 3), remembering(PlanVariant::Published)] {
            assert_eq!(Index::new(&map, &rho, &spec).practice(12, 3, &mut Ridge), Practice::default());
        }
        if practice.hops_lost > 0 {
            assert_eq!(out_of_contact(&after), 0);
        }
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
        }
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

    #[test]
    fn linear_solves() {
        assert_eq!(
            solve_linear([[2.0, 1.0], [1.0, 3.0]], [3.0, 5.0]).map(|x| x.map(|v| (v * 1e9).round() / 1e9)),
            Some([0.8, 1.4])
        );
        assert_eq!(solve_linear([[1.0, 2.0], [2.0, 4.0]], [1.0, 2.0]), None);
        assert_eq!(solve_linear([[0.0; 2]; 2], [1.0, 2.0]), None);
    }
}
