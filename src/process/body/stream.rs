//! The body's side of the sample stream: what it knows of the mapper's position and credit
//! ([`MapperLink`]), the batches it retains for replay until the mapper reports them durable, and
//! how a mapper's credit moves the stream (a new mapper, a restarted one, one that is ahead).

use std::collections::VecDeque;
use std::time::Instant;

use super::executor::{Executed, Executor};
use super::BodyCounters;
use crate::agent_log;
use crate::config::{Config, MAX_FIELDS};
use crate::ipc::service::{self, flow};
use crate::ipc::wire::{self, SampleAck, SampleHeader, SampleRecord};
use crate::motor::JOINTS;
use crate::process::{SequenceTracker, INFO, WARN};

/// A sample batch kept for replay until the mapper reports it durable.
pub(super) struct Retained {
    pub(super) header: SampleHeader,
    pub(super) index: Vec<u32>,
    pub(super) motor: Vec<[f32; JOINTS]>,
    pub(super) sensation: Vec<f32>,
}

/// What the body knows of the mapper's position in its sample stream.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct MapperLink {
    /// 0: no mapper seen yet.
    pub(super) incarnation: u64,
    pub(super) next_expected: u64,
    pub(super) durable: u64,
    pub(super) window: u64,
    pub(super) last_ack: Option<Instant>,
}

/// Everything the body keeps from one loop turn to the next.
pub(super) struct BodyState {
    pub(super) executor: Executor,
    pub(super) out: Executed,
    pub(super) retained: VecDeque<Retained>,
    pub(super) retained_contacts: usize,
    /// Next sample-batch sequence to assign.
    pub(super) produced: u64,
    /// Next sample batch to publish (≤ produced; < produced while replaying or without credit).
    pub(super) send_cursor: u64,
    /// Highest sequence ever published + 1 (below it, a publish is a replay).
    pub(super) sent_high: u64,
    /// Nothing produced yet: adopt the mapper's position (continuity across body restarts).
    pub(super) fresh: bool,
    /// The stream position this body started at (the batches of bodies before it).
    pub(super) stream_start: u64,
    pub(super) link: MapperLink,
    pub(super) commands: SequenceTracker,
    pub(super) counters: BodyCounters,
    pub(super) warned_incarnations: Vec<u64>,
    pub(super) last_liveness_check: Option<Instant>,
    pub(super) mapper_alive: bool,
    /// Sensation values per contact, fingertips per pose, the most contacts retained.
    pub(super) fields: usize,
    pub(super) tips: u32,
    pub(super) retain_limit: usize,
    /// This body's incarnation (credits about another body's stream are not ours).
    pub(super) me: u64,
    /// The babbling executed so far, as a sample position (walk × steps + step): the next
    /// babbling batch must start here or later.
    pub(super) babble_position: u64,
    pub(super) steps_per_walk: u64,
    /// The last commands publisher looked at, when, and whether it is the planner's.
    pub(super) commander: Option<(iceoryx2::identifiers::UniquePublisherId, Instant, bool)>,
}

impl BodyState {
    pub(super) fn new(config: &Config, source: &str, retain_limit: usize, me: u64) -> BodyState {
        BodyState {
            executor: Executor::new(config, std::path::Path::new(source)),
            out: Executed::default(),
            retained: VecDeque::new(),
            retained_contacts: 0,
            produced: 0,
            send_cursor: 0,
            sent_high: 0,
            fresh: true,
            stream_start: 0,
            link: MapperLink::default(),
            commands: SequenceTracker::default(),
            counters: BodyCounters::default(),
            warned_incarnations: Vec::new(),
            last_liveness_check: None,
            mapper_alive: false,
            fields: config.fields(),
            tips: config.fingertips.count() as u32,
            retain_limit,
            me,
            babble_position: 0,
            steps_per_walk: config.explore.steps,
            commander: None,
        }
    }

    pub(super) fn credit(&self, seq: u64) -> bool {
        self.link.incarnation != 0 && seq < self.link.next_expected.saturating_add(self.link.window)
    }

