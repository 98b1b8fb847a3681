//! A spatial index over every member of every kernel set, for the online mapper's flush: which
//! kept members might be nearer to a new member than its set's current rho to theirs.
//!
//! Kernel sets interleave in motor space (a cell of 64 neighbouring members holds ~27 sets), so
//! a bound per set prunes little: the bounding box of a whole set lies within the rho of a new
//! member's set to it for 97.6% of the pairs (reference sphere, 10^7 samples). A bound per
//! *place* does: the members are split (k-d, widest chordal coordinate at the median) into
//! cells of 64–[`CELL_MEMBERS`], each with its bounding box and, for every set i,
//! `cell_bound[i][cell]` ≥ the largest widened rho(i, j)² over the sets j present in the cell.
//! A new member of set i need only look at the cells whose box is within that bound; cells come
//! in groups of [`CELLS_PER_GROUP`] with the same two summaries. A new member then visits ~160
//! cells whatever the map's size (of 4 096 at 3·10^5 members, of 8 192 at 8.5·10^5).
//!
//! [`CellIndex::candidates`] works on a whole batch in two passes, so that memory is read in
//! order: first each new member lists the cells it must visit (boxes only, a few KB per group),
//! then each listed cell is read once for all the new members that listed it, every member
//! against the cell's bound, then against a byte-sized level of its own set's rho (`rho_code`,
//! a quarter of rho's size, so that it stays in cache), and only then exactly. On AVX-512 both
//! passes test 16 boxes a comparison (on AVX2 8, and pass 1 tests a group's cells only in the
//! parts of [`PART_CELLS`] whose own box lies within the group's bound), and the second filters
//! members by dot products first ([`crate::metric::dot_floor`]: 12 fused multiply-adds per 16
//! members, four new members per load of a chunk), then measures the few it keeps exactly;
//! every level visits the same cells and gives the same candidates (tested). With
//! [`CellIndex::threads`] > 1 (`OnlineMapper::set_threads`) pass 1 splits the queries and pass 2
//! the cells among named scoped threads (a call with fewer than 2 × [`MIN_QUERIES_PER_THREAD`]
//! queries stays on the caller's), and the parts are joined in order: the same visits and
//! candidates in the same order as on one thread (tested).
//!
//! Bounds only need to stay upper bounds. rho falls as members arrive, which leaves them valid
//! but looser: they are recomputed once [`LOWERED_BEFORE_REFRESH`] × N entries fell. When an
//! entry rises (a reservoir replacement of a closest member), the bounds of the cells that hold
//! either set are raised at once; when a cell takes a set it did not hold, each set's row of
//! bounds is raised to cover that set's rho when a new member of its set is next about to read
//! it (one row, just before it is read, instead of N rows at every insert). Members added
//! between two builds join the cell whose box they widen least, of those the tightest (group
//! first, then cell); the whole index is built again once the members have grown by half.
//!
//! Results do not depend on the index's history: the candidates are every (new member, kept
//! member) pair strictly nearer than their sets' rho, whatever the cells, and the mapper keeps
//! per set pair the nearest with ties to the lowest slots.

use crate::metric::{chunk_distances2, PairIsa, SquareMatrix, FAR, LANES};
use crate::motor::CHORDAL;

/// The bounds of the sets `rows` (see [`CellIndex::refresh_bounds`]) into `cell_bound` and
/// `group_bound`, those rows of the index's bounds, on the instructions `isa`.
fn refresh_rows(
    isa: PairIsa,
    cells: &[Cell],
    groups: &[Group],
    rho: &SquareMatrix,
    rows: std::ops::Range<usize>,
    cell_bound: &mut [f32],
    group_bound: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn on_avx2(
        cells: &[Cell],
        groups: &[Group],
        rho: &SquareMatrix,
        rows: std::ops::Range<usize>,
        cell_bound: &mut [f32],
        group_bound: &mut [f32],
    ) {
        refresh_rows_body(cells, groups, rho, rows, cell_bound, group_bound)
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn on_avx512(
        cells: &[Cell],
        groups: &[Group],
        rho: &SquareMatrix,
        rows: std::ops::Range<usize>,
        cell_bound: &mut [f32],
        group_bound: &mut [f32],
    ) {
        refresh_rows_body(cells, groups, rho, rows, cell_bound, group_bound)
    }
    match isa {
        // SAFETY: pair_isa takes each only when the CPU reports its instructions.
        #[cfg(target_arch = "x86_64")]
        PairIsa::Avx512 => unsafe { on_avx512(cells, groups, rho, rows, cell_bound, group_bound) },
        #[cfg(target_arch = "x86_64")]
        PairIsa::Avx2 => unsafe { on_avx2(cells, groups, rho, rows, cell_bound, group_bound) },
        _ => refresh_rows_body(cells, groups, rho, rows, cell_bound, group_bound),
    }
}

/// Cell by cell, the largest widened rho row over the cell's sets (rows of rho are contiguous:
/// rho(j, ·) = rho(·, j)), 64 cells at a time, then written out set by set; a [`REFRESH_TILE`]
/// of the sets i at a time, so that the columns of rho read stay in cache (whole rows, 4 MB at
/// N = 1000, came from memory again for every cell). `rows` starts at a tile.
#[inline(always)]
fn refresh_rows_body(
    all_cells: &[Cell],
    groups: &[Group],
    rho: &SquareMatrix,
    rows: std::ops::Range<usize>,
    cell_bound: &mut [f32],
    group_bound: &mut [f32],
) {
    const BLOCK: usize = 64;
    let cells = all_cells.len();
    let mut block = vec![0f32; BLOCK * REFRESH_TILE];
    for first in rows.clone().step_by(REFRESH_TILE) {
        let tile = REFRESH_TILE.min(rows.end - first);
        let base = first - rows.start;
        for start in (0..cells).step_by(BLOCK) {
            let len = BLOCK.min(cells - start);
            block[..len * REFRESH_TILE].fill(0.0);
            for b in 0..len {
                let t = &mut block[b * REFRESH_TILE..b * REFRESH_TILE + tile];
                for &j in &all_cells[start + b].sets {
                    let at = j as usize * rho.n + first;
                    // (`max`, not a comparison and a select: the compiler made that a masked
                    // store, microcoded and slow on some CPUs; rho is never NaN.)
                    for (t, &v) in t.iter_mut().zip(&rho.values[at..at + tile]) {
                        *t = t.max(v * v * (1.0 + 4.0 * f32::EPSILON));
                    }
                }
            }
            for i in 0..tile {
                let row = &mut cell_bound[(base + i) * cells + start..(base + i) * cells + start + len];
                for (b, u) in row.iter_mut().enumerate() {
                    *u = block[b * REFRESH_TILE + i];
                }
            }
        }
    }
    let n_groups = groups.len();
    for i in 0..rows.len() {
        let row = &cell_bound[i * cells..(i + 1) * cells];
        let grow = &mut group_bound[i * n_groups..(i + 1) * n_groups];
        for (g, group) in groups.iter().enumerate() {
            grow[g] = row[group.cells.clone()].iter().fold(0f32, |m, &v| if v > m { v } else { m });
        }
    }
}

/// Cells `bounds[t]..bounds[t + 1]` for thread t of pass 2: runs of cells with about as many
/// visits each (`start`: the visits' prefix sums over the cells, one more entry than cells),
/// from 0 to the last cell, never decreasing. (The online mapper's plain pass splits its sets
/// the same way, by their members.)
pub(crate) fn runs_of_cells(start: &[u32], threads: usize) -> Vec<usize> {
    let cells = start.len() - 1;
    let total = start[cells] as u64;
    (0..=threads)
        .map(|t| {
            if t == threads {
                cells
            } else {
                start.partition_point(|&s| (s as u64) * (threads as u64) < total * t as u64).min(cells)
            }
        })
        .collect()
}

/// Queries a thread of [`CellIndex::candidates`] takes at least (fewer: fewer threads; a call
/// with fewer than twice as many stays on the caller's thread).
pub(crate) const MIN_QUERIES_PER_THREAD: usize = 256;

/// `work(t)` for t in `0..threads`, the first on the caller's thread and the others on named
/// scoped threads (on the caller's too if one cannot be started), the results in `t`'s order;
/// a panic in any is raised again here.
pub(crate) fn on_threads<T: Send>(threads: usize, name: &str, work: impl Fn(usize) -> T + Sync) -> Vec<T> {
    std::thread::scope(|scope| {
        let work = &work;
        let spawned: Vec<Option<std::thread::ScopedJoinHandle<'_, T>>> = (1..threads)
            .map(|t| std::thread::Builder::new().name(format!("{name}-{t}")).spawn_scoped(scope, move || work(t)).ok())
            .collect();
        let mut results = vec![work(0)];
        for (k, handle) in spawned.into_iter().enumerate() {
            results.push(match handle {
                Some(h) => h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)),
                None => work(k + 1),
            });
        }
        results
    })
}

