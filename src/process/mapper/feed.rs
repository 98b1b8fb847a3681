//! What the mapper publishes of its map: change records as the map grows (`sm/map/changes`) and
//! whole-map snapshots served on request (`sm/map/requests` → `sm/map/snapshot`).

#[allow(unused_imports)]
use super::*;

/// Encodes the mapper's change events as feed records: new targets first, then members in
/// order, then the last value of each rho entry that changed.
pub fn encode_events(events: &[MapEvent], out: &mut Vec<MapChange>) {
    for e in events {
        if let MapEvent::NewTarget { set, sensation, delta } = e {
            encode_target(*set, sensation, *delta, [f32::NAN; JOINTS], out);
        }
    }
    let mut rho: HashMap<(u32, u32), f32> = HashMap::new();
    for e in events {
        match e {
            MapEvent::NewMember { set, motor, replaced } => out.push(MapChange {
                kind: change::MEMBER,
                set: *set,
                other: replaced.unwrap_or(u32::MAX),
                count: 0,
                value: 0.0,
                data: *motor,
            }),
            MapEvent::Rho { i, j, value } => {
                rho.insert(((*i).min(*j), (*i).max(*j)), *value);
            }
            MapEvent::NewTarget { .. } => {}
        }
    }
    let mut entries: Vec<((u32, u32), f32)> = rho.into_iter().collect();
    entries.sort_unstable_by_key(|e| e.0);
    for ((i, j), value) in entries {
        out.push(MapChange { kind: change::RHO, set: i, other: j, count: 0, value: value as f64, data: [0.0; 6] });
    }
}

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
