//! A copy of the map kept from the mapper's change feed ([`Replica`]), and the follower that keeps
//! it current ([`MapFollower`]): it joins with a snapshot (pulled in windows of parts), then
//! applies the live feed; a gap in the feed or a new mapper incarnation sends it back for a fresh
//! snapshot, so a late joiner, a slow reader or a reader of a restarted mapper always converges to
//! the mapper's map. Every record is bounds-checked: a malformed one is refused and counted.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::Node;

use crate::config::Config;
use crate::ipc::service::{self, flow, names, qos, IpcError, Role, Srv, Wakers};
use crate::ipc::wire::{
    self, change, Envelope, Kind, MapChange, MapHeader, SnapshotHeader, SnapshotRequest, WireError,
};
use crate::map::KernelMap;
use crate::metric::SquareMatrix;
use crate::motor::JOINTS;

/// The map as a reader keeps it.
#[derive(Debug, Clone)]
pub struct Replica {
    fields: usize,
    cap: usize,
    pub delta: f64,
    targets: Vec<f32>,
    target_motor: Vec<[f32; JOINTS]>,
    sets: Vec<Vec<[f32; JOINTS]>>,
    /// cap × cap once the first target arrives.
    rho: SquareMatrix,
    /// A target whose sensation is still arriving: (set, values received).
    pending_target: Option<(usize, usize)>,
    /// Changes applied (a version number for caches).
    pub version: u64,
}

fn malformed(detail: String) -> WireError {
    WireError::Malformed { what: "map change", detail }
}

