//! The online, incremental mapper: kernel sets that grow as sensations arrive (DESIGN §3
//! "Online").
//!
//! - Contacts arrive in batches with sequence numbers; gaps and duplicates are counted.
//! - δ = "auto": the first `map.calibration_contacts` contacts are gathered, the batch rule
//!   (farthest-point selection of N targets, δ = their smallest distance) fixes the targets and δ
//!   once, and the gathered contacts are then replayed as members. A numeric δ starts online at
//!   once: a contact farther than δ from every target becomes a target (up to N).
//! - Membership: within δ/2 of the nearest target (a kiddo k-d tree over the targets, grown
//!   in place). Once all N targets are chosen (with δ = "auto", right after calibration), the
//!   only question left is which target, if any, lies within δ/2; [`ProjectedTargets`] answers
//!   it exactly and several times faster: the targets' principal axes are a contraction, so a
//!   window on the first axis and a bound on the first four prune all but a few targets before
//!   the full distance is taken.
//! - rho is kept exact for the members kept: a new member of set i is compared with every other
//!   set's members (the vectorised kernel of `metric`; past 10^5 members only those the cell
//!   index of `map::cells` cannot rule out), and only the entries it lowers change.
//!   Past `map.member_cap`, "keep-first" drops new members and "reservoir" keeps a uniform sample
//!   (a replaced member that was the closest pair of some entries has those entries recomputed,
//!   so rho stays exact).
//! - A change feed ([`MapEvent`]) and a versioned snapshot ([`OnlineMapper::save`] /
//!   [`OnlineMapper::load`]) let other processes follow the map and a restarted mapper resume.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use kiddo::float::kdtree::KdTree;
use kiddo::SquaredEuclidean;
use serde::Serialize;

use crate::config::{CapPolicy, Config, Delta, MAX_FIELDS};
use crate::contacts::Contacts;
use crate::map::cells::{CellIndex, Entry};
use crate::map::{farthest_point_selection, smallest_pairwise_distance, KernelMap};
use crate::metric::{closest_pair, nearest_members, SetColumns, SquareMatrix};
use crate::motor::{chordal, CHORDAL, JOINTS};

/// Snapshot file format version; bump on any layout change.
pub const SNAPSHOT_VERSION: u32 = 1;
const SNAPSHOT_MAGIC: &[u8; 8] = b"SMMAPSNP";

#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a sensorimotor map snapshot")]
    NotASnapshot { path: PathBuf },
    #[error("{path}: snapshot version {found}, this build reads version {expected}")]
    SnapshotVersion { path: PathBuf, found: u32, expected: u32 },
    #[error("{path}: snapshot of another scenario (fingerprint {found:016x}, this scenario {expected:016x})")]
    ScenarioMismatch { path: PathBuf, found: u64, expected: u64 },
    #[error("{path}: truncated or corrupt snapshot")]
    Corrupt { path: PathBuf },
    #[error("a sensation has {got} values, the body has {expected} fields")]
    WrongWidth { got: usize, expected: usize },
}

/// One change of the map, for whoever keeps a copy of it.
#[derive(Debug, Clone, PartialEq)]
pub enum MapEvent {
    /// A new kernel set, its target sensation, and δ (fixed by then).
    NewTarget { set: u32, sensation: Vec<f32>, delta: f64 },
    /// A member joined `set` (and, with a cap, replaced member `replaced`).
    NewMember { set: u32, motor: [f32; JOINTS], replaced: Option<u32> },
    /// rho(i, j) changed.
    Rho { i: u32, j: u32, value: f32 },
}

/// Counters of the mapper.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct OnlineStats {
    pub batches: u64,
    pub contacts: u64,
    /// Sequence numbers skipped (batches that never arrived).
    pub missing_batches: u64,
    pub duplicate_batches: u64,
    pub members: u64,
    /// Contacts farther than δ/2 from every target.
    pub outside_sets: u64,
    /// Contacts past the member cap that were not kept.
    pub dropped_by_cap: u64,
    pub replaced_by_cap: u64,
    pub rho_updates: u64,
    /// Contacts used to fix δ = "auto" (0 with a numeric δ).
    pub calibration_contacts: u64,
}

/// The target index: a k-d tree over target sensations padded to a supported width.
enum TargetIndex {
    K4(KdTree<f32, u64, 4, 32, u32>),
    K8(KdTree<f32, u64, 8, 32, u32>),
    K12(KdTree<f32, u64, 12, 32, u32>),
    K16(KdTree<f32, u64, 16, 32, u32>),
    K20(KdTree<f32, u64, 20, 32, u32>),
    K24(KdTree<f32, u64, 24, 32, u32>),
    K32(KdTree<f32, u64, 32, 32, u32>),
    K48(KdTree<f32, u64, 48, 32, u32>),
    K64(KdTree<f32, u64, 64, 32, u32>),
}

macro_rules! with_index {
    ($index:expr, $tree:ident, $k:ident, $body:expr) => {
        match $index {
            TargetIndex::K4($tree) => {
                const $k: usize = 4;
                $body
            }
            TargetIndex::K8($tree) => {
                const $k: usize = 8;
                $body
            }
            TargetIndex::K12($tree) => {
                const $k: usize = 12;
                $body
            }
            TargetIndex::K16($tree) => {
                const $k: usize = 16;
                $body
            }
            TargetIndex::K20($tree) => {
                const $k: usize = 20;
                $body
            }
            TargetIndex::K24($tree) => {
                const $k: usize = 24;
                $body
            }
            TargetIndex::K32($tree) => {
                const $k: usize = 32;
                $body
            }
            TargetIndex::K48($tree) => {
                const $k: usize = 48;
                $body
            }
            TargetIndex::K64($tree) => {
                const $k: usize = 64;
                $body
            }
        }
    };
}

fn padded<const K: usize>(s: &[f32]) -> [f32; K] {
    let mut out = [0f32; K];
    out[..s.len()].copy_from_slice(s);
    out
}

impl TargetIndex {
    fn new(fields: usize) -> TargetIndex {
        match fields {
            0..=4 => TargetIndex::K4(KdTree::new()),
            5..=8 => TargetIndex::K8(KdTree::new()),
            9..=12 => TargetIndex::K12(KdTree::new()),
            13..=16 => TargetIndex::K16(KdTree::new()),
            17..=20 => TargetIndex::K20(KdTree::new()),
            21..=24 => TargetIndex::K24(KdTree::new()),
            25..=32 => TargetIndex::K32(KdTree::new()),
            33..=48 => TargetIndex::K48(KdTree::new()),
            _ => TargetIndex::K64(KdTree::new()),
        }
    }

    fn add(&mut self, s: &[f32], id: u64) {
        with_index!(self, tree, K, tree.add(&padded::<K>(s), id))
    }

    /// (id, squared distance) of the nearest target.
    fn nearest(&self, s: &[f32]) -> Option<(usize, f32)> {
        with_index!(self, tree, K, {
            if tree.size() == 0 {
                None
            } else {
                let nn = tree.nearest_one::<SquaredEuclidean>(&padded::<K>(s));
                Some((nn.item as usize, nn.distance))
            }
        })
    }
}

/// Axes of the projection of [`ProjectedTargets`].
const PROJECTED_AXES: usize = 4;

/// Targets per block of [`ProjectedTargets`]: one AVX2 register of each projected axis.
const PROJECTED_BLOCK: usize = 8;

/// The targets projected on their first principal axes, sorted along the first: a query within
/// radius r only looks at targets within r on every axis of the projection (an orthonormal
/// projection never lengthens a distance), then takes the full distance of those. The window
/// on the first axis holds ~80 of the reference sphere's 1000 targets and the bound on four
/// axes keeps ~1.4 of them, so the window is tested a block of [`PROJECTED_BLOCK`] targets at a
/// time without a branch per target.
#[derive(Debug, Clone)]
struct ProjectedTargets {
    fields: usize,
    mean: Vec<f32>,
    /// `fields` rows of PROJECTED_AXES values: field f's weight on each axis (orthonormal axes).
    weights: Vec<[f32; PROJECTED_AXES]>,
    /// Target ids sorted by their first coordinate.
    order: Vec<u32>,
    /// The sorted targets' coordinates, a block of PROJECTED_BLOCK per axis; the last block is
    /// padded with +∞ (never within any radius).
    blocks: Vec<[[f32; PROJECTED_BLOCK]; PROJECTED_AXES]>,
    /// Buckets of the first coordinate ([`ProjectedTargets::bucket`]): `bucket_start[b]` is the
    /// first target (in `order`) whose bucket is at least b, so no target before it lies at or
    /// past a key in bucket b.
    bucket_origin: f32,
    bucket_scale: f32,
    bucket_start: Vec<u32>,
}

/// Buckets of [`ProjectedTargets`] per target: ~0.25 targets of a bucket precede a key in it.
const BUCKETS_PER_TARGET: usize = 4;

impl ProjectedTargets {
    fn new(targets: &[f32], fields: usize) -> ProjectedTargets {
        let n = targets.len() / fields;
        let mut mean = vec![0f64; fields];
        for t in targets.chunks_exact(fields) {
            for (m, &v) in mean.iter_mut().zip(t) {
                *m += v as f64 / n as f64;
            }
        }
        let mut cov = nalgebra::DMatrix::<f64>::zeros(fields, fields);
        for t in targets.chunks_exact(fields) {
            for a in 0..fields {
                for b in 0..fields {
                    cov[(a, b)] += (t[a] as f64 - mean[a]) * (t[b] as f64 - mean[b]);
                }
            }
        }
        let eig = nalgebra::SymmetricEigen::new(cov);
        let mut by_value: Vec<usize> = (0..fields).collect();
        by_value.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let mut weights = vec![[0f32; PROJECTED_AXES]; fields];
        for (k, &e) in by_value.iter().take(PROJECTED_AXES).enumerate() {
            for (f, w) in weights.iter_mut().enumerate() {
                w[k] = eig.eigenvectors[(f, e)] as f32;
            }
        }
        let mean: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
        let mut p = ProjectedTargets {
            fields,
            mean,
            weights,
            order: Vec::new(),
            blocks: Vec::new(),
            bucket_origin: 0.0,
            bucket_scale: 0.0,
            bucket_start: Vec::new(),
        };
        let projected: Vec<[f32; PROJECTED_AXES]> = targets.chunks_exact(fields).map(|t| p.project(t)).collect();
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.sort_by(|&a, &b| projected[a as usize][0].total_cmp(&projected[b as usize][0]).then(a.cmp(&b)));
        p.blocks = vec![[[f32::INFINITY; PROJECTED_BLOCK]; PROJECTED_AXES]; n.div_ceil(PROJECTED_BLOCK)];
        for (k, &id) in order.iter().enumerate() {
            for a in 0..PROJECTED_AXES {
                p.blocks[k / PROJECTED_BLOCK][a][k % PROJECTED_BLOCK] = projected[id as usize][a];
            }
        }
        p.order = order;
        let buckets = (n * BUCKETS_PER_TARGET).max(1);
        if n > 0 {
            let span = p.first(n - 1) - p.first(0);
            p.bucket_origin = p.first(0);
            p.bucket_scale = if span > 0.0 { buckets as f32 / span } else { 0.0 };
        }
        p.bucket_start = vec![0; buckets];
        let mut k = 0;
        for b in 0..buckets {
            while k < n && p.bucket(p.first(k)) < b {
                k += 1;
            }
            p.bucket_start[b] = k as u32;
        }
        p
    }

