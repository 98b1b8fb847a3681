//! The map's change feed (`sm/map/changes`): the mapper's change events encoded as records
//! (targets, members, rho) and published after each group of batches ingested, paced so that a
//! burst (the whole first map when δ is fixed) never outruns the readers' queues.

use std::collections::{HashMap, VecDeque};
use std::time::{Duration, Instant};

use super::step::{MapperState, Ports};
use super::MapperCounters;
use crate::ipc::service::{self, flow};
use crate::ipc::wire::{change, Kind, MapChange, MapHeader};
use crate::map::online::MapEvent;
use crate::motor::JOINTS;
use crate::process::replica::encode_target;
use crate::process::Runtime;

/// Encodes the mapper's change events as feed records: new targets first, then members in
/// order, then the last value of each rho entry that changed, in row order, runs of up to six
/// entries of one row in one `RHO_ROW` record (after the calibration nearly every entry changes
/// at once: ~5·10^5 entries at N = 1000, a sixth as many records).
pub fn encode_events(events: &[MapEvent], out: &mut Vec<MapChange>) {
    for e in events {
        if let MapEvent::NewTarget { set, sensation, delta } = e {
            encode_target(*set, sensation, *delta, [f32::NAN; JOINTS], out);
        }
    }
    let mut rho: HashMap<(u32, u32), f32> = HashMap::with_capacity(events.len());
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
            MapEvent::RemovedMember { set, slot } => {
                out.push(MapChange { kind: change::REMOVE_MEMBER, set: *set, other: *slot, ..MapChange::default() })
            }
            MapEvent::Rho { i, j, value } => {
                rho.insert(((*i).min(*j), (*i).max(*j)), *value);
            }
            MapEvent::NewTarget { .. } => {}
        }
    }
    let mut entries: Vec<((u32, u32), f32)> = rho.into_iter().collect();
    entries.sort_unstable_by_key(|e| e.0);
    let mut k = 0;
    while k < entries.len() {
        let ((i, j0), _) = entries[k];
        let mut run = 1;
        while run < 6 && k + run < entries.len() && entries[k + run].0 == (i, j0 + run as u32) {
            run += 1;
        }
        if run == 1 {
            let value = entries[k].1 as f64;
            out.push(MapChange { kind: change::RHO, set: i, other: j0, count: 0, value, data: [0.0; 6] });
        } else {
            let mut data = [0.0; 6];
            for (d, e) in data.iter_mut().zip(&entries[k..k + run]) {
                *d = e.1;
            }
            out.push(MapChange { kind: change::RHO_ROW, set: i, other: j0, count: run as u32, value: 0.0, data });
        }
        k += run;
    }
}

/// Feed batches published per [`PACE_WINDOW`] at most: a reader's queue holds
/// `qos::MAP_CHANGES.buffer` (64) batches, so a reader kept off the cores for up to 8 windows
/// (40 ms) loses nothing. Ordinary groups publish one batch each, far below the pace.
pub(super) const PACE_BATCHES: usize = 8;
pub(super) const PACE_WINDOW: Duration = Duration::from_millis(5);

/// Feed batches numbered (their sequence fixed when the changes were drained, so that a snapshot
/// built meanwhile is consistent with them) but not yet published, and the pace's window.
pub(super) struct FeedOut {
    queue: VecDeque<(MapHeader, Vec<MapChange>)>,
    window_start: Instant,
    sent_in_window: usize,
}

impl FeedOut {
    pub(super) fn new() -> FeedOut {
        FeedOut { queue: VecDeque::new(), window_start: Instant::now(), sent_in_window: 0 }
    }

    /// Feed batches waiting for their turn.
    pub(super) fn queued(&self) -> usize {
        self.queue.len()
    }

    /// Room in the current window, starting a new window when the last one is over.
    fn room(&mut self) -> bool {
        if self.window_start.elapsed() >= PACE_WINDOW {
            self.window_start = Instant::now();
            self.sent_in_window = 0;
        }
        self.sent_in_window < PACE_BATCHES
    }
}

impl MapperState {
    /// Numbers the map's changes since the last group (rho updates of the group coalesced) as
    /// feed batches and publishes what the pace allows; nothing if the map did not change.
    pub(super) fn publish_changes(&mut self, rt: &Runtime, ports: &Ports) {
        let events = self.mapper.drain_events();
        if events.is_empty() {
            return;
        }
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
            self.feed_sequence += 1;
            if self.feed.queue.is_empty() && self.feed.room() {
                send_feed(&mut self.feed, &mut self.counters, ports, header, chunk);
            } else {
                self.feed.queue.push_back((header, chunk.to_vec()));
            }
        }
        self.pump_feed(rt, ports);
        ports.wake_readers.notify();
    }

    /// Publishes queued feed batches, in order, as far as the pace allows (each stamped anew, so
    /// that its latency is the readers' and not the queue's).
    pub(super) fn pump_feed(&mut self, rt: &Runtime, ports: &Ports) {
        let mut sent = false;
        while !self.feed.queue.is_empty() && self.feed.room() {
            let Some((mut header, records)) = self.feed.queue.pop_front() else { break };
            header.envelope = rt.envelope(Kind::MapChanges, header.envelope.sequence);
            send_feed(&mut self.feed, &mut self.counters, ports, header, &records);
            sent = true;
        }
        if sent {
            ports.wake_readers.notify();
        }
    }
}

/// One feed batch out, counted against the pace's window.
fn send_feed(
    feed: &mut FeedOut,
    counters: &mut MapperCounters,
    ports: &Ports,
    header: MapHeader,
    records: &[MapChange],
) {
    feed.sent_in_window += 1;
    if service::send_slice(&ports.changes, header, records) {
        counters.feed_batches += 1;
        counters.feed_records += records.len() as u64;
    } else {
        counters.failed_sends += 1;
    }
}
