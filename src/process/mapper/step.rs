//! One turn of the mapper's ingesting loop: answer the snapshot requests, ingest the batches
//! waiting (then bring rho up to date and publish the changes), save to disk when due, publish the
//! status. [`MapperState::step`] reads top to bottom in that order; [`MapperState::shutdown`] ends.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use super::check::Refusal;
use super::disk::{save, Resumed, Sidecar};
use super::feed::FeedOut;
use super::receive::{Pending, Receiving};
use super::serve::{build_snapshot, Served};
use super::{MapperCounters, MapperOptions};
use crate::agent_log;
use crate::config::Config;
use crate::ipc::service::{self, flow, names, qos, IpcError, Role, Srv, Wakers};
use crate::ipc::wire::{self, state, MapChange, MapHeader, Origin, SnapshotHeader, SnapshotRequest};
use crate::map::online::OnlineMapper;
use crate::process::ledger::StreamLedger;
use crate::process::{peak_memory_kib, AgentError, Peers, Runtime, Stop, INFO, WARN};

/// Contacts after which a snapshot is due before `snapshot_every` (2^16: ~0.6 s of the one-tip
/// reference at 16 M samples/s; the body then holds at most about twice as many, ~15 MiB).
pub(super) const SNAPSHOT_CONTACTS: u64 = 1 << 16;
/// The shortest time between two snapshots (a snapshot of N = 1000 sets is ~9 MB, written and
/// synced).
pub(super) const SNAPSHOT_MIN_INTERVAL: Duration = Duration::from_millis(250);

/// Contacts ingested before rho is brought up to date (see [`MapperState::ingest`]).
const INGEST_CONTACTS: usize = 4096;

/// The ingesting thread's ports: map changes out, snapshot requests in, snapshots out, wake-ups
/// out. (The sample stream and its credit are the receiving thread's.)
pub(super) struct Ports {
    pub(super) changes: Publisher<Srv, [MapChange], MapHeader>,
    pub(super) requests: Subscriber<Srv, SnapshotRequest, ()>,
    pub(super) snapshots: Publisher<Srv, [MapChange], SnapshotHeader>,
    pub(super) wake_readers: Wakers,
}

impl Ports {
    pub(super) fn open(node: &Node<Srv>) -> Result<Ports, IpcError> {
        let changes_factory = service::open_slices::<MapChange, MapHeader>(node, names::MAP_CHANGES, qos::MAP_CHANGES)?;
        let changes =
            service::slice_publisher(node, &changes_factory, names::MAP_CHANGES, flow::MAP_RECORDS_PER_BATCH, 2)?;
        let requests_factory =
            service::open_single::<SnapshotRequest>(node, names::SNAPSHOT_REQUESTS, qos::SNAPSHOT_REQUESTS)?;
        let requests = service::subscriber(node, &requests_factory, names::SNAPSHOT_REQUESTS, qos::SNAPSHOT_REQUESTS)?;
        let snapshot_factory = service::open_slices::<MapChange, SnapshotHeader>(node, names::SNAPSHOT, qos::SNAPSHOT)?;
        let snapshots =
            service::slice_publisher(node, &snapshot_factory, names::SNAPSHOT, flow::MAP_RECORDS_PER_BATCH, 2)?;
        let wake_readers = Wakers::new(node, &[Role::Planner, Role::Collect])?;
        Ok(Ports { changes, requests, snapshots, wake_readers })
    }
}