/// Members per cell when the index is built (the median splits leave cells of 64–128). Measured
/// on the reference sphere (AVX2): cells of at most 64 read half as many members a new member
/// (9 500 against 17 000 at 8.5·10^5 members) but test twice as many boxes in pass 1; the growth
/// to 10^6 members on one core took 42.7–43.7 s against 40.3–41.3 s with 128 (alternating runs;
/// 12 batches at 8.5·10^5: 705–770 against 683–690 ms; at most 256: 716–732).
pub const CELL_MEMBERS: usize = 128;

/// Cells per group.
const CELLS_PER_GROUP: usize = 32;
const _: () = assert!(
    CELLS_PER_GROUP / PART_CELLS <= 8 && PART_CELLS == 8,
    "pass 1 on AVX2 tests a group's parts in one register of 8, and a part's cells in another"
);

/// The index is built once the map holds this many members: below, the plain pass over each
/// set's members (one set in L1 for all the batch's queries) costs less. Measured on the
/// reference sphere: without a cap the two are even near 5·10^4 members; with a reservoir cap
/// (few new members a batch, many rho entries rising) the plain pass is still faster at 6.3·10^4
/// members (0.15 against 0.09 M contacts/s) and slower at 1.8·10^5 (0.04 against 0.06).
pub const INDEX_MIN_MEMBERS: usize = 100_000;

/// Sets i per pass of [`CellIndex::refresh_bounds`] over the cells: 128 columns of rho (512 KB at
/// N = 1000) stay in a core's cache while every cell reads them.
const REFRESH_TILE: usize = 128;

/// rho entries lowered, per set, before the bounds are recomputed.
const LOWERED_BEFORE_REFRESH: usize = 64;

/// 256 increasing levels of squared chordal distance, log-spaced from 1e-5 to 48 (chordal
/// distances in R^12 are at most √48), then +∞: [`RhoLevels::code`] rounds up onto them.
struct RhoLevels([f32; 256]);

impl RhoLevels {
    fn get() -> &'static RhoLevels {
        static LEVELS: std::sync::OnceLock<RhoLevels> = std::sync::OnceLock::new();
        LEVELS.get_or_init(|| {
            let mut v = [f32::INFINITY; 256];
            let ratio = (48.0f64 / 1e-5).powf(1.0 / 254.0);
            for (k, x) in v.iter_mut().enumerate().take(255) {
                *x = (1e-5 * ratio.powi(k as i32)) as f32;
            }
            v[254] = v[254].max(48.0);
            RhoLevels(v)
        })
    }

    /// The lowest level ≥ `w` (255, +∞, for anything above 48).
    fn code(&self, w: f32) -> u8 {
        self.0.partition_point(|&x| x < w).min(255) as u8
    }
}

#[derive(Debug, Clone)]
struct Chunk {
    x: [[f32; LANES]; CHORDAL],
    set: [u32; LANES],
    slot: [u32; LANES],
    fill: usize,
}

impl Chunk {
    fn new() -> Chunk {
        Chunk { x: [[FAR; LANES]; CHORDAL], set: [0; LANES], slot: [u32::MAX; LANES], fill: 0 }
    }
}

#[derive(Debug, Clone)]
struct Cell {
    lo: [f32; CHORDAL],
    hi: [f32; CHORDAL],
    chunks: Vec<Chunk>,
    /// The sets present, sorted.
    sets: Vec<u32>,
    group: usize,
}

#[derive(Debug, Clone)]
struct Group {
    lo: [f32; CHORDAL],
    hi: [f32; CHORDAL],
    cells: std::ops::Range<usize>,
    /// The cells' boxes, coordinate-major (absent cells at [`FAR`]): one pass tests them all.
    cell_lo: [[f32; CELLS_PER_GROUP]; CHORDAL],
    cell_hi: [[f32; CELLS_PER_GROUP]; CHORDAL],
    /// The boxes of the group's parts of [`PART_CELLS`] cells (lanes `0..CELLS_PER_GROUP /
    /// PART_CELLS`; absent parts at [`FAR`]): pass 1 on AVX2 tests a part's cells only if the
    /// part's box lies within the group's bound.
    part_lo: [[f32; 8]; CHORDAL],
    part_hi: [[f32; 8]; CHORDAL],
}

/// Cells per part of a group (see `Group::part_lo`).
const PART_CELLS: usize = 8;

/// The boxes of [`GROUP_BLOCK`] consecutive groups, coordinate-major (absent groups at
/// [`FAR`]), for the AVX-512 passes over the groups.
#[derive(Debug, Clone)]
struct GroupBlock {
    lo: [[f32; GROUP_BLOCK]; CHORDAL],
    hi: [[f32; GROUP_BLOCK]; CHORDAL],
}

const GROUP_BLOCK: usize = 16;

/// One member as the index sees it.
#[derive(Debug, Clone, Copy)]
pub struct Entry {
    pub set: u32,
    pub slot: u32,
    pub x: [f32; CHORDAL],
}

/// See the module doc.
#[derive(Debug, Clone)]
pub struct CellIndex {
    /// [`INDEX_MIN_MEMBERS`] unless set otherwise (tests).
    pub min_members: usize,
    /// Threads of [`CellIndex::candidates`] and [`CellIndex::refresh_bounds`] (1: the caller's
    /// own; the candidates are the same, in the same order, and the bounds the same, whatever the
    /// number).
    pub threads: usize,
    /// The most threads a call of [`CellIndex::candidates`] ran on (tests).
    pub(crate) most_threads: usize,
    /// The most threads a [`CellIndex::refresh_bounds`] ran on (tests).
    pub(crate) most_refresh_threads: usize,
    n_max: usize,
    cells: Vec<Cell>,
    groups: Vec<Group>,
    /// The groups' boxes again, [`GROUP_BLOCK`] at a time.
    group_blocks: Vec<GroupBlock>,
    /// `cell_bound[i * cells + c]`, `group_bound[i * groups + g]`: for set i, at least the
    /// largest rho(i, j)² over the sets j in cell c (group g), widened by a few ulps as the
    /// candidates' test is (so that rounding cannot hide a pair).
    cell_bound: Vec<f32>,
    group_bound: Vec<f32>,
    /// (cell, chunk, lane) of each set's slots.
    position: Vec<Vec<(u32, u32, u8)>>,
    /// The cells that hold (or held, before a replacement) members of each set, sorted.
    set_cells: Vec<Vec<u32>>,
    /// Members indexed when the index was last built.
    built: usize,
    /// Members added (or replaced) since the last build.
    inserted: usize,
    /// rho entries lowered since the last refresh (bounds only looser).
    lowered_since_refresh: usize,
    /// (cell, query, the query's bound over the cell) of the last [`CellIndex::candidates`]
    /// (kept for its allocation).
    visits: Vec<(u32, u32, f32)>,
    /// `rho_code[i * n_max + j]`: the widened rho(i, j)² rounded up to one of the 256 levels of
    /// [`RhoLevels`] (a quarter of rho's size, so that it stays in cache: the candidates' lane
    /// test reads it first and reads rho itself only for the lanes it does not rule out).
    rho_code: Vec<u8>,
    /// (cell, group, set) of cells that took a set in the current [`CellIndex::upsert_all`].
    new_sets: Vec<(u32, u32, u32)>,
    /// (cell, group, set) of every cell that took a set since the bounds were last computed,
    /// and for each set i how many of them its row of bounds covers (see
    /// [`CellIndex::apply_pending`]).
    pending: Vec<(u32, u32, u32)>,
    applied: Vec<u32>,
}

impl Group {
    fn widen_cell(&mut self, at: usize, x: &[f32; CHORDAL]) {
        for k in 0..CHORDAL {
            self.cell_lo[k][at] = self.cell_lo[k][at].min(x[k]);
            self.cell_hi[k][at] = self.cell_hi[k][at].max(x[k]);
            self.part_lo[k][at / PART_CELLS] = self.part_lo[k][at / PART_CELLS].min(x[k]);
            self.part_hi[k][at / PART_CELLS] = self.part_hi[k][at / PART_CELLS].max(x[k]);
        }
    }
}

