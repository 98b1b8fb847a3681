//! The mapper's receiving thread: takes every sample batch within the credit it grants the body
//! (`SampleAck`: next expected batch, window, durable point), keeps to one body's stream (the
//! publisher it follows; another is taken for a restarted body only once that one is gone),
//! checks each batch (protocol, scenario, then [`check_batch`]) and queues it, bounded, for the
//! ingesting thread.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};
use iceoryx2::identifiers::UniquePublisherId;

use super::check::{check_batch, Refusal};
use super::MapperOptions;
use crate::agent_log;
use crate::ipc::publishers::{publisher_alive, publisher_node_name};
use crate::ipc::service::{self, flow, names, qos, Role, Wakers};
use crate::ipc::wire::{self, Kind, SampleAck, SampleHeader, SampleRecord};
use crate::motor::JOINTS;
use crate::process::{AgentError, Latencies, Runtime, INFO, WARN};

/// A received batch waiting to be ingested.
pub(super) struct Pending {
    pub(super) sequence: u64,
    pub(super) origin: u32,
    pub(super) walk: u64,
    pub(super) first_step: u64,
    pub(super) executed: u64,
    /// Refused by the check: kept as an empty batch at its place in the stream.
    pub(super) refused: Option<Refusal>,
    pub(super) motor: Vec<[f32; JOINTS]>,
    pub(super) sensation: Vec<f32>,
}

/// What the receiving thread and the ingesting thread share.
#[derive(Debug, Default)]
pub(super) struct RxShared {
    pub(super) stop: AtomicBool,
    /// Set by the ingesting thread after each snapshot on disk.
    pub(super) durable: AtomicU64,
    pub(super) next_expected: AtomicU64,
    pub(super) batches_received: AtomicU64,
    pub(super) samples_received: AtomicU64,
    pub(super) contacts_received: AtomicU64,
    pub(super) stream_gaps: AtomicU64,
    pub(super) duplicate_batches: AtomicU64,
    /// Not of the body's stream: a wrong envelope (protocol, kind, scenario), another publisher.
    pub(super) foreign_envelope: AtomicU64,
    pub(super) foreign_publisher: AtomicU64,
    /// Of the body's stream, refused by the check.
    pub(super) refused_batches: AtomicU64,
    pub(super) failed_sends: AtomicU64,
    pub(super) latency_p50_ns: AtomicU64,
    pub(super) latency_p99_ns: AtomicU64,
    /// Without a snapshot file, received counts as settled.
    pub(super) durable_is_received: AtomicBool,
}

/// Everything the receiving thread needs.
pub(super) struct RxSetup {
    pub(super) agent: crate::ipc::service::Agent,
    pub(super) fingerprint: u64,
    pub(super) incarnation: u64,
    pub(super) fields: usize,
    pub(super) start: u64,
    pub(super) capacity: usize,
}

/// The receiving thread as the ingesting thread holds it: what they share, the queue, the thread.
pub(super) struct Receiving {
    pub(super) shared: Arc<RxShared>,
    pub(super) pending: Receiver<Pending>,
    pub(super) thread: JoinHandle<()>,
}

impl Receiving {
    /// Starts the receiving thread at sample batch `start` (every batch before `durable` in a
    /// snapshot a restart could use) and waits until it is connected.
    pub(super) fn start(
        rt: &Runtime,
        start: u64,
        durable: u64,
        fields: usize,
        options: &MapperOptions,
    ) -> Result<Receiving, AgentError> {
        let shared = Arc::new(RxShared::default());
        shared.durable.store(durable.min(start), Ordering::Relaxed);
        shared.next_expected.store(start, Ordering::Relaxed);
        shared.durable_is_received.store(options.snapshot.is_none(), Ordering::Relaxed);
        let (tx, pending) = crossbeam_channel::bounded::<Pending>(options.pending_batches);
        let (ready_tx, ready_rx) = crossbeam_channel::bounded(1);
        let setup = RxSetup {
            agent: rt.agent.clone(),
            fingerprint: rt.fingerprint,
            incarnation: rt.incarnation,
            fields,
            start,
            capacity: options.pending_batches,
        };
        let rx_shared = shared.clone();
        let thread = std::thread::Builder::new()
            .name("mapper-receive".into())
            .spawn(move || receive_samples(setup, tx, rx_shared, ready_tx))
            .map_err(|source| AgentError::Thread { thread: "receiving", source })?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(AgentError::Ipc(e)),
            Err(_) => return Err(AgentError::ThreadEnded { thread: "receiving" }),
        }
        Ok(Receiving { shared, pending, thread })
    }
}

