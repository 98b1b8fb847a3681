//! Whole-map snapshots served on request (`sm/map/requests` → `sm/map/snapshot`, pulled in
//! windows of parts), and the ones kept at each growth milestone for the report writer to pull.

use std::time::{Duration, Instant};

use super::step::{MapperState, Ports};
use crate::agent_log;
use crate::ipc::service::{self, flow};
use crate::ipc::wire::{self, Kind, MapChange, SnapshotHeader};
use crate::map::online::OnlineMapper;
use crate::process::replica::Replica;
use crate::process::{Runtime, DEBUG};

/// A snapshot being served: built once per request id, sent in windows of parts.
pub(super) struct Served {
    pub(super) request_id: u64,
    pub(super) header: SnapshotHeader,
    pub(super) records: Vec<MapChange>,
    pub(super) built: Instant,
    /// Kept until pulled (growth milestones), not expired after 30 s.
    pub(super) pinned: bool,
}

/// The whole map as a snapshot to serve.
#[allow(clippy::too_many_arguments)]
pub(super) fn build_snapshot(
    rt: &Runtime,
    mapper: &OnlineMapper,
    request_id: u64,
    feed_sequence: u64,
    samples: u64,
    exploration_complete: bool,
    fields: usize,
    pinned: bool,
) -> Served {
    let map = mapper.to_kernel_map();
    let records = Replica::encode(&map, &mapper.rho());
    let header = SnapshotHeader {
        envelope: rt.envelope(Kind::Snapshot, 0),
        request_id,
        part: 0,
        parts: records.len().div_ceil(flow::MAP_RECORDS_PER_BATCH).max(1) as u32,
        as_of_feed_sequence: feed_sequence.wrapping_sub(1),
        ingested_batches: mapper.next_sequence(),
        samples,
        contacts: mapper.stats().contacts,
        members: map.members.len() as u64,
        kernel_sets: map.len() as u32,
        fields: fields as u32,
        delta: mapper.delta().unwrap_or(f64::NAN),
        records: records.len() as u64,
        exploration_complete: exploration_complete as u32,
        _reserved: 0,
    };
    Served { request_id, header, records, built: Instant::now(), pinned }
}

impl MapperState {
    /// Answers the snapshot requests waiting: builds a snapshot per new request id (at most four
    /// unpinned kept; a growth record only if it was recorded) and sends the window of parts
    /// asked for. True if there was a request to answer.
    pub(super) fn serve_requests(&mut self, rt: &Runtime, ports: &Ports) -> bool {
        let mut busy = false;
        while let Ok(Some(sample)) = ports.requests.receive() {
            let r = *sample.payload();
            if r.envelope.check(Kind::SnapshotRequest, rt.fingerprint).is_err() {
                self.counters.refused_requests += 1;
                continue;
            }
            busy = true;
            self.served.retain(|s| {
                s.built.elapsed() < if s.pinned { Duration::from_secs(600) } else { Duration::from_secs(30) }
            });
            let is_growth = r.request_id & 0xffff_ffff_0000_0000 == wire::GROWTH_SNAPSHOT;
            if !self.served.iter().any(|s| s.request_id == r.request_id) {
                if is_growth {
                    // Not recorded (yet, or expired): nothing to send; the reader times out.
                    continue;
                }
                if self.served.iter().filter(|s| !s.pinned).count() >= 4 {
                    if let Some(i) = self.served.iter().position(|s| !s.pinned) {
                        self.served.remove(i);
                    }
                }
                self.served.push(build_snapshot(
                    rt,
                    &self.mapper,
                    r.request_id,
                    self.feed_sequence,
                    self.counters.samples_ingested,
                    self.exploration_complete,
                    self.fields,
                    false,
                ));
                self.counters.snapshots_served += 1;
                agent_log!(
                    DEBUG,
                    "mapper",
                    "snapshot {:016x} for pid {}: {} sets, {} records",
                    r.request_id,
                    r.requester_pid,
                    self.mapper.len(),
                    self.served.last().map_or(0, |s| s.records.len())
                );
            }
            if let Some(s) = self.served.iter().find(|s| s.request_id == r.request_id) {
                let end = r.first_part.saturating_add(r.parts_wanted.min(flow::SNAPSHOT_WINDOW)).min(s.header.parts);
                for part in r.first_part..end {
                    let from = part as usize * flow::MAP_RECORDS_PER_BATCH;
                    let to = (from + flow::MAP_RECORDS_PER_BATCH).min(s.records.len());
                    let mut header = s.header;
                    header.part = part;
                    header.envelope.sent_unix_ns = wire::now_unix_ns();
                    header.envelope.sequence = self.counters.snapshot_parts_sent;
                    if service::send_slice(&ports.snapshots, header, &s.records[from.min(to)..to]) {
                        self.counters.snapshot_parts_sent += 1;
                    } else {
                        self.counters.failed_sends += 1;
                    }
                }
                ports.wake_readers.notify();
                // A growth record pulled to its end is no longer needed.
                if is_growth && end >= s.header.parts {
                    self.served.retain(|x| x.request_id != r.request_id);
                }
            }
        }
        busy
    }
}