/// Squared distances from `p` to a group's cell boxes (0 inside), never more than the squared
/// distance to any member inside (each term and partial sum is monotone in float arithmetic).
#[inline(always)]
fn cell_distances2(
    p: &[f32; CHORDAL],
    lo: &[[f32; CELLS_PER_GROUP]; CHORDAL],
    hi: &[[f32; CELLS_PER_GROUP]; CHORDAL],
) -> [f32; CELLS_PER_GROUP] {
    let mut acc = [0f32; CELLS_PER_GROUP];
    for k in 0..CHORDAL {
        for l in 0..CELLS_PER_GROUP {
            let below = lo[k][l] - p[k];
            let above = p[k] - hi[k][l];
            let g = if below > above { below } else { above };
            let g = if g > 0.0 { g } else { 0.0 };
            acc[l] += g * g;
        }
    }
    acc
}

impl Default for CellIndex {
    fn default() -> CellIndex {
        CellIndex {
            min_members: INDEX_MIN_MEMBERS,
            threads: 1,
            most_threads: 0,
            most_refresh_threads: 0,
            n_max: 0,
            cells: Vec::new(),
            groups: Vec::new(),
            group_blocks: Vec::new(),
            cell_bound: Vec::new(),
            group_bound: Vec::new(),
            position: Vec::new(),
            set_cells: Vec::new(),
            built: 0,
            inserted: 0,
            lowered_since_refresh: 0,
            visits: Vec::new(),
            rho_code: Vec::new(),
            new_sets: Vec::new(),
            pending: Vec::new(),
            applied: Vec::new(),
        }
    }
}

#[inline(always)]
fn box_distance2(p: &[f32; CHORDAL], lo: &[f32; CHORDAL], hi: &[f32; CHORDAL]) -> f32 {
    let mut acc = 0f32;
    for k in 0..CHORDAL {
        let below = lo[k] - p[k];
        let above = p[k] - hi[k];
        let g = if below > above { below } else { above };
        let g = if g > 0.0 { g } else { 0.0 };
        acc += g * g;
    }
    acc
}

#[inline(always)]
fn widen(lo: &mut [f32; CHORDAL], hi: &mut [f32; CHORDAL], x: &[f32; CHORDAL]) {
    for k in 0..CHORDAL {
        lo[k] = lo[k].min(x[k]);
        hi[k] = hi[k].max(x[k]);
    }
}

/// How much a box grows, in the sum of its sides, to take `x`, and the sum of its sides: a new
/// member joins the box it widens least, and of the boxes that already hold it the tightest (the
/// first of those, the cells that happened to come first would take every new member inside
/// them and grow without bound).
fn growth(lo: &[f32; CHORDAL], hi: &[f32; CHORDAL], x: &[f32; CHORDAL]) -> (f32, f32) {
    let (mut g, mut size) = (0f32, 0f32);
    for k in 0..CHORDAL {
        g += (lo[k] - x[k]).max(0.0) + (x[k] - hi[k]).max(0.0);
        size += hi[k] - lo[k];
    }
    (g, size)
}

fn split(entries: &mut [Entry], leaves: &mut Vec<(usize, usize)>, base: usize) {
    if entries.len() <= CELL_MEMBERS {
        leaves.push((base, base + entries.len()));
        return;
    }
    let mut lo = [f32::INFINITY; CHORDAL];
    let mut hi = [f32::NEG_INFINITY; CHORDAL];
    for e in entries.iter() {
        widen(&mut lo, &mut hi, &e.x);
    }
    let mut axis = 0;
    for k in 1..CHORDAL {
        if hi[k] - lo[k] > hi[axis] - lo[axis] {
            axis = k;
        }
    }
    let mid = entries.len() / 2;
    entries.select_nth_unstable_by(mid, |a, b| {
        a.x[axis].total_cmp(&b.x[axis]).then((a.set, a.slot).cmp(&(b.set, b.slot)))
    });
    let (left, right) = entries.split_at_mut(mid);
    split(left, leaves, base);
    split(right, leaves, base + mid);
}

impl CellIndex {
    pub fn is_built(&self) -> bool {
        !self.cells.is_empty()
    }

    /// Cells in the index (tests).
    #[cfg(test)]
    pub(crate) fn cell_count(&self) -> usize {
        self.cells.len()
    }

    /// The visits of the last [`CellIndex::candidates`], (cell, query) in order (tests: every
    /// instruction set must visit the same cells).
    /// The same in the order pass 1 made them (query by query; tests).
    #[cfg(test)]
    pub(crate) fn last_visits_in_order(&self) -> Vec<(u32, u32)> {
        self.visits.iter().map(|&(c, r, _)| (c, r)).collect()
    }

    #[cfg(test)]
    pub(crate) fn last_visits(&self) -> Vec<(u32, u32)> {
        let mut v: Vec<(u32, u32)> = self.visits.iter().map(|&(c, r, _)| (c, r)).collect();
        v.sort_unstable();
        v
    }

    /// Every bound, over the cells and over the groups (tests).
    #[cfg(test)]
    pub(crate) fn bounds(&self) -> (Vec<f32>, Vec<f32>) {
        (self.cell_bound.clone(), self.group_bound.clone())
    }

    /// Groups of cells in the index (tests).
    #[cfg(test)]
    pub(crate) fn group_count(&self) -> usize {
        self.groups.len()
    }

    /// Whether the map holds enough members to index, and the index is missing or has taken,
    /// since it was built, half as many members again (new ones or replacements).
    pub fn wants_build(&self, members: usize) -> bool {
        members >= self.min_members && (self.built == 0 || self.inserted >= self.built / 2)
    }

    /// Builds the index over `entries` (every member of every set), for sets `0..n_max`.
    pub fn build(&mut self, mut entries: Vec<Entry>, n_max: usize, sets: usize, rho: &SquareMatrix) {
        let mut leaves = Vec::with_capacity(entries.len() / (CELL_MEMBERS / 2) + 1);
        split(&mut entries, &mut leaves, 0);
        self.n_max = n_max;
        self.built = entries.len();
        self.inserted = 0;
        self.position = vec![Vec::new(); sets];
        self.set_cells = vec![Vec::new(); sets];
        self.cells = Vec::with_capacity(leaves.len());
        for (c, &(lo, hi)) in leaves.iter().enumerate() {
            let mut cell = Cell {
                lo: [f32::INFINITY; CHORDAL],
                hi: [f32::NEG_INFINITY; CHORDAL],
                chunks: Vec::new(),
                sets: Vec::new(),
                group: c / CELLS_PER_GROUP,
            };
            for e in &entries[lo..hi] {
                Self::place(&mut cell, &mut self.position, &mut self.set_cells, c, e);
            }
            self.cells.push(cell);
        }
        self.groups = self
            .cells
            .chunks(CELLS_PER_GROUP)
            .enumerate()
            .map(|(g, cells)| {
                let mut group = Group {
                    lo: [f32::INFINITY; CHORDAL],
                    hi: [f32::NEG_INFINITY; CHORDAL],
                    cells: g * CELLS_PER_GROUP..g * CELLS_PER_GROUP + cells.len(),
                    cell_lo: [[FAR; CELLS_PER_GROUP]; CHORDAL],
                    cell_hi: [[FAR; CELLS_PER_GROUP]; CHORDAL],
                    part_lo: [[FAR; 8]; CHORDAL],
                    part_hi: [[FAR; 8]; CHORDAL],
                };
                for (at, c) in cells.iter().enumerate() {
                    widen(&mut group.lo, &mut group.hi, &c.lo);
                    widen(&mut group.lo, &mut group.hi, &c.hi);
                    let part = at / PART_CELLS;
                    for k in 0..CHORDAL {
                        group.cell_lo[k][at] = c.lo[k];
                        group.cell_hi[k][at] = c.hi[k];
                        // A part's first cell sets its box (absent parts stay at FAR).
                        let first = at % PART_CELLS == 0;
                        group.part_lo[k][part] = if first { c.lo[k] } else { group.part_lo[k][part].min(c.lo[k]) };
                        group.part_hi[k][part] = if first { c.hi[k] } else { group.part_hi[k][part].max(c.hi[k]) };
                    }
                }
                group
            })
            .collect();
        self.group_blocks = (0..self.groups.len().div_ceil(GROUP_BLOCK))
            .map(|_| GroupBlock { lo: [[FAR; GROUP_BLOCK]; CHORDAL], hi: [[FAR; GROUP_BLOCK]; CHORDAL] })
            .collect();
        for g in 0..self.groups.len() {
            self.sync_group_block(g);
        }
        let levels = RhoLevels::get();
        self.rho_code = vec![255; n_max * n_max];
        for i in 0..n_max.min(rho.n) {
            for j in 0..n_max.min(rho.n) {
                self.rho_code[i * n_max + j] = levels.code(Self::widened(rho.get(i, j)));
            }
        }
        self.refresh_bounds(rho);
    }