    /// The bucket of a first coordinate: monotone in `x` (a subtraction, a product by a
    /// positive scale and a saturating conversion all are), which is all the window needs.
    #[inline(always)]
    fn bucket(&self, x: f32) -> usize {
        (((x - self.bucket_origin) * self.bucket_scale) as usize).min(self.bucket_start.len() - 1)
    }

    /// The sorted first coordinate of target k (in `order`).
    fn first(&self, k: usize) -> f32 {
        self.blocks[k / PROJECTED_BLOCK][0][k % PROJECTED_BLOCK]
    }

    /// A start of the window for `key`: no target (in `order`) before it has a first coordinate
    /// at or past `key`, and on average a quarter of a target between it and the first that
    /// has. One lookup in the buckets (a binary search over the 1000 targets was a chain of ten
    /// dependent loads, a quarter of the membership lookup's time).
    #[inline(always)]
    fn window_start(&self, key: f32) -> usize {
        self.bucket_start[self.bucket(key)] as usize
    }

    /// Coordinates on the axes. Rounding may differ with the order of the sums (and between
    /// instruction sets); `within`'s window has a slack far above it.
    #[inline(always)]
    fn project(&self, s: &[f32]) -> [f32; PROJECTED_AXES] {
        // Four partial sums over the fields in turn (one chain of 20 multiply-adds waited on
        // each one's latency).
        let mut c = [[0f32; PROJECTED_AXES]; 4];
        let s = &s[..self.fields];
        let (w4, v4, m4) = (self.weights.chunks_exact(4), s.chunks_exact(4), self.mean.chunks_exact(4));
        let (w_rest, v_rest, m_rest) = (w4.remainder(), v4.remainder(), m4.remainder());
        for ((w, v), m) in w4.zip(v4).zip(m4) {
            for j in 0..4 {
                let d = v[j] - m[j];
                for a in 0..PROJECTED_AXES {
                    c[j][a] += w[j][a] * d;
                }
            }
        }
        for ((w, v), m) in w_rest.iter().zip(v_rest).zip(m_rest) {
            let d = v - m;
            for a in 0..PROJECTED_AXES {
                c[0][a] += w[a] * d;
            }
        }
        std::array::from_fn(|a| (c[0][a] + c[1][a]) + (c[2][a] + c[3][a]))
    }

    /// The nearest target within `radius` of `s` (id, squared distance), if any, ties to the
    /// lowest id. The squared distance is summed in order as kiddo sums it, so decisions match
    /// the k-d tree's.
    fn within(&self, s: &[f32], targets: &[f32], radius: f64) -> Option<(usize, f32)> {
        #[cfg(target_arch = "x86_64")]
        if crate::metric::pair_isa() != crate::metric::PairIsa::Portable {
            // SAFETY: pair_isa() reports AVX2 and FMA only when the CPU has both.
            return unsafe { self.within_avx2(s, targets, radius) };
        }
        self.within_body(s, targets, radius)
    }

    /// As `within_body`, with the window's blocks tested in one register per axis.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn within_avx2(&self, s: &[f32], targets: &[f32], radius: f64) -> Option<(usize, f32)> {
        use std::arch::x86_64::*;
        let p = self.project(s);
        let r = (radius * (1.0 + 1e-3) + 1e-6) as f32;
        let r2 = _mm256_set1_ps(r * r);
        let lo = self.window_start(p[0] - r);
        let pv: [__m256; PROJECTED_AXES] = std::array::from_fn(|a| _mm256_set1_ps(p[a]));
        let mut best: Option<(usize, f32)> = None;
        for b in lo / PROJECTED_BLOCK..self.blocks.len() {
            let block = &self.blocks[b];
            if block[0][0] > p[0] + r {
                break;
            }
            let mut partial = _mm256_setzero_ps();
            for a in 0..PROJECTED_AXES {
                // SAFETY: a block row is PROJECTED_BLOCK = 8 f32s; unaligned load.
                let d = _mm256_sub_ps(unsafe { _mm256_loadu_ps(block[a].as_ptr()) }, pv[a]);
                partial = _mm256_fmadd_ps(d, d, partial);
            }
            let mut near = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(partial, r2)) as u32;
            while near != 0 {
                let k = b * PROJECTED_BLOCK + near.trailing_zeros() as usize;
                near &= near - 1;
                let id = self.order[k] as usize;
                let t = &targets[id * self.fields..(id + 1) * self.fields];
                let d2 = crate::map::sensation_distance2(t, s);
                if best.is_none_or(|(bid, bd)| d2 < bd || (d2 == bd && id < bid)) {
                    best = Some((id, d2));
                }
            }
        }
        best.filter(|&(_, d2)| (d2 as f64).sqrt() <= radius)
    }

    #[inline(always)]
    fn within_body(&self, s: &[f32], targets: &[f32], radius: f64) -> Option<(usize, f32)> {
        let p = self.project(s);
        // Slack for rounding in the projection (it can only make the window wider).
        let r = (radius * (1.0 + 1e-3) + 1e-6) as f32;
        let r2 = r * r;
        let lo = self.window_start(p[0] - r);
        let mut best: Option<(usize, f32)> = None;
        // Whole blocks from the one holding `lo`: a target before `lo` or past p[0] + r fails
        // the bound on the first axis anyway, or at worst (rounding) gets its full distance.
        for b in lo / PROJECTED_BLOCK..self.blocks.len() {
            let block = &self.blocks[b];
            if block[0][0] > p[0] + r {
                break;
            }
            let mut partial = [0f32; PROJECTED_BLOCK];
            for a in 0..PROJECTED_AXES {
                for l in 0..PROJECTED_BLOCK {
                    let d = block[a][l] - p[a];
                    partial[l] += d * d;
                }
            }
            let mut near = 0u32;
            for (l, &v) in partial.iter().enumerate() {
                near |= u32::from(v <= r2) << l;
            }
            while near != 0 {
                let k = b * PROJECTED_BLOCK + near.trailing_zeros() as usize;
                near &= near - 1;
                let id = self.order[k] as usize;
                let t = &targets[id * self.fields..(id + 1) * self.fields];
                let d2 = crate::map::sensation_distance2(t, s);
                if best.is_none_or(|(bid, bd)| d2 < bd || (d2 == bd && id < bid)) {
                    best = Some((id, d2));
                }
            }
        }
        best.filter(|&(_, d2)| (d2 as f64).sqrt() <= radius)
    }
}

/// A kernel set as the online mapper keeps it.
#[derive(Debug, Clone, Default)]
struct OnlineSet {
    members: Vec<[f32; JOINTS]>,
    /// The members in chordal coordinates, laid out for the pair kernel.
    columns: SetColumns,
    /// Contacts that fell into this set (kept or not), for the reservoir.
    seen: u64,
    /// Slots written (new or replaced) since the last flush.
    pending: Vec<u32>,
    /// Slots replaced since the last flush (their old member may have been a closest pair).
    replaced: Vec<u32>,
}

/// The online mapper.
pub struct OnlineMapper {
    fields: usize,
    cap_targets: usize,
    delta_config: Delta,
    calibration_size: usize,
    member_cap: Option<usize>,
    cap_policy: CapPolicy,
    seed: u64,
    fingerprint: u64,
    delta: Option<f64>,
    calibration: Contacts,
    targets: Vec<f32>,
    target_motor: Vec<[f32; JOINTS]>,
    index: TargetIndex,
    /// Built once the N targets are all chosen.
    projected: Option<ProjectedTargets>,
    sets: Vec<OnlineSet>,
    /// rho between sets, N_max × N_max (rows beyond the current targets unused).
    rho: SquareMatrix,
    /// For each ordered pair (i, j): the index in set i of its member in rho(i, j)'s closest pair.
    closest: Vec<u32>,
    next_sequence: u64,
    /// Counter-based random draws of the reservoir (SplitMix64 of seed and this counter).
    draws: u64,
    stats: OnlineStats,
    events: Vec<MapEvent>,
    record_events: bool,
    /// Sets with pending slots since the last flush.
    touched: Vec<u32>,
    /// rho~ as [`OnlineMapper::rho_tilde`] last returned it, the rho entries lowered since, and
    /// whether it must be computed whole (a rho entry rose, a set was added, too many changed).
    tilde: Option<SquareMatrix>,
    tilde_lowered: Vec<(u32, u32)>,
    tilde_stale: bool,
    tilde_counts: TildeCounts,
    /// Every member in cells, for the flush's queries (see `map::cells`).
    cells: CellIndex,
    /// [`PLAIN_PAIRS_PER_THREAD`] unless set otherwise (tests).
    plain_pairs_per_thread: u64,
    /// The most threads a plain pass ran on (tests).
    most_plain_threads: usize,
}

/// How often [`OnlineMapper::rho_tilde`] computed rho~ whole and how often it updated it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct TildeCounts {
    pub full: u64,
    pub incremental: u64,
    /// rho entries folded in by the incremental updates.
    pub edges: u64,
}

/// Past this many lowered rho entries since the last rho~, computing it whole is cheaper than
/// folding them in one by one (N² each against a blocked Floyd–Warshall's ~N³/30 000 at N = 1000:
/// 18 ms against ~0.5 ms an entry, measured).
pub const TILDE_INCREMENTAL_EDGES: usize = 32;

/// Query × member pairs a thread of [`OnlineMapper::flush`]'s plain pass takes at least (fewer:
/// fewer threads; ~1 ms of work on one core).
const PLAIN_PAIRS_PER_THREAD: u64 = 4_000_000;

/// One set pair the plain pass may lower: the best query of set `i` (slot `a`) against its
/// nearest member of set `j` (slot `b`), `d2` apart.
#[derive(Debug, Clone, Copy)]
struct PlainHit {
    j: u32,
    i: u32,
    d2: f32,
    a: u32,
    b: u32,
}

