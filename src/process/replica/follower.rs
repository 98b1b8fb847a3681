//! The follower's state ([`MapFollower`]: its ports, the copy and the copy being loaded, where it
//! stands in the feed and in the snapshot protocol), its counters, what it last heard of the
//! mapper's progress, and what its owner may ask of it. Reading the feed is in `feed`, pulling and
//! installing snapshots in `snapshot`.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::Node;

use super::Replica;
use crate::config::Config;
use crate::ipc::service::{self, flow, names, qos, IpcError, Role, Srv, Wakers};
use crate::ipc::wire::{Envelope, MapChange, MapHeader, SnapshotHeader, SnapshotRequest};

/// Where a follower stands.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum SyncState {
    /// No snapshot yet (or the copy went stale).
    NeedSnapshot,
    /// Pulling the parts of snapshot `request_id`.
    Loading { request_id: u64, asked_until: u32, last_progress: Instant },
    /// Applying the feed.
    Synced,
}

/// Counters of a follower.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct FollowerCounters {
    pub feed_batches: u64,
    pub feed_records: u64,
    /// Feed batches lost (overflow of this reader's buffer, or a mapper restart).
    pub feed_gaps: u64,
    pub resyncs: u64,
    pub snapshots: u64,
    pub snapshot_parts: u64,
    pub refused: u64,
    pub malformed: u64,
}

/// What the latest header said about the mapper's progress.
#[derive(Debug, Clone, Copy, Default)]
pub struct MapProgress {
    pub mapper_incarnation: u64,
    pub ingested_batches: u64,
    pub samples: u64,
    pub contacts: u64,
    pub exploration_complete: bool,
}

/// Keeps a [`Replica`] current over the feed and snapshots.
pub struct MapFollower {
    pub(super) role: &'static str,
    pub(super) fingerprint: u64,
    pub(super) incarnation: u64,
    pub(super) changes: Subscriber<Srv, [MapChange], MapHeader>,
    pub(super) snapshot: Subscriber<Srv, [MapChange], SnapshotHeader>,
    pub(super) requests: Publisher<Srv, SnapshotRequest, ()>,
    pub(super) wake_mapper: Wakers,
    pub(super) replica: Replica,
    pub(super) fresh: Replica,
    pub(super) state: SyncState,
    /// Follow the live feed (false: snapshots on demand only).
    pub(super) live: bool,
    pub(super) feed_incarnation: u64,
    pub(super) feed_next: Option<u64>,
    pub(super) buffered: VecDeque<(MapHeader, Vec<MapChange>)>,
    pub(super) parts: Vec<Option<Vec<MapChange>>>,
    pub(super) part_header: Option<SnapshotHeader>,
    pub(super) request_sequence: u64,
    pub(super) next_request_id: u64,
    pub(super) snapshot_header: Option<SnapshotHeader>,
    /// Keep the parts of each snapshot installed, for an owner that records them.
    pub(super) keep_installed: bool,
    pub(super) installed: Vec<(SnapshotHeader, Vec<Vec<MapChange>>)>,
    pub progress: MapProgress,
    pub counters: FollowerCounters,
}

