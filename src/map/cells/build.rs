//! Building the index (k-d splits at the median of the widest chordal coordinate, cells grouped
//! in order) and taking members between builds: each joins the group, then the cell, whose box it
//! widens least ([`CellIndex::pick_on`], the same choice on every instruction level).

use super::bounds::RhoLevels;
use super::boxes::{growth, lane_growth, widen, Cell, Chunk, Group, GroupBlock};
use super::{CellIndex, Entry, CELLS_PER_GROUP, CELL_MEMBERS, GROUP_BLOCK, PART_CELLS};
use crate::isa::{isa, Isa};
use crate::metric::{SquareMatrix, CHUNK, FAR};
use crate::motor::CHORDAL;

/// Splits `entries` (k-d, at the median of the widest coordinate, ties by set and slot) into
/// leaves of at most [`CELL_MEMBERS`], appended to `leaves` as ranges offset by `base`.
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
        if cell.chunks.last().is_none_or(|k| k.fill == CHUNK) {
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
        let (g, c) = self.pick_on(isa(), &e.x);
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

    /// [`CellIndex::upsert`]'s choice: the group, then the cell in it, whose box `x` widens
    /// least (the first of the least), on the instructions `isa`, capped at what the CPU runs
    /// ([`crate::isa::detected`]; tests compare the levels).
    ///
    pub(crate) fn pick_on(&self, isa: Isa, x: &[f32; CHORDAL]) -> (usize, usize) {
        match isa.min(crate::isa::detected()) {
            // SAFETY: the level is at most the one the CPU reports (AVX-512F with AVX2 and FMA).
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { self.pick_avx512(x) },
            // SAFETY: the level is at most the one the CPU reports (AVX2 with FMA).
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { self.pick_avx2(x) },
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
    fn pick_avx512(&self, x: &[f32; CHORDAL]) -> (usize, usize) {
        self.pick_lanes(x)
    }

    /// [`CellIndex::pick_avx512`] on AVX2 (the same lanes, 8 to a register).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn pick_avx2(&self, x: &[f32; CHORDAL]) -> (usize, usize) {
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
}

#[cfg(test)]
mod tests {
    use super::*;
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
        let portable: Vec<(usize, usize)> = queries.iter().map(|q| index.pick_on(Isa::Portable, q)).collect();
        for isa in crate::isa::available() {
            let got: Vec<(usize, usize)> = queries.iter().map(|q| index.pick_on(isa, q)).collect();
            assert_eq!(got, portable, "{isa:?}");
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
