//! Embedding (Marcel et al., *Building a Sensorimotor Representation of a Naive Agent's Tactile
//! Space*): turning the agent's learned distances rho~ into coordinates. Agent-side: it embeds
//! what the agent learned and knows nothing of the truth (scoring against the truth is
//! [`crate::eval`]'s).
//!
//! * `distances`: Euclidean distance matrices of point sets (and the order-free two-tip one).
//! * `mds`: classical (Torgerson) MDS, by the top eigenpairs of `eigen`.
//! * `cca`: Curvilinear Component Analysis (Demartines & Hérault 1997), started from MDS.
//!
//! Conventions: plain row-major flat slices. A distance matrix is `&[f64]` of length `n * n`
//! (symmetric, zero diagonal); a point set is `&[f64]` of length `n * dim`. Nothing here panics on
//! input: degenerate input (n < 3, zero distances, wrong lengths, non-finite values) gives a
//! documented neutral result instead. Everything is deterministic; the loops that run on worker
//! threads (`rows`) split the work so that the result does not depend on the split.

mod cca;
mod distances;
mod eigen;
mod mds;
mod rows;

pub use cca::cca;
pub use distances::{distance_matrix, unordered_pair_distance_matrix};
pub use mds::{classical_mds, mds_distances};

#[cfg(test)]
pub(crate) mod test_support;