/// Everything the ingesting thread keeps from one loop turn to the next.
pub(super) struct MapperState {
    pub(super) mapper: OnlineMapper,
    pub(super) counters: MapperCounters,
    /// The stream's positions settled, by outcome (saved with the snapshot).
    pub(super) ledger: StreamLedger,
    pub(super) rx: Receiving,
    /// Resumed from a snapshot on disk.
    pub(super) restored: bool,
    /// ... from the snapshot before the latest (that one damaged or missing).
    pub(super) restored_previous: bool,
    pub(super) exploration_complete: bool,
    /// Wall clock (ns since the epoch) when the exploration's last batch was ingested.
    pub(super) exploration_complete_ns: u64,
    /// Next map-change batch sequence.
    pub(super) feed_sequence: u64,
    /// Feed batches numbered but not yet published (the pace).
    pub(super) feed: FeedOut,
    pub(super) last_save: Instant,
    /// The next batch to ingest as of the last snapshot on disk (the one before it is kept too).
    pub(super) saved_at: u64,
    /// The mapper's contacts at the last snapshot.
    pub(super) contacts_at_save: u64,
    pub(super) served: Vec<Served>,
    pub(super) records: Vec<MapChange>,
    /// Growth milestones recorded or passed.
    pub(super) growth_recorded: usize,
    /// From the scenario: sensation values per contact, samples of the exploration, its growth
    /// milestones, last walk, steps per walk, and the perception's exponent.
    pub(super) fields: usize,
    pub(super) total: u64,
    pub(super) milestones: Vec<u64>,
    pub(super) last_walk: u64,
    pub(super) steps: u64,
    pub(super) sensation_exponent: f64,
    /// From the options: record growth milestones; the snapshot file and how often to write it.
    pub(super) growth: bool,
    pub(super) snapshot: Option<PathBuf>,
    pub(super) snapshot_every: Duration,
}

impl MapperState {
    pub(super) fn new(
        config: &Config,
        options: &MapperOptions,
        mapper: OnlineMapper,
        sidecar: &Sidecar,
        resumed: Resumed,
        rx: Receiving,
    ) -> MapperState {
        MapperState {
            counters: MapperCounters { samples_ingested: sidecar.samples_ingested, ..Default::default() },
            ledger: sidecar.ledger,
            rx,
            restored: resumed != Resumed::New,
            restored_previous: resumed == Resumed::Previous,
            exploration_complete: sidecar.exploration_complete,
            exploration_complete_ns: 0,
            feed_sequence: 0,
            feed: FeedOut::new(),
            last_save: Instant::now(),
            saved_at: mapper.next_sequence(),
            contacts_at_save: mapper.stats().contacts,
            served: Vec::new(),
            records: Vec::new(),
            growth_recorded: 0,
            fields: config.fields(),
            total: config.explore.samples(),
            milestones: config.explore.growth_milestones(),
            last_walk: config.explore.walks - 1,
            steps: config.explore.steps,
            sensation_exponent: config.map.sensation_exponent,
            growth: options.growth,
            snapshot: options.snapshot.clone(),
            snapshot_every: options.snapshot_every,
            mapper,
        }
    }

    /// One loop turn; true if there was work (a turn without work has waited a little for a batch).
    pub(super) fn step(&mut self, rt: &mut Runtime, peers: &mut Peers, ports: &Ports) -> Result<bool, AgentError> {
        // 1. The feed's queue, then snapshot requests.
        self.pump_feed(rt, ports);
        let busy = self.serve_requests(rt, ports);
        // 2. Ingest.
        let busy = self.ingest(rt, ports, busy);
        // 3. Durability.
        self.save_if_due()?;
        // 4. Status.
        peers.poll_mismatch(rt.fingerprint);
        self.publish_status(rt, busy);
        Ok(busy)
    }

    /// Ingests the batches waiting (waiting a little for one when there is nothing else to do:
    /// `busy` false), up to INGEST_CONTACTS contacts, then brings rho up to date once: a flush
    /// costs a pass over the kept members per set touched, so fewer, larger flushes cost less (and
    /// replace fewer closest pairs twice). A batch that ends a growth milestone or the exploration
    /// ends the group, so that what follows sees the map as of that batch. True if the turn had
    /// work (`busy`, or a batch ingested).
    fn ingest(&mut self, rt: &Runtime, ports: &Ports, mut busy: bool) -> bool {
        let mut last: Option<Pending> = None;
        let mut grouped_contacts = 0usize;
        let mut milestone_hit = false;
        let mut completes = false;
        loop {
            let next = if busy {
                self.rx.pending.try_recv().ok()
            } else {
                self.rx.pending.recv_timeout(Duration::from_millis(5)).ok()
            };
            let Some(mut p) = next else { break };
            busy = true;
            // The agent's perception of the body's sensations (`map.sensation_exponent`).
            crate::map::perceive(&mut p.sensation, self.sensation_exponent);
            // The ledger, where the batch settles: positions skipped never arrived.
            self.ledger.lost += p.sequence.saturating_sub(self.mapper.next_sequence());
            let babble = p.origin == Origin::Babble as u32 && self.babble_is_new(&mut p);
            match self.mapper.ingest_batch_deferred(p.sequence, &p.motor, &p.sensation) {
                Ok(true) => match p.refused {
                    Some(reason) => self.ledger.refuse(reason),
                    None => self.ledger.ingested += 1,
                },
                Ok(false) => {} // already settled (the receiving thread passes none)
                Err(e) => {
                    agent_log!(WARN, "mapper", "batch {}: {e}", p.sequence);
                    self.ledger.refuse(Refusal::Malformed);
                }
            }
            self.counters.batches_ingested += 1;
            if p.refused != Some(Refusal::Duplicate) {
                self.counters.samples_ingested += p.executed;
            }
            grouped_contacts += p.motor.len();
            let global_end = p.walk * self.steps + p.first_step + p.executed;
            milestone_hit = self.growth
                && babble
                && self.milestones.get(self.growth_recorded).is_some_and(|&m| m == global_end && m < self.total);
            if !milestone_hit {
                while self.growth
                    && babble
                    && self.milestones.get(self.growth_recorded).is_some_and(|&m| m < global_end)
                {
                    self.growth_recorded += 1;
                }
            }
            completes = babble
                && p.walk == self.last_walk
                && p.first_step + p.executed == self.steps
                && !self.exploration_complete;
            last = Some(p);
            if milestone_hit || completes || grouped_contacts >= INGEST_CONTACTS {
                break;
            }
        }
        if let Some(p) = last {
            self.end_group(rt, ports, &p, milestone_hit, completes);
        }
        busy
    }

