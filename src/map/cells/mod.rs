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

mod bounds;
mod boxes;
mod build;
mod candidates;
#[cfg(target_arch = "x86_64")]
mod pass_avx2;
#[cfg(target_arch = "x86_64")]
mod pass_avx512;

pub(crate) use candidates::runs_of_cells;

use crate::motor::CHORDAL;
use boxes::{Cell, Group, GroupBlock};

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

/// Cells per part of a group (see `Group::part_lo`).
const PART_CELLS: usize = 8;

const GROUP_BLOCK: usize = 16;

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

/// Queries a thread of [`CellIndex::candidates`] takes at least (fewer: fewer threads; a call
/// with fewer than twice as many stays on the caller's thread).
pub(crate) const MIN_QUERIES_PER_THREAD: usize = 256;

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

impl CellIndex {
    pub fn is_built(&self) -> bool {
        !self.cells.is_empty()
    }

    /// Forgets every cell (the members' slots changed), keeping the settings: the next flush
    /// that [`CellIndex::wants_build`] builds it again.
    pub fn clear(&mut self) {
        *self = CellIndex { min_members: self.min_members, threads: self.threads, ..CellIndex::default() };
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

    /// The widened squared rho, as the queries' bounds are.
    #[inline]
    fn widened(r: f32) -> f32 {
        r * r * (1.0 + 4.0 * f32::EPSILON)
    }
}
