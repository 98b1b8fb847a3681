//! The learned map, [`KernelMap`]: target sensations and their kernel sets K^(i), members
//! stored set by set, in the layout both the batch and the online mapper hand to the metric.

use crate::motor::{Posture, JOINTS};

use super::sensation_distance2;

/// The learned map: target sensations and their kernel sets, members stored set by set.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KernelMap {
    /// S, values per sensation.
    pub fields: usize,
    /// δ in force (Eq. 10–11).
    pub delta: f64,
    /// N target sensations, `fields` values each.
    pub targets: Vec<f32>,
    /// The motor configuration of the contact each target was taken from.
    pub target_motor: Vec<[f32; JOINTS]>,
    /// Members of set i: `members[set_offsets[i]..set_offsets[i + 1]]`.
    pub set_offsets: Vec<usize>,
    /// Motor configurations of the members, rad (K^(i), Eq. 12).
    pub members: Vec<[f32; JOINTS]>,
}

impl KernelMap {
    /// Number of kernel sets.
    pub fn len(&self) -> usize {
        self.target_motor.len()
    }

    pub fn is_empty(&self) -> bool {
        self.target_motor.is_empty()
    }

    pub fn target(&self, i: usize) -> &[f32] {
        &self.targets[i * self.fields..(i + 1) * self.fields]
    }

    pub fn set(&self, i: usize) -> &[[f32; JOINTS]] {
        &self.members[self.set_offsets[i]..self.set_offsets[i + 1]]
    }

    pub fn set_size(&self, i: usize) -> usize {
        self.set_offsets[i + 1] - self.set_offsets[i]
    }

    /// Builds the set-by-set layout from per-set member lists.
    pub fn from_sets(
        fields: usize,
        delta: f64,
        targets: Vec<f32>,
        target_motor: Vec<[f32; JOINTS]>,
        sets: &[Vec<[f32; JOINTS]>],
    ) -> KernelMap {
        let mut set_offsets = Vec::with_capacity(sets.len() + 1);
        let mut members = Vec::with_capacity(sets.iter().map(Vec::len).sum());
        set_offsets.push(0);
        for s in sets {
            members.extend_from_slice(s);
            set_offsets.push(members.len());
        }
        KernelMap { fields, delta, targets, target_motor, set_offsets, members }
    }

    /// The same map with at most `cap` members per set, spread by farthest-point selection in
    /// motor space (the members rho was computed over, with `map.rho_members`).
    pub fn spread_capped(&self, cap: usize) -> KernelMap {
        // Sets claimed one at a time by the worker threads.
        let mut sets: Vec<Vec<[f32; JOINTS]>> = vec![Vec::new(); self.len()];
        let threads = crate::threads::default_threads();
        crate::threads::for_each_chunk("spread-capped", threads, &mut sets, 1, |i, slot| {
            let set = self.set(i);
            let coords: Vec<_> = set.iter().map(crate::motor::chordal).collect();
            slot[0] = crate::metric::spread_indices(&coords, cap).into_iter().map(|m| set[m]).collect();
        });
        KernelMap::from_sets(self.fields, self.delta, self.targets.clone(), self.target_motor.clone(), &sets)
    }

    /// The kernel set whose target sensation is nearest to `sensation`, and the distance.
    pub fn nearest_target(&self, sensation: &[f32]) -> Option<(usize, f32)> {
        (0..self.len())
            .map(|i| (i, sensation_distance2(self.target(i), sensation)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, d2)| (i, d2.sqrt()))
    }
}

impl crate::metric::MemberSets for KernelMap {
    fn len(&self) -> usize {
        KernelMap::len(self)
    }
    fn set(&self, i: usize) -> &[Posture] {
        KernelMap::set(self, i)
    }
}