    fn sync_group_block(&mut self, g: usize) {
        let (group, block) = (&self.groups[g], &mut self.group_blocks[g / GROUP_BLOCK]);
        for k in 0..CHORDAL {
            block.lo[k][g % GROUP_BLOCK] = group.lo[k];
            block.hi[k][g % GROUP_BLOCK] = group.hi[k];
        }
    }

    fn place(cell: &mut Cell, position: &mut [Vec<(u32, u32, u8)>], set_cells: &mut [Vec<u32>], c: usize, e: &Entry) {
        if cell.chunks.last().is_none_or(|k| k.fill == LANES) {
            cell.chunks.push(Chunk::new());
        }
        let k = cell.chunks.len() - 1;
        let chunk = &mut cell.chunks[k];
        let l = chunk.fill;
        chunk.fill += 1;
        for d in 0..CHORDAL {
            chunk.x[d][l] = e.x[d];
        }
        chunk.set[l] = e.set;
        chunk.slot[l] = e.slot;
        widen(&mut cell.lo, &mut cell.hi, &e.x);
        if let Err(at) = cell.sets.binary_search(&e.set) {
            cell.sets.insert(at, e.set);
        }
        let of_set = &mut set_cells[e.set as usize];
        if let Err(at) = of_set.binary_search(&(c as u32)) {
            of_set.insert(at, c as u32);
        }
        let pos = &mut position[e.set as usize];
        if pos.len() <= e.slot as usize {
            pos.resize(e.slot as usize + 1, (u32::MAX, 0, 0));
        }
        pos[e.slot as usize] = (c as u32, k as u32, l as u8);
    }

    /// The widened squared rho, as the queries' bounds are.
    #[inline]
    fn widened(r: f32) -> f32 {
        r * r * (1.0 + 4.0 * f32::EPSILON)
    }

    /// Recomputes every bound from `rho`; with [`CellIndex::threads`] > 1, a run of the
    /// [`REFRESH_TILE`]s of sets on each named scoped thread (each writes its own rows: the same
    /// bounds on any number of threads).
    pub fn refresh_bounds(&mut self, rho: &SquareMatrix) {
        let n = self.n_max;
        let (cells, groups) = (self.cells.len(), self.groups.len());
        let mut cell_bound = std::mem::take(&mut self.cell_bound);
        let mut group_bound = std::mem::take(&mut self.group_bound);
        cell_bound.clear();
        cell_bound.resize(n * cells, 0.0);
        group_bound.clear();
        group_bound.resize(n * groups, 0.0);
        let tiles = n.div_ceil(REFRESH_TILE);
        let threads = self.threads.min(tiles).max(1);
        self.most_refresh_threads = self.most_refresh_threads.max(threads);
        // Thread t's rows of sets, and its rows of both bounds.
        type Part<'a> = (std::ops::Range<usize>, &'a mut [f32], &'a mut [f32]);
        let mut parts: Vec<std::sync::Mutex<Option<Part<'_>>>> = Vec::with_capacity(threads);
        let (mut cell_rest, mut group_rest) = (&mut cell_bound[..], &mut group_bound[..]);
        for t in 0..threads {
            let rows = (tiles * t / threads * REFRESH_TILE).min(n)..(tiles * (t + 1) / threads * REFRESH_TILE).min(n);
            let (c, rest) = std::mem::take(&mut cell_rest).split_at_mut(rows.len() * cells);
            cell_rest = rest;
            let (g, rest) = std::mem::take(&mut group_rest).split_at_mut(rows.len() * groups);
            group_rest = rest;
            parts.push(std::sync::Mutex::new(Some((rows, c, g))));
        }
        let isa = crate::metric::pair_isa();
        let (all_cells, all_groups) = (&self.cells[..], &self.groups[..]);
        on_threads(threads, "sm-map-refresh", |t| {
            // (Each part is taken once: by its thread, or by the caller's if that one could not
            // be started.)
            if let Some((rows, c, g)) = parts[t].lock().unwrap_or_else(|e| e.into_inner()).take() {
                refresh_rows(isa, all_cells, all_groups, rho, rows, c, g);
            }
        });
        drop(parts);
        self.cell_bound = cell_bound;
        self.group_bound = group_bound;
        self.lowered_since_refresh = 0;
        self.pending.clear();
        self.applied = vec![0; self.n_max];
    }

    /// Raises the bounds of set `i` over the cells holding members of set `j` to cover `value`
    /// (rho(i, j) rose to it, or those cells just took set j).
    fn cover(&mut self, i: usize, cells_of_j: &[u32], value: f32) {
        let (cells, groups) = (self.cells.len(), self.groups.len());
        let w = Self::widened(value);
        for &c in cells_of_j {
            let b = &mut self.cell_bound[i * cells + c as usize];
            *b = if w > *b { w } else { *b };
            let g = self.cells[c as usize].group;
            let b = &mut self.group_bound[i * groups + g];
            *b = if w > *b { w } else { *b };
        }
    }

    /// Follows a change of rho(i, j) from `old` to `new`: a rise raises the bounds it must (a
    /// fall only leaves them looser, see [`CellIndex::refresh_if_needed`]).
    pub fn rho_changed(&mut self, i: usize, j: usize, old: f32, new: f32) {
        if !self.is_built() {
            return;
        }
        let code = RhoLevels::get().code(Self::widened(new));
        self.rho_code[i * self.n_max + j] = code;
        self.rho_code[j * self.n_max + i] = code;
        if new > old {
            if self.set_cells.len() <= i.max(j) {
                self.set_cells.resize(i.max(j) + 1, Vec::new());
            }
            let of_j = std::mem::take(&mut self.set_cells[j]);
            self.cover(i, &of_j, new);
            self.set_cells[j] = of_j;
            let of_i = std::mem::take(&mut self.set_cells[i]);
            self.cover(j, &of_i, new);
            self.set_cells[i] = of_i;
        } else {
            self.lowered_since_refresh += 1;
        }
    }

    /// Tightens the bounds once many rho entries fell since the last time (they stay valid
    /// meanwhile, only looser).
    pub fn refresh_if_needed(&mut self, rho: &SquareMatrix) {
        if self.lowered_since_refresh > LOWERED_BEFORE_REFRESH * self.n_max {
            self.refresh_bounds(rho);
        }
    }

    /// Adds a new member, or follows a replacement of one already indexed: the old one leaves
    /// its lane empty (a replacement lies anywhere in its set, so widening the old cell to it
    /// would loosen that cell for good) and the new one is added as a new member is.
    fn upsert(&mut self, e: Entry) {
        let known =
            self.position.get(e.set as usize).and_then(|p| p.get(e.slot as usize)).filter(|p| p.0 != u32::MAX).copied();
        if let Some((c, k, l)) = known {
            let chunk = &mut self.cells[c as usize].chunks[k as usize];
            for d in 0..CHORDAL {
                chunk.x[d][l as usize] = FAR;
            }
            chunk.slot[l as usize] = u32::MAX;
        }
        if self.position.len() <= e.set as usize {
            self.position.resize(e.set as usize + 1, Vec::new());
            self.set_cells.resize(e.set as usize + 1, Vec::new());
        }
        let (g, c) = self.pick_on(crate::metric::pair_isa(), &e.x);
        let new_set = self.cells[c].sets.binary_search(&e.set).is_err();
        Self::place(&mut self.cells[c], &mut self.position, &mut self.set_cells, c, &e);
        let group = &mut self.groups[g];
        widen(&mut group.lo, &mut group.hi, &e.x);
        group.widen_cell(c % CELLS_PER_GROUP, &e.x);
        self.sync_group_block(g);
        self.inserted += 1;
        if new_set {
            // The cell now holds set e.set: every set's bound over it must cover rho(·, e.set)
            // (logged for the rows of bounds, see `apply_pending`).
            self.new_sets.push((c as u32, g as u32, e.set));
        }
    }

