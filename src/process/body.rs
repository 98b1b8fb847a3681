//! `sm-body`: the world as a process. It executes every motor command batch it receives, in
//! order (forward kinematics + skin, `body::Body`), and publishes what the agent may know — one
//! sample batch per command batch: the contacts (motor configuration + sensation) and the count
//! of executed commands — and, on a separate service that only analysis reads, the truth
//! (fingertip positions of the contacts, or of every command of a planned move). It never
//! generates motion itself.
//!
//! Speed: babbling batches are consecutive small steps of a walk, so the body updates each
//! joint's sine and cosine incrementally (a rotation by the step, from short series), resyncs
//! exactly every 64 commands and whenever a step is large, and evaluates exactly (`Body::sense`)
//! every pose that might touch. Which commands touch, and their sensations, therefore do not
//! depend on the approximation: the contacts equal those of `explore::explore` for the same walk.
//!
//! Flow control (see `agent`): a sample batch is published only within the mapper's credit; every
//! batch is retained until the mapper reports it durable (in a snapshot on disk) and replayed to a
//! restarted mapper; without credit the body takes no new command, so the babbler stops too.

use std::collections::VecDeque;
use std::f64::consts::{PI, TAU};
use std::time::{Duration, Instant};

use crate::agent_log;
use crate::config::{Config, MAX_FIELDS};
use crate::ipc::service::{self, flow, names, qos, Role, Wakers};
use crate::ipc::wire::{
    self, state, CommandHeader, Kind, MotorCommand, Origin, SampleAck, SampleHeader, SampleRecord, TruthHeader,
    TruthRecord,
};
use crate::motor::{Motor, JOINTS};
use crate::process::startup;
use crate::process::{peak_memory_kib, AgentError, CommonOptions, Seen, SequenceTracker, Stop, DEBUG, INFO, WARN};
use crate::world::{Body, Trig};

/// Exact sin/cos recomputation period of the incremental update.
pub const RESYNC_COMMANDS: usize = 64;

/// Options of `sm-body`.
#[derive(Debug, Clone)]
pub struct BodyOptions {
    pub common: CommonOptions,
    /// The most contacts kept for replay (not yet durable at the mapper); past it the body waits.
    pub retain_contacts: usize,
}

impl Default for BodyOptions {
    fn default() -> Self {
        BodyOptions { common: CommonOptions::default(), retain_contacts: 1 << 20 }
    }
}

use crate::world::explore::{small_sin_cos, LARGE_STEP_RAD, NEAR_SKIN_MARGIN_MM};

/// What one command batch produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Executed {
    pub index: Vec<u32>,
    pub motor: Vec<[f32; JOINTS]>,
    /// `fields` values per contact.
    pub sensation: Vec<f32>,
    pub truth: Vec<TruthRecord>,
}

impl Executed {
    pub fn clear(&mut self) {
        self.index.clear();
        self.motor.clear();
        self.sensation.clear();
        self.truth.clear();
    }
    pub fn contacts(&self) -> usize {
        self.index.len()
    }
}

/// The body's kinematics and skin, executing command slices.
pub struct Executor {
    body: Body,
    fields: usize,
    axis_tip: Option<f64>,
    sensation: Vec<f32>,
}

impl Executor {
    pub fn new(config: &Config) -> Executor {
        let body = Body::new(config);
        let fields = body.fields();
        Executor { axis_tip: body.single_axis_tip_mm(), fields, body, sensation: vec![0.0; fields] }
    }

    pub fn fields(&self) -> usize {
        self.fields
    }

    fn truth_of(&self, index: u32, q: &Motor) -> TruthRecord {
        let tips = self.body.tips(q);
        let mut r = TruthRecord { index, tips: tips.count as u32, ..Default::default() };
        for (slot, tip) in r.tip_mm.iter_mut().zip(tips.tips()) {
            *slot = *tip;
        }
        r
    }

