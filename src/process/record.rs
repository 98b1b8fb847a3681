//! `sm-record`: the agent's services into an MCAP recording (`recording` for the format). A reader
//! thread subscribes to every service (opening each as it appears), copies each message out of
//! shared memory at once and hands it to the writer thread through a bounded queue; the writer
//! thread compresses and writes, and decodes the messages a person looks at onto JSON channels.
//! Memory stays bounded by the queue (at most [`QUEUE_MESSAGES`] messages) and the writer's one
//! chunk. Nothing the recorder does can slow the agent: it subscribes with the services' overflow,
//! so if it ever fell behind it would lose its own oldest messages, and it counts those as
//! missed (gaps in the senders' sequence numbers), per service and per file.
//!
//! The motor commands are left out by default: they are the planner's babbling, 25 times the
//! bytes of the samples, and the samples carry what the body executed. So are the mapper's
//! acknowledgements (flow control, hundreds a second, each one replacing the last) and the
//! snapshot traffic.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, Receiver, Sender};
use serde_json::{json, Value};

use crate::config::Config;
use crate::ipc::raw::{self, RawSubscriber, ServiceSpec};
use crate::ipc::service::{Agent, Srv};
use crate::ipc::wire::{bytes_of, change, decode, layouts, values_from, Envelope, MapChange, Status, WireValue};
use crate::process::replica::MapFollower;
use crate::process::{peak_memory_kib, quiet_iceoryx, AgentError, Seen, SequenceTracker};
use crate::recording::{FileCounts, RecordingWriter, RotatePolicy};
use iceoryx2::prelude::*;

/// The most messages between the reader and the writer thread.
pub const QUEUE_MESSAGES: usize = 512;

/// What to record and where.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// `recording.mcap` (numbered files beside it when it rotates).
    pub out: PathBuf,
    pub rotate: RotatePolicy,
    /// Stop after this long (0: at SIGINT or SIGTERM).
    pub seconds: f64,
    /// The scenario, attached to every file.
    pub config_toml: Option<String>,
    pub services: Vec<ServiceSpec>,
    /// Written once the recorder reads the services in `ready_when` (for launchers that start the
    /// babbling only then).
    pub ready_file: Option<PathBuf>,
    pub ready_when: Vec<ServiceSpec>,
    /// Finish the recording when the launching process dies.
    pub exit_with_parent: bool,
    /// The agent's scenario: with it, the recorder keeps its own copy of the map over the change
    /// feed, and when the feed has a gap it asks the mapper for a snapshot, which it records (the
    /// map recovered; the gap still counted as missed).
    pub follow: Option<Config>,
}

/// The services recorded by default: the samples, the truth, the map's change feed, goals, plan
/// results and every status. Left out (`--services` takes them): the motor commands, the
/// mapper's acknowledgements, and snapshot requests and parts (the feed carries the map).
pub fn default_services() -> Vec<ServiceSpec> {
    let left_out = ["commands", "ack", "requests", "snapshot"];
    raw::catalogue().into_iter().filter(|s| !left_out.contains(&s.short.as_str())).collect()
}

/// What a recording run did.
#[derive(Debug, Clone)]
pub struct RecordReport {
    pub files: Vec<PathBuf>,
    pub counts: FileCounts,
    pub seconds: f64,
    /// The fullest the queue to the writer thread was.
    pub peak_queue: usize,
    pub peak_memory_kib: u64,
}

enum Item {
    Message {
        service: usize,
        log_time: u64,
        envelope: Envelope,
        data: Vec<u8>,
    },
    Missed {
        service: usize,
        count: u64,
    },
    /// Snapshots asked for after gaps in a feed.
    Recovered {
        service: String,
        count: u64,
    },
}

/// Records until `options.seconds` have passed or SIGINT/SIGTERM, then drains what is waiting.
pub fn record(agent: &Agent, options: &RecordOptions) -> Result<RecordReport, AgentError> {
    quiet_iceoryx();
    let node = agent.node("sm-record")?;
    let writer = RecordingWriter::create(&options.out, options.rotate, options.config_toml.clone())?;
    let (tx, rx) = bounded::<Item>(QUEUE_MESSAGES);
    let services = options.services.clone();
    let thread = std::thread::Builder::new()
        .name("sm-record-writer".into())
        .spawn(move || write_all(writer, &services, rx))
        .map_err(|source| AgentError::Thread { thread: "sm-record-writer", source })?;
    let started = Instant::now();
    let read = read_all(&node, options, &tx, started);
    drop(tx);
    let written = thread.join().map_err(|_| AgentError::ThreadEnded { thread: "sm-record-writer" })?;
    let peak_queue = read?;
    let (files, counts) = written?;
    Ok(RecordReport {
        files,
        counts,
        seconds: started.elapsed().as_secs_f64(),
        peak_queue,
        peak_memory_kib: peak_memory_kib(),
    })
}