    /// Adds new members (or follows replacements, see [`CellIndex::upsert`]); the cells that took
    /// a set they did not hold are logged for the rows of bounds ([`CellIndex::apply_pending`]).
    pub fn upsert_all(&mut self, entries: impl Iterator<Item = Entry>) {
        for e in entries {
            self.upsert(e);
        }
        // In cell order, so that each row of bounds is then written in address order (a row is
        // 4 bytes a cell, ~20 KB at 3·10^5 members, and each set's row is written once a batch).
        self.new_sets.sort_unstable();
        self.pending.append(&mut self.new_sets);
    }

    /// Brings set i's bounds up to date with the cells that took a set since its row was last
    /// read: each row is raised only when a query of set i is about to read it (then it is read
    /// at once, from cache), instead of every row for every cell that took a set (N scattered
    /// writes each). rho as it stands is what the bound must cover.
    fn apply_pending(&mut self, i: usize, rho: &SquareMatrix) {
        let from = self.applied[i] as usize;
        if from == self.pending.len() {
            return;
        }
        let (cells, groups) = (self.cells.len(), self.groups.len());
        let r = &rho.values[i * rho.n..(i + 1) * rho.n];
        let (cell_bound, group_bound) =
            (&mut self.cell_bound[i * cells..(i + 1) * cells], &mut self.group_bound[i * groups..(i + 1) * groups]);
        for &(c, g, j) in &self.pending[from..] {
            let w = Self::widened(r[j as usize]);
            let b = &mut cell_bound[c as usize];
            *b = if w > *b { w } else { *b };
            let b = &mut group_bound[g as usize];
            *b = if w > *b { w } else { *b };
        }
        self.applied[i] = self.pending.len() as u32;
    }

    /// Every pair (query r, kept member b of another set j) with d(query, b)² strictly below
    /// the widened rho(set of r, j)² (rho as it stands), appended to `out` as (r, j, d², slot of
    /// b). Two passes keep the memory traffic low: each query lists the cells its bounds do not
    /// rule out (boxes only), then each listed cell is loaded once for all its queries.
    pub fn candidates(
        &mut self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        rho: &SquareMatrix,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        self.candidates_on(crate::metric::pair_isa(), queries, set_of, rho, out)
    }

    /// [`CellIndex::candidates`] on the instructions `isa` (at most what the CPU has; tests
    /// compare the levels on one index).
    pub(crate) fn candidates_on(
        &mut self,
        isa: PairIsa,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        rho: &SquareMatrix,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        let cells = self.cells.len();
        for &i in set_of {
            self.apply_pending(i as usize, rho);
        }
        // Pass 1: the cells each query must visit, counted per cell; with threads, each takes a
        // run of the queries and the runs' visits are joined in order (so a cell's visits stay
        // in the queries' order, as on one thread).
        let threads = self.threads.min(queries.len() / MIN_QUERIES_PER_THREAD).max(1);
        let mut visits = std::mem::take(&mut self.visits);
        visits.clear();
        let mut count = vec![0u32; cells + 1];
        self.most_threads = self.most_threads.max(threads);
        let this = &*self;
        if threads == 1 {
            this.pass1_on(isa, queries, set_of, &mut visits, &mut count);
        } else {
            let n = queries.len();
            let runs = on_threads(threads, "sm-map-pass1", |t| {
                let (from, to) = (n * t / threads, n * (t + 1) / threads);
                let (mut v, mut k) = (Vec::new(), vec![0u32; cells + 1]);
                this.pass1_on(isa, &queries[from..to], &set_of[from..to], &mut v, &mut k);
                for visit in &mut v {
                    visit.1 += from as u32;
                }
                (v, k)
            });
            for (v, k) in runs {
                visits.extend_from_slice(&v);
                for (total, n) in count.iter_mut().zip(&k) {
                    *total += n;
                }
            }
        }
        // Grouped by cell (a counting sort, queries in order within a cell).
        let mut start = vec![0u32; cells + 1];
        for c in 0..cells {
            start[c + 1] = start[c] + count[c];
        }
        let mut fill = start.clone();
        let mut by_cell = vec![(0u32, 0f32); visits.len()];
        for &(c, r, u) in &visits {
            by_cell[fill[c as usize] as usize] = (r, u);
            fill[c as usize] += 1;
        }
        self.visits = visits;
        // Pass 2: each thread takes a run of the cells holding about as many visits, and the
        // runs' candidates are joined in cell order (the order of one thread; one thread takes
        // every cell on the caller's thread).
        let this = &*self;
        let bounds = runs_of_cells(&start, threads);
        for found in on_threads(threads, "sm-map-pass2", |t| {
            let mut found = Vec::new();
            this.pass2_on(isa, queries, set_of, rho, &start, &by_cell, bounds[t]..bounds[t + 1], &mut found);
            found
        }) {
            out.extend_from_slice(&found);
        }
    }

    /// Pass 1 of [`CellIndex::candidates`] on the instructions `isa`.
    fn pass1_on(
        &self,
        isa: PairIsa,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        visits: &mut Vec<(u32, u32, f32)>,
        count: &mut [u32],
    ) {
        match isa {
            // SAFETY: the callers pass at most what pair_isa found the CPU has.
            #[cfg(target_arch = "x86_64")]
            PairIsa::Avx512 => unsafe { self.pass1_avx512(queries, set_of, visits, count) },
            #[cfg(target_arch = "x86_64")]
            PairIsa::Avx2 => unsafe { self.pass1_avx2(queries, set_of, visits, count) },
            _ => self.pass1_body(queries, set_of, visits, count),
        }
    }

    /// Pass 2 of [`CellIndex::candidates`] over the cells `cells`, on the instructions `isa`.
    #[allow(clippy::too_many_arguments)]
    fn pass2_on(
        &self,
        isa: PairIsa,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        rho: &SquareMatrix,
        start: &[u32],
        by_cell: &[(u32, f32)],
        cells: std::ops::Range<usize>,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        match isa {
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            PairIsa::Avx512 => unsafe { self.pass2_avx512(queries, set_of, rho, start, by_cell, cells, out) },
            #[cfg(target_arch = "x86_64")]
            PairIsa::Avx2 => unsafe { self.pass2_avx2(queries, set_of, rho, start, by_cell, cells, out) },
            _ => self.pass2_body(queries, set_of, rho, start, by_cell, cells, out),
        }
    }

    /// Set i's rows of bounds: over every cell, over every group.
    #[inline(always)]
    fn bounds_of(&self, i: usize) -> (&[f32], &[f32]) {
        let (cells, groups) = (self.cells.len(), self.groups.len());
        (&self.cell_bound[i * cells..(i + 1) * cells], &self.group_bound[i * groups..(i + 1) * groups])
    }

    /// Pass 1 of [`CellIndex::candidates`]: for each query, the cells whose box lies within its
    /// bound, as (cell, query, bound), counted per cell.
    #[inline(always)]
    fn pass1_body(
        &self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        visits: &mut Vec<(u32, u32, f32)>,
        count: &mut [u32],
    ) {
        for (r, p) in queries.iter().enumerate() {
            let (cell_bound, group_bound) = self.bounds_of(set_of[r] as usize);
            for (g, group) in self.groups.iter().enumerate() {
                if box_distance2(p, &group.lo, &group.hi) > group_bound[g] {
                    continue;
                }
                let lb = cell_distances2(p, &group.cell_lo, &group.cell_hi);
                for (at, c) in group.cells.clone().enumerate() {
                    if lb[at] <= cell_bound[c] {
                        visits.push((c as u32, r as u32, cell_bound[c]));
                        count[c] += 1;
                    }
                }
            }
        }
    }

