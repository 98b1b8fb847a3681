//! The map's change feed (`sm/map/changes`): the mapper's change events encoded as records
//! (targets, members, rho) and published after each group of batches ingested.

use std::collections::HashMap;

use super::step::{MapperState, Ports};
use crate::ipc::service::{self, flow};
use crate::ipc::wire::{change, Kind, MapChange, MapHeader};
use crate::map::online::MapEvent;
use crate::motor::JOINTS;
use crate::process::replica::encode_target;
use crate::process::Runtime;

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

impl MapperState {
    /// Publishes the map's changes since the last group (rho updates of the group coalesced) and
    /// wakes the readers; nothing if the map did not change.
    pub(super) fn publish_changes(&mut self, rt: &Runtime, ports: &Ports) {
        let events = self.mapper.drain_events();
        if !events.is_empty() {
            self.records.clear();
            encode_events(&events, &mut self.records);
            for chunk in self.records.chunks(flow::MAP_RECORDS_PER_BATCH) {
                let header = MapHeader {
                    envelope: rt.envelope(Kind::MapChanges, self.feed_sequence),
                    ingested_batches: self.mapper.next_sequence(),
                    samples: self.counters.samples_ingested,
                    contacts: self.mapper.stats().contacts,
                    members: self.mapper.members() as u64,
                    kernel_sets: self.mapper.len() as u32,
                    fields: self.fields as u32,
                    delta: self.mapper.delta().unwrap_or(f64::NAN),
                };
                if service::send_slice(&ports.changes, header, chunk) {
                    self.counters.feed_batches += 1;
                    self.counters.feed_records += chunk.len() as u64;
                } else {
                    self.counters.failed_sends += 1;
                }
                self.feed_sequence += 1;
            }
            ports.wake_readers.notify();
        }
    }
}