    /// Babbling is ingested once: a batch that starts before the walk position already ingested
    /// (executed again after a restart of the body or the planner) is refused as a duplicate and
    /// kept as an empty batch at its place in the stream. True if the batch is new babbling.
    fn babble_is_new(&mut self, p: &mut Pending) -> bool {
        let start = p.walk.saturating_mul(self.steps).saturating_add(p.first_step);
        if start < self.ledger.babble_position {
            if p.refused.is_none() {
                p.refused = Some(Refusal::Duplicate);
                p.motor.clear();
                p.sensation.clear();
            }
            return false;
        }
        self.ledger.babble_position = start.saturating_add(p.executed);
        true
    }

    /// After a group ending with batch `p`: rho brought up to date, the growth milestone recorded
    /// (a pinned snapshot), the exploration's end noted (δ fixed), the changes published.
    fn end_group(&mut self, rt: &Runtime, ports: &Ports, p: &Pending, milestone_hit: bool, completes: bool) {
        self.mapper.flush_pending();
        let global_end = p.walk * self.steps + p.first_step + p.executed;
        if milestone_hit {
            let id = wire::GROWTH_SNAPSHOT | self.growth_recorded as u64;
            self.served.push(build_snapshot(
                rt,
                &self.mapper,
                id,
                self.feed_sequence,
                global_end,
                false,
                self.fields,
                true,
            ));
            self.growth_recorded += 1;
            while self.growth && self.milestones.get(self.growth_recorded).is_some_and(|&m| m < global_end) {
                self.growth_recorded += 1;
            }
        }
        if completes {
            self.exploration_complete = true;
            self.exploration_complete_ns = wire::now_unix_ns();
            self.mapper.finish_calibration();
            agent_log!(
                INFO,
                "mapper",
                "exploration ingested: {} kernel sets, {} members, delta {:.4}",
                self.mapper.len(),
                self.mapper.members(),
                self.mapper.delta().unwrap_or(f64::NAN)
            );
        }
        self.publish_changes(rt, ports);
    }

    /// Durability: a snapshot on disk every `snapshot_every` if the map moved on, or sooner once
    /// [`SNAPSHOT_CONTACTS`] contacts arrived since the last (at most every
    /// [`SNAPSHOT_MIN_INTERVAL`]): the body holds every batch after the older of the two
    /// snapshots kept, so its memory follows the contacts between snapshots, not the time. (Without
    /// a snapshot file a restarted mapper starts from nothing: there is nothing to replay to it, so
    /// whatever was received counts as settled.)
    fn save_if_due(&mut self) -> Result<(), AgentError> {
        if let Some(path) = &self.snapshot {
            let since = self.last_save.elapsed();
            let contacts = self.mapper.stats().contacts - self.contacts_at_save;
            let due = since >= self.snapshot_every || (contacts >= SNAPSHOT_CONTACTS && since >= SNAPSHOT_MIN_INTERVAL);
            if self.mapper.next_sequence() != self.saved_at && due {
                save(
                    &self.mapper,
                    path,
                    self.counters.samples_ingested,
                    self.exploration_complete,
                    self.ledger,
                    &mut self.counters,
                )?;
                // Durable is the older of the two snapshots kept: should the latest be found
                // damaged, the body still holds every batch after the one before it.
                let before = self.saved_at;
                self.saved_at = self.mapper.next_sequence();
                self.rx.shared.durable.store(before, Ordering::Relaxed);
                self.last_save = Instant::now();
                self.contacts_at_save = self.mapper.stats().contacts;
            }
        }
        Ok(())
    }

