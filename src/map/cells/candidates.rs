//! [`CellIndex::candidates`]: the (new member, kept member) pairs nearer than their sets' rho, in
//! two passes (pass 1: the cells each new member must visit, from the boxes and bounds; pass 2:
//! each listed cell read once for all its visits), on named threads, and the portable bodies of
//! both passes (the vector ones are in `pass_avx2` and `pass_avx512`).

use super::bounds::RhoLevels;
use super::boxes::{box_distance2, cell_distances2, Chunk};
use super::{CellIndex, MIN_QUERIES_PER_THREAD};
use crate::isa::{isa, Isa};
use crate::metric::{chunk_distances2, SquareMatrix, CHUNK};
use crate::motor::CHORDAL;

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

impl CellIndex {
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
        self.candidates_on(isa(), queries, set_of, rho, out)
    }

    /// [`CellIndex::candidates`] on the instructions `isa`, capped at what the CPU runs
    /// ([`crate::isa::detected`]; tests compare the levels on one index).
    pub(crate) fn candidates_on(
        &mut self,
        isa: Isa,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        rho: &SquareMatrix,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        let isa = isa.min(crate::isa::detected());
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
            let runs = crate::threads::on_threads("sm-map-pass1", threads, |t| {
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
        for found in crate::threads::on_threads("sm-map-pass2", threads, |t| {
            let mut found = Vec::new();
            this.pass2_on(isa, queries, set_of, rho, &start, &by_cell, bounds[t]..bounds[t + 1], &mut found);
            found
        }) {
            out.extend_from_slice(&found);
        }
    }

    /// Pass 1 of [`CellIndex::candidates`] on the instructions `isa` (at most what the CPU runs:
    /// [`CellIndex::candidates_on`] caps it).
    fn pass1_on(
        &self,
        isa: Isa,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        visits: &mut Vec<(u32, u32, f32)>,
        count: &mut [u32],
    ) {
        match isa {
            // SAFETY: `isa` is at most the level the CPU reports (AVX-512F with AVX2 and FMA).
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { self.pass1_avx512(queries, set_of, visits, count) },
            // SAFETY: `isa` is at most the level the CPU reports (AVX2 with FMA).
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { self.pass1_avx2(queries, set_of, visits, count) },
            _ => self.pass1_body(queries, set_of, visits, count),
        }
    }

    /// Pass 2 of [`CellIndex::candidates`] over the cells `cells`, on the instructions `isa` (at
    /// most what the CPU runs, as for pass 1).
    #[allow(clippy::too_many_arguments)]
    fn pass2_on(
        &self,
        isa: Isa,
        queries: &[[f32; CHORDAL]],
        set_of: &[u32],
        rho: &SquareMatrix,
        start: &[u32],
        by_cell: &[(u32, f32)],
        cells: std::ops::Range<usize>,
        out: &mut Vec<(u32, u32, f32, u32)>,
    ) {
        match isa {
            // SAFETY: `isa` is at most the level the CPU reports (AVX-512F with AVX2 and FMA).
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { self.pass2_avx512(queries, set_of, rho, start, by_cell, cells, out) },
            // SAFETY: `isa` is at most the level the CPU reports (AVX2 with FMA).
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { self.pass2_avx2(queries, set_of, rho, start, by_cell, cells, out) },
            _ => self.pass2_body(queries, set_of, rho, start, by_cell, cells, out),
        }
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
    pub(super) fn check_lanes(
        &self,
        chunk: &Chunk,
        mut near: u32,
        dots: &[f32; CHUNK],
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
}
