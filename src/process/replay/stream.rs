//! The body's part in a replay: the recorded sample and truth batches published again, in their
//! recorded order, within the mapper's credit exactly as the body would (the mapper's
//! acknowledgements: next expected batch and window). Each batch keeps its contents byte for
//! byte; its envelope is this process's (scenario fingerprint, incarnation, a fresh sequence
//! from the mapper's position, send time), so a fresh mapper ingests the same experience in the
//! same order as the original one.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::ipc::service::{self, flow, names, qos, IpcError, Role, Srv, Wakers};
use crate::ipc::wire::{state, values_from, Kind, SampleAck, SampleHeader, SampleRecord, TruthHeader, TruthRecord};
use crate::process::{peak_memory_kib, Peers, Runtime};
use crate::recording::Recorded;

/// How fast the recording is played.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// As fast as the mapper's credit allows.
    Full,
    /// At the recorded times (never faster than the credit).
    Recorded,
}

/// Counters of the replaying body (its status).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplayCounters {
    pub samples: u64,
    pub contacts: u64,
    pub sample_batches: u64,
    pub truth_batches: u64,
    pub failed_sends: u64,
    pub malformed: u64,
}

pub(super) struct Ports {
    samples: Publisher<Srv, [SampleRecord], SampleHeader>,
    truth: Publisher<Srv, [TruthRecord], TruthHeader>,
    acks: Subscriber<Srv, SampleAck, ()>,
    wake_readers: Wakers,
}

impl Ports {
    pub(super) fn open(node: &Node<Srv>) -> Result<Ports, IpcError> {
        let samples_factory = service::open_slices::<SampleRecord, SampleHeader>(node, names::SAMPLES, qos::SAMPLES)?;
        let samples = service::slice_publisher(node, &samples_factory, names::SAMPLES, 512, 2)?;
        let truth_factory = service::open_slices::<TruthRecord, TruthHeader>(node, names::TRUTH, qos::TRUTH)?;
        let truth = service::slice_publisher(node, &truth_factory, names::TRUTH, 512, 2)?;
        let ack_factory = service::open_single::<SampleAck>(node, names::SAMPLE_ACK, qos::SAMPLE_ACK)?;
        let acks = service::subscriber(node, &ack_factory, names::SAMPLE_ACK, qos::SAMPLE_ACK)?;
        let wake_readers = Wakers::new(node, &[Role::Mapper, Role::Planner, Role::Collect])?;
        Ok(Ports { samples, truth, acks, wake_readers })
    }
}

/// The replaying body's state between batches.
pub(super) struct Player {
    pub(super) counters: ReplayCounters,
    /// The mapper's incarnation (0: none seen), next expected batch, and window.
    mapper: (u64, u64, u64),
    /// Sequence and executed samples of the batches sent and not yet acknowledged.
    unacked: VecDeque<(u64, u64)>,
    next_sequence: u64,
    truth_sequence: u64,
    pace: Pace,
    first_log_time: Option<(u64, Instant)>,
}

impl Player {
    pub(super) fn new(pace: Pace) -> Player {
        Player {
            counters: ReplayCounters::default(),
            mapper: (0, 0, 0),
            unacked: VecDeque::new(),
            next_sequence: 0,
            truth_sequence: 0,
            pace,
            first_log_time: None,
        }
    }

    /// The mapper's latest credit; on its first acknowledgement the stream starts where it expects.
    pub(super) fn take_acks(&mut self, rt: &Runtime, ports: &Ports) {
        while let Ok(Some(sample)) = ports.acks.receive() {
            let ack = *sample.payload();
            if ack.envelope.check(Kind::SampleAck, rt.fingerprint).is_err() {
                continue;
            }
            if self.mapper.0 != ack.envelope.incarnation {
                if self.mapper.0 == 0 {
                    self.next_sequence = ack.next_expected;
                }
                self.mapper.0 = ack.envelope.incarnation;
            }
            self.mapper.1 = self.mapper.1.max(ack.next_expected);
            self.mapper.2 = ack.window.min(flow::SAMPLE_WINDOW);
            while self.unacked.front().is_some_and(|(seq, _)| *seq < self.mapper.1) {
                self.unacked.pop_front();
            }
        }
    }

