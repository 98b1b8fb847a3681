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

mod disk;
mod feed;
mod receive;
use disk::*;
pub use feed::encode_events;
use feed::*;
use receive::*;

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