impl Replica {
    pub fn new(config: &Config) -> Replica {
        Replica {
            fields: config.fields(),
            cap: config.map.targets,
            delta: f64::NAN,
            targets: Vec::new(),
            target_motor: Vec::new(),
            sets: Vec::new(),
            rho: SquareMatrix { n: 0, values: Vec::new() },
            pending_target: None,
            version: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.sets.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sets.is_empty()
    }

    pub fn members(&self) -> usize {
        self.sets.iter().map(Vec::len).sum()
    }

    /// Applies one record; refuses (and leaves the replica unchanged by) a malformed one.
    pub fn apply(&mut self, c: &MapChange) -> Result<(), WireError> {
        let n = self.sets.len();
        let set = c.set as usize;
        match c.kind {
            change::TARGET => {
                if set != n || n >= self.cap || c.count as usize != self.fields || self.pending_target.is_some() {
                    return Err(malformed(format!(
                        "target {set} (have {n} of at most {}, {} values for {} fields)",
                        self.cap, c.count, self.fields
                    )));
                }
                if self.rho.n == 0 {
                    self.rho = SquareMatrix::filled(self.cap, f32::INFINITY);
                }
                if c.value.is_finite() {
                    self.delta = c.value;
                }
                self.targets.extend(std::iter::repeat_n(0.0, self.fields));
                self.target_motor.push(c.data);
                self.sets.push(Vec::new());
                self.pending_target = Some((set, 0));
            }
            change::TARGET_SENSATION => {
                let Some((pending, filled)) = self.pending_target else {
                    return Err(malformed(format!("sensation of target {set} without its target")));
                };
                let count = c.count as usize;
                if set != pending
                    || c.other as usize != filled
                    || count > 6
                    || filled + count > self.fields
                    || c.data[..count].iter().any(|v| !v.is_finite())
                {
                    return Err(malformed(format!("sensation part of target {set} at {} ({count} values)", c.other)));
                }
                let at = set * self.fields + filled;
                self.targets[at..at + count].copy_from_slice(&c.data[..count]);
                self.pending_target = (filled + count < self.fields).then_some((set, filled + count));
            }
            change::MEMBER => {
                if set >= n || c.data.iter().any(|v| !v.is_finite()) {
                    return Err(malformed(format!("member of set {set} (have {n})")));
                }
                if c.other == u32::MAX {
                    self.sets[set].push(c.data);
                } else if let Some(slot) = self.sets[set].get_mut(c.other as usize) {
                    *slot = c.data;
                } else {
                    return Err(malformed(format!(
                        "member {} of set {set} replaced, the set has {}",
                        c.other,
                        self.sets[set].len()
                    )));
                }
            }
            change::RHO => {
                let j = c.other as usize;
                if set >= n || j >= n || c.value.is_nan() || c.value < 0.0 {
                    return Err(malformed(format!("rho({set}, {j}) = {} with {n} sets", c.value)));
                }
                self.rho.set_sym(set, j, c.value as f32);
            }
            change::RHO_ROW => {
                let (j0, count) = (c.other as usize, c.count as usize);
                if set >= n || count > 6 || j0 + count > n || c.data[..count].iter().any(|v| v.is_nan() || *v < 0.0) {
                    return Err(malformed(format!("rho row {set} at {j0} ({count} values) with {n} sets")));
                }
                for k in 0..count {
                    self.rho.set_sym(set, j0 + k, c.data[k]);
                }
            }
            other => return Err(malformed(format!("unknown kind {other}"))),
        }
        self.version += 1;
        Ok(())
    }

    /// Whether no target is half received.
    pub fn complete(&self) -> bool {
        self.pending_target.is_none()
    }

    /// The map in the batch layout (target motor configurations are NaN where the feed did not
    /// carry them: the agent side never needs them).
    pub fn to_kernel_map(&self) -> KernelMap {
        KernelMap::from_sets(self.fields, self.delta, self.targets.clone(), self.target_motor.clone(), &self.sets)
    }

    /// rho over the current sets, n × n.
    pub fn rho(&self) -> SquareMatrix {
        let n = self.len();
        let mut out = SquareMatrix::filled(n, f32::INFINITY);
        for i in 0..n {
            out.values[i * n..(i + 1) * n].copy_from_slice(&self.rho.values[i * self.rho.n..i * self.rho.n + n]);
        }
        out
    }

    /// Encodes a whole map as records (a snapshot): targets with their motor configuration and
    /// sensation, members, rho rows (upper triangle).
    pub fn encode(map: &KernelMap, rho: &SquareMatrix) -> Vec<MapChange> {
        let n = map.len();
        let mut out = Vec::with_capacity(n * 8 + map.members.len() + n * n / 12);
        for i in 0..n {
            encode_target(i as u32, map.target(i), map.delta, map.target_motor[i], &mut out);
        }
        for i in 0..n {
            for q in map.set(i) {
                out.push(MapChange {
                    kind: change::MEMBER,
                    set: i as u32,
                    other: u32::MAX,
                    count: 0,
                    value: 0.0,
                    data: *q,
                });
            }
        }
        for i in 0..n {
            let mut j = i + 1;
            while j < n {
                let count = (n - j).min(6);
                let mut data = [0f32; 6];
                for k in 0..count {
                    data[k] = rho.get(i, j + k);
                }
                out.push(MapChange {
                    kind: change::RHO_ROW,
                    set: i as u32,
                    other: j as u32,
                    count: count as u32,
                    value: 0.0,
                    data,
                });
                j += count;
            }
        }
        out
    }
}

/// A TARGET record and its sensation parts.
pub fn encode_target(set: u32, sensation: &[f32], delta: f64, motor: [f32; JOINTS], out: &mut Vec<MapChange>) {
    out.push(MapChange {
        kind: change::TARGET,
        set,
        other: 0,
        count: sensation.len() as u32,
        value: delta,
        data: motor,
    });
    for (part, chunk) in sensation.chunks(6).enumerate() {
        let mut data = [0f32; 6];
        data[..chunk.len()].copy_from_slice(chunk);
        out.push(MapChange {
            kind: change::TARGET_SENSATION,
            set,
            other: (part * 6) as u32,
            count: chunk.len() as u32,
            value: 0.0,
            data,
        });
    }
}

/// Where a follower stands.
#[derive(Debug, Clone, PartialEq)]
enum SyncState {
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
    role: &'static str,
    fingerprint: u64,
    incarnation: u64,
    changes: Subscriber<Srv, [MapChange], MapHeader>,
    snapshot: Subscriber<Srv, [MapChange], SnapshotHeader>,
    requests: Publisher<Srv, SnapshotRequest, ()>,
    wake_mapper: Wakers,
    replica: Replica,
    fresh: Replica,
    state: SyncState,
    /// Follow the live feed (false: snapshots on demand only).
    live: bool,
    feed_incarnation: u64,
    feed_next: Option<u64>,
    buffered: VecDeque<(MapHeader, Vec<MapChange>)>,
    parts: Vec<Option<Vec<MapChange>>>,
    part_header: Option<SnapshotHeader>,
    request_sequence: u64,
    next_request_id: u64,
    snapshot_header: Option<SnapshotHeader>,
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
            changes: service::subscriber(&changes_factory, names::MAP_CHANGES, qos::MAP_CHANGES)?,
            snapshot: service::subscriber(&snapshot_factory, names::SNAPSHOT, qos::SNAPSHOT)?,
            requests: service::single_publisher(&requests_factory, names::SNAPSHOT_REQUESTS)?,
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

