//! The ledger of the sample stream: every batch the body produced is, at the end, ingested into
//! the map, refused with a reason, or lost, each side counting for itself. The body counts what
//! it produced and what the mapper has not confirmed; the mapper counts, at the place a batch
//! settles in the map (so that its counts travel in the snapshot's sidecar with the map), what it
//! ingested, what it refused by reason, and the stream positions that never arrived. The check
//! `produced = ingested + refused + lost` then compares two independent counts: a mapper that
//! takes a batch it should not, or drops one it should keep, unbalances it. Replays after a
//! restart and duplicates are recovered, not lost, and reported apart; so are messages that are
//! not of the body's stream (another publisher, another scenario or protocol).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::mapper::Refusal;
use crate::ipc::wire::Status;

/// The mapper's part: every position of the body's stream it has settled.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamLedger {
    pub ingested: u64,
    pub malformed: u64,
    pub non_finite: u64,
    pub out_of_range: u64,
    #[serde(default)]
    pub duplicate: u64,
    /// Positions skipped: batches that never arrived.
    pub lost: u64,
    /// The babbling ingested, as a sample position (walk × steps + step): a babbling batch that
    /// starts before it is a [`Refusal::Duplicate`].
    #[serde(default)]
    pub babble_position: u64,
}

impl StreamLedger {
    pub fn refuse(&mut self, reason: Refusal) {
        *self.refused_slot(reason) += 1;
    }

    /// Batches refused for `reason`.
    pub fn refused_for(&self, reason: Refusal) -> u64 {
        match reason {
            Refusal::Malformed => self.malformed,
            Refusal::NonFinite => self.non_finite,
            Refusal::OutOfRange => self.out_of_range,
            Refusal::Duplicate => self.duplicate,
        }
    }

    fn refused_slot(&mut self, reason: Refusal) -> &mut u64 {
        match reason {
            Refusal::Malformed => &mut self.malformed,
            Refusal::NonFinite => &mut self.non_finite,
            Refusal::OutOfRange => &mut self.out_of_range,
            Refusal::Duplicate => &mut self.duplicate,
        }
    }

    pub fn refused(&self) -> u64 {
        self.malformed + self.non_finite + self.out_of_range + self.duplicate
    }

    /// Positions settled: the stream's next position, counted.
    pub fn settled(&self) -> u64 {
        self.ingested + self.refused() + self.lost
    }

    /// The counters the mapper publishes in its status.
    pub fn counters(&self) -> [(&'static str, u64); 7] {
        [
            ("ledger_ingested", self.ingested),
            ("refused_malformed", self.malformed),
            ("refused_non_finite", self.non_finite),
            ("refused_out_of_range", self.out_of_range),
            ("refused_duplicate", self.duplicate),
            ("ledger_lost", self.lost),
            ("babble_position", self.babble_position),
        ]
    }

    /// Read back from a mapper's status.
    pub fn from_status(s: &Status) -> StreamLedger {
        let get = |name| s.counter(name).unwrap_or(0);
        StreamLedger {
            ingested: get("ledger_ingested"),
            malformed: get("refused_malformed"),
            non_finite: get("refused_non_finite"),
            out_of_range: get("refused_out_of_range"),
            duplicate: get("refused_duplicate"),
            lost: get("ledger_lost"),
            babble_position: get("babble_position"),
        }
    }
}

/// Where the lost batches were counted.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LostParts {
    /// Stream positions the mapper never received.
    pub never_arrived_at_mapper: u64,
    /// Batches the body still held, unconfirmed by the mapper, when the run ended.
    pub unacknowledged_at_body: u64,
    /// Of those never arrived: batches the body gave up (no longer retained when a mapper asked).
    pub given_up_by_body: u64,
}

/// Batches that came again and were recognised: not lost, not counted twice.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Recovered {
    pub replayed_by_body: u64,
    pub duplicates_at_mapper: u64,
    pub mapper_restarts: u64,
    /// Bodies and planners that replaced one that died: the babbling went on from the positions
    /// the agent had, and what a body executed twice was refused by the mapper as a duplicate.
    #[serde(default)]
    pub body_restarts: u64,
    #[serde(default)]
    pub planner_restarts: u64,
}

/// Messages on the stream's service that were not of the body's stream, refused by reason.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Foreign {
    /// Wrong protocol version, message kind or scenario fingerprint.
    pub envelope: u64,
    /// Another publisher than the body whose stream the mapper follows.
    pub other_publisher: u64,
}

/// `metrics.json`'s `ledger`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ledger {
    pub unit: String,
    /// Counted by the body: the batches it made, and the stream position it started at (the
    /// batches of bodies before it).
    pub produced: u64,
    pub produced_before_this_body: u64,
    /// Counted by the mapper.
    pub ingested: u64,
    pub refused: BTreeMap<String, u64>,
    pub refused_total: u64,
    pub lost: u64,
    pub lost_parts: LostParts,
    pub balanced: bool,
    pub recovered: Recovered,
    pub foreign: Foreign,
    /// Motor samples: produced (body) and ingested (mapper).
    pub samples_produced: u64,
    pub samples_ingested: u64,
}

