//! embed (in progress).