    fn send_request(&mut self, request_id: u64, first_part: u32) {
        let r = SnapshotRequest {
            envelope: Envelope::new(Kind::SnapshotRequest, self.fingerprint, self.incarnation, self.request_sequence),
            request_id,
            first_part,
            parts_wanted: flow::SNAPSHOT_WINDOW,
            requester_pid: std::process::id(),
            _reserved: 0,
        };
        self.request_sequence += 1;
        service::send_single(&self.requests, r);
        self.wake_mapper.notify();
    }

    /// Reads what arrived; returns whether the replica changed.
    pub fn poll(&mut self) -> bool {
        let mut changed = false;
        // The live feed.
        loop {
            let sample = match self.changes.receive() {
                Ok(Some(s)) => s,
                _ => break,
            };
            let h = *sample.user_header();
            if let Err(e) = h.envelope.check(Kind::MapChanges, self.fingerprint) {
                self.counters.refused += 1;
                if self.counters.refused == 1 {
                    crate::agent_log!(crate::process::WARN, self.role, "refused map changes: {e}");
                }
                continue;
            }
            self.note_progress(&h.envelope, h.ingested_batches, h.samples, h.contacts, None);
            if !self.live {
                continue;
            }
            self.counters.feed_batches += 1;
            self.counters.feed_records += sample.payload().len() as u64;
            // Continuity of the feed.
            let continuous =
                self.feed_incarnation == h.envelope.incarnation && self.feed_next == Some(h.envelope.sequence);
            if self.feed_next.is_some() && !continuous {
                if self.feed_incarnation == h.envelope.incarnation && h.envelope.sequence < self.feed_next.unwrap_or(0)
                {
                    continue; // duplicate
                }
                self.counters.feed_gaps += if self.feed_incarnation == h.envelope.incarnation {
                    h.envelope.sequence - self.feed_next.unwrap_or(0)
                } else {
                    1
                };
                if self.state == SyncState::Synced {
                    crate::agent_log!(crate::process::DEBUG, self.role, "map feed gap or new mapper: resynchronising");
                    self.state = SyncState::NeedSnapshot;
                    self.counters.resyncs += 1;
                }
                self.buffered.clear();
            }
            self.feed_incarnation = h.envelope.incarnation;
            self.feed_next = Some(h.envelope.sequence + 1);
            match self.state {
                SyncState::Synced => {
                    for c in sample.payload() {
                        if self.replica.apply(c).is_err() {
                            self.counters.malformed += 1;
                        }
                    }
                    changed = true;
                }
                _ => {
                    if self.buffered.len() < 4096 {
                        self.buffered.push_back((h, sample.payload().to_vec()));
                    } else {
                        self.buffered.clear();
                        self.state = SyncState::NeedSnapshot;
                    }
                }
            }
        }
        // Snapshot parts.
        loop {
            let sample = match self.snapshot.receive() {
                Ok(Some(s)) => s,
                _ => break,
            };
            let h = *sample.user_header();
            if h.envelope.check(Kind::Snapshot, self.fingerprint).is_err() {
                self.counters.refused += 1;
                continue;
            }
            let SyncState::Loading { request_id, .. } = self.state else { continue };
            if h.request_id != request_id || h.parts as usize > 1 << 20 || h.part >= h.parts.max(1) {
                continue;
            }
            if self.part_header.is_none_or(|p| p.envelope.incarnation != h.envelope.incarnation) {
                self.parts = vec![None; h.parts as usize];
                self.part_header = Some(h);
            }
            if let Some(slot) = self.parts.get_mut(h.part as usize) {
                if slot.is_none() {
                    *slot = Some(sample.payload().to_vec());
                    self.counters.snapshot_parts += 1;
                    if let SyncState::Loading { last_progress, .. } = &mut self.state {
                        *last_progress = Instant::now();
                    }
                }
            }
        }
        // Drive the snapshot protocol.
        match self.state.clone() {
            SyncState::NeedSnapshot => {
                let id = self.next_request_id;
                self.next_request_id = self.next_request_id.wrapping_add(1);
                self.parts.clear();
                self.part_header = None;
                self.send_request(id, 0);
                self.state = SyncState::Loading {
                    request_id: id,
                    asked_until: flow::SNAPSHOT_WINDOW,
                    last_progress: Instant::now(),
                };
            }
            SyncState::Loading { request_id, asked_until, last_progress } => {
                let have = self.parts.iter().take_while(|p| p.is_some()).count() as u32;
                let total = self.part_header.map_or(0, |h| h.parts);
                if self.part_header.is_some() && have == total {
                    changed |= self.install_snapshot();
                } else if self.part_header.is_some()
                    && have + flow::SNAPSHOT_WINDOW / 2 >= asked_until
                    && asked_until < total
                {
                    self.send_request(request_id, asked_until);
                    self.state = SyncState::Loading {
                        request_id,
                        asked_until: asked_until + flow::SNAPSHOT_WINDOW,
                        last_progress: Instant::now(),
                    };
                } else if last_progress.elapsed() > Duration::from_millis(500) {
                    // Lost parts or a mapper that is not there (yet): ask again from the first hole.
                    self.send_request(request_id, have);
                    self.state = SyncState::Loading {
                        request_id,
                        asked_until: have + flow::SNAPSHOT_WINDOW,
                        last_progress: Instant::now(),
                    };
                }
            }
            SyncState::Synced => {}
        }
        changed
    }

