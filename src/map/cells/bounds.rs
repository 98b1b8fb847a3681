//! The index's bounds: for every set i, over every cell and every group, at least the largest
//! widened rho(i, j)² of the sets j there; recomputed from rho in tiles of sets (on named
//! threads), raised at once when an entry of rho rises, raised row by row as cells take new sets
//! ([`CellIndex::apply_pending`]), and a byte-sized level of rho ([`RhoLevels`]) for pass 2.

use super::boxes::{Cell, Group};
use super::{CellIndex, LOWERED_BEFORE_REFRESH, REFRESH_TILE};
use crate::isa::{isa, Isa};
use crate::metric::SquareMatrix;

/// 256 increasing levels of squared chordal distance, log-spaced from 1e-5 to 48 (chordal
/// distances in R^12 are at most √48), then +∞: [`RhoLevels::code`] rounds up onto them.
pub(super) struct RhoLevels(pub(super) [f32; 256]);

impl RhoLevels {
    /// The levels (computed once).
    pub(super) fn get() -> &'static RhoLevels {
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
    pub(super) fn code(&self, w: f32) -> u8 {
        self.0.partition_point(|&x| x < w).min(255) as u8
    }
}

/// The bounds of the sets `rows` (see [`CellIndex::refresh_bounds`]) into `cell_bound` and
/// `group_bound`, those rows of the index's bounds, on the instructions `isa` (at most what the
/// CPU runs).
fn refresh_rows(
    isa: Isa,
    cells: &[Cell],
    groups: &[Group],
    rho: &SquareMatrix,
    rows: std::ops::Range<usize>,
    cell_bound: &mut [f32],
    group_bound: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn on_avx2(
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
    fn on_avx512(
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
        // SAFETY: the caller passes isa(), at most the level the CPU reports (AVX-512F with AVX2
        // and FMA).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { on_avx512(cells, groups, rho, rows, cell_bound, group_bound) },
        // SAFETY: as above (AVX2 with FMA).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { on_avx2(cells, groups, rho, rows, cell_bound, group_bound) },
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

impl CellIndex {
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
        let isa = isa();
        let (all_cells, all_groups) = (&self.cells[..], &self.groups[..]);
        crate::threads::on_threads("sm-map-refresh", threads, |t| {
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

    /// Brings set i's bounds up to date with the cells that took a set since its row was last
    /// read: each row is raised only when a query of set i is about to read it (then it is read
    /// at once, from cache), instead of every row for every cell that took a set (N scattered
    /// writes each). rho as it stands is what the bound must cover.
    pub(super) fn apply_pending(&mut self, i: usize, rho: &SquareMatrix) {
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

    /// Set i's rows of bounds: over every cell, over every group.
    #[inline(always)]
    pub(super) fn bounds_of(&self, i: usize) -> (&[f32], &[f32]) {
        let (cells, groups) = (self.cells.len(), self.groups.len());
        (&self.cell_bound[i * cells..(i + 1) * cells], &self.group_bound[i * groups..(i + 1) * groups])
    }
}