    /// Pass 1 on AVX2: [`CellIndex::pass1_avx512`] with 8 boxes a comparison (the same lower
    /// bounds, so the same visits).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn pass1_avx2(
        &self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        visits: &mut Vec<(u32, u32, f32)>,
        count: &mut [u32],
    ) {
        let groups = self.groups.len();
        let mut passed: Vec<u32> = Vec::with_capacity(groups);
        for (r, p) in queries.iter().enumerate() {
            let (cell_bound, group_bound) = self.bounds_of(set_of[r] as usize);
            passed.clear();
            for (b, block) in self.group_blocks.iter().enumerate() {
                let base = b * GROUP_BLOCK;
                let mut pass = 0u32;
                for half in 0..GROUP_BLOCK / 8 {
                    let len = groups.saturating_sub(base + half * 8).min(8);
                    if len == 0 {
                        break;
                    }
                    // SAFETY: AVX2 is enabled here; the masked load reads only groups that exist.
                    pass |= unsafe {
                        within_avx2(
                            box_distances2_avx2(p, &block.lo, &block.hi, half * 8),
                            group_bound.as_ptr().add(base + half * 8),
                            len,
                        )
                    } << (half * 8);
                }
                while pass != 0 {
                    passed.push((base + pass.trailing_zeros() as usize) as u32);
                    pass &= pass - 1;
                }
            }
            prefetch_bounds(&self.groups, &passed, cell_bound);
            for &g in &passed {
                let group = &self.groups[g as usize];
                // The parts whose box lies within the group's bound (a part's cells lie in its
                // box and have bounds at most the group's: the others would visit none).
                // SAFETY: as above.
                let mut parts = unsafe {
                    use std::arch::x86_64::*;
                    let lb = box_distances2_avx2(p, &group.part_lo, &group.part_hi, 0);
                    _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(lb, _mm256_set1_ps(group_bound[g as usize]))) as u32
                        & ((1 << (CELLS_PER_GROUP / PART_CELLS)) - 1)
                };
                while parts != 0 {
                    let part = parts.trailing_zeros() as usize;
                    parts &= parts - 1;
                    // (A part with no cells lies at FAR, which an infinite bound still takes.)
                    let first = group.cells.start + part * PART_CELLS;
                    if first >= group.cells.end {
                        break;
                    }
                    let len = (group.cells.end - first).min(PART_CELLS);
                    // SAFETY: as above; the masked load reads only cells that exist.
                    let mut near = unsafe {
                        within_avx2(
                            box_distances2_avx2(p, &group.cell_lo, &group.cell_hi, part * PART_CELLS),
                            cell_bound.as_ptr().add(first),
                            len,
                        )
                    };
                    while near != 0 {
                        let c = first + near.trailing_zeros() as usize;
                        near &= near - 1;
                        visits.push((c as u32, r as u32, cell_bound[c]));
                        count[c] += 1;
                    }
                }
            }
        }
    }

    /// Pass 2 of [`CellIndex::candidates`]: each listed cell once, against its queries; lanes
    /// under the cell's bound are then tested against their own set's level in `rho_code`, and
    /// only then against rho itself.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn pass2_body(
        &self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        rho: &SquareMatrix,
        start: &[u32],
        by_cell: &[(u32, f32)],
        cells: std::ops::Range<usize>,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        let levels = RhoLevels::get();
        for c in cells {
            let cell = &self.cells[c];
            for &(r, u) in &by_cell[start[c] as usize..start[c + 1] as usize] {
                let p = &queries[r as usize];
                let own = set_of[r as usize] as usize;
                let codes = &self.rho_code[own * self.n_max..(own + 1) * self.n_max];
                for chunk in &cell.chunks {
                    let acc = chunk_distances2(p, &chunk.x);
                    let mut near = 0u32;
                    for (l, &d) in acc.iter().enumerate() {
                        near |= ((d <= u) as u32) << l;
                    }
                    near &= (1u32 << chunk.fill) - 1;
                    while near != 0 {
                        let l = near.trailing_zeros() as usize;
                        near &= near - 1;
                        let j = chunk.set[l] as usize;
                        if j == own || chunk.slot[l] == u32::MAX || acc[l] >= levels.0[codes[j] as usize] {
                            continue;
                        }
                        if acc[l] < Self::widened(rho.values[own * rho.n + j]) {
                            out.push((r, j as u32, acc[l], chunk.slot[l]));
                        }
                    }
                }
            }
        }
    }

    /// The vector passes 2's test of the lanes `near` of `chunk` that passed a visit's cell
    /// bound (their dot products with the query `p` in `dots`): against the level of their own
    /// set's rho in `rho_code` first, then exactly; the pairs nearer than rho go to `out`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn check_lanes(
        &self,
        chunk: &Chunk,
        mut near: u32,
        dots: &[f32; LANES],
        r: u32,
        own: usize,
        p: &[f32; CHORDAL],
        rho: &SquareMatrix,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        use crate::metric::dot_floor;
        use crate::motor::chordal_distance2;
        let levels = RhoLevels::get();
        let codes = &self.rho_code[own * self.n_max..(own + 1) * self.n_max];
        while near != 0 {
            let l = near.trailing_zeros() as usize;
            near &= near - 1;
            let j = chunk.set[l] as usize;
            if j == own || chunk.slot[l] == u32::MAX || dots[l] < dot_floor(levels.0[codes[j] as usize]) {
                continue;
            }
            let x: [f32; CHORDAL] = std::array::from_fn(|k| chunk.x[k][l]);
            let d2 = chordal_distance2(p, &x);
            if d2 < Self::widened(rho.values[own * rho.n + j]) {
                out.push((r, j as u32, d2, chunk.slot[l]));
            }
        }
    }

    /// Pass 2 on AVX2: [`CellIndex::pass2_avx512`] with a chunk as two registers of 8.
    #[allow(clippy::too_many_arguments)]
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn pass2_avx2(
        &self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        rho: &SquareMatrix,
        start: &[u32],
        by_cell: &[(u32, f32)],
        cells: std::ops::Range<usize>,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        use crate::metric::{any_at_least4_avx2, at_least_avx2, chunk_dots4_avx2, dot_floor};
        for c in cells {
            let cell = &self.cells[c];
            let list = &by_cell[start[c] as usize..start[c + 1] as usize];
            for visits in list.chunks(4) {
                let q: [&[f32; CHORDAL]; 4] =
                    std::array::from_fn(|b| &queries[visits[b.min(visits.len() - 1)].0 as usize]);
                let floors: [f32; 4] = std::array::from_fn(|b| dot_floor(visits[b.min(visits.len() - 1)].1));
                for chunk in &cell.chunks {
                    // SAFETY: AVX2 and FMA are enabled on this function.
                    let dots = unsafe { chunk_dots4_avx2(q, &chunk.x) };
                    let valid = (1u32 << chunk.fill) - 1;
                    // SAFETY: as above.
                    let mut any = unsafe { any_at_least4_avx2(&dots, floors, valid) } & ((1 << visits.len()) - 1);
                    while any != 0 {
                        let b = any.trailing_zeros() as usize;
                        any &= any - 1;
                        let r = visits[b].0;
                        // SAFETY: as above.
                        let near = unsafe { at_least_avx2(dots[b], floors[b]) } & valid;
                        let mut lanes = [0f32; LANES];
                        // SAFETY: `lanes` holds 16 f32.
                        unsafe {
                            std::arch::x86_64::_mm256_storeu_ps(lanes.as_mut_ptr(), dots[b][0]);
                            std::arch::x86_64::_mm256_storeu_ps(lanes.as_mut_ptr().add(8), dots[b][1]);
                        }
                        self.check_lanes(chunk, near, &lanes, r, set_of[r as usize] as usize, q[b], rho, out);
                    }
                }
            }
        }
    }

    /// Pass 2 of [`CellIndex::candidates`] on AVX-512, four visits of a cell at a time: the
    /// dot-product filter ([`crate::metric::dot_floor`]) against the cell's bound, then against
    /// the lane's own set's level in `rho_code`, and only then the exact distance and rho.
    #[allow(clippy::too_many_arguments)]
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn pass2_avx512(
        &self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        rho: &SquareMatrix,
        start: &[u32],
        by_cell: &[(u32, f32)],
        cells: std::ops::Range<usize>,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        use crate::metric::{chunk_dots4_avx512, dot_floor};
        use std::arch::x86_64::*;
        for c in cells {
            let cell = &self.cells[c];
            let list = &by_cell[start[c] as usize..start[c + 1] as usize];
            for visits in list.chunks(4) {
                let q: [&[f32; CHORDAL]; 4] =
                    std::array::from_fn(|b| &queries[visits[b.min(visits.len() - 1)].0 as usize]);
                let floors: [f32; 4] = std::array::from_fn(|b| dot_floor(visits[b.min(visits.len() - 1)].1));
                for chunk in &cell.chunks {
                    // SAFETY: AVX-512F is enabled on this function.
                    let dots = unsafe { chunk_dots4_avx512(q, &chunk.x) };
                    let valid = ((1u32 << chunk.fill) - 1) as u16;
                    for (b, &(r, _)) in visits.iter().enumerate() {
                        let near =
                            _mm512_mask_cmp_ps_mask::<_CMP_GE_OQ>(valid, dots[b], _mm512_set1_ps(floors[b])) as u32;
                        if near == 0 {
                            continue;
                        }
                        let mut lanes = [0f32; LANES];
                        // SAFETY: `lanes` holds 16 f32.
                        unsafe { _mm512_storeu_ps(lanes.as_mut_ptr(), dots[b]) };
                        self.check_lanes(chunk, near, &lanes, r, set_of[r as usize] as usize, q[b], rho, out);
                    }
                }
            }
        }
    }

    /// [`CellIndex::upsert`]'s choice: the group, then the cell in it, whose box `x` widens
    /// least (the first of the least).
    pub(crate) fn pick_on(&self, isa: PairIsa, x: &[f32; CHORDAL]) -> (usize, usize) {
        match isa {
            // SAFETY: the callers pass at most what pair_isa found the CPU has.
            #[cfg(target_arch = "x86_64")]
            PairIsa::Avx512 => unsafe { self.pick_avx512(x) },
            #[cfg(target_arch = "x86_64")]
            PairIsa::Avx2 => unsafe { self.pick_avx2(x) },
            _ => {
                let first_least = |boxes: &mut dyn Iterator<Item = (usize, &[f32; CHORDAL], &[f32; CHORDAL])>| {
                    let mut best = ((f32::INFINITY, f32::INFINITY), 0usize);
                    for (i, lo, hi) in boxes {
                        let g = growth(lo, hi, x);
                        if g < best.0 {
                            best = (g, i);
                        }
                    }
                    best.1
                };
                let g = first_least(&mut self.groups.iter().enumerate().map(|(i, g)| (i, &g.lo, &g.hi)));
                let c =
                    first_least(&mut self.groups[g].cells.clone().map(|c| (c, &self.cells[c].lo, &self.cells[c].hi)));
                (g, c)
            }
        }
    }

    /// [`CellIndex::upsert`]'s choice on AVX-512: the group, then the cell, whose box `x` widens
    /// least, first of the least (the same sums in the same order as [`growth`], so the same
    /// choice).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn pick_avx512(&self, x: &[f32; CHORDAL]) -> (usize, usize) {
        self.pick_lanes(x)
    }

    /// [`CellIndex::pick_avx512`] on AVX2 (the same lanes, 8 to a register).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn pick_avx2(&self, x: &[f32; CHORDAL]) -> (usize, usize) {
        self.pick_lanes(x)
    }

    /// The choice of [`CellIndex::pick_on`] over the boxes in lanes (groups [`GROUP_BLOCK`] at a
    /// time, then the group's cells), for the vector levels to compile.
    #[inline(always)]
    fn pick_lanes(&self, x: &[f32; CHORDAL]) -> (usize, usize) {
        // Per lane, the first of the least over the blocks (a select, no branch: the blocks
        // outnumber the lanes' changes of best); then the first of the least of the lanes.
        let (mut best_grow, mut best_size, mut best_at) =
            ([f32::INFINITY; GROUP_BLOCK], [f32::INFINITY; GROUP_BLOCK], [0u32; GROUP_BLOCK]);
        for (b, block) in self.group_blocks.iter().enumerate() {
            let (grow, size) = lane_growth::<GROUP_BLOCK>(&block.lo, &block.hi, x);
            let len = (self.groups.len() - b * GROUP_BLOCK).min(GROUP_BLOCK);
            for l in 0..GROUP_BLOCK {
                let less = l < len && (grow[l] < best_grow[l] || (grow[l] == best_grow[l] && size[l] < best_size[l]));
                best_grow[l] = if less { grow[l] } else { best_grow[l] };
                best_size[l] = if less { size[l] } else { best_size[l] };
                best_at[l] = if less { (b * GROUP_BLOCK + l) as u32 } else { best_at[l] };
            }
        }
        let mut best = ((f32::INFINITY, f32::INFINITY), 0usize);
        for l in 0..GROUP_BLOCK {
            let at = best_at[l] as usize;
            if (best_grow[l], best_size[l]) < best.0 || ((best_grow[l], best_size[l]) == best.0 && at < best.1) {
                best = ((best_grow[l], best_size[l]), at);
            }
        }
        let g = best.1;
        let group = &self.groups[g];
        let (grow, size) = lane_growth::<CELLS_PER_GROUP>(&group.cell_lo, &group.cell_hi, x);
        let mut best = ((f32::INFINITY, f32::INFINITY), group.cells.start);
        for l in 0..group.cells.len() {
            if (grow[l], size[l]) < best.0 {
                best = ((grow[l], size[l]), group.cells.start + l);
            }
        }
        (g, best.1)
    }

    /// Pass 1 of [`CellIndex::candidates`] on AVX-512: sixteen group boxes, then sixteen cell
    /// boxes, a comparison (the same lower bounds as [`box_distance2`], so the same visits).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn pass1_avx512(
        &self,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        visits: &mut Vec<(u32, u32, f32)>,
        count: &mut [u32],
    ) {
        use std::arch::x86_64::*;
        let groups = self.groups.len();
        for (r, p) in queries.iter().enumerate() {
            let (cell_bound, group_bound) = self.bounds_of(set_of[r] as usize);
            for (b, block) in self.group_blocks.iter().enumerate() {
                let base = b * GROUP_BLOCK;
                let valid = ((1u32 << (groups - base).min(GROUP_BLOCK)) - 1) as u16;
                // SAFETY: AVX-512F is enabled here; the masked load reads only groups that exist.
                let mut pass = unsafe {
                    let lb = box_distances2_avx512(p, &block.lo, &block.hi, 0);
                    let bound = _mm512_maskz_loadu_ps(valid, group_bound.as_ptr().add(base));
                    _mm512_mask_cmp_ps_mask::<_CMP_LE_OQ>(valid, lb, bound) as u32
                };
                while pass != 0 {
                    let group = &self.groups[base + pass.trailing_zeros() as usize];
                    pass &= pass - 1;
                    for half in 0..CELLS_PER_GROUP / LANES {
                        let first = group.cells.start + half * LANES;
                        let len = group.cells.end.saturating_sub(first).min(LANES);
                        if len == 0 {
                            break;
                        }
                        let valid = ((1u32 << len) - 1) as u16;
                        // SAFETY: as above; the masked load reads only cells that exist.
                        let mut near = unsafe {
                            let lb = box_distances2_avx512(p, &group.cell_lo, &group.cell_hi, half * LANES);
                            let bound = _mm512_maskz_loadu_ps(valid, cell_bound.as_ptr().add(first));
                            _mm512_mask_cmp_ps_mask::<_CMP_LE_OQ>(valid, lb, bound) as u32
                        };
                        while near != 0 {
                            let c = first + near.trailing_zeros() as usize;
                            near &= near - 1;
                            visits.push((c as u32, r as u32, cell_bound[c]));
                            count[c] += 1;
                        }
                    }
                }
            }
        }
    }
}

