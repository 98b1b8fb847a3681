//! map (in progress).
