//! Reading the mapper's live change feed: each batch checked, its continuity tracked (a gap or a
//! new mapper incarnation sends the follower back for a snapshot), applied when synced, buffered
//! while a snapshot loads.

use super::follower::SyncState;
use super::MapFollower;
use crate::ipc::wire::Kind;

impl MapFollower {
    /// The live feed; returns whether the replica changed.
    pub(super) fn take_feed(&mut self) -> bool {
        let mut changed = false;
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
        changed
    }
}
