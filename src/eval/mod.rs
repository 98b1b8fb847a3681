//! Evaluation: measuring an embedding against the truth (Marcel et al., *Building a Sensorimotor
//! Representation of a Naive Agent's Tactile Space*). The analysis side: it may know the true
//! contact positions, which the agent side ([`crate::embed`] and below) never sees.
//!
//! * `align`: Umeyama's least-squares similarity onto the truth in any dimension (optionally
//!   allowing a mirror image), and its two-fingertip variant where the truth's tips are unordered.
//! * `quality`: trustworthiness and continuity (Venna & Kaski 2001).
//! * `dimension`: intrinsic dimension by TwoNN (Facco et al. 2017) and correlation dimension.
//!
//! Conventions as in [`crate::embed`]: row-major flat slices, n x n distance matrices, n x dim
//! point sets; degenerate input gives a documented neutral result, never a panic.

mod align;
mod dimension;
mod quality;

pub use align::{align_similarity, align_unordered_pairs, Alignment};
pub use dimension::{correlation_dimension, twonn_dimension};
pub use quality::{continuity, trustworthiness};