    /// Executes `commands` in order, appending the contacts to `out`, with their truth; with
    /// `truth_of_every_command`, the truth of every command instead (planned moves). A command with
    /// a non-finite angle is not executed (no contact, no truth); returns how many there were.
    pub fn execute(&mut self, commands: &[MotorCommand], truth_of_every_command: bool, out: &mut Executed) -> usize {
        let mut trig = Trig::default();
        let mut prev: Motor = [0.0; JOINTS];
        let mut refused = 0;
        let mut synced = false;
        for (k, c) in commands.iter().enumerate() {
            let q = c.q;
            if !q.iter().all(|v| v.is_finite()) {
                refused += 1;
                synced = false;
                continue;
            }
            let mut exact = !synced || k % RESYNC_COMMANDS == 0;
            if !exact {
                // The step of each joint, the short way round; a large one (or a wrap-around
                // whose difference is not within ±π of zero) is evaluated exactly.
                let mut d = [0.0; JOINTS];
                for p in 0..JOINTS {
                    let mut x = q[p] - prev[p];
                    if x > PI {
                        x -= TAU;
                    } else if x < -PI {
                        x += TAU;
                    }
                    d[p] = x;
                    exact |= x.abs() > LARGE_STEP_RAD;
                }
                if !exact {
                    for p in 0..JOINTS {
                        let (s, c) = small_sin_cos(d[p]);
                        let (c0, s0) = (trig.cos[p], trig.sin[p]);
                        trig.cos[p] = c0 * c - s0 * s;
                        trig.sin[p] = s0 * c + c0 * s;
                    }
                }
            }
            if exact {
                trig = Trig::of(&q);
                synced = true;
            }
            prev = q;
            let maybe = match self.axis_tip {
                Some(z_mm) => self.body.near_skin(&self.body.axis_point_in_base(&trig, z_mm), NEAR_SKIN_MARGIN_MM),
                None => {
                    let tips = self.body.tips_trig(&trig);
                    tips.tips().iter().all(|tip| self.body.near_skin(tip, NEAR_SKIN_MARGIN_MM))
                }
            };
            if maybe && self.body.sense(&q, &mut self.sensation) {
                out.index.push(k as u32);
                out.motor.push(q.map(|v| v as f32));
                out.sensation.extend_from_slice(&self.sensation);
                if !truth_of_every_command {
                    out.truth.push(self.truth_of(k as u32, &q));
                }
            }
            if truth_of_every_command {
                out.truth.push(self.truth_of(k as u32, &q));
            }
        }
        refused
    }
}

/// A sample batch kept for replay until the mapper reports it durable.
struct Retained {
    header: SampleHeader,
    index: Vec<u32>,
    motor: Vec<[f32; JOINTS]>,
    sensation: Vec<f32>,
}

/// What the body knows of the mapper's position in its sample stream.
#[derive(Debug, Clone, Copy, Default)]
struct MapperLink {
    /// 0: no mapper seen yet.
    incarnation: u64,
    next_expected: u64,
    durable: u64,
    window: u64,
    last_ack: Option<Instant>,
}

/// Counters of the body (its status and its report).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct BodyCounters {
    pub samples: u64,
    pub contacts: u64,
    pub command_batches: u64,
    pub sample_batches: u64,
    pub replayed_batches: u64,
    pub refused_commands: u64,
    /// Malformed batches, and single commands with a non-finite angle (not executed).
    pub malformed_commands: u64,
    pub command_gaps: u64,
    pub refused_acks: u64,
    pub failed_sends: u64,
    pub given_up_batches: u64,
    pub mapper_restarts: u64,
    /// Loop turns without work: no command waiting, or no credit from the mapper.
    pub idle_no_commands: u64,
    pub idle_no_credit: u64,
    /// Wall clock (ns since the epoch) of the first and the last babbling batch executed.
    pub babble_start_unix_ns: u64,
    pub babble_end_unix_ns: u64,
}

struct BodyState {
    executor: Executor,
    out: Executed,
    retained: VecDeque<Retained>,
    retained_contacts: usize,
    /// Next sample-batch sequence to assign.
    produced: u64,
    /// Next sample batch to publish (≤ produced; < produced while replaying or without credit).
    send_cursor: u64,
    /// Highest sequence ever published + 1 (below it, a publish is a replay).
    sent_high: u64,
    /// Nothing produced yet: adopt the mapper's position (continuity across body restarts).
    fresh: bool,
    link: MapperLink,
    commands: SequenceTracker,
    counters: BodyCounters,
    warned_incarnations: Vec<u64>,
    last_liveness_check: Option<Instant>,
    mapper_alive: bool,
}

impl BodyState {
    fn credit(&self, seq: u64) -> bool {
        self.link.incarnation != 0 && seq < self.link.next_expected.saturating_add(self.link.window)
    }

    /// Samples executed that the mapper has not confirmed receiving.
    fn unacked_samples(&self) -> u64 {
        self.retained
            .iter()
            .filter(|b| b.header.envelope.sequence >= self.link.next_expected)
            .map(|b| b.header.executed)
            .sum()
    }