    pub(super) fn has_mapper(&self) -> bool {
        self.mapper.0 != 0
    }

    fn credit(&self) -> bool {
        self.mapper.0 != 0 && self.next_sequence < self.mapper.1.saturating_add(self.mapper.2)
    }

    /// Samples sent that the mapper has not confirmed.
    pub(super) fn unacked_samples(&self) -> u64 {
        self.unacked.iter().map(|(_, n)| n).sum()
    }

    pub(super) fn publish_status(&self, rt: &mut Runtime, peers: &Peers, done: bool, force: bool) {
        let c = &self.counters;
        let state = match (self.mapper.0, done) {
            (0, _) => state::READY,
            (_, false) => state::RUNNING,
            (_, true) => state::WAITING,
        };
        rt.publish_status(
            state,
            &[
                ("samples", c.samples),
                ("contacts", c.contacts),
                ("sample_batches", c.sample_batches),
                ("truth_batches", c.truth_batches),
                ("samples_unacked", self.unacked_samples()),
                ("batches_created", c.sample_batches),
                ("batches_unacked", self.unacked.len() as u64),
                ("stream_start", 0),
                ("mapper_next_expected", self.mapper.1),
                ("failed_sends", c.failed_sends),
                ("malformed_batches", c.malformed),
                ("refused_peers", peers.refused),
                ("peak_memory_kib", peak_memory_kib()),
            ],
            Duration::from_millis(100),
            force,
        );
    }

    /// Publishes one recorded message (samples after waiting for credit and, with the recorded
    /// pace, for its time); false if the run is to stop.
    pub(super) fn play(&mut self, rt: &mut Runtime, peers: &mut Peers, ports: &Ports, m: &Recorded<'_>) -> bool {
        match m.service.short.as_str() {
            "samples" => {
                if !self.wait_for_turn(rt, peers, ports, m.log_time) {
                    return false;
                }
                self.send_samples(rt, ports, m);
            }
            "truth" => self.send_truth(rt, ports, m),
            _ => {}
        }
        true
    }

    fn wait_for_turn(&mut self, rt: &mut Runtime, peers: &mut Peers, ports: &Ports, log_time: u64) -> bool {
        let (first, started) = *self.first_log_time.get_or_insert((log_time, Instant::now()));
        loop {
            self.take_acks(rt, ports);
            peers.poll_mismatch(rt.fingerprint);
            self.publish_status(rt, peers, false, false);
            let due =
                self.pace == Pace::Full || started.elapsed() >= Duration::from_nanos(log_time.saturating_sub(first));
            if self.credit() && due {
                return true;
            }
            if rt.should_stop().is_some() {
                return false;
            }
            rt.sleep(Duration::from_millis(1));
        }
    }

    fn send_samples(&mut self, rt: &Runtime, ports: &Ports, m: &Recorded<'_>) {
        let (Some(header), Some(records)) =
            (values_from::<SampleHeader>(m.header), values_from::<SampleRecord>(m.records))
        else {
            self.counters.malformed += 1;
            return;
        };
        let mut header = header[0];
        header.envelope = rt.envelope(Kind::Samples, self.next_sequence);
        if !service::send_slice(&ports.samples, header, &records) {
            self.counters.failed_sends += 1;
        }
        self.unacked.push_back((self.next_sequence, header.executed));
        self.next_sequence += 1;
        self.counters.sample_batches += 1;
        self.counters.samples += header.executed;
        self.counters.contacts += records.len() as u64;
        ports.wake_readers.notify();
    }

    fn send_truth(&mut self, rt: &Runtime, ports: &Ports, m: &Recorded<'_>) {
        let (Some(header), Some(records)) =
            (values_from::<TruthHeader>(m.header), values_from::<TruthRecord>(m.records))
        else {
            self.counters.malformed += 1;
            return;
        };
        let mut header = header[0];
        header.envelope = rt.envelope(Kind::Truth, self.truth_sequence);
        self.truth_sequence += 1;
        self.counters.truth_batches += 1;
        if !service::send_slice(&ports.truth, header, &records) {
            self.counters.failed_sends += 1;
        }
    }
}