impl Ledger {
    /// The ledger from the body's and the mapper's last statuses (None: that process never
    /// reported, and its side counts nothing, so the ledger cannot balance unless nothing was
    /// produced).
    pub fn from_statuses(body: Option<&Status>, mapper: Option<&Status>) -> Ledger {
        let b = |name| body.and_then(|s| s.counter(name)).unwrap_or(0);
        let m = |name| mapper.and_then(|s| s.counter(name)).unwrap_or(0);
        let stream = mapper.map(StreamLedger::from_status).unwrap_or_default();
        let before = b("stream_start");
        let produced = before + b("batches_created");
        let unacked = b("batches_unacked");
        let lost = stream.lost + unacked;
        let refused = Refusal::ALL.iter().map(|&r| (r.name().to_string(), stream.refused_for(r))).collect();
        Ledger {
            unit: "sample batches".into(),
            produced,
            produced_before_this_body: before,
            ingested: stream.ingested,
            refused,
            refused_total: stream.refused(),
            lost,
            lost_parts: LostParts {
                never_arrived_at_mapper: stream.lost,
                unacknowledged_at_body: unacked,
                given_up_by_body: b("given_up_batches"),
            },
            balanced: produced == stream.settled() + unacked,
            recovered: Recovered {
                replayed_by_body: b("replayed_batches"),
                duplicates_at_mapper: m("duplicate_batches"),
                mapper_restarts: b("mapper_restarts"),
                body_restarts: 0,
                planner_restarts: 0,
            },
            foreign: Foreign { envelope: m("foreign_envelope"), other_publisher: m("foreign_publisher") },
            samples_produced: b("samples"),
            samples_ingested: m("samples_ingested"),
        }
    }

    /// The summary line's words: `ledger: produced 6201 = ingested 6201 + refused 0 + lost 0`.
    pub fn summary(&self) -> String {
        format!(
            "ledger: produced {} {} ingested {} + refused {} + lost {}{}",
            self.produced,
            if self.balanced { "=" } else { "!=" },
            self.ingested,
            self.refused_total,
            self.lost,
            if self.balanced { "" } else { "  (UNBALANCED)" }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(counters: &[(&str, u64)]) -> Status {
        let mut s = Status::default();
        s.set_counters(counters);
        s
    }

    #[test]
    fn a_clean_run_balances() {
        let body = status(&[("batches_created", 100), ("batches_unacked", 0), ("samples", 1600)]);
        let mapper = status(&[("ledger_ingested", 100), ("samples_ingested", 1600)]);
        let l = Ledger::from_statuses(Some(&body), Some(&mapper));
        assert!(l.balanced, "{l:?}");
        assert_eq!((l.produced, l.ingested, l.refused_total, l.lost), (100, 100, 0, 0));
        assert_eq!(l.summary(), "ledger: produced 100 = ingested 100 + refused 0 + lost 0");
    }

    #[test]
    fn refusals_gaps_and_unconfirmed_batches_are_each_counted() {
        let body = status(&[("batches_created", 100), ("batches_unacked", 3)]);
        let mapper = status(&[
            ("ledger_ingested", 90),
            ("refused_non_finite", 2),
            ("refused_out_of_range", 1),
            ("refused_malformed", 1),
            ("ledger_lost", 3),
        ]);
        let l = Ledger::from_statuses(Some(&body), Some(&mapper));
        assert!(l.balanced, "{l:?}");
        assert_eq!((l.refused_total, l.lost), (4, 6));
        assert_eq!(l.refused["non_finite"], 2);
    }

    #[test]
    fn a_mapper_that_settles_more_or_less_than_was_produced_unbalances_it() {
        let body = status(&[("batches_created", 100)]);
        // Jumped ahead by a forged sequence number: positions the body never produced.
        let ahead = status(&[("ledger_ingested", 50), ("ledger_lost", 1_000_000)]);
        assert!(!Ledger::from_statuses(Some(&body), Some(&ahead)).balanced);
        // Dropped batches as duplicates and acknowledged them: fewer settled than produced.
        let behind = status(&[("ledger_ingested", 97)]);
        let l = Ledger::from_statuses(Some(&body), Some(&behind));
        assert!(!l.balanced);
        assert!(l.summary().ends_with("(UNBALANCED)"), "{}", l.summary());
        // No mapper status at all.
        assert!(!Ledger::from_statuses(Some(&body), None).balanced);
    }

    #[test]
    fn a_later_body_counts_from_where_it_started() {
        let body = status(&[("stream_start", 40), ("batches_created", 60)]);
        let mapper = status(&[("ledger_ingested", 100)]);
        let l = Ledger::from_statuses(Some(&body), Some(&mapper));
        assert!(l.balanced);
        assert_eq!((l.produced, l.produced_before_this_body), (100, 40));
    }
}
