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
//! ([`PlanStep`]).

// Every wire type spells out its default, field by field, derivable or not (one style for a
// layout that other builds read).
#![allow(clippy::derivable_impls)]

use std::time::{SystemTime, UNIX_EPOCH};

use iceoryx2::prelude::ZeroCopySend;

use crate::config::MAX_FIELDS;
use crate::motor::JOINTS;

/// Bump on any change of a wire type's layout or meaning.
pub const PROTOCOL_VERSION: u32 = 1;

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

// ---------------------------------------------------------------------------------------------
// Motor commands: agent -> body.
// ---------------------------------------------------------------------------------------------

/// One absolute motor configuration q1..q6, rad.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::MotorCommand")]
pub struct MotorCommand {
    pub q: [f64; JOINTS],
}

/// Header of a command batch: the body executes the slice in order.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::CommandHeader")]
pub struct CommandHeader {
    pub envelope: Envelope,
    /// [`Origin`] as u32.
    pub origin: u32,
    pub _reserved: u32,
    /// The planner's request (0 for babbling).
    pub request_id: u64,
    /// Babbling: the walk and the index of the slice's first step in it (for sample indices).
    pub walk: u64,
    pub first_step: u64,
    /// Commands in the slice (checked against the slice length).
    pub count: u64,
}