/// How much each of `W` boxes (coordinate-major) grows, in the sum of its sides, to take `x`:
/// [`growth`] lane by lane.
#[inline(always)]
fn lane_growth<const W: usize>(
    lo: &[[f32; W]; CHORDAL],
    hi: &[[f32; W]; CHORDAL],
    x: &[f32; CHORDAL],
) -> ([f32; W], [f32; W]) {
    let (mut g, mut size) = ([0f32; W], [0f32; W]);
    for k in 0..CHORDAL {
        for l in 0..W {
            g[l] += (lo[k][l] - x[k]).max(0.0) + (x[k] - hi[k][l]).max(0.0);
            size[l] += hi[k][l] - lo[k][l];
        }
    }
    (g, size)
}

/// Asks for the bounds of the cells of the groups `passed` (one query's row, a cache line or
/// two a group, read next), so that their misses overlap instead of coming one at a time.
#[inline(always)]
fn prefetch_bounds(groups: &[Group], passed: &[u32], cell_bound: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    for &g in passed {
        let cells = &groups[g as usize].cells;
        for c in cells.clone().step_by(16) {
            // SAFETY: prefetching has no effect on memory; the address lies within the row.
            unsafe {
                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                    cell_bound.as_ptr().add(c) as *const i8
                )
            };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (groups, passed, cell_bound);
}

/// Squared distances from `p` to the 8 boxes at lanes `at..at + 8` of `W` (coordinate-major):
/// [`box_distance2`] lane by lane, in one AVX2 register.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn box_distances2_avx2<const W: usize>(
    p: &[f32; CHORDAL],
    lo: &[[f32; W]; CHORDAL],
    hi: &[[f32; W]; CHORDAL],
    at: usize,
) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    let zero = _mm256_setzero_ps();
    let mut acc = zero;
    for k in 0..CHORDAL {
        let pk = _mm256_set1_ps(p[k]);
        // SAFETY: lanes at..at + 8 lie within each row of W (the callers' W is 16 or 32).
        let (l, h) = unsafe { (_mm256_loadu_ps(lo[k].as_ptr().add(at)), _mm256_loadu_ps(hi[k].as_ptr().add(at))) };
        let g = _mm256_max_ps(_mm256_max_ps(_mm256_sub_ps(l, pk), _mm256_sub_ps(pk, h)), zero);
        acc = _mm256_add_ps(acc, _mm256_mul_ps(g, g));
    }
    acc
}