    fn publish_status(&self, rt: &mut Runtime, busy: bool) {
        let (mapper, c, shared) = (&self.mapper, &self.counters, &self.rx.shared);
        let s = mapper.stats();
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let received_next = get(&shared.next_expected);
        let durable = if self.snapshot.is_none() { received_next } else { get(&shared.durable) };
        let [l0, l1, l2, l3, l4, l5, l6] = self.ledger.counters();
        rt.publish_status(
            if self.rx.pending.is_empty() && self.exploration_complete && self.feed.queued() == 0 {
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
                ("pending", self.rx.pending.len() as u64),
                ("feed_queued", self.feed.queued() as u64),
                ("contacts", s.contacts),
                ("kernel_sets", mapper.len() as u64),
                ("members", mapper.members() as u64),
                ("delta_e9", mapper.delta().map_or(0, |d| (d * 1e9) as u64)),
                ("calibration_contacts", s.calibration_contacts),
                ("outside_sets", s.outside_sets),
                ("dropped_by_net", s.dropped_by_net),
                ("thinned_by_net", s.thinned_by_net),
                ("net_radius_e9", (mapper.net_radius() as f64 * 1e9) as u64),
                ("dropped_by_cap", s.dropped_by_cap),
                ("replaced_by_cap", s.replaced_by_cap),
                ("rho_updates", s.rho_updates),
                ("stream_gaps", get(&shared.stream_gaps)),
                ("duplicate_batches", get(&shared.duplicate_batches)),
                ("refused_batches", get(&shared.refused_batches)),
                ("refused_requests", c.refused_requests),
                ("foreign_envelope", get(&shared.foreign_envelope)),
                ("foreign_publisher", get(&shared.foreign_publisher)),
                ("feed_batches", c.feed_batches),
                ("feed_records", c.feed_records),
                ("snapshots_served", c.snapshots_served),
                ("snapshots_saved", c.snapshots_saved),
                ("latency_p50_ns", get(&shared.latency_p50_ns)),
                ("latency_p99_ns", get(&shared.latency_p99_ns)),
                ("exploration_complete", self.exploration_complete as u64),
                ("mapped_unix_ns", self.exploration_complete_ns),
                ("growth_recorded", self.growth_recorded as u64),
                ("restored", self.restored as u64),
                ("restored_previous", self.restored_previous as u64),
                ("peak_memory_kib", peak_memory_kib()),
                l0,
                l1,
                l2,
                l3,
                l4,
                l5,
                l6,
            ],
            Duration::from_millis(100),
            false,
        );
    }

    /// Stops the receiving thread, saves the state, publishes the last status (stopping) and logs
    /// the stop; gives the counters.
    pub(super) fn shutdown(self, rt: &mut Runtime, stop: Stop) -> Result<MapperCounters, AgentError> {
        let MapperState { mapper, counters: mut c, ledger, rx, exploration_complete, snapshot, saved_at, .. } = self;
        rx.shared.stop.store(true, Ordering::Relaxed);
        let _ = rx.thread.join();
        // The saved state covers what was ingested; received batches still pending are replayed by the
        // body to the next mapper (they are past `durable`).
        if !rx.pending.is_empty() {
            agent_log!(
                INFO,
                "mapper",
                "{} received batches not ingested ({})",
                rx.pending.len(),
                if stop == Stop::Signal { "signal" } else { "launcher gone" }
            );
        }
        // Saved unless the one on disk holds this state already: saving it again would put the
        // older snapshot out of reach for nothing.
        if let Some(path) = snapshot.as_ref().filter(|p| mapper.next_sequence() != saved_at || !p.exists()) {
            save(&mapper, path, c.samples_ingested, exploration_complete, ledger, &mut c)?;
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
}