    fn on_ack(&mut self, ack: &SampleAck, me: u64) {
        if ack.body_incarnation != 0 && ack.body_incarnation != me {
            // About another body's stream (a body that ran before this one): our position is ours.
            if ack.envelope.incarnation == self.link.incarnation {
                return;
            }
        }
        if ack.envelope.incarnation != self.link.incarnation {
            if self.link.incarnation != 0 {
                self.counters.mapper_restarts += 1;
            }
            let s = ack.next_expected;
            if self.fresh {
                self.produced = s;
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
                    self.send_cursor = oldest;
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

/// Runs `sm-body` until SIGINT/SIGTERM or the launcher's death.
pub fn run(config: &Config, options: &BodyOptions) -> Result<BodyCounters, AgentError> {
    let (mut rt, mut peers) = startup::join(Role::Body, config, &options.common)?;

    let node = &rt.node;
    let commands_factory = service::open_slices::<MotorCommand, CommandHeader>(node, names::COMMANDS, qos::COMMANDS)?;
    let commands = service::subscriber(&commands_factory, names::COMMANDS, qos::COMMANDS)?;
    let samples_factory = service::open_slices::<SampleRecord, SampleHeader>(node, names::SAMPLES, qos::SAMPLES)?;
    let samples = service::slice_publisher(&samples_factory, names::SAMPLES, 512, 2)?;
    let truth_factory = service::open_slices::<TruthRecord, TruthHeader>(node, names::TRUTH, qos::TRUTH)?;
    let truth = service::slice_publisher(&truth_factory, names::TRUTH, 512, 2)?;
    let ack_factory = service::open_single::<SampleAck>(node, names::SAMPLE_ACK, qos::SAMPLE_ACK)?;
    let acks = service::subscriber(&ack_factory, names::SAMPLE_ACK, qos::SAMPLE_ACK)?;
    let wake_readers = Wakers::new(node, &[Role::Mapper, Role::Planner])?;
    let wake_analysis = Wakers::new(node, &[Role::Collect])?;
    // Receive once: the subscriber is connected before anyone is told we are ready.
    let _ = commands.has_samples();

    let fields = config.fields();
    let mut st = BodyState {
        executor: Executor::new(config),
        out: Executed::default(),
        retained: VecDeque::new(),
        retained_contacts: 0,
        produced: 0,
        send_cursor: 0,
        sent_high: 0,
        fresh: true,
        link: MapperLink::default(),
        commands: SequenceTracker::default(),
        counters: BodyCounters::default(),
        warned_incarnations: Vec::new(),
        last_liveness_check: None,
        mapper_alive: false,
    };
    let me = rt.incarnation;
    startup::announce_ready(&rt, &format!("incarnation {me:016x}"));

    let stop = loop {
        if let Some(stop) = rt.should_stop() {
            break stop;
        }
        let mut busy = false;
        // Credits from the mapper.
        while let Ok(Some(sample)) = acks.receive() {
            let ack = *sample.payload();
            match ack.envelope.check(Kind::SampleAck, rt.fingerprint) {
                Ok(()) => st.on_ack(&ack, me),
                Err(e) => {
                    st.counters.refused_acks += 1;
                    if !st.warned_incarnations.contains(&ack.envelope.incarnation) {
                        st.warned_incarnations.push(ack.envelope.incarnation);
                        agent_log!(WARN, "body", "refused a mapper credit: {e}");
                    }
                }
            }
        }
        // Publish (or replay) what the credit allows.
        while st.send_cursor < st.produced && st.credit(st.send_cursor) {
            let Some(front) = st.retained.front() else { break };
            let offset = (st.send_cursor - front.header.envelope.sequence) as usize;
            let Some(b) = st.retained.get(offset) else { break };
            if publish_samples(&samples, b, fields) {
                if st.send_cursor < st.sent_high {
                    st.counters.replayed_batches += 1;
                }
                st.send_cursor += 1;
                st.sent_high = st.sent_high.max(st.send_cursor);
                busy = true;
            } else {
                st.counters.failed_sends += 1;
                break;
            }
        }
        if busy {
            wake_readers.notify();
        }
        // Execute the next command batch if its samples can go out.
        let can_execute =
            st.send_cursor == st.produced && st.credit(st.produced) && st.retained_contacts < options.retain_contacts;
        if !can_execute {
            st.counters.idle_no_credit += 1;
        }
        if can_execute {
            match commands.receive() {
                Ok(Some(sample)) => {
                    busy = true;
                    let header = *sample.user_header();
                    let payload = sample.payload();
                    if let Err(e) = header.envelope.check(Kind::Commands, rt.fingerprint) {
                        st.counters.refused_commands += 1;
                        if !st.warned_incarnations.contains(&header.envelope.incarnation) {
                            st.warned_incarnations.push(header.envelope.incarnation);
                            agent_log!(WARN, "body", "refused a command batch: {e}");
                        }
                    } else if header.count != payload.len() as u64 || Origin::from_u32(header.origin).is_none() {
                        st.counters.malformed_commands += 1;
                        agent_log!(
                            WARN,
                            "body",
                            "refused a malformed command batch (count {} for {} commands, origin {})",
                            header.count,
                            payload.len(),
                            header.origin
                        );
                    } else {
                        if let Seen::AfterGap { missing } = st.commands.see(&header.envelope) {
                            st.counters.command_gaps += missing;
                            agent_log!(WARN, "body", "{missing} command batches never arrived");
                        }
                        let planned = header.origin == Origin::Plan as u32;
                        st.out.clear();
                        let refused = st.executor.execute(payload, planned, &mut st.out);
                        if refused > 0 {
                            st.counters.malformed_commands += refused as u64;
                            agent_log!(WARN, "body", "{refused} commands with a non-finite angle not executed");
                        }
                        let seq = st.produced;
                        let sample_header = SampleHeader {
                            envelope: rt.envelope(Kind::Samples, seq),
                            command_incarnation: header.envelope.incarnation,
                            command_sequence: header.envelope.sequence,
                            origin: header.origin,
                            fields: fields as u32,
                            request_id: header.request_id,
                            walk: header.walk,
                            first_step: header.first_step,
                            executed: payload.len() as u64,
                            contacts: st.out.contacts() as u64,
                            command_sent_unix_ns: header.envelope.sent_unix_ns,
                        };
                        drop(sample);
                        let truth_header = TruthHeader {
                            envelope: rt.envelope(Kind::Truth, seq),
                            command_sequence: sample_header.command_sequence,
                            origin: sample_header.origin,
                            tips: config.fingertips.count() as u32,
                            request_id: sample_header.request_id,
                            first_step: sample_header.first_step,
                            executed: sample_header.executed,
                        };
                        if !service::send_slice(&truth, truth_header, &st.out.truth) {
                            st.counters.failed_sends += 1;
                        }
                        if !planned {
                            let now = wire::now_unix_ns();
                            if st.counters.babble_start_unix_ns == 0 {
                                st.counters.babble_start_unix_ns = now;
                            }
                            st.counters.babble_end_unix_ns = now;
                        }
                        st.counters.samples += sample_header.executed;
                        st.counters.contacts += sample_header.contacts;
                        st.counters.command_batches += 1;
                        let b = Retained {
                            header: sample_header,
                            index: std::mem::take(&mut st.out.index),
                            motor: std::mem::take(&mut st.out.motor),
                            sensation: std::mem::take(&mut st.out.sensation),
                        };
                        st.retained_contacts += b.index.len();
                        st.produced += 1;
                        st.fresh = false;
                        if publish_samples(&samples, &b, fields) {
                            st.send_cursor += 1;
                            st.sent_high = st.sent_high.max(st.send_cursor);
                            st.counters.sample_batches += 1;
                        } else {
                            st.counters.failed_sends += 1;
                        }
                        st.retained.push_back(b);
                        wake_readers.notify();
                        wake_analysis.notify();
                    }
                }
                Ok(None) => st.counters.idle_no_commands += 1,
                Err(e) => agent_log!(WARN, "body", "receiving commands: {e:?}"),
            }
        }
        // Is the mapper there? (Only looked at when its credits stopped.)
        let waiting = !can_execute && st.send_cursor == st.produced;
        if waiting
            && st.link.last_ack.is_none_or(|t| t.elapsed() > Duration::from_secs(1))
            && st.last_liveness_check.is_none_or(|t| t.elapsed() > Duration::from_secs(1))
        {
            st.last_liveness_check = Some(Instant::now());
            let alive = service::alive_node(&rt.agent, "sm-mapper", std::process::id());
            if alive != st.mapper_alive || st.link.incarnation == 0 {
                agent_log!(
                    DEBUG,
                    "body",
                    "mapper {}",
                    if alive { "alive, no credit yet" } else { "not running: waiting for one" }
                );
            }
            if !alive && st.mapper_alive {
                agent_log!(
                    WARN,
                    "body",
                    "the mapper is gone: holding {} retained batches, waiting for a mapper",
                    st.retained.len()
                );
            }
            st.mapper_alive = alive;
            // A fresh mapper will announce its position; treat the old one as gone.
            if !alive {
                st.link.window = 0;
            }
        }
        peers.poll_mismatch(rt.fingerprint);
        let state_now =
            if st.link.incarnation == 0 || (!can_execute && st.send_cursor == st.produced && !st.credit(st.produced)) {
                state::WAITING
            } else {
                state::RUNNING
            };
        let c = &st.counters;
        rt.publish_status(
            if st.link.incarnation == 0 { state::READY } else { state_now },
            &[
                ("samples", c.samples),
                ("contacts", c.contacts),
                ("command_batches", c.command_batches),
                ("sample_batches", st.produced),
                ("samples_unacked", st.unacked_samples()),
                ("mapper_next_expected", st.link.next_expected),
                ("mapper_durable", st.link.durable),
                ("retained_batches", st.retained.len() as u64),
                ("retained_contacts", st.retained_contacts as u64),
                ("replayed_batches", c.replayed_batches),
                ("refused_commands", c.refused_commands),
                ("malformed_commands", c.malformed_commands),
                ("command_gaps", c.command_gaps),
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
        if !busy {
            rt.sleep(Duration::from_millis(20));
        }
    };
    rt.publish_status(
        state::STOPPING,
        &[("samples", st.counters.samples), ("contacts", st.counters.contacts)],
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
        st.counters.samples,
        st.counters.contacts,
        st.produced,
        st.unacked_samples()
    );
    Ok(st.counters)
}

fn publish_samples(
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::babble::Walk;
    use crate::world::explore;
    use std::sync::atomic::AtomicU64;

    #[test]
    fn series_match_sin_cos() {
        for i in -100..=100 {
            let mu = i as f64 * 0.005;
            let (s, c) = small_sin_cos(mu);
            assert!((s - mu.sin()).abs() < 1e-10 && (c - mu.cos()).abs() < 1e-10, "{mu}");
        }
    }

    /// Executing the walks as command batches gives exactly the in-process exploration's contacts.
    #[test]
    fn batches_of_a_walk_give_the_exploration_contacts() {
        let mut config = Config::default();
        config.explore.walks = 3;
        config.explore.steps = 100_000;
        let reference = explore(&Body::new(&config), 5, &config.explore, 2, &AtomicU64::new(0));
        let mut ex = Executor::new(&config);
        let mut got = crate::contacts::Contacts::new(config.fields());
        for w in 0..3 {
            let commands: Vec<MotorCommand> = Walk::new(5, w, &config.explore).map(|q| MotorCommand { q }).collect();
            for (b, chunk) in commands.chunks(7_000).enumerate() {
                let mut out = Executed::default();
                ex.execute(chunk, false, &mut out);
                assert_eq!(out.truth.len(), out.contacts());
                for k in 0..out.contacts() {
                    let step = (b * 7_000) as u64 + out.index[k] as u64;
                    got.push(
                        out.motor[k],
                        &out.sensation[k * config.fields()..(k + 1) * config.fields()],
                        w * config.explore.steps + step,
                    );
                }
            }
        }
        assert!(reference.len() > 1000);
        assert_eq!(got, reference);
    }

    #[test]
    fn non_finite_commands_are_not_executed() {
        let config = Config::default();
        let mut ex = Executor::new(&config);
        let mut commands: Vec<MotorCommand> = (0..5).map(|i| MotorCommand { q: [i as f64 * 0.01; 6] }).collect();
        commands[2].q[3] = f64::NAN;
        commands[4].q[0] = f64::INFINITY;
        let mut out = Executed::default();
        assert_eq!(ex.execute(&commands, true, &mut out), 2);
        assert_eq!(out.truth.iter().map(|t| t.index).collect::<Vec<_>>(), vec![0, 1, 3]);
    }

    #[test]
    fn planned_batches_carry_the_truth_of_every_command() {
        let config = Config::default();
        let mut ex = Executor::new(&config);
        let commands: Vec<MotorCommand> =
            (0..10).map(|i| MotorCommand { q: [i as f64 * 0.3 - 1.5, 0.5, -0.3, 3.0, -2.0, 1.0] }).collect();
        let mut out = Executed::default();
        ex.execute(&commands, true, &mut out);
        assert_eq!(out.truth.len(), 10);
        let body = Body::new(&config);
        for (k, t) in out.truth.iter().enumerate() {
            assert_eq!(t.tip_mm[0], body.tips(&commands[k].q).tip_in_base[0]);
        }
    }
}
