//! explore (in progress).