struct Reading {
    sub: Box<dyn RawSubscriber>,
    index: usize,
    tracker: SequenceTracker,
    /// When the recorder subscribed, ns since the epoch.
    subscribed_ns: u64,
}

/// What the recorder knows of the senders, to count the messages a stream lost before its first
/// one reached the recorder: a sender that started after the recorder subscribed began at
/// sequence 0, so a first message numbered k means k missed.
#[derive(Default)]
struct Senders {
    /// Incarnation → when its process started (from the status services).
    started_ns: HashMap<u64, u64>,
    /// First messages numbered above 0, not yet judged: (service, incarnation, sequence,
    /// subscribed_ns).
    leading: Vec<(usize, u64, u64, u64)>,
}

impl Senders {
    /// Judges the first messages whose sender's start is known.
    fn resolve(&mut self, items: &mut Vec<Item>) {
        let started = &self.started_ns;
        self.leading.retain(|&(service, incarnation, sequence, subscribed)| match started.get(&incarnation) {
            Some(&t) => {
                if t >= subscribed {
                    items.push(Item::Missed { service, count: sequence });
                }
                false
            }
            None => true,
        });
    }
}

/// The reader thread's loop; returns the peak queue length.
fn read_all(
    node: &Node<Srv>,
    options: &RecordOptions,
    tx: &Sender<Item>,
    started: Instant,
) -> Result<usize, AgentError> {
    let mut open: Vec<Reading> = Vec::new();
    let mut last_open = None::<Instant>;
    let mut ready = options.ready_file.is_none();
    let mut peak_queue = 0;
    let parent = crate::process::ParentWatch::new(options.exit_with_parent);
    let mut copy: Option<MapCopy> = None;
    let mut senders = Senders::default();
    loop {
        if last_open.is_none_or(|t| t.elapsed() > Duration::from_millis(100)) {
            // One service at a time, polling in between: opening takes milliseconds, and a
            // busy service must not overflow while the next one opens.
            if !open_one(node, &options.services, &mut open, options.follow.is_some()) {
                last_open = Some(Instant::now());
            }
            if !ready && options.ready_when.iter().all(|w| open.iter().any(|r| r.sub.spec() == w)) {
                if let Some(path) = &options.ready_file {
                    std::fs::write(path, b"recording\n")
                        .map_err(|e| AgentError::BadArgument { argument: "--ready-file", reason: e.to_string() })?;
                }
                ready = true;
            }
        }
        if copy.is_none() && open.iter().any(|r| r.sub.spec().short == "changes") {
            let snapshot = options.services.iter().position(|s| s.short == "snapshot");
            copy = options.follow.as_ref().and_then(|c| MapCopy::new(node, c, snapshot));
        }
        if let Some(c) = copy.as_mut() {
            c.poll(tx);
        }
        let taken = poll(&mut open, &mut senders, tx)?;
        peak_queue = peak_queue.max(tx.len());
        let over = (options.seconds > 0.0 && started.elapsed().as_secs_f64() >= options.seconds) || parent.gone();
        // Wait only when nothing was waiting (but look for a signal on every turn: a stream that
        // never pauses must not keep the recorder from stopping); a signal ends the loop after a
        // last pass.
        let wait = if taken == 0 { Duration::from_millis(1) } else { Duration::ZERO };
        if over || node.wait(wait).is_err() {
            while poll(&mut open, &mut senders, tx)? > 0 {}
            return Ok(peak_queue);
        }
    }
}

/// Subscribes to the first wanted service that exists and is not read yet; false if none.
fn open_one(node: &Node<Srv>, services: &[ServiceSpec], open: &mut Vec<Reading>, following: bool) -> bool {
    for (index, spec) in services.iter().enumerate() {
        // With a copy of the map, the snapshots recorded are the copy's own, whole (a reader of
        // the snapshot service would see every requester's parts, and miss some in bursts).
        if open.iter().any(|r| r.index == index) || (following && spec.short == "snapshot") {
            continue;
        }
        // The largest queue the service allows: the recorder is the reader that must keep up.
        if let Ok(sub) = raw::subscribe(node, spec, Some(usize::MAX)) {
            let subscribed_ns = crate::ipc::wire::now_unix_ns();
            open.push(Reading { sub, index, tracker: SequenceTracker::default(), subscribed_ns });
            return true;
        }
    }
    false
}

