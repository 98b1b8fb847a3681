//! The kernel sets of a selection (Eq. 10–12): S^(i) = the contacts within δ/2 of target i, and
//! K^(i) their motor configurations; [`build_kernel_sets`] is the whole batch construction.

use crate::config::Delta;
use crate::contacts::Contacts;
use crate::motor::JOINTS;

use super::{farthest_point_selection, smallest_pairwise_distance, KernelMap, Selection};

/// The whole of Algorithm 1's set construction: targets, δ, S^(i), K^(i).
pub fn build_kernel_sets(contacts: &Contacts, targets: usize, delta: Delta) -> KernelMap {
    let sel = farthest_point_selection(contacts, targets, delta);
    let delta = match delta {
        Delta::Fixed(d) => d,
        Delta::Auto => smallest_pairwise_distance(contacts, &sel.chosen),
    };
    kernel_sets_from_selection(contacts, &sel, delta)
}

/// S^(i) = contacts within δ/2 of target i (Eq. 10); their motor configurations form K^(i).
pub fn kernel_sets_from_selection(contacts: &Contacts, sel: &Selection, delta: f64) -> KernelMap {
    let n_targets = sel.chosen.len();
    let mut sets: Vec<Vec<[f32; JOINTS]>> = vec![Vec::new(); n_targets];
    let half = (delta / 2.0) as f32;
    for i in 0..contacts.len() {
        if sel.nearest_distance[i] <= half {
            sets[sel.nearest[i] as usize].push(contacts.motor[i]);
        }
    }
    let mut targets = Vec::with_capacity(n_targets * contacts.fields);
    for &c in &sel.chosen {
        targets.extend_from_slice(contacts.sensation_of(c));
    }
    let target_motor = sel.chosen.iter().map(|&c| contacts.motor[c]).collect();
    KernelMap::from_sets(contacts.fields, delta, targets, target_motor, &sets)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::sensation_distance2;
    use crate::map::testing::random_contacts;

    #[test]
    fn targets_are_delta_apart_and_members_within_half_delta() {
        let c = random_contacts(3000, 5, 9);
        for delta in [Delta::Auto, Delta::Fixed(0.6)] {
            let map = build_kernel_sets(&c, 150, delta);
            for i in 0..map.len() {
                for j in i + 1..map.len() {
                    assert!(sensation_distance2(map.target(i), map.target(j)).sqrt() as f64 >= map.delta - 1e-6);
                }
            }
            // Every contact within δ/2 of a target is a member of that target's set, and only those.
            let mut expected = 0;
            for i in 0..c.len() {
                for t in 0..map.len() {
                    if (sensation_distance2(map.target(t), c.sensation_of(i)).sqrt() as f64) <= map.delta / 2.0 {
                        expected += 1;
                        assert!(map.set(t).contains(&c.motor[i]));
                    }
                }
            }
            assert_eq!(map.members.len(), expected);
            if let Delta::Fixed(d) = delta {
                assert_eq!(map.delta, d);
                assert!(map.len() < 150, "with δ = 0.6 the cap should not be reached");
            } else {
                assert_eq!(map.len(), 150);
            }
        }
    }
}