/// The lanes (of the first `len`) of `lb` at most the bounds at `bound..bound + len`, which
/// are the only ones read.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn within_avx2(lb: std::arch::x86_64::__m256, bound: *const f32, len: usize) -> u32 {
    use std::arch::x86_64::*;
    let mask = _mm256_cmpgt_epi32(_mm256_set1_epi32(len as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
    // SAFETY: the caller's `len` bounds are readable; the others are masked out and not read.
    let b = unsafe { _mm256_maskload_ps(bound, mask) };
    (_mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(lb, b)) as u32) & ((1u32 << len) - 1)
}

/// Squared distances from `p` to the 16 boxes at lanes `at..at + 16` of `W` (coordinate-major):
/// [`box_distance2`] lane by lane, in one register.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn box_distances2_avx512<const W: usize>(
    p: &[f32; CHORDAL],
    lo: &[[f32; W]; CHORDAL],
    hi: &[[f32; W]; CHORDAL],
    at: usize,
) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let zero = _mm512_setzero_ps();
    let mut acc = zero;
    for k in 0..CHORDAL {
        let pk = _mm512_set1_ps(p[k]);
        // SAFETY: lanes at..at + 16 lie within each row of W (the callers' W is 16 or 32).
        let (l, h) = unsafe { (_mm512_loadu_ps(lo[k].as_ptr().add(at)), _mm512_loadu_ps(hi[k].as_ptr().add(at))) };
        let g = _mm512_max_ps(_mm512_max_ps(_mm512_sub_ps(l, pk), _mm512_sub_ps(pk, h)), zero);
        acc = _mm512_add_ps(acc, _mm512_mul_ps(g, g));
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metric::pair_isa;
    use crate::rng::WalkRng;

    fn chordal(rng: &mut WalkRng, around: Option<&[f32; CHORDAL]>) -> [f32; CHORDAL] {
        let mut x = [0f32; CHORDAL];
        for j in 0..CHORDAL / 2 {
            let a = match around {
                Some(c) => c[2 * j + 1].atan2(c[2 * j]) as f64 + 0.05 * (rng.unit() - 0.5),
                None => std::f64::consts::TAU * rng.unit(),
            };
            x[2 * j] = a.cos() as f32;
            x[2 * j + 1] = a.sin() as f32;
        }
        x
    }

    /// Asserts that the CPU's vector levels choose as the portable scan for every query, and
    /// returns the portable choices.
    fn assert_pick_agrees(index: &CellIndex, queries: &[[f32; CHORDAL]]) -> Vec<(usize, usize)> {
        let portable: Vec<(usize, usize)> = queries.iter().map(|q| index.pick_on(PairIsa::Portable, q)).collect();
        for isa in [PairIsa::Avx2, PairIsa::Avx512] {
            if pair_isa() == isa || (isa == PairIsa::Avx2 && pair_isa() == PairIsa::Avx512) {
                let got: Vec<(usize, usize)> = queries.iter().map(|q| index.pick_on(isa, q)).collect();
                assert_eq!(got, portable, "{isa:?}");
            }
        }
        portable
    }

    /// The insert choice (group, then cell) is the same on every instruction level over an index
    /// of several blocks of [`GROUP_BLOCK`] groups, for points at members (no growth in the
    /// groups holding them), near them and far. (Exact ties are the next test's.)
    #[test]
    fn pick_agrees_across_instruction_sets_over_many_groups() {
        let mut rng = WalkRng::seed_from_u64(7);
        let sets = 40;
        // Every point twice (two sets): the median splits cut between the copies of some, whose
        // point then lies inside two cells, often of two groups (no growth in both).
        let points: Vec<[f32; CHORDAL]> = (0..100_000).map(|_| chordal(&mut rng, None)).collect();
        let entries: Vec<Entry> = (0..200_000u32)
            .map(|k| Entry { set: k % sets as u32, slot: k / sets as u32, x: points[k as usize / 2] })
            .collect();
        let mut index = CellIndex::default();
        index.build(entries.clone(), sets, sets, &SquareMatrix::filled(sets, 1.0));
        assert!(index.group_count() > 2 * GROUP_BLOCK, "{} groups", index.group_count());
        let mut queries: Vec<[f32; CHORDAL]> = points.clone();
        queries.extend(points.iter().step_by(101).map(|x| chordal(&mut rng, Some(x))));
        queries.extend((0..500).map(|_| chordal(&mut rng, None)));
        let inside = |q: &[f32; CHORDAL]| index.groups.iter().filter(|g| growth(&g.lo, &g.hi, q).0 == 0.0).count();
        let several = queries.iter().filter(|q| inside(q) > 1).count();
        assert!(several > 10, "{several} of {} points inside several groups", queries.len());
        let portable = assert_pick_agrees(&index, &queries);
        assert!(portable.iter().any(|&(g, _)| g >= GROUP_BLOCK), "choices beyond the first block");
    }

    /// The same over points of a lattice (each angle a quarter turn): boxes that coincide, so
    /// that growth and size tie exactly across lanes and blocks and the first group decides.
    #[test]
    fn pick_agrees_across_instruction_sets_on_exact_ties() {
        const QUARTER: [[f32; 2]; 4] = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]];
        let mut rng = WalkRng::seed_from_u64(11);
        let sets = 40;
        let lattice = |rng: &mut WalkRng| {
            let mut x = [0f32; CHORDAL];
            for j in 0..CHORDAL / 2 {
                let q = QUARTER[(rng.unit() * 4.0) as usize % 4];
                x[2 * j] = q[0];
                x[2 * j + 1] = q[1];
            }
            x
        };
        let entries: Vec<Entry> = (0..240_000u32)
            .map(|k| Entry { set: k % sets as u32, slot: k / sets as u32, x: lattice(&mut rng) })
            .collect();
        let mut index = CellIndex::default();
        index.build(entries, sets, sets, &SquareMatrix::filled(sets, 1.0));
        assert!(index.group_count() > 2 * GROUP_BLOCK, "{} groups", index.group_count());
        // The median splits order the tied groups alike in index and lane; shuffled (the choice
        // reads only the groups, their blocks and the cells), the first of a tie can sit in a
        // later lane than another, as after inserts.
        for g in (1..index.groups.len()).rev() {
            index.groups.swap(g, (rng.unit() * (g + 1) as f64) as usize % (g + 1));
        }
        for g in 0..index.groups.len() {
            index.sync_group_block(g);
        }
        let queries: Vec<[f32; CHORDAL]> = (0..3_000).map(|_| lattice(&mut rng)).collect();
        // Exact ties of (growth, size) between groups in different lanes, or in one lane of
        // different blocks: the cases the first-of-the-least rule decides.
        let tied = queries
            .iter()
            .filter(|q| {
                let g: Vec<(f32, f32)> = index.groups.iter().map(|g| growth(&g.lo, &g.hi, q)).collect();
                let least = g.iter().copied().fold((f32::INFINITY, f32::INFINITY), |a, b| if b < a { b } else { a });
                g.iter().filter(|&&v| v == least).count() > 1
            })
            .count();
        assert!(tied > 100, "{tied} of {} queries with a tie", queries.len());
        assert_pick_agrees(&index, &queries);
    }
}
