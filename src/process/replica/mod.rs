//! A copy of the map kept from the mapper's change feed ([`Replica`]), and the follower that keeps
//! it current ([`MapFollower`]): it joins with a snapshot (pulled in windows of parts), then
//! applies the live feed; a gap in the feed or a new mapper incarnation sends it back for a fresh
//! snapshot, so a late joiner, a slow reader or a reader of a restarted mapper always converges to
//! the mapper's map. Every record is bounds-checked: a malformed one is refused and counted.
//!
//! - `copy`: the [`Replica`] itself and how one change record applies to it;
//! - `encode`: a whole map as records (a snapshot), one target as records;
//! - `follower`: the [`MapFollower`]'s state, its counters and what the collector may ask of it;
//! - `feed`: reading the live feed (continuity, gaps, buffering while a snapshot loads);
//! - `snapshot`: pulling a snapshot in windows of parts and installing it.

mod copy;
mod encode;
mod feed;
mod follower;
mod snapshot;

pub use copy::Replica;
pub use encode::encode_target;
pub use follower::{FollowerCounters, MapFollower, MapProgress};

use crate::ipc::wire;

/// Time since `ns` (ns since the epoch), saturating.
pub fn age_ns(ns: u64) -> u64 {
    wire::now_unix_ns().saturating_sub(ns)
}