/// The plain pass over the sets `over` (see [`OnlineMapper::flush_plain`]): for each set j in
/// order, each query's nearest member of j within its set's rho to j (widened by a few ulps so
/// that rounding cannot hide a pair that lowers it; rho is read, not written), and of those the
/// best query of each set (ties to the first), in the queries' order. A query's own set is
/// skipped with a bound of 0.
fn plain_hits(
    sets: &[OnlineSet],
    rho: &SquareMatrix,
    queries: &[[f32; CHORDAL]],
    owner: &[(u32, u32)],
    groups: &[(u32, usize, usize)],
    over: std::ops::Range<usize>,
) -> Vec<PlainHit> {
    let mut nearest = vec![(f32::INFINITY, u32::MAX); queries.len()];
    let mut hit_queries: Vec<usize> = Vec::new();
    let mut out = Vec::new();
    for j in over {
        if sets[j].members.is_empty() {
            continue;
        }
        // (rho is symmetric: row j, read in the queries' order, is read in order.)
        let row_j = rho.row(j);
        for &(i, from, to) in groups {
            let r = row_j[i as usize];
            let bound = if i as usize == j { 0.0 } else { r * r * (1.0 + 4.0 * f32::EPSILON) };
            nearest[from..to].fill((bound, u32::MAX));
        }
        nearest_members(queries, &sets[j].columns, &mut nearest);
        // The best query of each set i (queries are grouped by set), over the few queries that
        // found a member nearer than their bound (in order: ties to the first).
        hit_queries.clear();
        hit_queries.extend(nearest.iter().enumerate().filter(|(_, o)| o.1 != u32::MAX).map(|(r, _)| r));
        let mut h = 0;
        while h < hit_queries.len() {
            let i = owner[hit_queries[h]].0;
            let mut best = (f32::INFINITY, u32::MAX, u32::MAX);
            while h < hit_queries.len() && owner[hit_queries[h]].0 == i {
                let r = hit_queries[h];
                if nearest[r].0 < best.0 {
                    best = (nearest[r].0, owner[r].1, nearest[r].1);
                }
                h += 1;
            }
            // (A query's own set has a bound of 0: no hit.)
            if best.1 != u32::MAX {
                out.push(PlainHit { j: j as u32, i, d2: best.0, a: best.1, b: best.2 });
            }
        }
    }
    out
}

/// Lowers the shortest paths `t` (symmetric) for a rho entry (i, j) now `w`: every path may now
/// go through the edge once, a→i→j→b or a→j→i→b.
fn fold_edge(t: &mut SquareMatrix, i: usize, j: usize, w: f32) {
    let n = t.n;
    let di: Vec<f32> = t.values[i * n..(i + 1) * n].to_vec();
    let dj: Vec<f32> = t.values[j * n..(j + 1) * n].to_vec();
    for a in 0..n {
        let (ai, aj) = (di[a] + w, dj[a] + w);
        if !(ai.is_finite() || aj.is_finite()) {
            continue;
        }
        for ((x, &jb), &ib) in t.values[a * n..(a + 1) * n].iter_mut().zip(&dj).zip(&di) {
            let via = (ai + jb).min(aj + ib);
            *x = if via < *x { via } else { *x };
        }
    }
}

fn splitmix(seed: u64, counter: u64) -> u64 {
    crate::rng::splitmix64_mix(seed ^ counter.wrapping_mul(crate::rng::SPLITMIX_GAMMA))
}

impl OnlineMapper {
    pub fn new(config: &Config) -> Result<OnlineMapper, MapError> {
        let fields = config.fields().min(MAX_FIELDS);
        let n = config.map.targets;
        Ok(OnlineMapper {
            fields,
            cap_targets: n,
            delta_config: config.map.delta,
            calibration_size: config.map.calibration_contacts,
            member_cap: config.map.member_cap,
            cap_policy: config.map.cap_policy,
            seed: config.seed,
            fingerprint: config.fingerprint(),
            delta: match config.map.delta {
                Delta::Fixed(d) => Some(d),
                Delta::Auto => None,
            },
            calibration: Contacts::new(fields),
            targets: Vec::new(),
            target_motor: Vec::new(),
            index: TargetIndex::new(fields),
            projected: None,
            sets: Vec::new(),
            rho: SquareMatrix { n: 0, values: Vec::new() },
            closest: Vec::new(),
            next_sequence: 0,
            draws: 0,
            stats: OnlineStats::default(),
            events: Vec::new(),
            record_events: true,
            touched: Vec::new(),
            tilde: None,
            tilde_lowered: Vec::new(),
            tilde_stale: true,
            tilde_counts: TildeCounts::default(),
            cells: CellIndex::default(),
            plain_pairs_per_thread: PLAIN_PAIRS_PER_THREAD,
            most_plain_threads: 0,
        })
    }

    /// Whether to keep a change feed (off for in-process runs that do not read it).
    pub fn set_record_events(&mut self, on: bool) {
        self.record_events = on;
        if !on {
            self.events.clear();
        }
    }

    pub fn stats(&self) -> OnlineStats {
        self.stats.clone()
    }

    pub fn delta(&self) -> Option<f64> {
        self.delta
    }

    pub fn len(&self) -> usize {
        self.target_motor.len()
    }

    pub fn is_empty(&self) -> bool {
        self.target_motor.is_empty()
    }

    pub fn members(&self) -> usize {
        self.sets.iter().map(|s| s.members.len()).sum()
    }

    /// The sequence number expected next.
    pub fn next_sequence(&self) -> u64 {
        self.next_sequence
    }

    /// How δ was fixed, for metrics.json.
    pub fn delta_rule(&self) -> String {
        match self.delta_config {
            Delta::Fixed(_) => "config".into(),
            Delta::Auto => format!(
                "auto: the smallest distance between the farthest-point targets of the first {} contacts (map.calibration_contacts)",
                self.stats.calibration_contacts
            ),
        }
    }

    /// Takes the changes since the last call.
    pub fn drain_events(&mut self) -> Vec<MapEvent> {
        std::mem::take(&mut self.events)
    }

    /// Ingests one batch of contacts with its sequence number. A batch older than expected is a
    /// duplicate (counted, ignored); a newer one means batches were lost (counted, accepted).
    /// Returns whether the batch was accepted.
    pub fn ingest_batch(
        &mut self,
        sequence: u64,
        motor: &[[f32; JOINTS]],
        sensation: &[f32],
    ) -> Result<bool, MapError> {
        let accepted = self.ingest_batch_deferred(sequence, motor, sensation)?;
        self.flush();
        Ok(accepted)
    }

    /// As [`OnlineMapper::ingest_batch`], but rho is brought up to date only by the next
    /// [`OnlineMapper::flush_pending`] (or `ingest_batch`): several batches then cost one pass.
    /// Until then `rho`, the change feed's rho events and [`OnlineMapper::save`] lag behind.
    pub fn ingest_batch_deferred(
        &mut self,
        sequence: u64,
        motor: &[[f32; JOINTS]],
        sensation: &[f32],
    ) -> Result<bool, MapError> {
        if sequence < self.next_sequence {
            self.stats.duplicate_batches += 1;
            return Ok(false);
        }
        if motor.len() * self.fields != sensation.len() {
            return Err(MapError::WrongWidth { got: sensation.len() / motor.len().max(1), expected: self.fields });
        }
        self.stats.missing_batches += sequence - self.next_sequence;
        self.next_sequence = sequence + 1;
        self.stats.batches += 1;
        for (i, q) in motor.iter().enumerate() {
            self.ingest_one(*q, &sensation[i * self.fields..(i + 1) * self.fields]);
        }
        Ok(true)
    }

    /// Brings rho up to date with every member written since the last flush.
    pub fn flush_pending(&mut self) {
        self.flush();
    }

    /// Feeds a whole exploration in arrival order, `batch` contacts at a time.
    pub fn ingest_contacts(&mut self, contacts: &Contacts, batch: usize) -> Result<(), MapError> {
        let batch = batch.max(1);
        let mut start = 0;
        while start < contacts.len() {
            let end = (start + batch).min(contacts.len());
            let seq = self.next_sequence;
            self.ingest_batch(
                seq,
                &contacts.motor[start..end],
                &contacts.sensation[start * contacts.fields..end * contacts.fields],
            )?;
            if !self.record_events {
                self.events.clear();
            }
            start = end;
        }
        Ok(())
    }

    /// Fixes δ = "auto" with what has been gathered so far (the end of a short run).
    pub fn finish_calibration(&mut self) {
        if self.delta.is_none() && self.calibration.len() >= 2 {
            self.calibrate();
            self.flush();
        }
    }

    fn ingest_one(&mut self, q: [f32; JOINTS], s: &[f32]) {
        self.stats.contacts += 1;
        let Some(delta) = self.delta else {
            self.calibration.push(q, s, self.stats.contacts);
            if self.calibration.len() >= self.calibration_size {
                self.calibrate();
            }
            return;
        };
        if let Some(projected) = &self.projected {
            match projected.within(s, &self.targets, delta / 2.0) {
                Some((set, _)) => self.add_member(set, q),
                None => self.stats.outside_sets += 1,
            }
            return;
        }
        let nearest = self.index.nearest(s);
        match nearest {
            Some((_, d2)) if (d2 as f64).sqrt() <= delta / 2.0 => {
                let (set, _) = nearest.unwrap_or((0, 0.0));
                self.add_member(set, q);
            }
            Some((_, d2)) if (d2 as f64).sqrt() <= delta || self.len() >= self.cap_targets => {
                self.stats.outside_sets += 1;
            }
            _ => {
                let set = self.add_target(q, s);
                self.add_member(set, q);
            }
        }
    }

    fn calibrate(&mut self) {
        let contacts = std::mem::take(&mut self.calibration);
        let sel = farthest_point_selection(&contacts, self.cap_targets, Delta::Auto);
        let delta = smallest_pairwise_distance(&contacts, &sel.chosen);
        self.delta = Some(delta);
        self.stats.calibration_contacts = contacts.len() as u64;
        for &c in &sel.chosen {
            self.add_target(contacts.motor[c], contacts.sensation_of(c));
        }
        // Replay the calibration contacts as members, in arrival order.
        let half = (delta / 2.0) as f32;
        for i in 0..contacts.len() {
            if sel.nearest_distance[i] <= half {
                self.add_member(sel.nearest[i] as usize, contacts.motor[i]);
            } else {
                self.stats.outside_sets += 1;
            }
        }
    }

    fn add_target(&mut self, q: [f32; JOINTS], s: &[f32]) -> usize {
        let id = self.target_motor.len();
        self.targets.extend_from_slice(s);
        self.target_motor.push(q);
        self.index.add(s, id as u64);
        self.sets.push(OnlineSet::default());
        self.tilde_stale = true;
        if self.target_motor.len() == self.cap_targets {
            self.projected = Some(ProjectedTargets::new(&self.targets, self.fields));
        }
        // Grow rho's storage to the cap at once (N_max², about 4 MB for N = 1000).
        if self.rho.n == 0 {
            let n = self.cap_targets;
            self.rho = SquareMatrix::filled(n, f32::INFINITY);
            self.closest = vec![u32::MAX; n * n];
        }
        if self.record_events {
            self.events.push(MapEvent::NewTarget {
                set: id as u32,
                sensation: s.to_vec(),
                delta: self.delta.unwrap_or(f64::NAN),
            });
        }
        id
    }

