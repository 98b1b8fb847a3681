//! Kernel sets (the paper's Algorithm 1, Eq. 10–13): target sensations by farthest-point
//! selection, the sets S^(i) of contact sensations within δ/2 of target i, and the kernel sets
//! K^(i) of their motor configurations.
//!
//! - `perception`: how a sensation is perceived, and the distance between two.
//! - `kernel_map`: the learned map, [`KernelMap`].
//! - `select`: farthest-point selection of the targets, δ = "auto".
//! - `kernel_sets`: S^(i) and K^(i) of a selection, the whole batch construction.
//! - [`online`]: the online, incremental mapper.
//! - `cells`: the cell index the online mapper's rho updates use past 10^5 members.

mod cells;
mod kernel_map;
mod kernel_sets;
pub mod online;
mod perception;
mod select;

pub use kernel_map::KernelMap;
pub use kernel_sets::{build_kernel_sets, kernel_sets_from_selection};
pub use perception::{perceive, sensation_distance2, unperceive};
pub use select::{farthest_point_selection, smallest_pairwise_distance, Selection};

/// Data for the tests of the map's files.
#[cfg(test)]
mod testing {
    use crate::contacts::Contacts;
    use rand::{Rng, SeedableRng};

    /// `n` contacts with uniform sensations of `fields` values and motor configurations in
    /// [-3, 3) rad.
    pub fn random_contacts(n: usize, fields: usize, seed: u64) -> Contacts {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut c = Contacts::new(fields);
        for i in 0..n {
            let s: Vec<f32> = (0..fields).map(|_| rng.random::<f32>()).collect();
            let q = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
            c.push(q, &s, i as u64);
        }
        c
    }
}