impl MapFollower {
    /// `live`: follow the feed continuously (planner); otherwise only [`MapFollower::request`]
    /// brings the copy up to date (collector).
    pub fn new(
        node: &Node<Srv>,
        config: &Config,
        role: &'static str,
        incarnation: u64,
        live: bool,
    ) -> Result<MapFollower, IpcError> {
        let changes_factory = service::open_slices::<MapChange, MapHeader>(node, names::MAP_CHANGES, qos::MAP_CHANGES)?;
        let snapshot_factory = service::open_slices::<MapChange, SnapshotHeader>(node, names::SNAPSHOT, qos::SNAPSHOT)?;
        let requests_factory =
            service::open_single::<SnapshotRequest>(node, names::SNAPSHOT_REQUESTS, qos::SNAPSHOT_REQUESTS)?;
        Ok(MapFollower {
            role,
            fingerprint: config.fingerprint(),
            incarnation,
            changes: service::subscriber(node, &changes_factory, names::MAP_CHANGES, qos::MAP_CHANGES)?,
            snapshot: service::subscriber(node, &snapshot_factory, names::SNAPSHOT, qos::SNAPSHOT)?,
            requests: service::single_publisher(node, &requests_factory, names::SNAPSHOT_REQUESTS)?,
            wake_mapper: Wakers::new(node, &[Role::Mapper])?,
            replica: Replica::new(config),
            fresh: Replica::new(config),
            state: if live { SyncState::NeedSnapshot } else { SyncState::Synced },
            live,
            feed_incarnation: 0,
            feed_next: None,
            buffered: VecDeque::new(),
            parts: Vec::new(),
            part_header: None,
            request_sequence: 0,
            next_request_id: incarnation.rotate_left(17),
            snapshot_header: None,
            keep_installed: false,
            installed: Vec::new(),
            progress: MapProgress::default(),
            counters: FollowerCounters::default(),
        })
    }

    pub fn replica(&self) -> &Replica {
        &self.replica
    }

    /// Whether the copy is current (snapshot loaded and the feed applied without gaps).
    pub fn synced(&self) -> bool {
        self.state == SyncState::Synced && self.part_header.is_none()
    }

    /// Asks for a fresh snapshot (the collector's way to read the map at a moment of its choice).
    pub fn request(&mut self) {
        self.state = SyncState::NeedSnapshot;
    }

    /// Asks for the snapshot the mapper keeps under `request_id` (a growth record).
    pub fn request_id(&mut self, request_id: u64) {
        self.parts.clear();
        self.part_header = None;
        self.send_request(request_id, 0);
        self.state =
            SyncState::Loading { request_id, asked_until: flow::SNAPSHOT_WINDOW, last_progress: Instant::now() };
    }

    /// Gives up a pending request (e.g. a growth record that will not come).
    pub fn cancel(&mut self) {
        self.parts.clear();
        self.part_header = None;
        self.state = if self.live { SyncState::NeedSnapshot } else { SyncState::Synced };
    }

    /// How long the current request has gone without a part.
    pub fn stalled_for(&self) -> Duration {
        match &self.state {
            SyncState::Loading { last_progress, .. } => last_progress.elapsed(),
            _ => Duration::ZERO,
        }
    }

    /// Whether a requested snapshot is still loading.
    pub fn loading(&self) -> bool {
        !matches!(self.state, SyncState::Synced)
    }

    /// Reads what arrived; returns whether the replica changed.
    pub fn poll(&mut self) -> bool {
        let mut changed = self.take_feed();
        self.take_parts();
        changed |= self.drive_snapshot();
        changed
    }

    pub(super) fn note_progress(
        &mut self,
        envelope: &Envelope,
        ingested: u64,
        samples: u64,
        contacts: u64,
        complete: Option<bool>,
    ) {
        self.progress.mapper_incarnation = envelope.incarnation;
        self.progress.ingested_batches = ingested;
        self.progress.samples = samples;
        self.progress.contacts = contacts;
        if let Some(c) = complete {
            self.progress.exploration_complete = c;
        }
    }

    /// Keeps the parts of every snapshot installed from now on, for [`MapFollower::take_installed`].
    pub fn keep_installed(&mut self) {
        self.keep_installed = true;
    }

    /// The snapshots installed since the last call (with `keep_installed`): the header of their
    /// first part and every part's records, in part order.
    pub fn take_installed(&mut self) -> Vec<(SnapshotHeader, Vec<Vec<MapChange>>)> {
        std::mem::take(&mut self.installed)
    }

    /// The header of the last installed snapshot.
    pub fn last_snapshot(&self) -> Option<&SnapshotHeader> {
        self.snapshot_header.as_ref()
    }
}
