//! One turn of the body's loop: take the mapper's credits, publish (or replay) what they allow,
//! execute the next command batch if its samples can go out, look for the mapper when its
//! credits stopped, publish the status. [`BodyState::step`] reads top to bottom in that order.

use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::stream::{publish_samples, BodyState, Retained};
use crate::agent_log;
use crate::ipc::publishers::publisher_node_name;
use crate::ipc::service::{self, names, qos, IpcError, Role, Srv, Wakers};
use crate::ipc::wire::{
    self, state, CommandHeader, Kind, MotorCommand, Origin, SampleAck, SampleHeader, SampleRecord, TruthHeader,
    TruthRecord, WorldChange,
};
use crate::process::{peak_memory_kib, Peers, Runtime, Seen, Stop, DEBUG, INFO, WARN};

/// The body's ports: commands in, samples and truth out, the mapper's credits in, wake-ups out.
pub(super) struct Ports {
    commands_factory: PortFactory<Srv, [MotorCommand], CommandHeader>,
    commands: Subscriber<Srv, [MotorCommand], CommandHeader>,
    samples: Publisher<Srv, [SampleRecord], SampleHeader>,
    truth: Publisher<Srv, [TruthRecord], TruthHeader>,
    acks: Subscriber<Srv, SampleAck, ()>,
    world_changes: Subscriber<Srv, WorldChange, ()>,
    wake_readers: Wakers,
    wake_analysis: Wakers,
}

impl Ports {
    pub(super) fn open(node: &Node<Srv>) -> Result<Ports, IpcError> {
        let commands_factory =
            service::open_slices::<MotorCommand, CommandHeader>(node, names::COMMANDS, qos::COMMANDS)?;
        let commands = service::subscriber(node, &commands_factory, names::COMMANDS, qos::COMMANDS)?;
        let samples_factory = service::open_slices::<SampleRecord, SampleHeader>(node, names::SAMPLES, qos::SAMPLES)?;
        let samples = service::slice_publisher(node, &samples_factory, names::SAMPLES, 512, 2)?;
        let truth_factory = service::open_slices::<TruthRecord, TruthHeader>(node, names::TRUTH, qos::TRUTH)?;
        let truth = service::slice_publisher(node, &truth_factory, names::TRUTH, 512, 2)?;
        let ack_factory = service::open_single::<SampleAck>(node, names::SAMPLE_ACK, qos::SAMPLE_ACK)?;
        let acks = service::subscriber(node, &ack_factory, names::SAMPLE_ACK, qos::SAMPLE_ACK)?;
        let changes_factory = service::open_single::<WorldChange>(node, names::WORLD_CHANGES, qos::WORLD_CHANGES)?;
        let world_changes = service::subscriber(node, &changes_factory, names::WORLD_CHANGES, qos::WORLD_CHANGES)?;
        let wake_readers = Wakers::new(node, &[Role::Mapper, Role::Planner])?;
        let wake_analysis = Wakers::new(node, &[Role::Collect])?;
        // Receive once: the subscriber is connected before anyone is told we are ready.
        let _ = commands.has_samples();
        let _ = world_changes.has_samples();
        Ok(Ports { commands_factory, commands, samples, truth, acks, world_changes, wake_readers, wake_analysis })
    }
}

impl BodyState {
    /// One loop turn; true if there was work (the loop then does not sleep).
    pub(super) fn step(&mut self, rt: &mut Runtime, peers: &mut Peers, ports: &Ports) -> bool {
        self.take_credits(rt, ports);
        self.take_world_changes(rt, ports);
        let mut busy = self.publish_credited(ports);
        if busy {
            ports.wake_readers.notify();
        }
        // Execute the next command batch if its samples can go out.
        let can_execute = self.send_cursor == self.produced
            && self.credit(self.produced)
            && self.retained_contacts < self.retain_limit;
        if can_execute {
            busy |= self.execute_next(rt, ports);
        } else {
            self.counters.idle_no_credit += 1;
        }
        self.look_for_mapper(rt, can_execute);
        peers.poll_mismatch(rt.fingerprint);
        let waiting = ports.commands.has_samples().unwrap_or(false);
        self.publish_status(rt, peers, can_execute, waiting);
        busy
    }

