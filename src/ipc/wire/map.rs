//! The map, mapper to planner and analysis: [`MapChange`] records under a [`MapHeader`] (the
//! change feed) or a [`SnapshotHeader`] (a snapshot pulled with a [`SnapshotRequest`]).

#![allow(clippy::derivable_impls)]

use super::Envelope;
use iceoryx2::prelude::ZeroCopySend;

/// [`MapChange::kind`] values.
pub mod change {
    /// A new kernel set: `set`, `count` = S, `value` = δ, `data` = the target contact's motor
    /// configuration (NaN in the live feed), followed by its sensation in `TargetSensation` records.
    pub const TARGET: u32 = 1;
    /// Part of a target sensation: `set`, `other` = offset of the first value, `count` values.
    pub const TARGET_SENSATION: u32 = 2;
    /// A member joined `set`; `other` = the slot it replaced or `u32::MAX`; `data` = its motor
    /// configuration.
    pub const MEMBER: u32 = 3;
    /// rho(set, other) = value (Eq. 14).
    pub const RHO: u32 = 4;
    /// rho(set, other + k) = `data[k]` for k < count (snapshots, and runs of one row's changed
    /// entries in the feed).
    pub const RHO_ROW: u32 = 5;
    /// The member in slot `other` of `set` left it; the set's last member takes that slot.
    pub const REMOVE_MEMBER: u32 = 6;
}

/// One change of the map (or one piece of a snapshot), 48 bytes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::MapChange")]
pub struct MapChange {
    pub kind: u32,
    pub set: u32,
    pub other: u32,
    pub count: u32,
    pub value: f64,
    pub data: [f32; 6],
}

impl Default for MapChange {
    fn default() -> Self {
        MapChange { kind: 0, set: 0, other: 0, count: 0, value: 0.0, data: [0.0; 6] }
    }
}

/// Header of a map-change batch (the live feed). `envelope.sequence` counts feed batches; a gap
/// or a new mapper incarnation means the reader's copy is stale and it asks for a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::MapHeader")]
pub struct MapHeader {
    pub envelope: Envelope,
    /// The mapper's next expected sample batch once these changes are applied.
    pub ingested_batches: u64,
    /// Motor samples (executed commands) of the ingested batches, and their contacts.
    pub samples: u64,
    pub contacts: u64,
    pub members: u64,
    pub kernel_sets: u32,
    pub fields: u32,
    /// δ, NaN while "auto" is still calibrating.
    pub delta: f64,
}

impl Default for MapHeader {
    fn default() -> Self {
        MapHeader {
            envelope: Envelope::default(),
            ingested_batches: 0,
            samples: 0,
            contacts: 0,
            members: 0,
            kernel_sets: 0,
            fields: 0,
            delta: f64::NAN,
        }
    }
}

/// A request for the whole map (a late joiner, or a reader that saw a gap).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::SnapshotRequest")]
pub struct SnapshotRequest {
    pub envelope: Envelope,
    /// A new id asks for a fresh snapshot; the same id asks for more parts of it.
    pub request_id: u64,
    pub first_part: u32,
    pub parts_wanted: u32,
    pub requester_pid: u32,
    pub _reserved: u32,
}

impl Default for SnapshotRequest {
    fn default() -> Self {
        SnapshotRequest {
            envelope: Envelope::default(),
            request_id: 0,
            first_part: 0,
            parts_wanted: 0,
            requester_pid: 0,
            _reserved: 0,
        }
    }
}

/// Snapshot request ids `GROWTH_SNAPSHOT | k` name the mapper's record of its map after the k-th
/// growth milestone (`ExploreSpec::growth_milestones`); other ids ask for the map as it is now.
pub const GROWTH_SNAPSHOT: u64 = 0x4752_4f57_0000_0000;

/// Header of one part of a snapshot: the whole map as of feed batch `as_of_feed_sequence`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::SnapshotHeader")]
pub struct SnapshotHeader {
    pub envelope: Envelope,
    pub request_id: u64,
    pub part: u32,
    pub parts: u32,
    /// Feed batches up to and including this sequence are in the snapshot (u64::MAX: none yet).
    pub as_of_feed_sequence: u64,
    pub ingested_batches: u64,
    pub samples: u64,
    pub contacts: u64,
    pub members: u64,
    pub kernel_sets: u32,
    pub fields: u32,
    pub delta: f64,
    pub records: u64,
    /// 1 once the last babbling batch (Eq. 9, all L walks) has been ingested.
    pub exploration_complete: u32,
    pub _reserved: u32,
}

impl Default for SnapshotHeader {
    fn default() -> Self {
        SnapshotHeader {
            envelope: Envelope::default(),
            request_id: 0,
            part: 0,
            parts: 0,
            as_of_feed_sequence: u64::MAX,
            ingested_batches: 0,
            samples: 0,
            contacts: 0,
            members: 0,
            kernel_sets: 0,
            fields: 0,
            delta: f64::NAN,
            records: 0,
            exploration_complete: 0,
            _reserved: 0,
        }
    }
}
