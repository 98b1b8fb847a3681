//! Test fixtures shared by the planning tests: a small chain-shaped map, worlds that answer like
//! it (with and without a stretch where contact is lost), and plan specifications.

use super::{Monitored, World};
use crate::config::{PlanSpec, PlanVariant};
use crate::map::KernelMap;
use crate::motor::{Motor, JOINTS};

/// A chain of 6 sets along q1, 3 members each (q2 varies inside a set).
pub(super) fn chain_map() -> KernelMap {
    let sets: Vec<Vec<[f32; JOINTS]>> =
        (0..6).map(|i| (0..3).map(|m| [i as f32 * 0.2, m as f32 * 0.05, 0.0, 0.0, 0.0, 0.0]).collect()).collect();
    let targets: Vec<f32> = (0..6).flat_map(|i| [i as f32 + 1.0, 1.0]).collect();
    KernelMap::from_sets(2, 1.0, targets, sets.iter().map(|s| s[0]).collect(), &sets)
}

/// The world of [`chain_map`].
pub(super) struct Line;
impl World for Line {
    fn execute(&mut self, q: &Motor) -> Vec<f32> {
        // The sensation of set i is (i + 1, 1); contact only while q2 stays small.
        if q[1].abs() < 0.2 {
            vec![(q[0] / 0.2) as f32 + 1.0, 1.0]
        } else {
            vec![0.0, 0.0]
        }
    }
}

/// `Line`, except that between q1 = 0.45 and 0.55 contact holds only for q2 ≥ 0.08: of the
/// hops from set 2 to set 3, only those between their third members (q2 = 0.1) keep it.
pub(super) struct Ridge;
impl World for Ridge {
    fn execute(&mut self, q: &Motor) -> Vec<f32> {
        if q[0] > 0.45 && q[0] < 0.55 && q[1] < 0.08 {
            return vec![0.0, 0.0];
        }
        Line.execute(q)
    }
}

pub(super) fn spec(variant: PlanVariant, interpolation: usize) -> PlanSpec {
    PlanSpec { neighbors: 2, interpolation, variant, remember_hops: false, practice_moves: 0 }
}

/// [`spec`] with `remember_hops` on.
pub(super) fn remembering(variant: PlanVariant) -> PlanSpec {
    PlanSpec { remember_hops: true, ..spec(variant, 3) }
}

/// The commands of a monitored move that found no contact.
pub(super) fn out_of_contact(run: &Monitored) -> usize {
    run.execution.contact.iter().filter(|&&c| !c).count()
}