    /// Credits from the mapper.
    fn take_credits(&mut self, rt: &Runtime, ports: &Ports) {
        while let Ok(Some(sample)) = ports.acks.receive() {
            let ack = *sample.payload();
            match ack.envelope.check(Kind::SampleAck, rt.fingerprint) {
                Ok(()) => self.on_ack(&ack),
                Err(e) => {
                    self.counters.refused_acks += 1;
                    if !self.warned_incarnations.contains(&ack.envelope.incarnation) {
                        self.warned_incarnations.push(ack.envelope.incarnation);
                        agent_log!(WARN, "body", "refused a mapper credit: {e}");
                    }
                }
            }
        }
    }

    /// Changes of the world asked for at run time (`sm-body change`): checked against the world in
    /// force and applied at the next batch, or refused and counted.
    fn take_world_changes(&mut self, rt: &Runtime, ports: &Ports) {
        while let Ok(Some(sample)) = ports.world_changes.receive() {
            let change = sample.payload();
            let asked = match (change.envelope.check(Kind::WorldChange, rt.fingerprint), change.text()) {
                (Err(e), _) => Err(e.to_string()),
                (Ok(()), None) => Err("its text is not UTF-8 or longer than the message".to_string()),
                (Ok(()), Some(text)) => self.executor.world_mut().ask_text(text).map_err(|e| e.to_string()),
            };
            match asked {
                Ok(()) => agent_log!(INFO, "body", "a change of the world asked for: {}", change.text().unwrap_or("")),
                Err(e) => {
                    if change.envelope.check(Kind::WorldChange, rt.fingerprint).is_err() {
                        self.executor.world_mut().refused += 1;
                    }
                    agent_log!(WARN, "body", "refused a change of the world: {e}");
                }
            }
        }
    }

    /// Publishes (or replays) what the credit allows; true if anything went out.
    fn publish_credited(&mut self, ports: &Ports) -> bool {
        let mut busy = false;
        while self.send_cursor < self.produced && self.credit(self.send_cursor) {
            let Some(front) = self.retained.front() else { break };
            let offset = (self.send_cursor - front.header.envelope.sequence) as usize;
            let Some(b) = self.retained.get(offset) else { break };
            if publish_samples(&ports.samples, b, self.fields) {
                if self.send_cursor < self.sent_high {
                    self.counters.replayed_batches += 1;
                }
                self.send_cursor += 1;
                self.sent_high = self.sent_high.max(self.send_cursor);
                busy = true;
            } else {
                self.counters.failed_sends += 1;
                break;
            }
        }
        busy
    }

