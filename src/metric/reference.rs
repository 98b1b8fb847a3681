//! The plain references the fast paths are tested against: rho by brute force over every member
//! pair, Floyd–Warshall without tiles, and Dijkstra from one source.

use super::{MemberSets, OrdF32, SquareMatrix};
use crate::motor::{chordal, chordal_distance2, CHORDAL};

/// rho by brute force over all member pairs: the reference for tests.
pub fn rho_brute_force(map: &impl MemberSets) -> SquareMatrix {
    let n = map.len();
    let mut rho = SquareMatrix::filled(n, f32::INFINITY);
    let coords: Vec<Vec<[f32; CHORDAL]>> = (0..n).map(|i| map.set(i).iter().map(chordal).collect()).collect();
    for i in 0..n {
        for j in i + 1..n {
            let mut best = f32::INFINITY;
            for a in &coords[i] {
                for b in &coords[j] {
                    best = best.min(chordal_distance2(a, b));
                }
            }
            rho.set_sym(i, j, best.sqrt());
        }
    }
    rho
}

/// All-pairs shortest paths by Floyd–Warshall: the reference for tests.
pub fn floyd_warshall(weights: &SquareMatrix) -> SquareMatrix {
    let n = weights.n;
    let mut d = weights.clone();
    for k in 0..n {
        for i in 0..n {
            let dik = d.values[i * n + k];
            if !dik.is_finite() {
                continue;
            }
            for j in 0..n {
                let via = dik + d.values[k * n + j];
                if via < d.values[i * n + j] {
                    d.values[i * n + j] = via;
                }
            }
        }
    }
    d
}

/// Single-source shortest paths over an adjacency list into `dist` (length n).
pub fn dijkstra(adjacency: &[Vec<(u32, f32)>], source: usize, dist: &mut [f32]) {
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;
    dist.fill(f32::INFINITY);
    dist[source] = 0.0;
    let mut heap = BinaryHeap::new();
    heap.push(Reverse((OrdF32(0.0), source as u32)));
    while let Some(Reverse((OrdF32(d), u))) = heap.pop() {
        if d > dist[u as usize] {
            continue;
        }
        for &(v, w) in &adjacency[u as usize] {
            let nd = d + w;
            if nd < dist[v as usize] {
                dist[v as usize] = nd;
                heap.push(Reverse((OrdF32(nd), v)));
            }
        }
    }
}
