//! The dense matrices of the metric (rho, rho~) and the sets it measures: [`SquareMatrix`],
//! [`MemberSets`] (what a kernel map is to the metric) and [`OrdF32`] (f32 ordered, for heaps).

use crate::motor::Posture;

/// A dense symmetric N×N matrix of f32 (rho or rho~), +∞ where undefined (an empty set).
#[derive(Debug, Clone, PartialEq)]
pub struct SquareMatrix {
    pub n: usize,
    pub values: Vec<f32>,
}

impl SquareMatrix {
    pub fn filled(n: usize, value: f32) -> SquareMatrix {
        let mut m = SquareMatrix { n, values: vec![value; n * n] };
        for i in 0..n {
            m.values[i * n + i] = 0.0;
        }
        m
    }

    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f32 {
        self.values[i * self.n + j]
    }

    #[inline]
    pub fn set_sym(&mut self, i: usize, j: usize, v: f32) {
        self.values[i * self.n + j] = v;
        self.values[j * self.n + i] = v;
    }

    pub fn row(&self, i: usize) -> &[f32] {
        &self.values[i * self.n..(i + 1) * self.n]
    }

    /// The values as f64, row-major (for the embedding maths).
    pub fn to_f64(&self) -> Vec<f64> {
        self.values.iter().map(|&v| v as f64).collect()
    }
}

/// Kernel sets as the metric sees them: numbered lists of motor configurations (the map's
/// `KernelMap` is one; the metric needs nothing else of it).
pub trait MemberSets {
    /// Number of sets.
    fn len(&self) -> usize;
    /// The members of set `i`.
    fn set(&self, i: usize) -> &[Posture];
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// f32 with a total order, for heaps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrdF32(pub f32);
impl Eq for OrdF32 {}
impl PartialOrd for OrdF32 {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for OrdF32 {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}