    /// Admits a member (subject to the cap); rho is brought up to date by the next flush.
    fn add_member(&mut self, set: usize, q: [f32; JOINTS]) {
        self.sets[set].seen += 1;
        let len = self.sets[set].members.len();
        let slot = match self.member_cap {
            Some(cap) if len >= cap => match self.cap_policy {
                CapPolicy::KeepFirst => None,
                CapPolicy::Reservoir => {
                    self.draws += 1;
                    let r = splitmix(self.seed, self.draws) % self.sets[set].seen;
                    (r < cap as u64).then_some(r as usize)
                }
            },
            _ => Some(len),
        };
        let Some(slot) = slot else {
            self.stats.dropped_by_cap += 1;
            return;
        };
        let c = chordal(&q);
        let replaced = slot < len;
        let s = &mut self.sets[set];
        if replaced {
            s.members[slot] = q;
            s.columns.replace(slot, c);
            s.replaced.push(slot as u32);
            self.stats.replaced_by_cap += 1;
        } else {
            s.members.push(q);
            s.columns.push(c);
        }
        if s.pending.is_empty() {
            self.touched.push(set as u32);
        }
        s.pending.push(slot as u32);
        self.stats.members += 1;
        if self.record_events {
            self.events.push(MapEvent::NewMember {
                set: set as u32,
                motor: q,
                replaced: replaced.then_some(slot as u32),
            });
        }
    }

    fn set_rho(&mut self, i: usize, j: usize, d2: f32, a: u32, b: u32) {
        let n = self.rho.n;
        let value = d2.sqrt();
        if !self.tilde_stale {
            if value > self.rho.get(i, j) || self.tilde_lowered.len() >= TILDE_INCREMENTAL_EDGES {
                self.tilde_stale = true;
                self.tilde_lowered.clear();
            } else {
                self.tilde_lowered.push((i as u32, j as u32));
            }
        }
        self.cells.rho_changed(i, j, self.rho.get(i, j), value);
        self.rho.set_sym(i, j, value);
        self.closest[i * n + j] = a;
        self.closest[j * n + i] = b;
        self.stats.rho_updates += 1;
        if self.record_events {
            self.events.push(MapEvent::Rho { i: i as u32, j: j as u32, value });
        }
    }

    /// Brings rho up to date with the members written since the last flush: entries whose
    /// closest pair used a replaced member are recomputed, then every written member is compared
    /// with every other set (only entries it lowers change). rho is then exactly the minimum
    /// over the current members, whatever the batch boundaries.
    fn flush(&mut self) {
        let n = self.rho.n;
        let sets = self.sets.len();
        let touched = std::mem::take(&mut self.touched);
        for &i in &touched {
            let i = i as usize;
            let mut replaced = std::mem::take(&mut self.sets[i].replaced);
            replaced.sort_unstable();
            replaced.dedup();
            for j in 0..sets {
                if j != i && replaced.binary_search(&self.closest[i * n + j]).is_ok() {
                    let (d2, a, b) = closest_pair(&self.sets[i].columns, None, &self.sets[j].columns);
                    self.set_rho(i, j, d2, a, b);
                }
            }
        }
        // Every written member against every set, in one pass over each set's members.
        let mut queries: Vec<[f32; CHORDAL]> = Vec::new();
        let mut owner: Vec<(u32, u32)> = Vec::new(); // (set, slot), grouped by set
        for &i in &touched {
            let mut pending = std::mem::take(&mut self.sets[i as usize].pending);
            pending.sort_unstable();
            pending.dedup();
            for slot in pending {
                queries.push(self.sets[i as usize].columns.rows()[slot as usize]);
                owner.push((i, slot));
            }
        }
        if queries.is_empty() {
            return;
        }
        if std::env::var_os("SM_NO_CELLS").is_none() && self.cells.wants_build(self.members()) {
            let entries = self
                .sets
                .iter()
                .enumerate()
                .flat_map(|(i, s)| {
                    s.columns.rows().iter().enumerate().map(move |(slot, x)| Entry {
                        set: i as u32,
                        slot: slot as u32,
                        x: *x,
                    })
                })
                .collect();
            self.cells.build(entries, n, sets, &self.rho);
        } else if self.cells.is_built() {
            self.cells.upsert_all(owner.iter().zip(&queries).map(|(&(set, slot), x)| Entry { set, slot, x: *x }));
            self.cells.refresh_if_needed(&self.rho);
        }
        if !self.cells.is_built() {
            self.flush_plain(&queries, &owner);
            return;
        }
        // A set with an undefined rho to a set that has members (its first members are in this
        // batch) would list every member as a candidate: its queries take the plain pass.
        let mut fresh = vec![false; sets];
        let mut r = 0;
        while r < owner.len() {
            let i = owner[r].0 as usize;
            fresh[i] = (0..sets).any(|j| j != i && !self.sets[j].members.is_empty() && !self.rho.get(i, j).is_finite());
            while r < owner.len() && owner[r].0 as usize == i {
                r += 1;
            }
        }
        let (mut plain_q, mut plain_o, mut cell_q, mut cell_o) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (q, o) in queries.iter().zip(&owner) {
            if fresh[o.0 as usize] {
                plain_q.push(*q);
                plain_o.push(*o);
            } else {
                cell_q.push(*q);
                cell_o.push(*o);
            }
        }
        if !plain_q.is_empty() {
            self.flush_plain(&plain_q, &plain_o);
        }
        if !cell_q.is_empty() {
            self.flush_through_cells(&cell_q, &cell_o);
        }
    }

    /// The queries of [`OnlineMapper::flush`] (grouped by set) in one pass over each set's members.
    ///
    /// With [`OnlineMapper::set_threads`] > 1 (and at least [`PLAIN_PAIRS_PER_THREAD`] query ×
    /// member pairs a thread) the sets are split into runs of about as many members, each run on
    /// a named scoped thread. Every thread bounds its queries by rho as it stood when this pass
    /// began (after the flush recomputed the entries of replaced members, which may rise), and
    /// the hits are then applied in set order with the exact test against rho as it stands. rho
    /// only falls during the pass, so a bound is never tighter than the one a set-by-set pass
    /// would use, a looser one only lets through pairs that the strict test refuses, and each
    /// query's nearest member below its bound does not depend on the bound: the map and the
    /// change feed are the same on any number of threads (tested), and the same as setting rho
    /// set by set.
    fn flush_plain(&mut self, queries: &[[f32; CHORDAL]], owner: &[(u32, u32)]) {
        let sets = self.sets.len();
        // (set, first query, end) of each run of queries of one set.
        let mut groups: Vec<(u32, usize, usize)> = Vec::new();
        for (r, &(i, _)) in owner.iter().enumerate() {
            match groups.last_mut() {
                Some(g) if g.0 == i => g.2 = r + 1,
                _ => groups.push((i, r, r + 1)),
            }
        }
        // Members before each set (prefix sums), to split the sets into runs of equal work.
        let mut start = vec![0u32; sets + 1];
        for j in 0..sets {
            start[j + 1] = start[j] + self.sets[j].members.len() as u32;
        }
        let pairs = queries.len() as u64 * start[sets] as u64;
        let threads = self.cells.threads.min((pairs / self.plain_pairs_per_thread) as usize).max(1);
        // (One thread: every set on the caller's thread.)
        let runs = crate::map::cells::runs_of_cells(&start, threads);
        let (all_sets, rho) = (&self.sets, &self.rho);
        let hits = crate::map::cells::on_threads(threads, "sm-map-plain", |t| {
            plain_hits(all_sets, rho, queries, owner, &groups, runs[t]..runs[t + 1])
        });
        self.most_plain_threads = self.most_plain_threads.max(threads);
        for h in hits.into_iter().flatten() {
            let (i, j) = (h.i as usize, h.j as usize);
            if h.d2.sqrt() < self.rho.get(j, i) {
                self.set_rho(i, j, h.d2, h.a, h.b);
            }
        }
    }

    /// The queries of [`OnlineMapper::flush`] through the cell index (`map::cells`): every pair
    /// of a new member and a kept member of another set nearer than their sets' rho, then, per
    /// set pair, the nearest such pair (ties to the lowest slots) lowers rho. Both orders of a
    /// pair of new members meet in the same entry, so the result is the exact minimum over the
    /// members, whatever the batch.
    fn flush_through_cells(&mut self, queries: &[[f32; CHORDAL]], owner: &[(u32, u32)]) {
        let set_of: Vec<u32> = owner.iter().map(|o| o.0).collect();
        let mut found = Vec::new();
        self.cells.candidates(queries, &set_of, &self.rho, &mut found);
        // (lower set, higher set, d², slot in the lower, slot in the higher), best first.
        let mut pairs: Vec<(u32, u32, f32, u32, u32)> = found
            .into_iter()
            .map(|(r, j, d, b)| {
                let (i, a) = owner[r as usize];
                if i < j {
                    (i, j, d, a, b)
                } else {
                    (j, i, d, b, a)
                }
            })
            .collect();
        pairs.sort_unstable_by(|x, y| {
            (x.0, x.1).cmp(&(y.0, y.1)).then(x.2.total_cmp(&y.2)).then((x.3, x.4).cmp(&(y.3, y.4)))
        });
        pairs.dedup_by_key(|x| (x.0, x.1));
        for (i, j, d, a, b) in pairs {
            let (i, j) = (i as usize, j as usize);
            if d.sqrt() < self.rho.get(i, j) {
                self.set_rho(i, j, d, a, b);
            }
        }
    }

    /// Lets the flush's queries run on `threads` threads (default 1): the plain pass's sets, the
    /// cell index's two passes (`map::cells`, past `map::cells::INDEX_MIN_MEMBERS` members) and
    /// the refresh of its bounds. The map, the change feed and the snapshot are the same whatever
    /// the number (tested).
    pub fn set_threads(&mut self, threads: usize) {
        self.cells.threads = threads.max(1);
    }

    /// Lets the flush index the members once the map holds `members` (default
    /// `map::cells::INDEX_MIN_MEMBERS`; the result is the same either way, only the cost
    /// differs). For tests and measurements.
    #[doc(hidden)]
    pub fn set_cell_index_min_members(&mut self, members: usize) {
        self.cells.min_members = members.max(1);
    }

