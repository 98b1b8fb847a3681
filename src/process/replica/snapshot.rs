//! Pulling a snapshot of the map from the mapper in windows of parts (asking again from the first
//! hole when parts stop coming) and installing it: a fresh copy from the parts, checked, then the
//! feed buffered while it loaded, if it continues the snapshot.

use std::time::{Duration, Instant};

use super::follower::SyncState;
use super::{MapFollower, Replica};
use crate::ipc::service::{self, flow};
use crate::ipc::wire::{Envelope, Kind, SnapshotRequest};

impl MapFollower {
    pub(super) fn send_request(&mut self, request_id: u64, first_part: u32) {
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

    /// Snapshot parts.
    pub(super) fn take_parts(&mut self) {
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
    }

    /// Drives the snapshot protocol; returns whether a snapshot was installed.
    pub(super) fn drive_snapshot(&mut self) -> bool {
        let mut changed = false;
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
        if self.keep_installed {
            self.installed.push((h, parts.into_iter().flatten().collect()));
        }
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
}