/// The receiving thread: takes every sample batch the credit allows, checks it, queues it for
/// ingestion and keeps the body's credit current, so the mapper's own work (calibration, rho)
/// never holds the body up beyond the queue's capacity.
pub(super) fn receive_samples(
    setup: RxSetup,
    tx: Sender<Pending>,
    shared: Arc<RxShared>,
    ready: Sender<Result<(), crate::ipc::service::IpcError>>,
) {
    let opened = (|| -> Result<_, crate::ipc::service::IpcError> {
        let node = setup.agent.node("sm-mapper-rx")?;
        let samples_factory = service::open_slices::<SampleRecord, SampleHeader>(&node, names::SAMPLES, qos::SAMPLES)?;
        let samples = service::subscriber(&node, &samples_factory, names::SAMPLES, qos::SAMPLES)?;
        let ack_factory = service::open_single::<SampleAck>(&node, names::SAMPLE_ACK, qos::SAMPLE_ACK)?;
        let acks = service::single_publisher(&node, &ack_factory, names::SAMPLE_ACK)?;
        let wake_body = Wakers::new(&node, &[Role::Body])?;
        let inbox = service::inbox(&node, Role::Mapper)?;
        Ok((node, samples_factory, samples, acks, wake_body, inbox))
    })();
    let (node, samples_factory, samples, acks, wake_body, inbox) = match opened {
        Ok(p) => {
            let _ = ready.send(Ok(()));
            p
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    // Connected before the first credit goes out: nothing the body sends after it is dropped.
    let _ = samples.has_samples();
    let fields = setup.fields;
    let mut received_next = setup.start;
    let mut body_incarnation = 0u64;
    let mut stream_publisher = None;
    let mut foreign_warned = false;
    let mut alive_checked: Option<(Instant, bool)> = None;
    let mut ack_sequence = 0u64;
    let mut last_ack: Option<(Instant, u64, u64, u64)> = None;
    let mut candidate: Option<(UniquePublisherId, Instant, bool)> = None;
    let body_node = format!("sm-{}", Role::Body.name());
    let mut latency = Latencies::default();
    let mut latency_at = (Instant::now(), 0u64);
    let mut refused_warned = false;
    let envelope = |kind, seq| wire::Envelope::new(kind, setup.fingerprint, setup.incarnation, seq);
    while !shared.stop.load(Ordering::Relaxed) {
        let mut busy = false;
        while tx.len() < setup.capacity {
            let sample = match samples.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    agent_log!(WARN, "mapper", "receiving samples: {e:?}");
                    break;
                }
            };
            busy = true;
            let h = *sample.user_header();
            if let Err(e) = h.envelope.check(Kind::Samples, setup.fingerprint) {
                shared.foreign_envelope.fetch_add(1, Ordering::Relaxed);
                if !refused_warned {
                    refused_warned = true;
                    agent_log!(WARN, "mapper", "refused a sample batch: {e}");
                }
                continue;
            }
            // One body's stream: a second publisher is a stranger while the first lives.
            let publisher = sample.header().publisher_id();
            if let Some(current) = stream_publisher.filter(|p| *p != publisher) {
                // Looked up at most every 100 ms: a flood of strangers costs a comparison each.
                if alive_checked.is_none_or(|(t, _): (Instant, bool)| t.elapsed() > Duration::from_millis(100)) {
                    alive_checked = Some((Instant::now(), publisher_alive(&samples_factory, &setup.agent, current)));
                }
                if alive_checked.is_some_and(|(_, alive)| alive) {
                    shared.foreign_publisher.fetch_add(1, Ordering::Relaxed);
                    if !foreign_warned {
                        foreign_warned = true;
                        agent_log!(
                            WARN,
                            "mapper",
                            "refused sample batches from a second publisher while the body's lives"
                        );
                    }
                    continue;
                }
            }
            if stream_publisher != Some(publisher) {
                // A new stream is the body's only: a publisher of a node named otherwise (a tool,
                // a stranger) is never followed, even while no body is there.
                if candidate.is_none_or(|(p, t, _): (UniquePublisherId, Instant, bool)| {
                    p != publisher || t.elapsed() > Duration::from_millis(100)
                }) {
                    let is_body = publisher_node_name(&samples_factory, &setup.agent, publisher)
                        .is_some_and(|name| name == body_node);
                    candidate = Some((publisher, Instant::now(), is_body));
                }
                if !candidate.is_some_and(|(_, _, is_body)| is_body) {
                    shared.foreign_publisher.fetch_add(1, Ordering::Relaxed);
                    if !foreign_warned {
                        foreign_warned = true;
                        agent_log!(WARN, "mapper", "refused sample batches from a publisher that is not the body");
                    }
                    continue;
                }
                alive_checked = None;
            }
            stream_publisher = Some(publisher);
            let seq = h.envelope.sequence;
            if body_incarnation != h.envelope.incarnation {
                if body_incarnation != 0 {
                    agent_log!(
                        INFO,
                        "mapper",
                        "a new body ({:016x}) continues the stream at batch {seq}",
                        h.envelope.incarnation
                    );
                }
                body_incarnation = h.envelope.incarnation;
            }
            if seq < received_next {
                shared.duplicate_batches.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            if seq > received_next {
                shared.stream_gaps.fetch_add(seq - received_next, Ordering::Relaxed);
                agent_log!(WARN, "mapper", "sample batches {received_next}..{seq} never arrived");
            }
            received_next = seq + 1;
            latency.add(wire::now_unix_ns().saturating_sub(h.envelope.sent_unix_ns));
            let payload = sample.payload();
            let refused = check_batch(&h, payload, fields).err();
            let mut p = Pending {
                sequence: seq,
                origin: h.origin,
                walk: h.walk,
                first_step: h.first_step,
                executed: if refused.is_none() { h.executed } else { 0 },
                refused,
                motor: Vec::new(),
                sensation: Vec::new(),
            };
            if let Some(reason) = refused {
                // Refused, but the stream position is kept: an empty batch stands in for it.
                let n = shared.refused_batches.fetch_add(1, Ordering::Relaxed) + 1;
                if n <= 5 || n.is_power_of_two() {
                    agent_log!(WARN, "mapper", "refused sample batch {seq} ({}: {} records, header says {} contacts of {} samples, {} fields; {n} refused so far)", reason.name(), payload.len(), h.contacts, h.executed, h.fields);
                }
            } else {
                shared.batches_received.fetch_add(1, Ordering::Relaxed);
                shared.samples_received.fetch_add(h.executed, Ordering::Relaxed);
                shared.contacts_received.fetch_add(h.contacts, Ordering::Relaxed);
                p.motor.reserve(payload.len());
                p.sensation.reserve(payload.len() * fields);
                for r in payload {
                    p.motor.push(r.motor);
                    p.sensation.extend_from_slice(&r.sensation[..fields]);
                }
            }
            if tx.send(p).is_err() {
                return;
            }
        }
        shared.next_expected.store(received_next, Ordering::Relaxed);
        // The credit: the queue's free room, at most the window.
        let durable = if shared.durable_is_received.load(Ordering::Relaxed) {
            received_next
        } else {
            shared.durable.load(Ordering::Relaxed)
        };
        let window = flow::SAMPLE_WINDOW.min(setup.capacity.saturating_sub(tx.len()) as u64);
        if last_ack.is_none_or(|(t, n, d, w)| {
            n != received_next || d != durable || w != window || t.elapsed() > Duration::from_millis(50)
        }) {
            let ack = SampleAck {
                envelope: envelope(Kind::SampleAck, ack_sequence),
                body_incarnation,
                next_expected: received_next,
                durable,
                window,
                pending: tx.len() as u64,
            };
            ack_sequence += 1;
            if service::send_single(&acks, ack) {
                wake_body.notify();
            } else {
                shared.failed_sends.fetch_add(1, Ordering::Relaxed);
            }
            last_ack = Some((Instant::now(), received_next, durable, window));
        }
        if latency.count() != latency_at.1 && latency_at.0.elapsed() > Duration::from_millis(250) {
            shared.latency_p50_ns.store(latency.quantile(0.5), Ordering::Relaxed);
            shared.latency_p99_ns.store(latency.quantile(0.99), Ordering::Relaxed);
            latency_at = (Instant::now(), latency.count());
        }
        if !busy {
            let _ = inbox.timed_wait(|_| {}, Duration::from_millis(10));
        }
    }
    drop(node);
}
