//! `sm-mapper`: the online mapper (`map::online::OnlineMapper`) behind the body's sample stream.
//!
//! - Receives every sample batch within the credit it grants (`SampleAck`: next expected batch,
//!   window, durable point), checks each batch (protocol, scenario, widths, finite values) and
//!   queues it; ingests one batch per loop turn, so its per-turn work stays bounded and credits and
//!   snapshot requests are answered between batches.
//! - Publishes the map's changes as they happen (`sm/map/changes`: targets, members, rho; rho
//!   updates of one batch coalesced) and serves the whole map to whoever asks
//!   (`sm/map/requests` → `sm/map/snapshot`, pulled in windows of parts).
//! - Writes its state to disk periodically and on shutdown (`OnlineMapper::save`, atomic), plus a
//!   small sidecar with the stream position; on start it resumes from that snapshot, reports the
//!   position to the body, and the body replays the batches it has not seen.
//! - δ = "auto" is fixed after `map.calibration_contacts` contacts, or when the last babbling batch
//!   (walk L-1, step V) has been ingested, as in `sm-batch --mapper online`.

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::agent::{AgentError, CommonOptions, Latencies, Runtime, Stop, DEBUG, INFO, WARN};
use crate::agent_log;
use crate::body::JOINTS;
use crate::config::Config;
use crate::ipc::service::{self, flow, names, qos, Role, Wakers};
use crate::ipc::wire::{self, change, state, Kind, MapChange, MapHeader, Origin, SampleAck, SampleHeader, SampleRecord, SnapshotHeader, SnapshotRequest};
use crate::map::online::{MapEvent, OnlineMapper};

use super::replica::{encode_target, Replica};

/// Options of `sm-mapper`.
#[derive(Debug, Clone)]
pub struct MapperOptions {
    pub common: CommonOptions,
    /// Snapshot file: resumed from if present, written every `snapshot_every` and on shutdown.
    pub snapshot: Option<PathBuf>,
    pub snapshot_every: Duration,
    /// The most received batches waiting to be ingested (the credit shrinks as it fills).
    pub pending_batches: usize,
}

impl Default for MapperOptions {
    fn default() -> Self {
        MapperOptions { common: CommonOptions::default(), snapshot: None, snapshot_every: Duration::from_secs(2), pending_batches: 8192 }
    }
}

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
            MapEvent::NewMember { set, motor, replaced } => out.push(MapChange { kind: change::MEMBER, set: *set, other: replaced.unwrap_or(u32::MAX), count: 0, value: 0.0, data: *motor }),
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
}

/// Counters of the mapper.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct MapperCounters {
    pub batches_received: u64,
    pub samples_received: u64,
    pub contacts_received: u64,
    pub batches_ingested: u64,
    pub samples_ingested: u64,
    pub stream_gaps: u64,
    pub duplicate_batches: u64,
    pub refused_batches: u64,
    pub malformed_batches: u64,
    pub feed_batches: u64,
    pub feed_records: u64,
    pub snapshots_served: u64,
    pub snapshot_parts_sent: u64,
    pub snapshots_saved: u64,
    pub failed_sends: u64,
}