impl Default for CommandHeader {
    fn default() -> Self {
        CommandHeader {
            envelope: Envelope::default(),
            origin: 0,
            _reserved: 0,
            request_id: 0,
            walk: 0,
            first_step: 0,
            count: 0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Sensorimotor samples: body -> mapper, planner (and analysis).
// ---------------------------------------------------------------------------------------------

/// A contact sample: the motor configuration and the sensation (Eq. 7/8) of one executed command.
/// Commands of the batch that are not listed did not touch (zero sensation).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::SampleRecord")]
pub struct SampleRecord {
    /// Index of the command in its command batch.
    pub index: u32,
    pub _reserved: u32,
    pub motor: [f32; JOINTS],
    /// The first `fields` values are the sensation; the rest are zero.
    pub sensation: [f32; MAX_FIELDS],
}

impl Default for SampleRecord {
    fn default() -> Self {
        SampleRecord { index: 0, _reserved: 0, motor: [0.0; JOINTS], sensation: [0.0; MAX_FIELDS] }
    }
}

/// Header of a sample batch: one per executed command batch, even without contacts, so the
/// count of executed samples is exact and every gap in `envelope.sequence` is a loss.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::SampleHeader")]
pub struct SampleHeader {
    pub envelope: Envelope,
    /// The command batch this answers: its sender's incarnation and sequence number.
    pub command_incarnation: u64,
    pub command_sequence: u64,
    pub origin: u32,
    /// S, sensation values per record.
    pub fields: u32,
    pub request_id: u64,
    pub walk: u64,
    pub first_step: u64,
    /// Commands executed (= samples); records in the slice = contacts.
    pub executed: u64,
    pub contacts: u64,
    /// When the command batch was sent (ns since the epoch), for latency.
    pub command_sent_unix_ns: u64,
}

impl Default for SampleHeader {
    fn default() -> Self {
        SampleHeader {
            envelope: Envelope::default(),
            command_incarnation: 0,
            command_sequence: 0,
            origin: 0,
            fields: 0,
            request_id: 0,
            walk: 0,
            first_step: 0,
            executed: 0,
            contacts: 0,
            command_sent_unix_ns: 0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Truth: body -> analysis only.
// ---------------------------------------------------------------------------------------------

/// Where the fingertips were for one executed command, mm, base frame. Truth: only analysis and
/// evaluation may read it.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::TruthRecord")]
pub struct TruthRecord {
    pub index: u32,
    pub tips: u32,
    pub tip_mm: [[f64; 3]; 2],
}

impl Default for TruthRecord {
    fn default() -> Self {
        TruthRecord { index: 0, tips: 0, tip_mm: [[0.0; 3]; 2] }
    }
}

/// Header of a truth batch: the same sequence number as the sample batch it belongs to. Records:
/// every contact of a babbling batch, every command of a planned batch.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::TruthHeader")]
pub struct TruthHeader {
    pub envelope: Envelope,
    pub command_sequence: u64,
    pub origin: u32,
    pub tips: u32,
    pub request_id: u64,
    pub first_step: u64,
    pub executed: u64,
}

impl Default for TruthHeader {
    fn default() -> Self {
        TruthHeader {
            envelope: Envelope::default(),
            command_sequence: 0,
            origin: 0,
            tips: 0,
            request_id: 0,
            first_step: 0,
            executed: 0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Flow control: mapper -> body.
// ---------------------------------------------------------------------------------------------

/// The mapper's credit and durability report for the body's sample stream.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::SampleAck")]
pub struct SampleAck {
    pub envelope: Envelope,
    /// The body incarnation this ack is about (0: any; a fresh mapper before it saw the body).
    pub body_incarnation: u64,
    /// The next sample-batch sequence the mapper expects: every batch below has been received.
    pub next_expected: u64,
    /// Every batch below this is in a snapshot on disk: the body may forget it.
    pub durable: u64,
    /// How many more batches past `next_expected` the body may send.
    pub window: u64,
    /// Batches received and not yet ingested.
    pub pending: u64,
}

impl Default for SampleAck {
    fn default() -> Self {
        SampleAck {
            envelope: Envelope::default(),
            body_incarnation: 0,
            next_expected: 0,
            durable: 0,
            window: 0,
            pending: 0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The map: mapper -> planner, analysis.
// ---------------------------------------------------------------------------------------------

/// [`MapChange::kind`] values.
pub mod change {
    /// A new kernel set: `set`, `count` = S, `value` = δ, `data` = the target contact's motor
    /// configuration (NaN in the live feed), followed by its sensation in `TargetSensation` records.
    pub const TARGET: u32 = 1;
    /// Part of a target sensation: `set`, `other` = offset of the first value, `count` values.
    pub const TARGET_SENSATION: u32 = 2;
    /// A member joined `set`; `other` = the slot it replaced or `u32::MAX`; `data` = its motor
    /// configuration.
    pub const MEMBER: u32 = 3;
    /// rho(set, other) = value (Eq. 14).
    pub const RHO: u32 = 4;
    /// Snapshots: rho(set, other + k) = `data[k]` for k < count.
    pub const RHO_ROW: u32 = 5;
}

/// One change of the map (or one piece of a snapshot), 48 bytes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::MapChange")]
pub struct MapChange {
    pub kind: u32,
    pub set: u32,
    pub other: u32,
    pub count: u32,
    pub value: f64,
    pub data: [f32; 6],
}

impl Default for MapChange {
    fn default() -> Self {
        MapChange { kind: 0, set: 0, other: 0, count: 0, value: 0.0, data: [0.0; 6] }
    }
}

/// Header of a map-change batch (the live feed). `envelope.sequence` counts feed batches; a gap
/// or a new mapper incarnation means the reader's copy is stale and it asks for a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::MapHeader")]
pub struct MapHeader {
    pub envelope: Envelope,
    /// The mapper's next expected sample batch once these changes are applied.
    pub ingested_batches: u64,
    /// Motor samples (executed commands) of the ingested batches, and their contacts.
    pub samples: u64,
    pub contacts: u64,
    pub members: u64,
    pub kernel_sets: u32,
    pub fields: u32,
    /// δ, NaN while "auto" is still calibrating.
    pub delta: f64,
}

impl Default for MapHeader {
    fn default() -> Self {
        MapHeader {
            envelope: Envelope::default(),
            ingested_batches: 0,
            samples: 0,
            contacts: 0,
            members: 0,
            kernel_sets: 0,
            fields: 0,
            delta: f64::NAN,
        }
    }
}

/// A request for the whole map (a late joiner, or a reader that saw a gap).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::SnapshotRequest")]
pub struct SnapshotRequest {
    pub envelope: Envelope,
    /// A new id asks for a fresh snapshot; the same id asks for more parts of it.
    pub request_id: u64,
    pub first_part: u32,
    pub parts_wanted: u32,
    pub requester_pid: u32,
    pub _reserved: u32,
}

impl Default for SnapshotRequest {
    fn default() -> Self {
        SnapshotRequest {
            envelope: Envelope::default(),
            request_id: 0,
            first_part: 0,
            parts_wanted: 0,
            requester_pid: 0,
            _reserved: 0,
        }
    }
}

/// Snapshot request ids `GROWTH_SNAPSHOT | k` name the mapper's record of its map after the k-th
/// growth milestone (`ExploreSpec::growth_milestones`); other ids ask for the map as it is now.
pub const GROWTH_SNAPSHOT: u64 = 0x4752_4f57_0000_0000;

/// Header of one part of a snapshot: the whole map as of feed batch `as_of_feed_sequence`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::SnapshotHeader")]
pub struct SnapshotHeader {
    pub envelope: Envelope,
    pub request_id: u64,
    pub part: u32,
    pub parts: u32,
    /// Feed batches up to and including this sequence are in the snapshot (u64::MAX: none yet).
    pub as_of_feed_sequence: u64,
    pub ingested_batches: u64,
    pub samples: u64,
    pub contacts: u64,
    pub members: u64,
    pub kernel_sets: u32,
    pub fields: u32,
    pub delta: f64,
    pub records: u64,
    /// 1 once the last babbling batch (Eq. 9, all L walks) has been ingested.
    pub exploration_complete: u32,
    pub _reserved: u32,
}

impl Default for SnapshotHeader {
    fn default() -> Self {
        SnapshotHeader {
            envelope: Envelope::default(),
            request_id: 0,
            part: 0,
            parts: 0,
            as_of_feed_sequence: u64::MAX,
            ingested_batches: 0,
            samples: 0,
            contacts: 0,
            members: 0,
            kernel_sets: 0,
            fields: 0,
            delta: f64::NAN,
            records: 0,
            exploration_complete: 0,
            _reserved: 0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Goals and plan results.
// ---------------------------------------------------------------------------------------------

/// [`Goal::kind`] values.
pub mod goal {
    /// Reach kernel set `goal_set`.
    pub const SET: u32 = 1;
    /// Reach the kernel set whose target is nearest to `sensation`.
    pub const SENSATION: u32 = 2;
    /// `start_set` value: start from the set nearest to the arm's last commanded configuration.
    pub const FROM_CURRENT: u32 = u32::MAX;
}

/// A goal for the planner.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::Goal")]
pub struct Goal {
    pub envelope: Envelope,
    pub request_id: u64,
    pub kind: u32,
    pub start_set: u32,
    pub goal_set: u32,
    pub fields: u32,
    pub sensation: [f32; MAX_FIELDS],
}

impl Default for Goal {
    fn default() -> Self {
        Goal {
            envelope: Envelope::default(),
            request_id: 0,
            kind: 0,
            start_set: goal::FROM_CURRENT,
            goal_set: 0,
            fields: 0,
            sensation: [0.0; MAX_FIELDS],
        }
    }
}

/// [`PlanResultHeader::status`] values.
pub mod plan_status {
    pub const REACHED: u32 = 1;
    pub const NOT_REACHED: u32 = 2;
    /// No route, an empty or unknown set, or no map yet.
    pub const NO_PLAN: u32 = 3;
    /// The body did not answer every command in time (it may have died).
    pub const NO_FEEDBACK: u32 = 4;
}

/// One executed planned command and what the planner observed.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::PlanStep")]
pub struct PlanStep {
    pub kernel: u32,
    pub contact: u32,
    /// Distance of the observed sensation to the goal's target sensation.
    pub goal_distance: f32,
    pub _reserved: u32,
    pub q: [f64; JOINTS],
}

impl Default for PlanStep {
    fn default() -> Self {
        PlanStep { kernel: 0, contact: 0, goal_distance: 0.0, _reserved: 0, q: [0.0; JOINTS] }
    }
}

/// The outcome of a goal; the slice holds every executed command.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::PlanResultHeader")]
pub struct PlanResultHeader {
    pub envelope: Envelope,
    pub request_id: u64,
    pub status: u32,
    pub start_set: u32,
    pub goal_set: u32,
    /// 1 published, 2 member-path.
    pub variant: u32,
    pub neighbors: u32,
    pub route_sets: u32,
    pub route_rho: f64,
    pub max_motor_jump: f64,
    pub contact_fraction: f64,
    pub final_sensation_distance: f64,
    pub map_kernel_sets: u32,
    pub _reserved: u32,
    pub map_members: u64,
    /// Goal received -> plan computed, and goal received -> first command sent.
    pub plan_ns: u64,
    pub first_command_ns: u64,
    /// First command sent -> last sensation received.
    pub execute_ns: u64,
    /// The command batch that carried the plan (the truth stream is matched on it).
    pub command_incarnation: u64,
    pub command_sequence: u64,
}

impl Default for PlanResultHeader {
    fn default() -> Self {
        PlanResultHeader {
            envelope: Envelope::default(),
            request_id: 0,
            status: 0,
            start_set: 0,
            goal_set: 0,
            variant: 0,
            neighbors: 0,
            route_sets: 0,
            route_rho: 0.0,
            max_motor_jump: 0.0,
            contact_fraction: 0.0,
            final_sensation_distance: f64::INFINITY,
            map_kernel_sets: 0,
            _reserved: 0,
            map_members: 0,
            plan_ns: 0,
            first_command_ns: 0,
            execute_ns: 0,
            command_incarnation: 0,
            command_sequence: 0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Status: every process -> analysis (and the launcher's ready handshake).
// ---------------------------------------------------------------------------------------------

/// The most counters in a [`Status`].
pub const MAX_COUNTERS: usize = 40;
/// Bytes of a counter name.
pub const COUNTER_NAME: usize = 24;

/// A named counter (name NUL-padded ASCII).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::Counter")]
pub struct Counter {
    pub name: [u8; COUNTER_NAME],
    pub value: u64,
}

impl Default for Counter {
    fn default() -> Self {
        Counter { name: [0; COUNTER_NAME], value: 0 }
    }
}

impl Counter {
    pub fn new(name: &str, value: u64) -> Counter {
        debug_assert!(name.len() <= COUNTER_NAME, "counter name {name:?} longer than {COUNTER_NAME} bytes");
        let mut c = Counter { name: [0; COUNTER_NAME], value };
        for (slot, b) in c.name.iter_mut().zip(name.bytes()) {
            *slot = b;
        }
        c
    }

    /// The name, if it is printable ASCII.
    pub fn name(&self) -> Option<&str> {
        let end = self.name.iter().position(|&b| b == 0).unwrap_or(COUNTER_NAME);
        let bytes = &self.name[..end];
        if bytes.iter().all(|b| b.is_ascii_graphic()) {
            std::str::from_utf8(bytes).ok()
        } else {
            None
        }
    }
}

/// [`Status::state`] values.
pub mod state {
    pub const STARTING: u32 = 1;
    /// Ports open, handshakes done: ready for work.
    pub const READY: u32 = 2;
    pub const RUNNING: u32 = 3;
    /// Waiting on a peer (e.g. the body waiting for a mapper's credit).
    pub const WAITING: u32 = 4;
    /// Work done (e.g. the babbling finished).
    pub const DONE: u32 = 5;
    pub const STOPPING: u32 = 6;

    pub fn name(state: u32) -> &'static str {
        match state {
            STARTING => "starting",
            READY => "ready",
            RUNNING => "running",
            WAITING => "waiting",
            DONE => "done",
            STOPPING => "stopping",
            _ => "?",
        }
    }
}

/// A process's status, published a few times a second (history 1: a late reader gets the last).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::Status")]
pub struct Status {
    pub envelope: Envelope,
    pub pid: u32,
    pub state: u32,
    pub counters_used: u32,
    pub _reserved: u32,
    pub started_unix_ns: u64,
    pub counters: [Counter; MAX_COUNTERS],
}

impl Default for Status {
    fn default() -> Self {
        Status {
            envelope: Envelope::default(),
            pid: 0,
            state: 0,
            counters_used: 0,
            _reserved: 0,
            started_unix_ns: 0,
            counters: [Counter::default(); MAX_COUNTERS],
        }
    }
}

impl Status {
    /// The counters as (name, value); malformed names are skipped.
    pub fn counters(&self) -> Vec<(String, u64)> {
        let used = (self.counters_used as usize).min(MAX_COUNTERS);
        self.counters[..used].iter().filter_map(|c| c.name().map(|n| (n.to_string(), c.value))).collect()
    }

    pub fn counter(&self, name: &str) -> Option<u64> {
        let used = (self.counters_used as usize).min(MAX_COUNTERS);
        self.counters[..used].iter().find(|c| c.name() == Some(name)).map(|c| c.value)
    }

    pub fn set_counters(&mut self, counters: &[(&str, u64)]) {
        let n = counters.len().min(MAX_COUNTERS);
        for (slot, (name, value)) in self.counters.iter_mut().zip(counters) {
            *slot = Counter::new(name, *value);
        }
        self.counters_used = n as u32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