    fn note_progress(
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

    fn install_snapshot(&mut self) -> bool {
        let Some(h) = self.part_header.take() else { return false };
        let parts = std::mem::take(&mut self.parts);
        self.fresh = Replica::new_like(&self.replica);
        let mut bad = 0u64;
        for part in parts.iter().flatten() {
            for c in part {
                if self.fresh.apply(c).is_err() {
                    bad += 1;
                }
            }
        }
        self.counters.malformed += bad;
        if bad > 0 || self.fresh.len() != h.kernel_sets as usize {
            crate::agent_log!(
                crate::process::WARN,
                self.role,
                "refused a snapshot ({bad} malformed records, {} of {} sets): asking again",
                self.fresh.len(),
                h.kernel_sets
            );
            self.state = SyncState::NeedSnapshot;
            return false;
        }
        self.counters.snapshots += 1;
        std::mem::swap(&mut self.replica, &mut self.fresh);
        if h.delta.is_finite() {
            self.replica.delta = h.delta;
        }
        let complete = h.exploration_complete != 0;
        self.note_progress(&h.envelope, h.ingested_batches, h.samples, h.contacts, Some(complete));
        self.snapshot_header = Some(h);
        // Apply the buffered feed past the snapshot, if it continues it.
        let next = h.as_of_feed_sequence.wrapping_add(1);
        let mut expected = next;
        let mut ok = true;
        while let Some((fh, records)) = self.buffered.pop_front() {
            if fh.envelope.incarnation != h.envelope.incarnation || fh.envelope.sequence < next {
                continue;
            }
            if fh.envelope.sequence != expected {
                ok = false;
                break;
            }
            expected += 1;
            for c in &records {
                if self.replica.apply(c).is_err() {
                    self.counters.malformed += 1;
                }
            }
        }
        self.buffered.clear();
        if self.live && !ok {
            self.state = SyncState::NeedSnapshot;
            self.counters.resyncs += 1;
        } else {
            if self.live && (self.feed_incarnation != h.envelope.incarnation || self.feed_next.is_none_or(|n| n < next))
            {
                self.feed_incarnation = h.envelope.incarnation;
                self.feed_next = Some(self.feed_next.map_or(next, |n| n.max(next)));
            }
            self.state = SyncState::Synced;
        }
        true
    }

    /// The header of the last installed snapshot.
    pub fn last_snapshot(&self) -> Option<&SnapshotHeader> {
        self.snapshot_header.as_ref()
    }
}

impl Replica {
    fn new_like(other: &Replica) -> Replica {
        Replica {
            fields: other.fields,
            cap: other.cap,
            delta: f64::NAN,
            targets: Vec::new(),
            target_motor: Vec::new(),
            sets: Vec::new(),
            rho: SquareMatrix { n: 0, values: Vec::new() },
            pending_target: None,
            version: 0,
        }
    }
}

/// Time since `ns` (ns since the epoch), saturating.
pub fn age_ns(ns: u64) -> u64 {
    wire::now_unix_ns().saturating_sub(ns)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::online::{MapEvent, OnlineMapper};
    use std::path::Path;

    fn scenario() -> Config {
        let sets: Vec<String> =
            ["explore.walks=2", "explore.steps=40000", "map.targets=60", "map.calibration_contacts=200"]
                .iter()
                .map(|s| s.to_string())
                .collect();
        Config::from_toml_str("", Path::new("test.toml"), &sets).unwrap()
    }

    #[test]
    fn snapshot_encoding_round_trips() {
        let config = scenario();
        let c = crate::world::explore(
            &crate::world::Body::new(&config),
            1,
            &config.explore,
            2,
            &std::sync::atomic::AtomicU64::new(0),
        );
        let mut m = OnlineMapper::new(&config).unwrap();
        m.ingest_contacts(&c, 50).unwrap();
        m.finish_calibration();
        let (map, rho) = (m.to_kernel_map(), m.rho());
        let mut r = Replica::new(&config);
        for rec in Replica::encode(&map, &rho) {
            r.apply(&rec).unwrap();
        }
        assert!(r.complete());
        assert_eq!(r.to_kernel_map(), map);
        assert_eq!(r.rho(), rho);
    }

    #[test]
    fn malformed_records_are_refused() {
        let config = scenario();
        let mut r = Replica::new(&config);
        let bad = [
            MapChange { kind: change::MEMBER, set: 0, other: u32::MAX, ..Default::default() },
            MapChange { kind: change::TARGET, set: 3, count: 20, ..Default::default() },
            MapChange { kind: change::TARGET, set: 0, count: 7, ..Default::default() },
            MapChange { kind: change::RHO, set: 0, other: 1, value: 1.0, ..Default::default() },
            MapChange { kind: 99, ..Default::default() },
        ];
        for b in bad {
            assert!(r.apply(&b).is_err(), "{b:?}");
        }
        assert_eq!(r.version, 0);
        let mut out = Vec::new();
        encode_target(0, &[0.5; 20], 0.1, [0.0; 6], &mut out);
        for c in &out {
            r.apply(c).unwrap();
        }
        let mut nan = MapChange { kind: change::MEMBER, set: 0, other: u32::MAX, ..Default::default() };
        nan.data[2] = f32::NAN;
        assert!(r.apply(&nan).is_err());
        let replace_missing = MapChange { kind: change::MEMBER, set: 0, other: 4, ..Default::default() };
        assert!(r.apply(&replace_missing).is_err());
    }

    /// The feed encoding used by the mapper (`mapper::encode_events`) rebuilds the mapper's map.
    #[test]
    fn feed_rebuilds_the_map() {
        let config = scenario();
        let c = crate::world::explore(
            &crate::world::Body::new(&config),
            1,
            &config.explore,
            2,
            &std::sync::atomic::AtomicU64::new(0),
        );
        let mut m = OnlineMapper::new(&config).unwrap();
        let mut r = Replica::new(&config);
        let mut records = Vec::new();
        for (seq, start) in (0..c.len()).step_by(37).enumerate() {
            let end = (start + 37).min(c.len());
            m.ingest_batch(seq as u64, &c.motor[start..end], &c.sensation[start * c.fields..end * c.fields]).unwrap();
            let events: Vec<MapEvent> = m.drain_events();
            records.clear();
            crate::process::mapper::encode_events(&events, &mut records);
            for rec in &records {
                r.apply(rec).unwrap();
            }
        }
        let map = m.to_kernel_map();
        assert_eq!(r.to_kernel_map().targets, map.targets);
        assert_eq!(r.to_kernel_map().members, map.members);
        assert_eq!(r.rho(), m.rho());
    }
}
