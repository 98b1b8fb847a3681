//! `sm-mapper`: the online mapper (`map::online::OnlineMapper`) behind the body's sample stream.
//!
//! - A receiving thread takes every sample batch within the credit it grants (`SampleAck`: next
//!   expected batch, window, durable point), checks each batch (protocol, scenario, widths, finite
//!   values) and queues it (bounded: the credit shrinks as the queue fills), so the mapper's own
//!   work — the one-time calibration of δ, rho updates — never holds the body up; the ingesting
//!   thread takes one batch per turn and answers snapshot requests between batches.
//! - Publishes the map's changes as they happen (`sm/map/changes`: targets, members, rho; rho
//!   updates of one batch coalesced) and serves the whole map to whoever asks
//!   (`sm/map/requests` → `sm/map/snapshot`, pulled in windows of parts).
//! - Writes its state to disk periodically and on shutdown (`OnlineMapper::save`, atomic), plus a
//!   small sidecar with the stream position; on start it resumes from that snapshot, reports the
//!   position to the body, and the body replays the batches it has not seen.
//! - δ = "auto" is fixed after `map.calibration_contacts` contacts, or when the last babbling batch
//!   (walk L-1, step V) has been ingested, as in `sm-batch --mapper online`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::Sender;

use crate::agent_log;
use crate::config::Config;
use crate::ipc::service::{self, flow, names, qos, Role, Wakers};
use crate::ipc::wire::{
    self, change, state, Kind, MapChange, MapHeader, Origin, SampleAck, SampleHeader, SampleRecord, SnapshotHeader,
    SnapshotRequest,
};
use crate::map::online::{MapEvent, OnlineMapper};
use crate::motor::JOINTS;
use crate::process::startup;
use crate::process::{peak_memory_kib, AgentError, CommonOptions, Latencies, Runtime, Stop, DEBUG, INFO, WARN};

use super::replica::{encode_target, Replica};

/// Options of `sm-mapper`.
#[derive(Debug, Clone)]
pub struct MapperOptions {
    pub common: CommonOptions,
    /// Snapshot file: resumed from if present, written every `snapshot_every` and on shutdown.
    pub snapshot: Option<PathBuf>,
    pub snapshot_every: Duration,
    /// The most received batches waiting to be ingested (the credit shrinks as it fills). Small
    /// by default: when mapping is slower than the body, the body is paced by the mapper (as the
    /// in-process pipeline's bounded channel paces its exploration) instead of running ahead into
    /// a queue; measured at 10^8 samples this gives 92–94% of the in-process rate end to end,
    /// against 74–79% with a queue of 8192 batches and the mapper yielding to the motor loop.
    pub pending_batches: usize,
    /// Keep a snapshot of the map at each growth milestone for the report writer to pull.
    pub growth: bool,
    /// Niceness of the ingesting thread (the receiving thread keeps the process's). 0 by default;
    /// a positive value lets the motor loop (babbling, body) go first when the cores are busy,
    /// which pays only with a long queue (`pending_batches`) to absorb the difference.
    pub ingest_nice: i32,
    /// Threads of the flush's queries (`OnlineMapper::set_threads`): 1 by default, since the
    /// body and the planner share the cores; the map is the same whatever the number.
    pub flush_threads: usize,
}

impl Default for MapperOptions {
    fn default() -> Self {
        MapperOptions {
            common: CommonOptions::default(),
            snapshot: None,
            snapshot_every: Duration::from_secs(2),
            pending_batches: 64,
            growth: false,
            ingest_nice: 0,
            flush_threads: 1,
        }
    }
}

/// Contacts ingested before rho is brought up to date (see the main loop, step 2).
const INGEST_CONTACTS: usize = 4096;

/// Encodes the mapper's change events as feed records: new targets first, then members in
/// order, then the last value of each rho entry that changed.
pub fn encode_events(events: &[MapEvent], out: &mut Vec<MapChange>) {
    for e in events {
        if let MapEvent::NewTarget { set, sensation, delta } = e {
            encode_target(*set, sensation, *delta, [f32::NAN; JOINTS], out);
        }
    }
    let mut rho: HashMap<(u32, u32), f32> = HashMap::new();
    for e in events {
        match e {
            MapEvent::NewMember { set, motor, replaced } => out.push(MapChange {
                kind: change::MEMBER,
                set: *set,
                other: replaced.unwrap_or(u32::MAX),
                count: 0,
                value: 0.0,
                data: *motor,
            }),
            MapEvent::Rho { i, j, value } => {
                rho.insert(((*i).min(*j), (*i).max(*j)), *value);
            }
            MapEvent::NewTarget { .. } => {}
        }
    }
    let mut entries: Vec<((u32, u32), f32)> = rho.into_iter().collect();
    entries.sort_unstable_by_key(|e| e.0);
    for ((i, j), value) in entries {
        out.push(MapChange { kind: change::RHO, set: i, other: j, count: 0, value: value as f64, data: [0.0; 6] });
    }
}