/// Runs `sm-mapper` until SIGINT/SIGTERM or the launcher's death.
pub fn run(config: &Config, options: &MapperOptions) -> Result<MapperCounters, AgentError> {
    let mut rt = Runtime::start(Role::Mapper, config, &options.common)?;
    rt.check_single()?;
    let mut peers = rt.peers(&[Role::Body, Role::Planner, Role::Collect])?;
    rt.publish_status(state::STARTING, &[], Duration::ZERO, true);
    rt.check_peers(&mut peers, &options.common, Duration::from_millis(250))?;

    // Resume from the snapshot if there is one (another scenario's is refused by `load`).
    let mut sidecar = Sidecar::default();
    let mut restored = false;
    let mut mapper = match &options.snapshot {
        Some(path) if path.exists() => {
            let m = OnlineMapper::load(path, config)?;
            if let Some(s) = std::fs::read_to_string(sidecar_path(path)).ok().and_then(|t| serde_json::from_str::<Sidecar>(&t).ok()) {
                if s.next_sequence == m.next_sequence() {
                    sidecar = s;
                }
            }
            sidecar.next_sequence = m.next_sequence();
            restored = true;
            agent_log!(INFO, "mapper", "resumed from {}: {} kernel sets, {} members, next sample batch {}", path.display(), m.len(), m.members(), m.next_sequence());
            m
        }
        _ => OnlineMapper::new(config)?,
    };
    let fields = config.fields();
    let last_walk = config.explore.walks - 1;
    let steps = config.explore.steps;

    let node = &rt.node;
    let samples_factory = service::open_slices::<SampleRecord, SampleHeader>(node, names::SAMPLES, qos::SAMPLES)?;
    let samples = service::subscriber(&samples_factory, names::SAMPLES, qos::SAMPLES)?;
    let ack_factory = service::open_single::<SampleAck>(node, names::SAMPLE_ACK, qos::SAMPLE_ACK)?;
    let acks = service::single_publisher(&ack_factory, names::SAMPLE_ACK)?;
    let changes_factory = service::open_slices::<MapChange, MapHeader>(node, names::MAP_CHANGES, qos::MAP_CHANGES)?;
    let changes = service::slice_publisher(&changes_factory, names::MAP_CHANGES, flow::MAP_RECORDS_PER_BATCH, 2)?;
    let requests_factory = service::open_single::<SnapshotRequest>(node, names::SNAPSHOT_REQUESTS, qos::SNAPSHOT_REQUESTS)?;
    let requests = service::subscriber(&requests_factory, names::SNAPSHOT_REQUESTS, qos::SNAPSHOT_REQUESTS)?;
    let snapshot_factory = service::open_slices::<MapChange, SnapshotHeader>(node, names::SNAPSHOT, qos::SNAPSHOT)?;
    let snapshots = service::slice_publisher(&snapshot_factory, names::SNAPSHOT, flow::MAP_RECORDS_PER_BATCH, 2)?;
    let wake_body = Wakers::new(node, &[Role::Body])?;
    let wake_readers = Wakers::new(node, &[Role::Planner, Role::Collect])?;
    // Connected before the first credit goes out: nothing the body sends after it is dropped.
    let _ = samples.has_samples();

    let mut c = MapperCounters { samples_ingested: sidecar.samples_ingested, ..Default::default() };
    let mut exploration_complete = sidecar.exploration_complete;
    let mut pending: VecDeque<Pending> = VecDeque::new();
    let mut received_next = mapper.next_sequence();
    let mut durable = mapper.next_sequence();
    let mut body_incarnation = 0u64;
    let mut feed_sequence = 0u64;
    let mut ack_sequence = 0u64;
    let mut last_ack: Option<(Instant, u64, u64, u64)> = None;
    let mut last_save = Instant::now();
    let mut saved_at = mapper.next_sequence();
    let mut served: Vec<Served> = Vec::new();
    let mut latency = Latencies::default();
    let mut latency_summary = (0u64, 0u64, Instant::now());
    let mut records: Vec<MapChange> = Vec::new();
    let mut refused_warned = false;
    agent_log!(INFO, "mapper", "ready (agent {}, scenario {:016x}, expecting sample batch {received_next})", rt.agent.name, rt.fingerprint);

    let stop = loop {
        if let Some(stop) = rt.should_stop() {
            break stop;
        }
        let mut busy = false;
        // 1. Receive what the credit allowed.
        while pending.len() < options.pending_batches {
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
            if let Err(e) = h.envelope.check(Kind::Samples, rt.fingerprint) {
                c.refused_batches += 1;
                if !refused_warned {
                    refused_warned = true;
                    agent_log!(WARN, "mapper", "refused a sample batch: {e}");
                }
                continue;
            }
            let seq = h.envelope.sequence;
            if body_incarnation != h.envelope.incarnation {
                if body_incarnation != 0 {
                    agent_log!(INFO, "mapper", "a new body ({:016x}) continues the stream at batch {seq}", h.envelope.incarnation);
                }
                body_incarnation = h.envelope.incarnation;
            }
            if seq < received_next {
                c.duplicate_batches += 1;
                continue;
            }
            if seq > received_next {
                c.stream_gaps += seq - received_next;
                agent_log!(WARN, "mapper", "sample batches {received_next}..{seq} never arrived");
            }
            received_next = seq + 1;
            latency.add(wire::now_unix_ns().saturating_sub(h.envelope.sent_unix_ns));
            let payload = sample.payload();
            let valid = h.fields as usize == fields
                && h.contacts == payload.len() as u64
                && payload.iter().all(|r| (r.index as u64) < h.executed && r.motor.iter().all(|v| v.is_finite()) && r.sensation[..fields].iter().all(|v| v.is_finite()));
            if !valid {
                c.malformed_batches += 1;
                agent_log!(WARN, "mapper", "refused malformed sample batch {seq} ({} records, header says {} contacts of {} samples, {} fields)", payload.len(), h.contacts, h.executed, h.fields);
                // Keep the stream position: an empty batch stands in for it.
                pending.push_back(Pending { sequence: seq, origin: h.origin, walk: h.walk, first_step: h.first_step, executed: h.executed, motor: Vec::new(), sensation: Vec::new() });
                continue;
            }
            c.batches_received += 1;
            c.samples_received += h.executed;
            c.contacts_received += h.contacts;
            let mut p = Pending { sequence: seq, origin: h.origin, walk: h.walk, first_step: h.first_step, executed: h.executed, motor: Vec::with_capacity(payload.len()), sensation: Vec::with_capacity(payload.len() * fields) };
            for r in payload {
                p.motor.push(r.motor);
                p.sensation.extend_from_slice(&r.sensation[..fields]);
            }
            pending.push_back(p);
        }
        // 2. Credit.
        let window = flow::SAMPLE_WINDOW.min((options.pending_batches - pending.len()) as u64);
        let changed = last_ack.is_none_or(|(t, n, d, w)| n != received_next || d != durable || w != window || t.elapsed() > Duration::from_millis(50));
        if changed {
            let ack = SampleAck { envelope: rt.envelope(Kind::SampleAck, ack_sequence), body_incarnation, next_expected: received_next, durable, window, pending: pending.len() as u64 };
            ack_sequence += 1;
            if service::send_single(&acks, ack) {
                wake_body.notify();
            } else {
                c.failed_sends += 1;
            }
            last_ack = Some((Instant::now(), received_next, durable, window));
        }
        // 3. Snapshot requests.
        while let Ok(Some(sample)) = requests.receive() {
            let r = *sample.payload();
            if r.envelope.check(Kind::SnapshotRequest, rt.fingerprint).is_err() {
                c.refused_batches += 1;
                continue;
            }
            busy = true;
            served.retain(|s| s.built.elapsed() < Duration::from_secs(30));
            if !served.iter().any(|s| s.request_id == r.request_id) {
                let map = mapper.to_kernel_map();
                let rec = Replica::encode(&map, &mapper.rho());
                let header = SnapshotHeader {
                    envelope: rt.envelope(Kind::Snapshot, 0),
                    request_id: r.request_id,
                    part: 0,
                    parts: rec.len().div_ceil(flow::MAP_RECORDS_PER_BATCH).max(1) as u32,
                    as_of_feed_sequence: feed_sequence.wrapping_sub(1),
                    ingested_batches: mapper.next_sequence(),
                    samples: c.samples_ingested,
                    contacts: mapper.stats().contacts,
                    members: map.members.len() as u64,
                    kernel_sets: map.len() as u32,
                    fields: fields as u32,
                    delta: mapper.delta().unwrap_or(f64::NAN),
                    records: rec.len() as u64,
                    exploration_complete: exploration_complete as u32,
                    _reserved: 0,
                };
                if served.len() >= 4 {
                    served.remove(0);
                }
                served.push(Served { request_id: r.request_id, header, records: rec, built: Instant::now() });
                c.snapshots_served += 1;
                agent_log!(DEBUG, "mapper", "snapshot {:016x} for pid {}: {} sets, {} records", r.request_id, r.requester_pid, map.len(), served.last().map_or(0, |s| s.records.len()));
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
            }
        }
        // 4. Ingest one batch.
        if let Some(p) = pending.pop_front() {
            busy = true;
            if let Err(e) = mapper.ingest_batch(p.sequence, &p.motor, &p.sensation) {
                agent_log!(WARN, "mapper", "batch {}: {e}", p.sequence);
            }
            c.batches_ingested += 1;
            c.samples_ingested += p.executed;
            if p.origin == Origin::Babble as u32 && p.walk == last_walk && p.first_step + p.executed == steps && !exploration_complete {
                exploration_complete = true;
                mapper.finish_calibration();
                agent_log!(INFO, "mapper", "exploration ingested: {} kernel sets, {} members, delta {:.4}", mapper.len(), mapper.members(), mapper.delta().unwrap_or(f64::NAN));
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
        // 5. Durability.
        if let Some(path) = &options.snapshot {
            if mapper.next_sequence() != saved_at && last_save.elapsed() >= options.snapshot_every {
                save(&mapper, path, c.samples_ingested, exploration_complete, &mut c)?;
                saved_at = mapper.next_sequence();
                durable = saved_at;
                last_save = Instant::now();
            }
        } else {
            // Without a snapshot file a restarted mapper starts from nothing: there is nothing to
            // replay to it, so whatever it received counts as settled.
            durable = received_next;
        }
        // 6. Status.
        peers.poll_mismatch(rt.fingerprint);
        if latency_summary.2.elapsed() > Duration::from_secs(1) {
            latency_summary = (latency.quantile(0.5), latency.quantile(0.99), Instant::now());
        }
        let s = mapper.stats();
        rt.publish_status(
            if pending.is_empty() && exploration_complete { state::DONE } else if busy { state::RUNNING } else { state::READY },
            &[
                ("samples_received", c.samples_received),
                ("samples_ingested", c.samples_ingested),
                ("batches_received", c.batches_received),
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
                ("stream_gaps", c.stream_gaps),
                ("duplicate_batches", c.duplicate_batches),
                ("refused_batches", c.refused_batches),
                ("malformed_batches", c.malformed_batches),
                ("feed_batches", c.feed_batches),
                ("feed_records", c.feed_records),
                ("snapshots_served", c.snapshots_served),
                ("snapshots_saved", c.snapshots_saved),
                ("latency_p50_ns", latency_summary.0),
                ("latency_p99_ns", latency_summary.1),
                ("exploration_complete", exploration_complete as u64),
                ("restored", restored as u64),
            ],
            Duration::from_millis(100),
            false,
        );
        if !busy {
            rt.sleep(Duration::from_millis(20));
        }
    };
    // The saved state covers what was ingested; received batches still pending are replayed by the
    // body to the next mapper (they are past `durable`).
    if !pending.is_empty() {
        agent_log!(INFO, "mapper", "{} received batches not ingested ({})", pending.len(), if stop == Stop::Signal { "signal" } else { "launcher gone" });
    }
    if let Some(path) = &options.snapshot {
        save(&mapper, path, c.samples_ingested, exploration_complete, &mut c)?;
    }
    rt.publish_status(state::STOPPING, &[("samples_ingested", c.samples_ingested), ("kernel_sets", mapper.len() as u64)], Duration::ZERO, true);
    agent_log!(INFO, "mapper", "stopping: {} samples ingested, {} kernel sets, {} members", c.samples_ingested, mapper.len(), mapper.members());
    Ok(c)
}

fn save(mapper: &OnlineMapper, path: &Path, samples_ingested: u64, exploration_complete: bool, c: &mut MapperCounters) -> Result<(), AgentError> {
    mapper.save(path)?;
    let sidecar = Sidecar { next_sequence: mapper.next_sequence(), samples_ingested, exploration_complete };
    let text = serde_json::to_string(&sidecar).unwrap_or_default();
    crate::report::write_atomic(&sidecar_path(path), text.as_bytes())?;
    c.snapshots_saved += 1;
    Ok(())
}
