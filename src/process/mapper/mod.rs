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

mod check;
mod disk;
mod feed;
mod receive;
mod serve;
mod step;

use std::path::PathBuf;
use std::time::Duration;

use crate::agent_log;
use crate::config::Config;
use crate::ipc::service::Role;
use crate::process::startup;
use crate::process::{AgentError, CommonOptions, DEBUG};

pub use check::{check_batch, Refusal, MAX_EXECUTED};
pub use feed::encode_events;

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
    let disk::Start { mut mapper, sidecar, resumed, durable } = disk::resume(config, options.snapshot.as_deref())?;
    mapper.set_threads(options.flush_threads);
    let ports = step::Ports::open(&rt.node)?;
    let rx = receive::Receiving::start(&rt, mapper.next_sequence(), durable, config.fields(), options)?;
    if options.ingest_nice != 0 {
        lower_this_thread_priority(options.ingest_nice);
    }
    let mut mapping = step::MapperState::new(config, options, mapper, &sidecar, resumed, rx);
    startup::announce_ready(&rt, &format!("expecting sample batch {}", mapping.mapper.next_sequence()));
    let stop = loop {
        if let Some(stop) = rt.should_stop() {
            break stop;
        }
        // A turn without work has already waited a little for a batch (in `step`).
        mapping.step(&mut rt, &mut peers, &ports)?;
    };
    mapping.shutdown(&mut rt, stop)
}

/// Sets the niceness of the calling thread only (Linux: a thread is a task with its own nice
/// value); elsewhere, and on failure, nothing changes.
pub(crate) fn lower_this_thread_priority(nice: i32) {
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