    /// Samples executed that the mapper has not confirmed receiving.
    pub(super) fn unacked_samples(&self) -> u64 {
        self.retained
            .iter()
            .filter(|b| b.header.envelope.sequence >= self.link.next_expected)
            .map(|b| b.header.executed)
            .sum()
    }

    pub(super) fn on_ack(&mut self, ack: &SampleAck) {
        if ack.body_incarnation != 0 && ack.body_incarnation != self.me {
            // About another body's stream (a body that ran before this one): our position is ours.
            if ack.envelope.incarnation == self.link.incarnation {
                return;
            }
        }
        if ack.envelope.incarnation != self.link.incarnation {
            if self.link.incarnation != 0 {
                self.counters.mapper_restarts += 1;
            }
            let mut s = ack.next_expected;
            if self.fresh {
                self.produced = s;
                self.stream_start = s;
                self.send_cursor = s;
                self.sent_high = s;
                agent_log!(
                    INFO,
                    "body",
                    "mapper {:016x} expects sample batch {s}: starting the stream there",
                    ack.envelope.incarnation
                );
            } else {
                let oldest = self.retained.front().map_or(self.produced, |b| b.header.envelope.sequence);
                if s < oldest {
                    self.counters.given_up_batches += oldest - s;
                    agent_log!(WARN, "body", "mapper {:016x} expects batch {s} but batches before {oldest} are no longer retained: {} batches lost", ack.envelope.incarnation, oldest - s);
                    // The stream goes on from the oldest batch kept: the mapper counts the
                    // positions before it as lost (a gap), as the body counts them given up.
                    self.send_cursor = oldest;
                    s = oldest;
                } else if s > self.produced {
                    self.counters.given_up_batches += s - self.send_cursor;
                    agent_log!(
                        WARN,
                        "body",
                        "mapper {:016x} expects batch {s}, beyond this body's stream ({}): skipping ahead",
                        ack.envelope.incarnation,
                        self.produced
                    );
                    self.produced = s;
                    self.send_cursor = s;
                } else {
                    if s < self.send_cursor {
                        agent_log!(
                            INFO,
                            "body",
                            "mapper {:016x} resumes at batch {s}: replaying {} retained batches",
                            ack.envelope.incarnation,
                            self.send_cursor - s
                        );
                    }
                    self.send_cursor = s;
                }
            }
            self.link.incarnation = ack.envelope.incarnation;
            self.link.next_expected = s;
        } else {
            self.link.next_expected = self.link.next_expected.max(ack.next_expected);
        }
        self.link.durable = ack.durable.min(self.link.next_expected);
        self.link.window = ack.window.min(flow::SAMPLE_WINDOW);
        self.link.last_ack = Some(Instant::now());
        self.mapper_alive = true;
        while self.retained.front().is_some_and(|b| b.header.envelope.sequence < self.link.durable) {
            if let Some(b) = self.retained.pop_front() {
                self.retained_contacts -= b.index.len();
            }
        }
    }
}

/// Publishes one retained batch (its header stamped with the send time); false if the sample could not be loaned or sent.
pub(super) fn publish_samples(
    publisher: &iceoryx2::port::publisher::Publisher<service::Srv, [SampleRecord], SampleHeader>,
    b: &Retained,
    fields: usize,
) -> bool {
    let Ok(mut sample) = publisher.loan_slice_uninit(b.index.len()) else { return false };
    let mut header = b.header;
    header.envelope.sent_unix_ns = wire::now_unix_ns();
    *sample.user_header_mut() = header;
    let sample = sample.write_from_fn(|k| {
        let mut r = SampleRecord { index: b.index[k], _reserved: 0, motor: b.motor[k], sensation: [0.0; MAX_FIELDS] };
        r.sensation[..fields].copy_from_slice(&b.sensation[k * fields..(k + 1) * fields]);
        r
    });
    sample.send().is_ok()
}
