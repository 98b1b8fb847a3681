//! Motor babbling (Eq. 9): L random walks of V steps on the motor torus, each from a uniform
//! random configuration, `m_i[p] = mod(m_i[p-1] + μ + π, 2π) - π` with μ ~ N(0, σ) per joint.
//!
//! A walk is a stream of motor commands: it knows nothing of the body that executes them. The
//! world's fused explorer ([`crate::world::explore`]) runs the same walks in lock step with the
//! body; a babbling process sends them as commands.

use std::f64::consts::PI;

use crate::config::ExploreSpec;
use crate::motor::{wrap_angle, Motor, JOINTS};
use crate::rng::{WalkRng, Ziggurat};

/// The seed of walk `walk` of a run seeded `seed` (SplitMix64 of both).
pub fn walk_seed(seed: u64, walk: u64) -> u64 {
    crate::rng::splitmix64_mix(
        seed.wrapping_mul(crate::rng::SPLITMIX_GAMMA)
            .wrapping_add(walk.wrapping_add(1).wrapping_mul(0xBF58_476D_1CE4_E5B9)),
    )
}

/// One random walk of Eq. 9 as a stream of motor configurations (for a babbling process that
/// sends commands instead of executing them). Yields V configurations, the first uniform.
pub struct Walk {
    pub(crate) rng: WalkRng,
    zig: &'static Ziggurat,
    pub(crate) q: Motor,
    sigma_rad: f64,
    remaining: u64,
    started: bool,
}

impl Walk {
    pub fn new(seed: u64, walk: u64, spec: &ExploreSpec) -> Walk {
        let mut rng = WalkRng::seed_from_u64(walk_seed(seed, walk));
        let q = std::array::from_fn(|_| wrap_angle((2.0 * rng.unit() - 1.0) * PI));
        Walk { rng, zig: Ziggurat::get(), q, sigma_rad: spec.sigma_rad, remaining: spec.steps, started: false }
    }
}

impl Iterator for Walk {
    type Item = Motor;
    fn next(&mut self) -> Option<Motor> {
        if self.remaining == 0 {
            return None;
        }
        self.remaining -= 1;
        if self.started {
            for p in 0..JOINTS {
                let mu = self.sigma_rad * self.rng.normal(self.zig);
                self.q[p] = wrap_angle(self.q[p] + mu);
            }
        }
        self.started = true;
        Some(self.q)
    }
}