    /// rho~ (Eq. 15) of the current map, on demand: computed whole the first time, after a set
    /// was added or a rho entry rose (a reservoir replacement), or when more than
    /// [`TILDE_INCREMENTAL_EDGES`] entries were lowered since the last call; otherwise the lowered
    /// entries are folded into the last rho~ (N² each). Either way it equals the all-pairs
    /// shortest paths of [`OnlineMapper::rho`] (to rounding: the sums may associate differently).
    pub fn rho_tilde(&mut self, threads: usize) -> &SquareMatrix {
        let n = self.len();
        let whole = self.tilde_stale || self.tilde.as_ref().is_none_or(|t| t.n != n);
        if whole {
            self.tilde = Some(crate::metric::shortest_paths(&self.rho(), threads));
            self.tilde_counts.full += 1;
        } else if !self.tilde_lowered.is_empty() {
            let mut lowered = std::mem::take(&mut self.tilde_lowered);
            lowered.sort_unstable();
            lowered.dedup();
            if let Some(t) = self.tilde.as_mut() {
                for &(i, j) in &lowered {
                    let (i, j) = (i as usize, j as usize);
                    let w = self.rho.get(i, j);
                    if w < t.get(i, j) {
                        fold_edge(t, i, j, w);
                    }
                }
            }
            self.tilde_counts.incremental += 1;
            self.tilde_counts.edges += lowered.len() as u64;
        }
        self.tilde_lowered.clear();
        self.tilde_stale = false;
        self.tilde.get_or_insert_with(|| SquareMatrix::filled(0, 0.0))
    }

    /// How [`OnlineMapper::rho_tilde`] has been computed so far.
    pub fn tilde_counts(&self) -> TildeCounts {
        self.tilde_counts
    }

    /// rho over the current sets (N × N).
    pub fn rho(&self) -> SquareMatrix {
        let n = self.len();
        let mut out = SquareMatrix::filled(n, f32::INFINITY);
        for i in 0..n {
            out.values[i * n..(i + 1) * n].copy_from_slice(&self.rho.values[i * self.rho.n..i * self.rho.n + n]);
        }
        out
    }

    /// The current map in the batch layout.
    pub fn to_kernel_map(&self) -> KernelMap {
        let sets: Vec<Vec<[f32; JOINTS]>> = self.sets.iter().map(|s| s.members.clone()).collect();
        KernelMap::from_sets(
            self.fields,
            self.delta.unwrap_or(f64::NAN),
            self.targets.clone(),
            self.target_motor.clone(),
            &sets,
        )
    }

    // -----------------------------------------------------------------------------------------
    // Snapshots.
    // -----------------------------------------------------------------------------------------