    /// Takes one command batch, if one is waiting: checks it, executes it, publishes its truth and
    /// its sample batch, retains the batch. True if a batch was taken (good or not).
    fn execute_next(&mut self, rt: &Runtime, ports: &Ports) -> bool {
        let sample = match ports.commands.receive() {
            Ok(Some(sample)) => sample,
            Ok(None) => {
                self.counters.idle_no_commands += 1;
                return false;
            }
            Err(e) => {
                agent_log!(WARN, "body", "receiving commands: {e:?}");
                return false;
            }
        };
        let header = *sample.user_header();
        let payload = sample.payload();
        // Commands come from the agent's planner alone (its node's name): a tool or a stranger
        // on the service moves no arm and no babbling position.
        let publisher = sample.header().publisher_id();
        if self.commander.is_none_or(|(p, t, _): (UniquePublisherId, Instant, bool)| {
            p != publisher || t.elapsed() > Duration::from_millis(100)
        }) {
            let planner = publisher_node_name(&ports.commands_factory, &rt.agent, publisher)
                .is_some_and(|name| name == format!("sm-{}", Role::Planner.name()));
            self.commander = Some((publisher, Instant::now(), planner));
        }
        if !self.commander.is_some_and(|(_, _, planner)| planner) {
            self.counters.foreign_commands += 1;
            if self.counters.foreign_commands == 1 {
                agent_log!(WARN, "body", "refused command batches from a publisher that is not the planner");
            }
            return true;
        }
        if let Err(e) = header.envelope.check(Kind::Commands, rt.fingerprint) {
            self.counters.refused_commands += 1;
            if !self.warned_incarnations.contains(&header.envelope.incarnation) {
                self.warned_incarnations.push(header.envelope.incarnation);
                agent_log!(WARN, "body", "refused a command batch: {e}");
            }
            return true;
        }
        if header.count != payload.len() as u64 || Origin::from_u32(header.origin).is_none() {
            self.counters.malformed_commands += 1;
            agent_log!(
                WARN,
                "body",
                "refused a malformed command batch (count {} for {} commands, origin {})",
                header.count,
                payload.len(),
                header.origin
            );
            return true;
        }
        if let Seen::AfterGap { missing } = self.commands.see(&header.envelope) {
            self.counters.command_gaps += missing;
            agent_log!(WARN, "body", "{missing} command batches never arrived");
        }
        let planned = header.origin == Origin::Plan as u32;
        if !planned && !self.take_babble_position(&header) {
            return true;
        }
        self.out.clear();
        let position =
            (!planned).then(|| header.walk.saturating_mul(self.steps_per_walk).saturating_add(header.first_step));
        let refused = self.executor.execute(payload, planned, position, &mut self.out);
        if refused > 0 {
            self.counters.malformed_commands += refused as u64;
            agent_log!(WARN, "body", "{refused} commands with a non-finite angle not executed");
        }
        let seq = self.produced;
        let sample_header = SampleHeader {
            envelope: rt.envelope(Kind::Samples, seq),
            command_incarnation: header.envelope.incarnation,
            command_sequence: header.envelope.sequence,
            origin: header.origin,
            fields: self.fields as u32,
            request_id: header.request_id,
            walk: header.walk,
            first_step: header.first_step,
            executed: payload.len() as u64,
            contacts: self.out.contacts() as u64,
            command_sent_unix_ns: header.envelope.sent_unix_ns,
        };
        drop(sample);
        let truth_header = TruthHeader {
            envelope: rt.envelope(Kind::Truth, seq),
            command_sequence: sample_header.command_sequence,
            origin: sample_header.origin,
            tips: self.tips,
            request_id: sample_header.request_id,
            first_step: sample_header.first_step,
            executed: sample_header.executed,
        };
        if !service::send_slice(&ports.truth, truth_header, &self.out.truth) {
            self.counters.failed_sends += 1;
        }
        if !planned {
            let now = wire::now_unix_ns();
            if self.counters.babble_start_unix_ns == 0 {
                self.counters.babble_start_unix_ns = now;
            }
            self.counters.babble_end_unix_ns = now;
        }
        self.counters.samples += sample_header.executed;
        self.counters.contacts += sample_header.contacts;
        self.counters.command_batches += 1;
        let b = Retained {
            header: sample_header,
            index: std::mem::take(&mut self.out.index),
            motor: std::mem::take(&mut self.out.motor),
            sensation: std::mem::take(&mut self.out.sensation),
        };
        self.retained_contacts += b.index.len();
        self.produced += 1;
        self.counters.batches_created += 1;
        self.fresh = false;
        if publish_samples(&ports.samples, &b, self.fields) {
            self.send_cursor += 1;
            self.sent_high = self.sent_high.max(self.send_cursor);
            self.counters.sample_batches += 1;
        } else {
            self.counters.failed_sends += 1;
        }
        self.retained.push_back(b);
        ports.wake_readers.notify();
        ports.wake_analysis.notify();
        true
    }

    /// Is the mapper there? (Only looked at when its credits stopped.)
    fn look_for_mapper(&mut self, rt: &Runtime, can_execute: bool) {
        let waiting = !can_execute && self.send_cursor == self.produced;
        if !(waiting
            && self.link.last_ack.is_none_or(|t| t.elapsed() > Duration::from_secs(1))
            && self.last_liveness_check.is_none_or(|t| t.elapsed() > Duration::from_secs(1)))
        {
            return;
        }
        self.last_liveness_check = Some(Instant::now());
        let alive = service::alive_node(&rt.agent, "sm-mapper", std::process::id());
        if alive != self.mapper_alive || self.link.incarnation == 0 {
            agent_log!(
                DEBUG,
                "body",
                "mapper {}",
                if alive { "alive, no credit yet" } else { "not running: waiting for one" }
            );
        }
        if !alive && self.mapper_alive {
            agent_log!(
                WARN,
                "body",
                "the mapper is gone: holding {} retained batches, waiting for a mapper",
                self.retained.len()
            );
        }
        self.mapper_alive = alive;
        // A fresh mapper will announce its position; treat the old one as gone.
        if !alive {
            self.link.window = 0;
        }
    }

