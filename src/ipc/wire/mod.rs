//! Every type that crosses a process boundary (the invariant "wire types live only in
//! `ipc::wire`"): `#[repr(C)]`, `ZeroCopySend`, an explicit `sm::` type name, primitives and
//! arrays only (no nalgebra, no petgraph, no pointers).
//!
//! Each user header starts with an [`Envelope`]: the protocol version, the message kind, the
//! scenario fingerprint (`Config::fingerprint`, a hash of the resolved configuration), the
//! sender's incarnation (one per process start) and a sequence number. A receiver checks the
//! envelope with [`Envelope::check`] before it reads anything else and refuses (counts, never
//! crashes on) a message of another protocol, another kind or another scenario. iceoryx2 itself
//! refuses to connect ports whose payload or header types differ in name, size or alignment, so a
//! process of another build with another layout cannot even open the service.
//!
//! Batches travel as slices: motor commands ([`MotorCommand`]), contact samples
//! ([`SampleRecord`]), truth ([`TruthRecord`]), map changes ([`MapChange`]), plan steps
//! ([`PlanStep`]). One file per stream: `commands`, `samples`, `truth`, `flow` (the mapper's
//! acknowledgements), `map`, `plan` (goals and results), `status`; this file holds the envelope
//! every header starts with.

// Every wire type spells out its default, field by field, derivable or not (one style for a
// layout that other builds read).
#![allow(clippy::derivable_impls)]

mod commands;
mod decode;
mod flow;
mod layout;
mod map;
mod plan;
mod samples;
mod status;
mod truth;
mod world;

pub use commands::*;
pub use decode::{bytes_of, decode, envelope_of, message_json, to_json, values_from, WireValue};
pub use flow::*;
pub use layout::{constants, layouts, FieldLayout, FieldType, TypeLayout};
pub use map::*;
pub use plan::*;
pub use samples::*;
pub use status::*;
pub use truth::*;
pub use world::*;

use std::time::{SystemTime, UNIX_EPOCH};

use iceoryx2::prelude::ZeroCopySend;

/// Bump on any change of a wire type's layout or meaning.
pub const PROTOCOL_VERSION: u32 = 2;

/// What a message is; checked on receive so that a header of one service is never read as another.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Kind {
    Commands = 1,
    Samples = 2,
    Truth = 3,
    SampleAck = 4,
    MapChanges = 5,
    SnapshotRequest = 6,
    Snapshot = 7,
    Goal = 8,
    PlanResult = 9,
    Status = 10,
    WorldChange = 11,
}

/// Why a message was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("protocol version {found}, this build speaks version {expected}")]
    Protocol { found: u32, expected: u32 },
    #[error("message kind {found}, expected {expected}")]
    Kind { found: u32, expected: u32 },
    #[error("scenario fingerprint {found:016x}, this process runs scenario {expected:016x} (started with another configuration?)")]
    Fingerprint { found: u64, expected: u64 },
    #[error("malformed {what}: {detail}")]
    Malformed { what: &'static str, detail: String },
}

/// The first field of every header and single-message payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::Envelope")]
pub struct Envelope {
    pub protocol: u32,
    pub kind: u32,
    /// `Config::fingerprint` of the sender's scenario.
    pub fingerprint: u64,
    /// Random per process start: a restarted process is recognised as new.
    pub incarnation: u64,
    /// Per publisher and service: 0, 1, 2, ... (a gap is a lost message).
    pub sequence: u64,
    /// Wall clock when sent, ns since the Unix epoch (latency measurements only).
    pub sent_unix_ns: u64,
}

impl Envelope {
    pub fn new(kind: Kind, fingerprint: u64, incarnation: u64, sequence: u64) -> Envelope {
        Envelope {
            protocol: PROTOCOL_VERSION,
            kind: kind as u32,
            fingerprint,
            incarnation,
            sequence,
            sent_unix_ns: now_unix_ns(),
        }
    }

    /// Refuses another protocol, another kind or another scenario, in that order.
    pub fn check(&self, kind: Kind, fingerprint: u64) -> Result<(), WireError> {
        if self.protocol != PROTOCOL_VERSION {
            return Err(WireError::Protocol { found: self.protocol, expected: PROTOCOL_VERSION });
        }
        if self.kind != kind as u32 {
            return Err(WireError::Kind { found: self.kind, expected: kind as u32 });
        }
        if self.fingerprint != fingerprint {
            return Err(WireError::Fingerprint { found: self.fingerprint, expected: fingerprint });
        }
        Ok(())
    }
}

impl Default for Envelope {
    fn default() -> Self {
        Envelope { protocol: PROTOCOL_VERSION, kind: 0, fingerprint: 0, incarnation: 0, sequence: 0, sent_unix_ns: 0 }
    }
}

/// ns since the Unix epoch (0 if the clock is before it).
pub fn now_unix_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// A fresh incarnation number: clock and pid mixed (SplitMix64).
pub fn new_incarnation() -> u64 {
    crate::rng::splitmix64_mix(now_unix_ns() ^ ((std::process::id() as u64) << 32)) | 1
}

/// Who issued a command batch (the body does not care; the mapper and analysis may).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Origin {
    /// Motor babbling, Eq. 9.
    Babble = 1,
    /// A planned move (Algorithm 2).
    Plan = 2,
}

impl Origin {
    pub fn from_u32(v: u32) -> Option<Origin> {
        match v {
            1 => Some(Origin::Babble),
            2 => Some(Origin::Plan),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MAX_FIELDS;

    #[test]
    fn envelopes_refuse_other_protocols_kinds_and_scenarios() {
        let e = Envelope::new(Kind::Samples, 0xabc, 7, 3);
        assert_eq!(e.check(Kind::Samples, 0xabc), Ok(()));
        assert!(matches!(e.check(Kind::Truth, 0xabc), Err(WireError::Kind { .. })));
        let err = e.check(Kind::Samples, 0xdef).unwrap_err();
        assert!(err.to_string().contains("0000000000000abc") && err.to_string().contains("0000000000000def"), "{err}");
        let mut old = e;
        old.protocol = 0;
        assert!(matches!(old.check(Kind::Samples, 0xabc), Err(WireError::Protocol { found: 0, .. })));
    }

    #[test]
    fn layouts_are_fixed() {
        assert_eq!(std::mem::size_of::<Envelope>(), 40);
        assert_eq!(std::mem::size_of::<MapChange>(), 48);
        assert_eq!(std::mem::size_of::<MotorCommand>(), 48);
        assert_eq!(std::mem::size_of::<SampleRecord>(), 8 + 24 + 4 * MAX_FIELDS);
        assert_eq!(std::mem::size_of::<PlanStep>(), 64);
    }

    #[test]
    fn counters_round_trip_and_reject_garbage() {
        let mut s = Status::default();
        s.set_counters(&[("samples", 5), ("lost", 0)]);
        assert_eq!(s.counter("samples"), Some(5));
        assert_eq!(s.counters().len(), 2);
        s.counters[0].name = [0xff; COUNTER_NAME];
        assert_eq!(s.counters().len(), 1);
        s.counters_used = 1000;
        assert!(s.counters().len() <= MAX_COUNTERS);
    }
}
