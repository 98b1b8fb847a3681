//! Flow control, mapper to body: [`SampleAck`], the next expected batch, the window granted
//! and the durable point.

#![allow(clippy::derivable_impls)]

use super::Envelope;
use iceoryx2::prelude::ZeroCopySend;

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