    /// A babbling batch is executed once: one that starts before the walk position already
    /// executed (sent again by a planner that restarted) is refused and counted. False if refused.
    fn take_babble_position(&mut self, header: &CommandHeader) -> bool {
        let start = header.walk.saturating_mul(self.steps_per_walk).saturating_add(header.first_step);
        if start < self.babble_position {
            self.counters.duplicate_commands += 1;
            agent_log!(
                WARN,
                "body",
                "refused a babbling batch at sample {start}: the walk is executed up to {}",
                self.babble_position
            );
            return false;
        }
        self.babble_position = start.saturating_add(header.count);
        true
    }

    fn publish_status(&self, rt: &mut Runtime, peers: &Peers, can_execute: bool, commands_waiting: bool) {
        let state_now = if self.link.incarnation == 0
            || (!can_execute && self.send_cursor == self.produced && !self.credit(self.produced))
        {
            state::WAITING
        } else {
            state::RUNNING
        };
        let c = &self.counters;
        rt.publish_status(
            if self.link.incarnation == 0 { state::READY } else { state_now },
            &[
                ("samples", c.samples),
                ("contacts", c.contacts),
                ("command_batches", c.command_batches),
                ("sample_batches", self.produced),
                ("samples_unacked", self.unacked_samples()),
                ("batches_created", c.batches_created),
                ("batches_unacked", self.produced.saturating_sub(self.link.next_expected)),
                ("stream_start", self.stream_start),
                ("mapper_next_expected", self.link.next_expected),
                ("mapper_durable", self.link.durable),
                ("retained_batches", self.retained.len() as u64),
                ("retained_contacts", self.retained_contacts as u64),
                ("replayed_batches", c.replayed_batches),
                ("refused_commands", c.refused_commands),
                ("foreign_commands", c.foreign_commands),
                ("malformed_commands", c.malformed_commands),
                ("command_gaps", c.command_gaps),
                ("duplicate_commands", c.duplicate_commands),
                ("babble_position", self.babble_position),
                ("world_changes", self.executor.world().version()),
                ("world_changes_scheduled", self.executor.world().scheduled_applied),
                ("world_changes_asked", self.executor.world().runtime_asked),
                ("world_changes_runtime", self.executor.world().runtime_applied),
                ("world_changes_refused", self.executor.world().refused),
                ("commands_waiting", commands_waiting as u64),
                ("refused_acks", c.refused_acks),
                ("failed_sends", c.failed_sends),
                ("given_up_batches", c.given_up_batches),
                ("mapper_restarts", c.mapper_restarts),
                ("refused_peers", peers.refused),
                ("idle_no_commands", c.idle_no_commands),
                ("idle_no_credit", c.idle_no_credit),
                ("babble_start_unix_ns", c.babble_start_unix_ns),
                ("babble_end_unix_ns", c.babble_end_unix_ns),
                ("peak_memory_kib", peak_memory_kib()),
            ],
            Duration::from_millis(100),
            false,
        );
    }

    /// The last status (stopping) and the log line of the stop.
    pub(super) fn shutdown(&self, rt: &mut Runtime, stop: Stop) {
        rt.publish_status(
            state::STOPPING,
            &[("samples", self.counters.samples), ("contacts", self.counters.contacts)],
            Duration::ZERO,
            true,
        );
        agent_log!(
            INFO,
            "body",
            "stopping ({}): {} samples, {} contacts, {} batches, {} unacked samples",
            match stop {
                Stop::Signal => "signal",
                Stop::ParentGone => "launcher gone",
                Stop::Done => "done",
            },
            self.counters.samples,
            self.counters.contacts,
            self.produced,
            self.unacked_samples()
        );
    }
}
