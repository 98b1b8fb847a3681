//! Sensorimotor samples, body to mapper and planner (and analysis): [`SampleRecord`] slices
//! (motor configuration and sensation of each contact) under a [`SampleHeader`].

#![allow(clippy::derivable_impls)]

use super::Envelope;
use crate::config::MAX_FIELDS;
use crate::motor::JOINTS;
use iceoryx2::prelude::ZeroCopySend;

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