/// Takes every waiting message of every service into the queue; returns how many.
fn poll(open: &mut [Reading], senders: &mut Senders, tx: &Sender<Item>) -> Result<u64, AgentError> {
    let mut taken = 0;
    let mut items = Vec::new();
    for r in open.iter_mut() {
        let (index, tracker, subscribed) = (r.index, &mut r.tracker, r.subscribed_ns);
        let is_status = r.sub.spec().header == Status::TYPE_NAME;
        while r.sub.receive_with(&mut |v| {
            match tracker.see(&v.envelope) {
                Seen::AfterGap { missing } => items.push(Item::Missed { service: index, count: missing }),
                Seen::NewSender if v.envelope.sequence > 0 => {
                    senders.leading.push((index, v.envelope.incarnation, v.envelope.sequence, subscribed))
                }
                _ => {}
            }
            if is_status {
                if let Some(st) = values_from::<Status>(v.header) {
                    senders.started_ns.insert(st[0].envelope.incarnation, st[0].started_unix_ns);
                }
            }
            let mut data = Vec::with_capacity(v.header.len() + v.records.len());
            data.extend_from_slice(v.header);
            data.extend_from_slice(v.records);
            let log_time = crate::ipc::wire::now_unix_ns();
            items.push(Item::Message { service: index, log_time, envelope: v.envelope, data });
        })? {
            taken += 1;
            senders.resolve(&mut items);
            for item in items.drain(..) {
                // The writer ended (a disk error): stop reading, the error comes from its join.
                if tx.send(item).is_err() {
                    return Ok(0);
                }
            }
        }
    }
    Ok(taken)
}

/// The writer thread: every item to the recording; returns the files and counts.
fn write_all(
    mut writer: RecordingWriter,
    services: &[ServiceSpec],
    rx: Receiver<Item>,
) -> Result<(Vec<PathBuf>, FileCounts), AgentError> {
    let table = layouts();
    for item in rx {
        match item {
            Item::Missed { service, count } => writer.count_missed(&services[service].name, count),
            Item::Recovered { service, count } => writer.count_recovered(&service, count),
            Item::Message { service, log_time, envelope, data } => {
                let spec = &services[service];
                writer.write_raw(spec, log_time, &envelope, &data)?;
                if let Some(value) = json_view(table, spec, &data) {
                    writer.write_json(&spec.name, log_time, &envelope, &value)?;
                }
            }
        }
    }
    Ok(writer.finish()?)
}

/// What a person looks at, decoded: every status, goal and plan result, and of the map's change
/// feed the batches that bring new kernel sets (their targets).
fn json_view(table: &[crate::ipc::wire::TypeLayout], spec: &ServiceSpec, data: &[u8]) -> Option<Value> {
    let (header_size, record_size) = crate::recording::raw_sizes(spec);
    let (header, records) = data.split_at(header_size.min(data.len()));
    match spec.short.as_str() {
        "changes" | "snapshot" => {
            let changes: Vec<MapChange> = crate::ipc::wire::values_from(records)?;
            let targets: Vec<Value> = changes
                .iter()
                .filter(|c| c.kind == change::TARGET)
                .map(|c| json!({ "set": c.set, "delta": c.value }))
                .collect();
            (!targets.is_empty())
                .then(|| json!({ "header": decode(table, spec.header, header), "new_kernel_sets": targets }))
        }
        "results" => {
            let record = spec.record?;
            let steps: Vec<Value> =
                records.chunks_exact(record_size.max(1)).map(|r| decode(table, record, r)).collect();
            Some(json!({ "header": decode(table, spec.header, header), "steps": steps }))
        }
        "goals" | "requests" | "world-changes" => Some(decode(table, spec.header, header)),
        s if s.starts_with("status/") => Some(decode(table, spec.header, header)),
        _ => None,
    }
}

/// The recorder's copy of the map: a live follower of the feed that takes a snapshot after a gap;
/// each snapshot it installs is recorded whole, part by part, on the snapshot channel.
struct MapCopy {
    follower: MapFollower,
    resyncs: u64,
    /// The snapshot service's place in the recorded services.
    snapshot: Option<usize>,
}

impl MapCopy {
    fn new(node: &Node<Srv>, config: &Config, snapshot: Option<usize>) -> Option<MapCopy> {
        let incarnation = crate::ipc::wire::new_incarnation();
        let mut follower = MapFollower::new(node, config, "record", incarnation, true).ok()?;
        follower.keep_installed();
        Some(MapCopy { follower, resyncs: 0, snapshot })
    }

    fn poll(&mut self, tx: &Sender<Item>) {
        self.follower.poll();
        let resyncs = self.follower.counters.resyncs;
        if resyncs > self.resyncs {
            let service = crate::ipc::service::names::MAP_CHANGES.to_string();
            let _ = tx.send(Item::Recovered { service, count: resyncs - self.resyncs });
            self.resyncs = resyncs;
        }
        for (header, parts) in self.follower.take_installed() {
            let Some(service) = self.snapshot else { continue };
            for (part, records) in parts.iter().enumerate() {
                let mut h = header;
                h.part = part as u32;
                let mut data = bytes_of(std::slice::from_ref(&h)).to_vec();
                data.extend_from_slice(bytes_of(records));
                let log_time = crate::ipc::wire::now_unix_ns();
                let _ = tx.send(Item::Message { service, log_time, envelope: h.envelope, data });
            }
        }
    }
}