/// A received batch waiting to be ingested.
struct Pending {
    sequence: u64,
    origin: u32,
    walk: u64,
    first_step: u64,
    executed: u64,
    motor: Vec<[f32; JOINTS]>,
    sensation: Vec<f32>,
}

/// The stream position saved next to the snapshot (the snapshot itself holds the map).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct Sidecar {
    next_sequence: u64,
    samples_ingested: u64,
    exploration_complete: bool,
}

fn sidecar_path(snapshot: &Path) -> PathBuf {
    let mut name = snapshot.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".stream.json");
    snapshot.with_file_name(name)
}

/// A snapshot being served: built once per request id, sent in windows of parts.
struct Served {
    request_id: u64,
    header: SnapshotHeader,
    records: Vec<MapChange>,
    built: Instant,
    /// Kept until pulled (growth milestones), not expired after 30 s.
    pinned: bool,
}

/// The whole map as a snapshot to serve.
#[allow(clippy::too_many_arguments)]
fn build_snapshot(
    rt: &Runtime,
    mapper: &OnlineMapper,
    request_id: u64,
    feed_sequence: u64,
    samples: u64,
    exploration_complete: bool,
    fields: usize,
    pinned: bool,
) -> Served {
    let map = mapper.to_kernel_map();
    let records = Replica::encode(&map, &mapper.rho());
    let header = SnapshotHeader {
        envelope: rt.envelope(Kind::Snapshot, 0),
        request_id,
        part: 0,
        parts: records.len().div_ceil(flow::MAP_RECORDS_PER_BATCH).max(1) as u32,
        as_of_feed_sequence: feed_sequence.wrapping_sub(1),
        ingested_batches: mapper.next_sequence(),
        samples,
        contacts: mapper.stats().contacts,
        members: map.members.len() as u64,
        kernel_sets: map.len() as u32,
        fields: fields as u32,
        delta: mapper.delta().unwrap_or(f64::NAN),
        records: records.len() as u64,
        exploration_complete: exploration_complete as u32,
        _reserved: 0,
    };
    Served { request_id, header, records, built: Instant::now(), pinned }
}

/// Counters of the mapper's ingesting thread.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct MapperCounters {
    pub batches_ingested: u64,
    pub samples_ingested: u64,
    pub refused_requests: u64,
    pub feed_batches: u64,
    pub feed_records: u64,
    pub snapshots_served: u64,
    pub snapshot_parts_sent: u64,
    pub snapshots_saved: u64,
    pub failed_sends: u64,
}

/// What the receiving thread and the ingesting thread share.
#[derive(Debug, Default)]
struct RxShared {
    stop: AtomicBool,
    /// Set by the ingesting thread after each snapshot on disk.
    durable: AtomicU64,
    next_expected: AtomicU64,
    batches_received: AtomicU64,
    samples_received: AtomicU64,
    contacts_received: AtomicU64,
    stream_gaps: AtomicU64,
    duplicate_batches: AtomicU64,
    refused_batches: AtomicU64,
    malformed_batches: AtomicU64,
    failed_sends: AtomicU64,
    latency_p50_ns: AtomicU64,
    latency_p99_ns: AtomicU64,
    /// Without a snapshot file, received counts as settled.
    durable_is_received: AtomicBool,
}

/// Everything the receiving thread needs.
struct RxSetup {
    agent: crate::ipc::service::Agent,
    fingerprint: u64,
    incarnation: u64,
    fields: usize,
    start: u64,
    capacity: usize,
}

