//! rho~ (Eq. 15) on demand: the all-pairs shortest paths of rho, computed whole when it must be
//! and otherwise updated from the rho entries lowered since the last call.

use serde::Serialize;

use crate::metric::SquareMatrix;

use super::OnlineMapper;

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

impl OnlineMapper {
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::online::testing::{contacts, scenario};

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
}