    /// Writes the whole state to `path` atomically (temporary file, fsync, rename).
    pub fn save(&self, path: &Path) -> Result<(), MapError> {
        debug_assert!(self.touched.is_empty(), "save after flush_pending: pending members are not in rho");
        let io = |source| MapError::Io { path: path.to_path_buf(), source };
        let mut w = Vec::with_capacity(1 << 20);
        w.extend_from_slice(SNAPSHOT_MAGIC);
        put_u32(&mut w, SNAPSHOT_VERSION);
        put_u64(&mut w, self.fingerprint);
        put_u64(&mut w, self.fields as u64);
        put_f64(&mut w, self.delta.unwrap_or(f64::NAN));
        put_u64(&mut w, self.next_sequence);
        put_u64(&mut w, self.draws);
        let s = &self.stats;
        for v in [
            s.batches,
            s.contacts,
            s.missing_batches,
            s.duplicate_batches,
            s.members,
            s.outside_sets,
            s.dropped_by_cap,
            s.replaced_by_cap,
            s.rho_updates,
            s.calibration_contacts,
        ] {
            put_u64(&mut w, v);
        }
        // Calibration buffer (δ = "auto" not yet fixed).
        put_u64(&mut w, self.calibration.len() as u64);
        for i in 0..self.calibration.len() {
            put_f32s(&mut w, &self.calibration.motor[i]);
            put_f32s(&mut w, self.calibration.sensation_of(i));
            put_u64(&mut w, self.calibration.sample_index[i]);
        }
        put_u64(&mut w, self.len() as u64);
        for i in 0..self.len() {
            put_f32s(&mut w, &self.targets[i * self.fields..(i + 1) * self.fields]);
            put_f32s(&mut w, &self.target_motor[i]);
            let set = &self.sets[i];
            put_u64(&mut w, set.seen);
            put_u64(&mut w, set.members.len() as u64);
            for m in &set.members {
                put_f32s(&mut w, m);
            }
        }
        // rho and the closest pairs over the current sets.
        let n = self.len();
        for i in 0..n {
            put_f32s(&mut w, &self.rho.values[i * self.rho.n..i * self.rho.n + n]);
            for j in 0..n {
                put_u32(&mut w, self.closest[i * self.rho.n + j]);
            }
        }
        let tmp = path.with_extension("snapshot.tmp");
        {
            let mut f = std::fs::File::create(&tmp).map_err(io)?;
            f.write_all(&w).map_err(io)?;
            f.sync_all().map_err(io)?;
        }
        std::fs::rename(&tmp, path).map_err(io)?;
        if let Some(dir) = path.parent() {
            if let Ok(d) = std::fs::File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    }

    /// Restores a mapper saved by [`OnlineMapper::save`] for the same scenario.
    pub fn load(path: &Path, config: &Config) -> Result<OnlineMapper, MapError> {
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .map_err(|source| MapError::Io { path: path.to_path_buf(), source })?;
        let corrupt = || MapError::Corrupt { path: path.to_path_buf() };
        let mut r = Reader { bytes: &bytes, at: 0 };
        if r.take(8) != Some(SNAPSHOT_MAGIC.as_slice()) {
            return Err(MapError::NotASnapshot { path: path.to_path_buf() });
        }
        let version = r.u32().ok_or_else(corrupt)?;
        if version != SNAPSHOT_VERSION {
            return Err(MapError::SnapshotVersion {
                path: path.to_path_buf(),
                found: version,
                expected: SNAPSHOT_VERSION,
            });
        }
        let fingerprint = r.u64().ok_or_else(corrupt)?;
        if fingerprint != config.fingerprint() {
            return Err(MapError::ScenarioMismatch {
                path: path.to_path_buf(),
                found: fingerprint,
                expected: config.fingerprint(),
            });
        }
        let mut m = OnlineMapper::new(config)?;
        let fields = r.u64().ok_or_else(corrupt)? as usize;
        if fields != m.fields {
            return Err(corrupt());
        }
        let delta = r.f64().ok_or_else(corrupt)?;
        m.delta = (!delta.is_nan()).then_some(delta);
        m.next_sequence = r.u64().ok_or_else(corrupt)?;
        m.draws = r.u64().ok_or_else(corrupt)?;
        let mut counters = [0u64; 10];
        for c in counters.iter_mut() {
            *c = r.u64().ok_or_else(corrupt)?;
        }
        let [batches, contacts, missing_batches, duplicate_batches, members, outside_sets, dropped_by_cap, replaced_by_cap, rho_updates, calibration_contacts] =
            counters;
        m.stats = OnlineStats {
            batches,
            contacts,
            missing_batches,
            duplicate_batches,
            members,
            outside_sets,
            dropped_by_cap,
            replaced_by_cap,
            rho_updates,
            calibration_contacts,
        };
        let calibration = r.u64().ok_or_else(corrupt)? as usize;
        for _ in 0..calibration {
            let q = r.motor().ok_or_else(corrupt)?;
            let s = r.f32s(fields).ok_or_else(corrupt)?;
            let index = r.u64().ok_or_else(corrupt)?;
            m.calibration.push(q, &s, index);
        }
        let n = r.u64().ok_or_else(corrupt)? as usize;
        if n > m.cap_targets {
            return Err(corrupt());
        }
        let record = m.record_events;
        m.record_events = false;
        for _ in 0..n {
            let s = r.f32s(fields).ok_or_else(corrupt)?;
            let q = r.motor().ok_or_else(corrupt)?;
            let id = m.add_target(q, &s);
            let seen = r.u64().ok_or_else(corrupt)?;
            let len = r.u64().ok_or_else(corrupt)? as usize;
            let set = &mut m.sets[id];
            set.seen = seen;
            for _ in 0..len {
                let q = r.motor().ok_or_else(corrupt)?;
                set.members.push(q);
                set.columns.push(chordal(&q));
            }
        }
        m.record_events = record;
        let stride = m.rho.n;
        for i in 0..n {
            let row = r.f32s(n).ok_or_else(corrupt)?;
            m.rho.values[i * stride..i * stride + n].copy_from_slice(&row);
            for j in 0..n {
                m.closest[i * stride + j] = r.u32().ok_or_else(corrupt)?;
            }
        }
        if r.at != bytes.len() {
            return Err(corrupt());
        }
        Ok(m)
    }
}

fn put_u32(w: &mut Vec<u8>, v: u32) {
    w.extend_from_slice(&v.to_le_bytes());
}
fn put_u64(w: &mut Vec<u8>, v: u64) {
    w.extend_from_slice(&v.to_le_bytes());
}
fn put_f64(w: &mut Vec<u8>, v: f64) {
    w.extend_from_slice(&v.to_le_bytes());
}
fn put_f32s(w: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        w.extend_from_slice(&x.to_le_bytes());
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Option<&[u8]> {
        let end = self.at.checked_add(n)?;
        let out = self.bytes.get(self.at..end)?;
        self.at = end;
        Some(out)
    }
    fn u32(&mut self) -> Option<u32> {
        self.take(4).and_then(|b| b.try_into().ok()).map(u32::from_le_bytes)
    }
    fn u64(&mut self) -> Option<u64> {
        self.take(8).and_then(|b| b.try_into().ok()).map(u64::from_le_bytes)
    }
    fn f64(&mut self) -> Option<f64> {
        self.take(8).and_then(|b| b.try_into().ok()).map(f64::from_le_bytes)
    }
    fn f32s(&mut self, n: usize) -> Option<Vec<f32>> {
        let b = self.take(n.checked_mul(4)?)?;
        Some(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }
    fn motor(&mut self) -> Option<[f32; JOINTS]> {
        let v = self.f32s(JOINTS)?;
        Some(std::array::from_fn(|p| v[p]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::sensation_distance2;
    use crate::world::Body;
    use std::sync::atomic::AtomicU64;

    fn scenario(sets: &[&str]) -> Config {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Config::from_toml_str("", Path::new("test.toml"), &sets).unwrap()
    }

    fn contacts(config: &Config) -> Contacts {
        crate::world::explore(&Body::new(config), config.seed, &config.explore, 2, &AtomicU64::new(0))
    }

    /// The projected lookup finds exactly the target a scan of all targets finds within the
    /// radius (δ/2 for membership, and wider radii that hold several targets).
    #[test]
    fn projected_lookup_equals_a_scan_of_every_target() {
        for sets in [
            vec!["explore.walks=4", "explore.steps=50000", "map.targets=150", "map.calibration_contacts=600"],
            vec![
                "explore.walks=8",
                "explore.steps=100000",
                "end_effector.fingertips=2",
                "map.targets=30",
                "map.calibration_contacts=100",
            ],
        ] {
            let config = scenario(&sets);
            let c = contacts(&config);
            let mut m = OnlineMapper::new(&config).unwrap();
            m.ingest_contacts(&c, 500).unwrap();
            let projected = m.projected.clone().expect("all targets chosen");
            let delta = m.delta().unwrap();
            let mut members = 0;
            for radius in [delta / 2.0, delta, 3.0 * delta] {
                for k in 0..c.len() {
                    let s = c.sensation_of(k);
                    let scan = (0..m.len())
                        .map(|t| (t, sensation_distance2(&m.targets[t * m.fields..(t + 1) * m.fields], s)))
                        .filter(|&(_, d2)| (d2 as f64).sqrt() <= radius)
                        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
                    assert_eq!(projected.within(s, &m.targets, radius), scan, "{sets:?} contact {k} radius {radius}");
                    assert_eq!(
                        projected.within_body(s, &m.targets, radius),
                        scan,
                        "portable: {sets:?} contact {k} radius {radius}"
                    );
                    members += usize::from(radius == delta / 2.0 && scan.is_some());
                }
            }
            assert!(members > c.len() / 10, "{sets:?}: {members} of {} within δ/2", c.len());
        }
    }

    /// Asserts that for every key the window starts at or before the first target (in `order`)
    /// whose first coordinate reaches it; returns how many targets it starts early in all.
    fn assert_window_starts_in_time(p: &ProjectedTargets, keys: &[f32]) -> usize {
        let firsts: Vec<f32> = (0..p.order.len()).map(|k| p.first(k)).collect();
        let mut before = 0;
        for &key in keys {
            let first_reaching = firsts.partition_point(|&f| f < key);
            let start = p.window_start(key);
            assert!(
                start <= first_reaching,
                "{} targets, key {key}: start {start} past {first_reaching}",
                firsts.len()
            );
            before += first_reaching - start;
        }
        before
    }

    /// The window starts at or before the first target whose first coordinate reaches the key
    /// (for keys at, between, before and past the targets'), and on average less than one target
    /// before it.
    #[test]
    fn window_starts_at_or_just_before_the_first_target_reaching_the_key() {
        let config =
            scenario(&["explore.walks=4", "explore.steps=50000", "map.targets=150", "map.calibration_contacts=600"]);
        let c = contacts(&config);
        let mut m = OnlineMapper::new(&config).unwrap();
        m.ingest_contacts(&c, 500).unwrap();
        let p = m.projected.clone().expect("all targets chosen");
        let n = p.order.len();
        let firsts: Vec<f32> = (0..n).map(|k| p.first(k)).collect();
        assert!(firsts.windows(2).all(|w| w[0] <= w[1]));
        let (lo, hi) = (firsts[0], firsts[n - 1]);
        let mut keys: Vec<f32> = firsts.iter().flat_map(|&f| [f, f.next_down(), f.next_up()]).collect();
        keys.extend((0..=1000).map(|k| lo - 1.0 + (hi - lo + 2.0) * k as f32 / 1000.0));
        keys.extend([f32::NEG_INFINITY, f32::INFINITY]);
        let before = assert_window_starts_in_time(&p, &keys);
        assert!((before as f64) < keys.len() as f64, "{before} targets before the window over {} keys", keys.len());
    }

    /// The window's start for degenerate targets (one, all alike, two values) and keys (NaN,
    /// infinities, the targets' neighbouring floats) is never past the first target reaching
    /// the key.
    #[test]
    fn window_start_with_degenerate_targets_and_keys() {
        let fields = 3;
        let one = vec![0.25f32; fields];
        let alike: Vec<f32> = (0..50 * fields).map(|_| 0.5).collect();
        let two: Vec<f32> = (0..40 * fields).map(|k| if (k / fields) % 2 == 0 { 0.1 } else { 0.9 }).collect();
        for targets in [one, alike, two] {
            let p = ProjectedTargets::new(&targets, fields);
            let firsts: Vec<f32> = (0..p.order.len()).map(|k| p.first(k)).collect();
            let mut keys = vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 0.0, -0.0, f32::MAX, f32::MIN];
            keys.extend(firsts.iter().flat_map(|&f| [f, f.next_down(), f.next_up()]));
            assert_window_starts_in_time(&p, &keys);
        }
    }

    /// The lookup equals a scan for sensations whose length is not a multiple of the
    /// projection's four partial sums (7 fields: the remainder's fields count too).
    #[test]
    fn projected_lookup_equals_a_scan_with_seven_fields() {
        let mut rng = crate::rng::WalkRng::seed_from_u64(5);
        let fields = 7;
        let targets: Vec<f32> = (0..300 * fields).map(|_| rng.unit() as f32).collect();
        let p = ProjectedTargets::new(&targets, fields);
        for _ in 0..2000 {
            let s: Vec<f32> = (0..fields).map(|_| rng.unit() as f32).collect();
            let naive: Vec<f32> =
                (0..PROJECTED_AXES).map(|a| (0..fields).map(|f| p.weights[f][a] * (s[f] - p.mean[f])).sum()).collect();
            for (a, (&got, want)) in p.project(&s).iter().zip(naive).enumerate() {
                assert!((got - want).abs() < 1e-5, "axis {a}: {got} against {want}");
            }
            for radius in [0.1, 0.3, 0.6] {
                let scan = (0..300)
                    .map(|t| (t, sensation_distance2(&targets[t * fields..(t + 1) * fields], &s)))
                    .filter(|&(_, d2)| (d2 as f64).sqrt() <= radius)
                    .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
                assert_eq!(p.within(&s, &targets, radius), scan);
                assert_eq!(p.within_body(&s, &targets, radius), scan);
            }
        }
    }

    /// Deferring the flush over several batches gives the same map as flushing every batch.
    #[test]
    fn deferred_batches_give_the_map_of_flushed_ones() {
        for cap in ["map.member_cap=0", "map.member_cap=4"] {
            let config = scenario(&[
                "explore.walks=4",
                "explore.steps=50000",
                "map.targets=100",
                "map.calibration_contacts=300",
                cap,
            ]);
            let c = contacts(&config);
            let (mut each, mut grouped) = (OnlineMapper::new(&config).unwrap(), OnlineMapper::new(&config).unwrap());
            for (k, start) in (0..c.len()).step_by(50).enumerate() {
                let end = (start + 50).min(c.len());
                let (motor, sensation) = (&c.motor[start..end], &c.sensation[start * c.fields..end * c.fields]);
                each.ingest_batch(k as u64, motor, sensation).unwrap();
                grouped.ingest_batch_deferred(k as u64, motor, sensation).unwrap();
                if k % 7 == 6 {
                    grouped.flush_pending();
                }
            }
            grouped.flush_pending();
            assert_eq!(each.to_kernel_map(), grouped.to_kernel_map(), "{cap}");
            assert_eq!(each.rho().values, grouped.rho().values, "{cap}");
        }
    }

    /// rho~ on demand equals the all-pairs shortest paths of the current rho after every batch,
    /// whether it was computed whole or updated from the entries lowered since.
    #[test]
    fn rho_tilde_on_demand_equals_the_shortest_paths_of_rho() {
        for cap in ["map.member_cap=0", "map.member_cap=3"] {
            let config = scenario(&[
                "explore.walks=4",
                "explore.steps=50000",
                "map.targets=80",
                "map.calibration_contacts=300",
                cap,
            ]);
            let c = contacts(&config);
            let mut m = OnlineMapper::new(&config).unwrap();
            for (k, start) in (0..c.len()).step_by(5).enumerate() {
                let end = (start + 5).min(c.len());
                m.ingest_batch(k as u64, &c.motor[start..end], &c.sensation[start * c.fields..end * c.fields]).unwrap();
                if m.len() < 2 {
                    continue;
                }
                let expected = crate::metric::floyd_warshall(&m.rho());
                let got = m.rho_tilde(2).clone();
                assert_eq!(got.n, expected.n);
                for (a, b) in got.values.iter().zip(&expected.values) {
                    assert!(a == b || (a - b).abs() <= 1e-4 * b.abs().max(1.0), "{cap}, batch {k}: {a} vs {b}");
                }
            }
            let counts = m.tilde_counts();
            assert!(counts.full >= 1 && counts.incremental >= 10, "{cap}: {counts:?}");
        }
    }

    /// The cell index's passes give the same candidates and choose the same cells at every
    /// instruction level, also for queries within rounding of a member or of a bound (the
    /// AVX-512 passes filter by dot products first: they must drop nothing the exact test keeps).
    #[test]
    fn cell_index_passes_agree_across_instruction_sets() {
        use crate::metric::{pair_isa, PairIsa};
        // One group of cells partly filled (parts of it without cells), then several groups.
        for (steps, groups) in [(50_000, 1..2), (1_400_000, 3..usize::MAX)] {
            let config = scenario(&[
                "explore.walks=4",
                &format!("explore.steps={steps}"),
                "map.targets=120",
                "map.calibration_contacts=400",
            ]);
            let mut m = OnlineMapper::new(&config).unwrap();
            m.set_cell_index_min_members(300);
            m.ingest_contacts(&contacts(&config), 97).unwrap();
            assert!(
                groups.contains(&m.cells.group_count()) && (steps > 50_000 || m.cells.cell_count() < 32),
                "{} cells",
                m.cells.cell_count()
            );
            // Queries: every 7th member as it is (distance 0 to it) and moved by 1e-4 and by -3e-5 on
            // one coordinate (pairs within the filters' rounding margin), asked for another set.
            let mut queries = Vec::new();
            let mut set_of = Vec::new();
            for (i, s) in m.sets.iter().enumerate() {
                for row in s.columns.rows().iter().step_by(7) {
                    for shift in [0.0f32, 1e-4, -3e-5] {
                        let mut q = *row;
                        q[(i + queries.len()) % CHORDAL] += shift;
                        queries.push(q);
                        set_of.push(((i + 1) % m.sets.len()) as u32);
                    }
                }
            }
            let rho = m.rho.clone();
            let mut run = |isa| {
                let mut out = Vec::new();
                m.cells.candidates_on(isa, &queries, &set_of, &rho, &mut out);
                out.sort_by_key(|a| (a.0, a.1, a.3));
                let visits = m.cells.last_visits();
                let picks: Vec<(usize, usize)> = queries.iter().map(|q| m.cells.pick_on(isa, q)).collect();
                (out, visits, picks)
            };
            let portable = run(PairIsa::Portable);
            assert!(!portable.0.is_empty(), "some queries lie nearer than their sets' rho");
            for isa in [PairIsa::Avx2, PairIsa::Avx512] {
                if pair_isa() == isa || (isa == PairIsa::Avx2 && pair_isa() == PairIsa::Avx512) {
                    assert_eq!(run(isa), portable, "{isa:?}");
                }
            }
        }
    }

    #[test]
    fn cell_index_candidates_are_the_same_on_any_number_of_threads() {
        let config =
            scenario(&["explore.walks=4", "explore.steps=700000", "map.targets=120", "map.calibration_contacts=400"]);
        let mut m = OnlineMapper::new(&config).unwrap();
        m.set_cell_index_min_members(300);
        m.ingest_contacts(&contacts(&config), 97).unwrap();
        // Every 3rd member, moved by 1e-3 on one coordinate and asked for another set: enough
        // queries for three threads, some nearer than their sets' rho.
        let (mut queries, mut set_of) = (Vec::new(), Vec::new());
        for (i, s) in m.sets.iter().enumerate() {
            for row in s.columns.rows().iter().step_by(3) {
                let mut q = *row;
                q[queries.len() % CHORDAL] += 1e-3;
                queries.push(q);
                set_of.push(((i + 1) % m.sets.len()) as u32);
            }
        }
        assert!(queries.len() >= 3 * crate::map::cells::MIN_QUERIES_PER_THREAD, "{} queries", queries.len());
        let rho = m.rho.clone();
        use crate::metric::{pair_isa, PairIsa};
        for isa in [PairIsa::Portable, PairIsa::Avx2, PairIsa::Avx512] {
            if !(isa == PairIsa::Portable
                || pair_isa() == isa
                || (isa == PairIsa::Avx2 && pair_isa() == PairIsa::Avx512))
            {
                continue;
            }
            let mut run = |threads| {
                m.cells.threads = threads;
                m.cells.most_threads = 0;
                let mut out = Vec::new();
                m.cells.candidates_on(isa, &queries, &set_of, &rho, &mut out);
                assert_eq!(m.cells.most_threads, threads);
                (out, m.cells.last_visits_in_order())
            };
            let one = run(1);
            assert!(one.0.len() > 10, "{} candidates", one.0.len());
            // The same candidates and visits in the same order (neither sorted here).
            assert_eq!(run(2), one, "{isa:?}");
            assert_eq!(run(3), one, "{isa:?}");
        }
    }

    #[test]
    fn bound_refresh_on_threads_gives_the_same_bounds() {
        // More than two tiles of sets (map::cells::REFRESH_TILE = 128), the last one partial,
        // and several blocks of 64 cells and several groups in each row.
        let config =
            scenario(&["explore.walks=4", "explore.steps=2000000", "map.targets=333", "map.calibration_contacts=1200"]);
        let mut m = OnlineMapper::new(&config).unwrap();
        m.set_cell_index_min_members(300);
        m.ingest_contacts(&contacts(&config), 5000).unwrap();
        assert!(
            m.cells.is_built() && m.sets.len() > 2 * 128 && !m.sets.len().is_multiple_of(128),
            "{} sets",
            m.sets.len()
        );
        assert!(m.cells.cell_count() > 2 * 64 && m.cells.group_count() > 2, "{} cells", m.cells.cell_count());
        let rho = m.rho.clone();
        let mut run = |threads, used| {
            m.cells.threads = threads;
            m.cells.most_refresh_threads = 0;
            m.cells.refresh_bounds(&rho);
            assert_eq!(m.cells.most_refresh_threads, used, "{threads} threads asked");
            m.cells.bounds()
        };
        let one = run(1, 1);
        // Every cell here holds sets other than i, at a rho above 0: no bound is left at 0.
        assert!(one.0.iter().all(|&b| b > 0.0) && one.1.iter().all(|&b| b > 0.0), "bounds left at 0");
        // (7 threads for 3 tiles: 3 run.)
        assert!(run(2, 2) == one && run(3, 3) == one && run(7, 3) == one, "the bounds differ");
    }

    #[test]
    fn pass_2_runs_of_cells_cover_every_cell_once() {
        use crate::map::cells::runs_of_cells;
        let mut rng = crate::rng::WalkRng::seed_from_u64(7);
        for cells in [1usize, 2, 3, 17, 500] {
            for threads in [2usize, 3, 8, 600] {
                // Visits per cell: none, all in one cell, or random with empty cells.
                for kind in 0..3 {
                    let mut start = vec![0u32; cells + 1];
                    for c in 0..cells {
                        let visits = match kind {
                            0 => 0,
                            1 => (c == cells / 2) as u32 * 1000,
                            _ => ((rng.next_u64() % 4) as u32).saturating_sub(1) * 7,
                        };
                        start[c + 1] = start[c] + visits;
                    }
                    let bounds = runs_of_cells(&start, threads);
                    assert_eq!(bounds.len(), threads + 1);
                    assert_eq!((bounds[0], bounds[threads]), (0, cells));
                    assert!(bounds.windows(2).all(|w| w[0] <= w[1]), "{bounds:?}");
                    // No run holds much more than its share of the visits.
                    let total = start[cells] as u64;
                    let most = (0..cells).map(|c| (start[c + 1] - start[c]) as u64).max().unwrap_or(0);
                    for t in 0..threads {
                        let held = (start[bounds[t + 1]] - start[bounds[t]]) as u64;
                        assert!(held <= total / threads as u64 + most + 1, "run {t} holds {held} of {total}");
                    }
                }
            }
        }
    }

    /// Feeds `c` to a new mapper (set up by `setup`) on `threads` threads, in batches of `batch`
    /// contacts with its change feed on, and returns it with its snapshot's bytes (written in
    /// `dir`) and its events.
    fn fed_on_threads(
        config: &Config,
        c: &Contacts,
        dir: &Path,
        threads: usize,
        batch: usize,
        setup: impl FnOnce(&mut OnlineMapper),
    ) -> (OnlineMapper, Vec<u8>, Vec<MapEvent>) {
        let mut m = OnlineMapper::new(config).unwrap();
        setup(&mut m);
        m.set_threads(threads);
        m.set_record_events(true);
        m.ingest_contacts(c, batch).unwrap();
        let path = dir.join(format!("t{threads}.snapshot"));
        m.save(&path).unwrap();
        let events = m.drain_events();
        (m, std::fs::read(&path).unwrap(), events)
    }

    #[test]
    fn flush_on_threads_gives_the_same_snapshot() {
        // (Several groups of cells of up to 128 members by the end.)
        let config =
            scenario(&["explore.walks=4", "explore.steps=1400000", "map.targets=120", "map.calibration_contacts=400"]);
        let c = contacts(&config);
        let dir = std::env::temp_dir().join(format!("sm-threads-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let snapshot = |threads: usize| {
            // Batches large enough that their queries go to several threads.
            let (m, bytes, events) =
                fed_on_threads(&config, &c, &dir, threads, 4000, |m| m.set_cell_index_min_members(300));
            assert!(m.cells.is_built() && m.cells.group_count() > 1, "{} cells", m.cells.cell_count());
            assert_eq!(m.cells.most_threads, threads, "the most threads the index's passes ran on");
            (bytes, events, m.stats().rho_updates)
        };
        let one = snapshot(1);
        assert!(one.2 > 0);
        // The same snapshot bytes and the same change feed, event for event.
        assert!(snapshot(2) == one && snapshot(3) == one, "the snapshots or the change feeds differ");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn plain_pass_on_threads_gives_the_same_snapshot() {
        // No cell index: every flush takes the plain pass, split by sets among the threads.
        let config =
            scenario(&["explore.walks=4", "explore.steps=300000", "map.targets=120", "map.calibration_contacts=400"]);
        let c = contacts(&config);
        let dir = std::env::temp_dir().join(format!("sm-plain-threads-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let snapshot = |threads: usize| {
            let (m, bytes, events) = fed_on_threads(&config, &c, &dir, threads, 1000, |m| {
                m.set_cell_index_min_members(usize::MAX);
                m.plain_pairs_per_thread = 1000;
            });
            assert!(!m.cells.is_built());
            assert_eq!(m.most_plain_threads, threads, "the most threads a plain pass ran on");
            (bytes, events, m.stats().rho_updates, m.rho())
        };
        let one = snapshot(1);
        assert!(one.2 > 0);
        // No cap, so no entry rises: every rho event lowers its entry strictly, one event per
        // update (as setting rho set by set does; a pass that let equal pairs through would
        // emit more).
        let mut last = std::collections::HashMap::new();
        let mut events = 0u64;
        for e in &one.1 {
            if let MapEvent::Rho { i, j, value } = *e {
                let before = last.insert((i.min(j), i.max(j)), value).unwrap_or(f32::INFINITY);
                assert!(value < before, "rho({i}, {j}) went from {before} to {value}");
                events += 1;
            }
        }
        assert_eq!(events, one.2);
        // Exact: the rho of the members, by brute force.
        let mut m = OnlineMapper::new(&config).unwrap();
        m.set_cell_index_min_members(usize::MAX);
        m.ingest_contacts(&c, 1000).unwrap();
        let brute = crate::metric::rho_brute_force(&m.to_kernel_map());
        assert_eq!(brute.n, one.3.n);
        for (b, o) in brute.values.iter().zip(&one.3.values) {
            assert!(b == o || (b - o).abs() < 1e-5, "rho {o} against {b} by brute force");
        }
        // The same snapshot bytes and the same change feed, event for event.
        assert!(snapshot(2) == one && snapshot(3) == one, "the snapshots or the change feeds differ");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn online_rho_equals_batch_rho_of_the_same_members() {
        for sets in [
            vec!["explore.walks=4", "explore.steps=50000", "map.targets=120", "map.calibration_contacts=400"],
            vec!["explore.walks=4", "explore.steps=50000", "map.targets=150", "map.delta=0.15"],
            vec![
                "explore.walks=4",
                "explore.steps=50000",
                "map.targets=100",
                "map.calibration_contacts=300",
                "map.member_cap=5",
            ],
            vec![
                "explore.walks=4",
                "explore.steps=50000",
                "map.targets=100",
                "map.calibration_contacts=300",
                "map.member_cap=5",
                "map.cap_policy=\"keep-first\"",
            ],
        ] {
            let config = scenario(&sets);
            let c = contacts(&config);
            let mut m = OnlineMapper::new(&config).unwrap();
            m.ingest_contacts(&c, 97).unwrap();
            // The same through the cell index (map::cells) from 300 members on: the same rho.
            let mut indexed = OnlineMapper::new(&config).unwrap();
            indexed.set_cell_index_min_members(300);
            indexed.ingest_contacts(&c, 97).unwrap();
            assert!(indexed.cells.is_built() || indexed.members() < 300, "{sets:?}");
            assert_eq!(indexed.rho(), m.rho(), "{sets:?}: rho through the cell index");
            assert_eq!(indexed.to_kernel_map(), m.to_kernel_map());
            let map = m.to_kernel_map();
            assert!(map.len() > 20, "{sets:?}: {} sets", map.len());
            let brute = crate::metric::rho_brute_force(&map);
            let online = m.rho();
            for i in 0..map.len() {
                for j in 0..map.len() {
                    assert!(
                        (online.get(i, j) - brute.get(i, j)).abs() < 1e-5 || online.get(i, j) == brute.get(i, j),
                        "{sets:?} rho({i},{j})"
                    );
                }
            }
            // Targets ≥ δ apart; with a cap, no set is larger than it.
            for i in 0..map.len() {
                for j in i + 1..map.len() {
                    assert!(sensation_distance2(map.target(i), map.target(j)).sqrt() as f64 >= map.delta - 1e-6);
                }
                if let Some(cap) = config.map.member_cap {
                    assert!(map.set_size(i) <= cap);
                }
            }
            // Every kept member came from a contact within δ/2 of its set's target.
            for i in 0..map.len() {
                for q in map.set(i) {
                    let k = c.motor.iter().position(|x| x == q).unwrap();
                    let d = sensation_distance2(map.target(i), c.sensation_of(k)).sqrt() as f64;
                    assert!(d <= map.delta / 2.0 + 1e-6);
                }
            }
        }
    }

    #[test]
    fn auto_delta_matches_the_batch_rule_on_the_calibration_contacts() {
        let config =
            scenario(&["explore.walks=4", "explore.steps=50000", "map.targets=100", "map.calibration_contacts=500"]);
        let c = contacts(&config);
        let mut m = OnlineMapper::new(&config).unwrap();
        m.ingest_contacts(&c, 64).unwrap();
        let batch = crate::map::build_kernel_sets(&c.prefix(500), 100, Delta::Auto);
        assert_eq!(m.delta(), Some(batch.delta));
        assert_eq!(m.to_kernel_map().targets, batch.targets);
        assert_eq!(m.stats().calibration_contacts, 500);
    }

    #[test]
    fn sequence_gaps_and_duplicates_are_counted() {
        let config = scenario(&["map.delta=0.2", "map.targets=10"]);
        let mut m = OnlineMapper::new(&config).unwrap();
        let q = [[0.1f32; JOINTS]];
        let s = vec![0.5f32; 20];
        assert!(m.ingest_batch(0, &q, &s).unwrap());
        assert!(m.ingest_batch(3, &q, &s).unwrap());
        assert!(!m.ingest_batch(2, &q, &s).unwrap());
        assert!(!m.ingest_batch(3, &q, &s).unwrap());
        let st = m.stats();
        assert_eq!((st.batches, st.missing_batches, st.duplicate_batches), (2, 2, 2));
        assert!(matches!(m.ingest_batch(4, &q, &s[..5]), Err(MapError::WrongWidth { .. })));
    }

    #[test]
    fn snapshot_restart_gives_the_uninterrupted_map() {
        for sets in [
            vec![
                "explore.walks=4",
                "explore.steps=40000",
                "map.targets=80",
                "map.calibration_contacts=300",
                "map.member_cap=6",
            ],
            vec!["explore.walks=4", "explore.steps=40000", "map.targets=80", "map.calibration_contacts=100000"],
        ] {
            // The plain flush, and the cell index from a few hundred members on.
            for index_from in [usize::MAX, 200] {
                let config = scenario(&sets);
                let c = contacts(&config);
                let half = c.len() / 2;
                let mut whole = OnlineMapper::new(&config).unwrap();
                whole.set_cell_index_min_members(index_from);
                whole.ingest_contacts(&c, 50).unwrap();

                let dir = tempfile::tempdir().unwrap();
                let path = dir.path().join("map.snapshot");
                let mut first = OnlineMapper::new(&config).unwrap();
                first.set_cell_index_min_members(index_from);
                first.ingest_contacts(&c.prefix(half), 50).unwrap();
                first.save(&path).unwrap();
                drop(first);
                let mut resumed = OnlineMapper::load(&path, &config).unwrap();
                resumed.set_cell_index_min_members(index_from);
                let rest = Contacts {
                    fields: c.fields,
                    motor: c.motor[half..].to_vec(),
                    sensation: c.sensation[half * c.fields..].to_vec(),
                    sample_index: c.sample_index[half..].to_vec(),
                };
                resumed.ingest_contacts(&rest, 50).unwrap();
                resumed.finish_calibration();
                whole.finish_calibration();
                assert_eq!(whole.cells.is_built(), index_from < whole.members(), "{sets:?}");
                assert!(resumed.len() > 10);
                // Batch boundaries differ, so compare the maps and rho, not the batch counters.
                assert_eq!(resumed.to_kernel_map(), whole.to_kernel_map(), "{sets:?}");
                assert_eq!(resumed.rho(), whole.rho());
                let (a, b) = (dir.path().join("a"), dir.path().join("b"));
                resumed.save(&a).unwrap();
                whole.save(&b).unwrap();
                assert_eq!(resumed.stats().members, whole.stats().members);
                // The snapshots agree past the counters (the batch counts differ by the restart).
                let (sa, sb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
                let counters = 8 + 4 + 8 + 8 + 8 + 8 + 8 + 10 * 8;
                assert_eq!(sa.len(), sb.len());
                assert!(
                    sa[counters..] == sb[counters..],
                    "{sets:?}: snapshots differ past the counters (index from {index_from})"
                );
            }
        }
    }

    #[test]
    fn snapshots_of_another_scenario_or_version_are_refused() {
        let config = scenario(&["map.delta=0.2", "map.targets=10"]);
        let m = OnlineMapper::new(&config).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("map.snapshot");
        m.save(&path).unwrap();
        let other = scenario(&["map.delta=0.2", "map.targets=10", "seed=9"]);
        let err = OnlineMapper::load(&path, &other).err().unwrap();
        assert!(matches!(err, MapError::ScenarioMismatch { .. }), "{err}");
        assert!(err.to_string().contains(&format!("{:016x}", other.fingerprint())));
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[8] = 99;
        std::fs::write(&path, &bytes).unwrap();
        assert!(matches!(OnlineMapper::load(&path, &config), Err(MapError::SnapshotVersion { found: 99, .. })));
        std::fs::write(&path, b"hello").unwrap();
        assert!(matches!(OnlineMapper::load(&path, &config), Err(MapError::NotASnapshot { .. })));
        m.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        assert!(OnlineMapper::load(&path, &config).is_err());
    }

    #[test]
    fn change_feed_rebuilds_the_map() {
        let config =
            scenario(&["explore.walks=2", "explore.steps=40000", "map.targets=60", "map.calibration_contacts=200"]);
        let c = contacts(&config);
        let mut m = OnlineMapper::new(&config).unwrap();
        let mut targets: Vec<Vec<f32>> = Vec::new();
        let mut members: Vec<Vec<[f32; JOINTS]>> = Vec::new();
        let mut rho = std::collections::HashMap::new();
        for (seq, chunk) in (0..c.len()).collect::<Vec<_>>().chunks(40).enumerate() {
            let (a, b) = (chunk[0], chunk[chunk.len() - 1] + 1);
            m.ingest_batch(seq as u64, &c.motor[a..b], &c.sensation[a * c.fields..b * c.fields]).unwrap();
            for e in m.drain_events() {
                match e {
                    MapEvent::NewTarget { sensation, .. } => {
                        targets.push(sensation);
                        members.push(Vec::new());
                    }
                    MapEvent::NewMember { set, motor, replaced } => match replaced {
                        Some(slot) => members[set as usize][slot as usize] = motor,
                        None => members[set as usize].push(motor),
                    },
                    MapEvent::Rho { i, j, value } => {
                        rho.insert((i.min(j), i.max(j)), value);
                    }
                }
            }
        }
        let map = m.to_kernel_map();
        assert_eq!(targets.concat(), map.targets);
        for i in 0..map.len() {
            assert_eq!(members[i], map.set(i));
        }
        let r = m.rho();
        for ((i, j), v) in rho {
            assert_eq!(r.get(i as usize, j as usize), v);
        }
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        /// Contacts with random motor configurations and sensations on a curve in R^3 (so that
        /// sets have several members), fed in batches of random sizes.
        fn run(
            seed: u64,
            n: usize,
            delta: f64,
            cap: Option<usize>,
            policy: &str,
            batch: usize,
            cells: bool,
        ) -> (OnlineMapper, Contacts) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
            let mut c = Contacts::new(3);
            for i in 0..n {
                let t: f32 = rng.random_range(0.0..6.0);
                let s = [t.cos() * 0.5 + 0.5, t.sin() * 0.5 + 0.5, rng.random_range(0.0..0.05)];
                let q = std::array::from_fn(|p| (t + p as f32 * 0.3 + rng.random_range(-0.3..0.3)).sin() * 3.0);
                c.push(q, &s, i as u64);
            }
            let mut sets = vec![
                "map.targets=60".to_string(),
                format!("map.delta={delta}"),
                format!("map.cap_policy=\"{policy}\""),
                format!("seed={seed}"),
                "body.fields=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]".to_string(),
            ];
            if let Some(cap) = cap {
                sets.push(format!("map.member_cap={cap}"));
            }
            let config = Config::from_toml_str("", Path::new("prop.toml"), &sets).unwrap();
            let mut m = OnlineMapper::new(&config).unwrap();
            if cells {
                m.set_cell_index_min_members(16);
            }
            m.ingest_contacts(&c, batch).unwrap();
            (m, c)
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(24))]
            #[test]
            fn invariants_hold(seed in 0u64..1000, n in 50usize..600, delta in 0.05f64..0.4, cap in prop::option::of(1usize..8), keep_first in any::<bool>(), batch in 1usize..200, cells in any::<bool>()) {
                let policy = if keep_first { "keep-first" } else { "reservoir" };
                let (m, c) = run(seed, n, delta, cap, policy, batch, cells);
                let map = m.to_kernel_map();
                // Targets pairwise at least δ apart.
                for i in 0..map.len() {
                    for j in i + 1..map.len() {
                        prop_assert!(sensation_distance2(map.target(i), map.target(j)).sqrt() as f64 >= delta - 1e-6);
                    }
                }
                // Every member comes from a contact within δ/2 of its set's target.
                for i in 0..map.len() {
                    if let Some(cap) = cap {
                        prop_assert!(map.set_size(i) <= cap);
                    }
                    for q in map.set(i) {
                        let k = c.motor.iter().position(|x| x == q).unwrap();
                        prop_assert!(sensation_distance2(map.target(i), c.sensation_of(k)).sqrt() as f64 <= delta / 2.0 + 1e-6);
                    }
                }
                // rho symmetric and equal to brute force; rho~ a metric equal to all-pairs shortest paths.
                let rho = m.rho();
                let brute = crate::metric::rho_brute_force(&map);
                for i in 0..map.len() {
                    for j in 0..map.len() {
                        prop_assert_eq!(rho.get(i, j), rho.get(j, i));
                        let (a, b) = (rho.get(i, j), brute.get(i, j));
                        prop_assert!(a == b || (a - b).abs() < 1e-5, "rho({},{}) {} vs {}", i, j, a, b);
                    }
                }
                let tilde = crate::metric::shortest_paths(&rho, 2);
                let fw = crate::metric::floyd_warshall(&rho);
                for a in 0..map.len() {
                    for b in 0..map.len() {
                        let x = tilde.get(a, b);
                        prop_assert!(x == fw.get(a, b) || (x - fw.get(a, b)).abs() < 1e-4);
                        for k in 0..map.len() {
                            if tilde.get(a, k).is_finite() && tilde.get(k, b).is_finite() {
                                prop_assert!(x <= tilde.get(a, k) + tilde.get(k, b) + 1e-4);
                            }
                        }
                    }
                }
            }
        }
    }
}