/// The receiving thread: takes every sample batch the credit allows, checks it, queues it for
/// ingestion and keeps the body's credit current, so the mapper's own work (calibration, rho)
/// never holds the body up beyond the queue's capacity.
fn receive_samples(
    setup: RxSetup,
    tx: Sender<Pending>,
    shared: Arc<RxShared>,
    ready: Sender<Result<(), crate::ipc::service::IpcError>>,
) {
    let opened = (|| -> Result<_, crate::ipc::service::IpcError> {
        let node = setup.agent.node("sm-mapper-rx")?;
        let samples_factory = service::open_slices::<SampleRecord, SampleHeader>(&node, names::SAMPLES, qos::SAMPLES)?;
        let samples = service::subscriber(&samples_factory, names::SAMPLES, qos::SAMPLES)?;
        let ack_factory = service::open_single::<SampleAck>(&node, names::SAMPLE_ACK, qos::SAMPLE_ACK)?;
        let acks = service::single_publisher(&ack_factory, names::SAMPLE_ACK)?;
        let wake_body = Wakers::new(&node, &[Role::Body])?;
        let inbox = service::inbox(&node, Role::Mapper)?;
        Ok((node, samples, acks, wake_body, inbox))
    })();
    let (node, samples, acks, wake_body, inbox) = match opened {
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
    let mut ack_sequence = 0u64;
    let mut last_ack: Option<(Instant, u64, u64, u64)> = None;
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
                shared.refused_batches.fetch_add(1, Ordering::Relaxed);
                if !refused_warned {
                    refused_warned = true;
                    agent_log!(WARN, "mapper", "refused a sample batch: {e}");
                }
                continue;
            }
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
            let valid = h.fields as usize == fields
                && h.contacts == payload.len() as u64
                && payload.iter().all(|r| {
                    (r.index as u64) < h.executed
                        && r.motor.iter().all(|v| v.is_finite())
                        && r.sensation[..fields].iter().all(|v| v.is_finite())
                });
            let mut p = Pending {
                sequence: seq,
                origin: h.origin,
                walk: h.walk,
                first_step: h.first_step,
                executed: h.executed,
                motor: Vec::new(),
                sensation: Vec::new(),
            };
            if valid {
                shared.batches_received.fetch_add(1, Ordering::Relaxed);
                shared.samples_received.fetch_add(h.executed, Ordering::Relaxed);
                shared.contacts_received.fetch_add(h.contacts, Ordering::Relaxed);
                p.motor.reserve(payload.len());
                p.sensation.reserve(payload.len() * fields);
                for r in payload {
                    p.motor.push(r.motor);
                    p.sensation.extend_from_slice(&r.sensation[..fields]);
                }
            } else {
                // Refused, but the stream position is kept: an empty batch stands in for it.
                shared.malformed_batches.fetch_add(1, Ordering::Relaxed);
                agent_log!(WARN, "mapper", "refused malformed sample batch {seq} ({} records, header says {} contacts of {} samples, {} fields)", payload.len(), h.contacts, h.executed, h.fields);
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

/// Runs `sm-mapper` until SIGINT/SIGTERM or the launcher's death.
pub fn run(config: &Config, options: &MapperOptions) -> Result<MapperCounters, AgentError> {
    let (mut rt, mut peers) = startup::join(Role::Mapper, config, &options.common)?;

    // Resume from the snapshot if there is one (another scenario's is refused by `load`).
    let mut sidecar = Sidecar::default();
    let mut restored = false;
    let mut mapper = match &options.snapshot {
        Some(path) if path.exists() => {
            let m = OnlineMapper::load(path, config)?;
            if let Some(s) =
                std::fs::read_to_string(sidecar_path(path)).ok().and_then(|t| serde_json::from_str::<Sidecar>(&t).ok())
            {
                if s.next_sequence == m.next_sequence() {
                    sidecar = s;
                }
            }
            sidecar.next_sequence = m.next_sequence();
            restored = true;
            agent_log!(
                INFO,
                "mapper",
                "resumed from {}: {} kernel sets, {} members, next sample batch {}",
                path.display(),
                m.len(),
                m.members(),
                m.next_sequence()
            );
            m
        }
        _ => OnlineMapper::new(config)?,
    };
    mapper.set_threads(options.flush_threads);
    let fields = config.fields();
    let total = config.explore.samples();
    let milestones = config.explore.growth_milestones();
    let mut growth_recorded = 0usize;
    let last_walk = config.explore.walks - 1;
    let steps = config.explore.steps;

    let node = &rt.node;
    let changes_factory = service::open_slices::<MapChange, MapHeader>(node, names::MAP_CHANGES, qos::MAP_CHANGES)?;
    let changes = service::slice_publisher(&changes_factory, names::MAP_CHANGES, flow::MAP_RECORDS_PER_BATCH, 2)?;
    let requests_factory =
        service::open_single::<SnapshotRequest>(node, names::SNAPSHOT_REQUESTS, qos::SNAPSHOT_REQUESTS)?;
    let requests = service::subscriber(&requests_factory, names::SNAPSHOT_REQUESTS, qos::SNAPSHOT_REQUESTS)?;
    let snapshot_factory = service::open_slices::<MapChange, SnapshotHeader>(node, names::SNAPSHOT, qos::SNAPSHOT)?;
    let snapshots = service::slice_publisher(&snapshot_factory, names::SNAPSHOT, flow::MAP_RECORDS_PER_BATCH, 2)?;
    let wake_readers = Wakers::new(node, &[Role::Planner, Role::Collect])?;

    // The receiving thread.
    let shared = Arc::new(RxShared::default());
    shared.durable.store(mapper.next_sequence(), Ordering::Relaxed);
    shared.next_expected.store(mapper.next_sequence(), Ordering::Relaxed);
    shared.durable_is_received.store(options.snapshot.is_none(), Ordering::Relaxed);
    let (tx, pending) = crossbeam_channel::bounded::<Pending>(options.pending_batches);
    let (ready_tx, ready_rx) = crossbeam_channel::bounded(1);
    let setup = RxSetup {
        agent: rt.agent.clone(),
        fingerprint: rt.fingerprint,
        incarnation: rt.incarnation,
        fields,
        start: mapper.next_sequence(),
        capacity: options.pending_batches,
    };
    let rx_shared = shared.clone();
    let rx_thread = std::thread::Builder::new()
        .name("mapper-receive".into())
        .spawn(move || receive_samples(setup, tx, rx_shared, ready_tx))
        .map_err(|source| AgentError::Thread { thread: "receiving", source })?;
    match ready_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(AgentError::Ipc(e)),
        Err(_) => return Err(AgentError::ThreadEnded { thread: "receiving" }),
    }

    if options.ingest_nice != 0 {
        lower_this_thread_priority(options.ingest_nice);
    }
    let mut c = MapperCounters { samples_ingested: sidecar.samples_ingested, ..Default::default() };
    let mut exploration_complete = sidecar.exploration_complete;
    let mut exploration_complete_ns = 0u64;
    let mut feed_sequence = 0u64;
    let mut last_save = Instant::now();
    let mut saved_at = mapper.next_sequence();
    let mut served: Vec<Served> = Vec::new();
    let mut records: Vec<MapChange> = Vec::new();
    startup::announce_ready(&rt, &format!("expecting sample batch {}", mapper.next_sequence()));

    let stop = loop {
        if let Some(stop) = rt.should_stop() {
            break stop;
        }
        let mut busy = false;
        // 1. Snapshot requests.
        while let Ok(Some(sample)) = requests.receive() {
            let r = *sample.payload();
            if r.envelope.check(Kind::SnapshotRequest, rt.fingerprint).is_err() {
                c.refused_requests += 1;
                continue;
            }
            busy = true;
            served.retain(|s| {
                s.built.elapsed() < if s.pinned { Duration::from_secs(600) } else { Duration::from_secs(30) }
            });
            let is_growth = r.request_id & 0xffff_ffff_0000_0000 == wire::GROWTH_SNAPSHOT;
            if !served.iter().any(|s| s.request_id == r.request_id) {
                if is_growth {
                    // Not recorded (yet, or expired): nothing to send; the reader times out.
                    continue;
                }
                if served.iter().filter(|s| !s.pinned).count() >= 4 {
                    if let Some(i) = served.iter().position(|s| !s.pinned) {
                        served.remove(i);
                    }
                }
                served.push(build_snapshot(
                    &rt,
                    &mapper,
                    r.request_id,
                    feed_sequence,
                    c.samples_ingested,
                    exploration_complete,
                    fields,
                    false,
                ));
                c.snapshots_served += 1;
                agent_log!(
                    DEBUG,
                    "mapper",
                    "snapshot {:016x} for pid {}: {} sets, {} records",
                    r.request_id,
                    r.requester_pid,
                    mapper.len(),
                    served.last().map_or(0, |s| s.records.len())
                );
            }
            if let Some(s) = served.iter().find(|s| s.request_id == r.request_id) {
                let end = r.first_part.saturating_add(r.parts_wanted.min(flow::SNAPSHOT_WINDOW)).min(s.header.parts);
                for part in r.first_part..end {
                    let from = part as usize * flow::MAP_RECORDS_PER_BATCH;
                    let to = (from + flow::MAP_RECORDS_PER_BATCH).min(s.records.len());
                    let mut header = s.header;
                    header.part = part;
                    header.envelope.sent_unix_ns = wire::now_unix_ns();
                    header.envelope.sequence = c.snapshot_parts_sent;
                    if service::send_slice(&snapshots, header, &s.records[from.min(to)..to]) {
                        c.snapshot_parts_sent += 1;
                    } else {
                        c.failed_sends += 1;
                    }
                }
                wake_readers.notify();
                // A growth record pulled to its end is no longer needed.
                if is_growth && end >= s.header.parts {
                    served.retain(|x| x.request_id != r.request_id);
                }
            }
        }
        // 2. Ingest the batches waiting (waiting a little for one when there is nothing else to
        // do), up to INGEST_CONTACTS contacts, then bring rho up to date once: a flush costs a
        // pass over the kept members per set touched, so fewer, larger flushes cost less (and
        // replace fewer closest pairs twice). A batch that ends a growth milestone or the
        // exploration ends the group, so that what follows sees the map as of that batch.
        let mut last: Option<Pending> = None;
        let mut grouped_contacts = 0usize;
        let mut milestone_hit = false;
        let mut completes = false;
        loop {
            let next = if busy { pending.try_recv().ok() } else { pending.recv_timeout(Duration::from_millis(5)).ok() };
            let Some(mut p) = next else { break };
            busy = true;
            // The agent's perception of the body's sensations (`map.sensation_exponent`).
            crate::map::perceive(&mut p.sensation, config.map.sensation_exponent);
            if let Err(e) = mapper.ingest_batch_deferred(p.sequence, &p.motor, &p.sensation) {
                agent_log!(WARN, "mapper", "batch {}: {e}", p.sequence);
            }
            c.batches_ingested += 1;
            c.samples_ingested += p.executed;
            grouped_contacts += p.motor.len();
            let babble = p.origin == Origin::Babble as u32;
            let global_end = p.walk * steps + p.first_step + p.executed;
            milestone_hit = options.growth
                && babble
                && milestones.get(growth_recorded).is_some_and(|&m| m == global_end && m < total);
            if !milestone_hit {
                while options.growth && babble && milestones.get(growth_recorded).is_some_and(|&m| m < global_end) {
                    growth_recorded += 1;
                }
            }
            completes = babble && p.walk == last_walk && p.first_step + p.executed == steps && !exploration_complete;
            last = Some(p);
            if milestone_hit || completes || grouped_contacts >= INGEST_CONTACTS {
                break;
            }
        }
        if let Some(p) = last {
            mapper.flush_pending();
            let global_end = p.walk * steps + p.first_step + p.executed;
            if milestone_hit {
                let id = wire::GROWTH_SNAPSHOT | growth_recorded as u64;
                served.push(build_snapshot(&rt, &mapper, id, feed_sequence, global_end, false, fields, true));
                growth_recorded += 1;
                while options.growth && milestones.get(growth_recorded).is_some_and(|&m| m < global_end) {
                    growth_recorded += 1;
                }
            }
            if completes {
                exploration_complete = true;
                exploration_complete_ns = wire::now_unix_ns();
                mapper.finish_calibration();
                agent_log!(
                    INFO,
                    "mapper",
                    "exploration ingested: {} kernel sets, {} members, delta {:.4}",
                    mapper.len(),
                    mapper.members(),
                    mapper.delta().unwrap_or(f64::NAN)
                );
            }
            let events = mapper.drain_events();
            if !events.is_empty() {
                records.clear();
                encode_events(&events, &mut records);
                for chunk in records.chunks(flow::MAP_RECORDS_PER_BATCH) {
                    let header = MapHeader {
                        envelope: rt.envelope(Kind::MapChanges, feed_sequence),
                        ingested_batches: mapper.next_sequence(),
                        samples: c.samples_ingested,
                        contacts: mapper.stats().contacts,
                        members: mapper.members() as u64,
                        kernel_sets: mapper.len() as u32,
                        fields: fields as u32,
                        delta: mapper.delta().unwrap_or(f64::NAN),
                    };
                    if service::send_slice(&changes, header, chunk) {
                        c.feed_batches += 1;
                        c.feed_records += chunk.len() as u64;
                    } else {
                        c.failed_sends += 1;
                    }
                    feed_sequence += 1;
                }
                wake_readers.notify();
            }
        }
        // 3. Durability. (Without a snapshot file a restarted mapper starts from nothing: there is
        // nothing to replay to it, so whatever was received counts as settled.)
        if let Some(path) = &options.snapshot {
            if mapper.next_sequence() != saved_at && last_save.elapsed() >= options.snapshot_every {
                save(&mapper, path, c.samples_ingested, exploration_complete, &mut c)?;
                saved_at = mapper.next_sequence();
                shared.durable.store(saved_at, Ordering::Relaxed);
                last_save = Instant::now();
            }
        }
        // 4. Status.
        peers.poll_mismatch(rt.fingerprint);
        let s = mapper.stats();
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let received_next = get(&shared.next_expected);
        let durable = if options.snapshot.is_none() { received_next } else { get(&shared.durable) };
        rt.publish_status(
            if pending.is_empty() && exploration_complete {
                state::DONE
            } else if busy {
                state::RUNNING
            } else {
                state::READY
            },
            &[
                ("samples_received", get(&shared.samples_received)),
                ("samples_ingested", c.samples_ingested),
                ("batches_received", get(&shared.batches_received)),
                ("next_expected", received_next),
                ("ingested_next", mapper.next_sequence()),
                ("durable", durable),
                ("pending", pending.len() as u64),
                ("contacts", s.contacts),
                ("kernel_sets", mapper.len() as u64),
                ("members", mapper.members() as u64),
                ("delta_e9", mapper.delta().map_or(0, |d| (d * 1e9) as u64)),
                ("calibration_contacts", s.calibration_contacts),
                ("outside_sets", s.outside_sets),
                ("dropped_by_cap", s.dropped_by_cap),
                ("replaced_by_cap", s.replaced_by_cap),
                ("rho_updates", s.rho_updates),
                ("stream_gaps", get(&shared.stream_gaps)),
                ("duplicate_batches", get(&shared.duplicate_batches)),
                ("refused_batches", get(&shared.refused_batches) + c.refused_requests),
                ("malformed_batches", get(&shared.malformed_batches)),
                ("feed_batches", c.feed_batches),
                ("feed_records", c.feed_records),
                ("snapshots_served", c.snapshots_served),
                ("snapshots_saved", c.snapshots_saved),
                ("latency_p50_ns", get(&shared.latency_p50_ns)),
                ("latency_p99_ns", get(&shared.latency_p99_ns)),
                ("exploration_complete", exploration_complete as u64),
                ("mapped_unix_ns", exploration_complete_ns),
                ("growth_recorded", growth_recorded as u64),
                ("restored", restored as u64),
                ("peak_memory_kib", peak_memory_kib()),
            ],
            Duration::from_millis(100),
            false,
        );
    };
    shared.stop.store(true, Ordering::Relaxed);
    let _ = rx_thread.join();
    // The saved state covers what was ingested; received batches still pending are replayed by the
    // body to the next mapper (they are past `durable`).
    if !pending.is_empty() {
        agent_log!(
            INFO,
            "mapper",
            "{} received batches not ingested ({})",
            pending.len(),
            if stop == Stop::Signal { "signal" } else { "launcher gone" }
        );
    }
    if let Some(path) = &options.snapshot {
        save(&mapper, path, c.samples_ingested, exploration_complete, &mut c)?;
    }
    rt.publish_status(
        state::STOPPING,
        &[("samples_ingested", c.samples_ingested), ("kernel_sets", mapper.len() as u64)],
        Duration::ZERO,
        true,
    );
    agent_log!(
        INFO,
        "mapper",
        "stopping: {} samples ingested, {} kernel sets, {} members",
        c.samples_ingested,
        mapper.len(),
        mapper.members()
    );
    Ok(c)
}

/// Sets the niceness of the calling thread only (Linux: a thread is a task with its own nice
/// value); elsewhere, and on failure, nothing changes.
fn lower_this_thread_priority(nice: i32) {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: plain system calls on the calling thread's own id; no memory is passed.
        let done = unsafe {
            let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
            libc::setpriority(libc::PRIO_PROCESS, tid, nice)
        };
        if done != 0 {
            agent_log!(DEBUG, "mapper", "could not set the ingesting thread's niceness to {nice}");
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = nice;
}

fn save(
    mapper: &OnlineMapper,
    path: &Path,
    samples_ingested: u64,
    exploration_complete: bool,
    c: &mut MapperCounters,
) -> Result<(), AgentError> {
    mapper.save(path)?;
    let sidecar = Sidecar { next_sequence: mapper.next_sequence(), samples_ingested, exploration_complete };
    let text = serde_json::to_string(&sidecar).unwrap_or_default();
    crate::report::write_atomic(&sidecar_path(path), text.as_bytes())?;
    c.snapshots_saved += 1;
    Ok(())
}
