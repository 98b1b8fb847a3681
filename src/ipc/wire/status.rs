//! Status, every process to analysis (and the launcher's ready handshake): [`Status`] with
//! named [`Counter`]s and a [`state`].

#![allow(clippy::derivable_impls)]

use super::Envelope;
use iceoryx2::prelude::ZeroCopySend;

/// The most counters in a [`Status`].
pub const MAX_COUNTERS: usize = 64;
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
        debug_assert!(counters.len() <= MAX_COUNTERS, "{} counters, a status holds {MAX_COUNTERS}", counters.len());
        let n = counters.len().min(MAX_COUNTERS);
        for (slot, (name, value)) in self.counters.iter_mut().zip(counters) {
            *slot = Counter::new(name, *value);
        }
        self.counters_used = n as u32;
    }
}
