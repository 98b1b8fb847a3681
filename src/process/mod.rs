//! The agent as separate OS processes on iceoryx2: one module per process, each with a
//! `run(config, options)` that its thin binary calls.
//!
//! - [`body`] (`sm-body`): the world. Executes every motor command batch it receives and
//!   publishes sample batches (contacts + count) and, separately, truth.
//! - [`babble`]: motor babbling (Eq. 9), issued by the planner process in explore mode.
//! - [`plan_index`]: the planner's planning index (`plan::Index` tagged with its map version).
//! - [`mapper`] (`sm-mapper`): the online mapper behind a credit-controlled sample stream; the
//!   map-change feed, snapshots to late joiners, snapshots on disk, restart from them.
//! - [`planner`] (`sm-planner`): a copy of the map from the feed ([`replica`]), goals, Algorithm 2,
//!   plan execution through the body, results.
//! - [`collect`] (`sm-collect`): the evaluation side and report writer: progress line, the task
//!   (two farthest targets, chosen with truth), the run folder.
//! - [`tap`] (`sm-tap`) and [`goal`] (`sm-goal`): tools that attach to a running agent; [`mod@bench`]
//!   (`sm-bench`): the throughput and latency table; [`cli`]: the arguments all binaries share.
//!
//! Flow control (the mapper never misses a sample; nothing waits forever on a dead process):
//! every iceoryx2 service keeps safe overflow on, so no send ever blocks in iceoryx2; the two
//! streams that must be lossless are credited on top. The babbler/planner keeps at most
//! `flow::COMMAND_WINDOW` command batches unanswered by the body (answers are the sample batches,
//! which carry the command sequence they answer); the body publishes a sample batch only within
//! the credit of the mapper's latest `SampleAck` (`next_expected + window`), keeps every batch
//! that is not yet in a mapper snapshot on disk (`durable`) and replays from `next_expected` when
//! a restarted mapper reports an older position. Waits are short timed waits on a wake-up event
//! in a loop that also checks for SIGINT/SIGTERM, for the launcher's death and for the peer's
//! liveness, so a dead peer makes a process wait (visibly, state "waiting") but never hang.

pub mod babble;
pub mod bench;
pub mod body;
pub mod cli;
pub mod collect;
mod error;
pub mod goal;
pub mod mapper;
pub mod plan_index;
pub mod planner;
pub mod replica;
pub mod tap;

pub use error::AgentError;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::config::Config;
use crate::ipc::service::{self, names, qos, Agent, Role, Srv};
use crate::ipc::wire::{self, Envelope, Kind, Status};

/// Options every process shares.
#[derive(Debug, Clone)]
pub struct CommonOptions {
    /// The agent (iceoryx2 prefix `sm_NAME_`).
    pub agent: String,
    /// iceoryx2 configuration file (default: `config/iceoryx2.toml`).
    pub iceoryx_config: Option<PathBuf>,
    /// Exit when the launching process dies (run.sh, tests).
    pub exit_with_parent: bool,
    /// Where the scenario came from, for messages.
    pub config_source: String,
}

impl Default for CommonOptions {
    fn default() -> Self {
        CommonOptions {
            agent: "default".into(),
            iceoryx_config: None,
            exit_with_parent: false,
            config_source: "(defaults)".into(),
        }
    }
}

/// Why a process loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// SIGINT or SIGTERM.
    Signal,
    /// The launching process died.
    ParentGone,
    /// The process's work is done.
    Done,
}

/// Log levels of [`agent_log!`](crate::agent_log): SM_LOG=error|warn|info|debug (default info).
pub fn log_level() -> u8 {
    static LEVEL: std::sync::OnceLock<u8> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| match std::env::var("SM_LOG").as_deref() {
        Ok("error") => 0,
        Ok("warn") => 1,
        Ok("debug") => 3,
        _ => 2,
    })
}

/// Prints to stdout, ignoring a closed pipe (`sm-tap watch samples | head` must not panic).
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout(), $($arg)*);
    }};
}

/// `log!(level, role, ...)`: one line on stderr, with the role and the time since start.
#[macro_export]
macro_rules! agent_log {
    ($level:expr, $role:expr, $($arg:tt)*) => {
        if $crate::process::log_level() >= $level {
            eprintln!("[{} {:>9.3}s] {}", $role, $crate::process::uptime_secs(), format_args!($($arg)*));
        }
    };
}
pub const ERROR: u8 = 0;
pub const WARN: u8 = 1;
pub const INFO: u8 = 2;
pub const DEBUG: u8 = 3;

/// Seconds since this process started (for log lines).
pub fn uptime_secs() -> f64 {
    static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    START.get_or_init(Instant::now).elapsed().as_secs_f64()
}

/// iceoryx2's own log output: errors only unless IOX2_LOG_LEVEL says otherwise.
pub fn quiet_iceoryx() {
    iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Error);
}

/// Peak resident memory of this process, KiB (Linux; 0 elsewhere).
pub fn peak_memory_kib() -> u64 {
    (crate::report::peak_memory_mib() * 1024.0) as u64
}

/// Watches the launching process: `gone()` once this process has been re-parented.
#[derive(Debug, Clone, Copy)]
pub struct ParentWatch {
    parent: Option<u32>,
}

impl ParentWatch {
    pub fn new(enabled: bool) -> ParentWatch {
        ParentWatch { parent: enabled.then(std::os::unix::process::parent_id) }
    }
    pub fn gone(&self) -> bool {
        self.parent.is_some_and(|p| std::os::unix::process::parent_id() != p)
    }
}

/// What every process holds: its node, its wake-up inbox, its status publisher, its identity.
pub struct Runtime {
    pub role: Role,
    pub agent: Agent,
    pub node: Node<Srv>,
    pub inbox: Listener<Srv>,
    pub fingerprint: u64,
    pub incarnation: u64,
    pub started_unix_ns: u64,
    status: Publisher<Srv, Status, ()>,
    status_sequence: u64,
    last_status: Option<Instant>,
    parent: ParentWatch,
    /// Time spent asleep waiting for peers, and how often (for the status: a busy pipeline
    /// stage that sleeps a lot is starved by a peer).
    pub slept_ns: std::cell::Cell<u64>,
    pub sleeps: std::cell::Cell<u64>,
}

/// The status services of the other roles, read to check scenarios and follow peers.
pub struct Peers {
    subscribers: Vec<(Role, Subscriber<Srv, Status, ()>)>,
    pub latest: Vec<(Role, Option<(Status, Instant)>)>,
    pub refused: u64,
    warned: Vec<u64>,
}

impl Runtime {
    /// Opens the node `sm-<role>`, its inbox and status publisher.
    pub fn start(role: Role, config: &Config, common: &CommonOptions) -> Result<Runtime, AgentError> {
        quiet_iceoryx();
        uptime_secs();
        let agent = Agent::new(&common.agent, common.iceoryx_config.as_deref())?;
        let node = agent.node(&format!("sm-{}", role.name()))?;
        let inbox = service::inbox(&node, role)?;
        let name = names::status(role);
        let factory = service::open_single::<Status>(&node, &name, qos::STATUS)?;
        let status = service::single_publisher(&factory, &name)?;
        Ok(Runtime {
            role,
            agent,
            node,
            inbox,
            fingerprint: config.fingerprint(),
            incarnation: wire::new_incarnation(),
            started_unix_ns: wire::now_unix_ns(),
            status,
            status_sequence: 0,
            last_status: None,
            parent: ParentWatch::new(common.exit_with_parent),
            slept_ns: std::cell::Cell::new(0),
            sleeps: std::cell::Cell::new(0),
        })
    }

    pub fn envelope(&self, kind: Kind, sequence: u64) -> Envelope {
        Envelope::new(kind, self.fingerprint, self.incarnation, sequence)
    }

    /// A reason to stop: a termination signal or the launcher's death.
    pub fn should_stop(&self) -> Option<Stop> {
        if self.node.wait(Duration::ZERO).is_err() {
            return Some(Stop::Signal);
        }
        if self.parent.gone() {
            return Some(Stop::ParentGone);
        }
        None
    }

    /// Sleeps until woken by a peer or `timeout` passes; consumes the pending wake-ups.
    pub fn sleep(&self, timeout: Duration) {
        let t = Instant::now();
        let _ = self.inbox.timed_wait(|_| {}, timeout);
        self.slept_ns.set(self.slept_ns.get() + t.elapsed().as_nanos() as u64);
        self.sleeps.set(self.sleeps.get() + 1);
    }

    /// Consumes pending wake-ups without sleeping.
    pub fn drain_inbox(&self) {
        let _ = self.inbox.try_wait(|_| {});
    }

    /// Publishes the status if `every` has passed since the last one (or `force`).
    pub fn publish_status(&mut self, state: u32, counters: &[(&str, u64)], every: Duration, force: bool) {
        if !force && self.last_status.is_some_and(|t| t.elapsed() < every) {
            return;
        }
        let mut s = Status {
            envelope: self.envelope(Kind::Status, self.status_sequence),
            pid: std::process::id(),
            state,
            started_unix_ns: self.started_unix_ns,
            ..Default::default()
        };
        let mut all: Vec<(&str, u64)> = counters.to_vec();
        all.push(("slept_ns", self.slept_ns.get()));
        all.push(("sleeps", self.sleeps.get()));
        s.set_counters(&all);
        self.status_sequence += 1;
        let _ = self.status.send_copy(s);
        self.last_status = Some(Instant::now());
    }

    /// Follows the status of `roles`.
    pub fn peers(&self, roles: &[Role]) -> Result<Peers, AgentError> {
        let mut subscribers = Vec::new();
        for &r in roles {
            let name = names::status(r);
            let factory = service::open_single::<Status>(&self.node, &name, qos::STATUS)?;
            subscribers.push((r, service::subscriber(&factory, &name, qos::STATUS)?));
        }
        Ok(Peers { latest: roles.iter().map(|r| (*r, None)).collect(), subscribers, refused: 0, warned: Vec::new() })
    }

    /// Refuses to run next to a process of another scenario, or next to a live process of the
    /// same role: waits up to `wait` for the peers' statuses (history 1, refreshed every 100 ms).
    pub fn check_peers(&self, peers: &mut Peers, common: &CommonOptions, wait: Duration) -> Result<(), AgentError> {
        let until = Instant::now() + wait;
        loop {
            if let Some((role, found)) = peers.poll_mismatch(self.fingerprint) {
                return Err(AgentError::ScenarioMismatch {
                    agent: self.agent.name.clone(),
                    role: role.name(),
                    found,
                    expected: self.fingerprint,
                    config: common.config_source.clone(),
                });
            }
            if Instant::now() >= until {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Refuses to start a second process of this role in the same agent.
    pub fn check_single(&self) -> Result<(), AgentError> {
        let name = format!("sm-{}", self.role.name());
        let me = std::process::id();
        if let Ok(nodes) = service::list_nodes(&self.agent) {
            if let Some(other) =
                nodes.iter().find(|n| n.alive && n.name == name && n.pid.is_some_and(|p| p as u32 != me))
            {
                return Err(AgentError::AlreadyRunning {
                    agent: self.agent.name.clone(),
                    role: self.role.name(),
                    pid: other.pid.unwrap_or(0) as u32,
                });
            }
        }
        Ok(())
    }
}

impl Peers {
    /// Reads new statuses; returns the first peer of another scenario (logged once per peer).
    pub fn poll_mismatch(&mut self, fingerprint: u64) -> Option<(Role, u64)> {
        let mut mismatch = None;
        for (i, (role, sub)) in self.subscribers.iter().enumerate() {
            while let Ok(Some(sample)) = sub.receive() {
                let s = *sample.payload();
                if s.envelope.protocol != wire::PROTOCOL_VERSION || s.envelope.kind != Kind::Status as u32 {
                    self.refused += 1;
                    continue;
                }
                if s.envelope.fingerprint != fingerprint {
                    self.refused += 1;
                    if !self.warned.contains(&s.envelope.incarnation) {
                        self.warned.push(s.envelope.incarnation);
                        mismatch = Some((*role, s.envelope.fingerprint));
                    }
                    continue;
                }
                self.latest[i].1 = Some((s, Instant::now()));
            }
        }
        mismatch
    }

    /// The latest status of `role` no older than `max_age`.
    pub fn get(&self, role: Role, max_age: Duration) -> Option<&Status> {
        self.latest
            .iter()
            .find(|(r, _)| *r == role)
            .and_then(|(_, s)| s.as_ref())
            .filter(|(_, t)| t.elapsed() <= max_age)
            .map(|(s, _)| s)
    }

    pub fn get_any(&self, role: Role) -> Option<&Status> {
        self.latest.iter().find(|(r, _)| *r == role).and_then(|(_, s)| s.as_ref()).map(|(s, _)| s)
    }
}

/// Per-sender sequence tracking: counts gaps (lost messages) and duplicates of one stream.
#[derive(Debug, Clone, Default)]
pub struct SequenceTracker {
    incarnation: u64,
    next: Option<u64>,
    pub received: u64,
    pub gaps: u64,
    pub duplicates: u64,
    pub restarts: u64,
}

/// What a tracker saw of one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seen {
    InOrder,
    /// `missing` messages before this one never arrived.
    AfterGap {
        missing: u64,
    },
    Duplicate,
    /// The first message of a new sender incarnation.
    NewSender,
}

impl SequenceTracker {
    pub fn see(&mut self, envelope: &Envelope) -> Seen {
        self.received += 1;
        if self.next.is_none() || envelope.incarnation != self.incarnation {
            if self.next.is_some() {
                self.restarts += 1;
            }
            self.incarnation = envelope.incarnation;
            self.next = Some(envelope.sequence + 1);
            return Seen::NewSender;
        }
        let next = self.next.unwrap_or(0);
        if envelope.sequence == next {
            self.next = Some(next + 1);
            Seen::InOrder
        } else if envelope.sequence > next {
            let missing = envelope.sequence - next;
            self.gaps += missing;
            self.next = Some(envelope.sequence + 1);
            Seen::AfterGap { missing }
        } else {
            self.duplicates += 1;
            Seen::Duplicate
        }
    }

    pub fn incarnation(&self) -> u64 {
        self.incarnation
    }
}

/// A streaming latency record (ns): exact percentiles over a bounded reservoir.
#[derive(Debug, Clone, Default)]
pub struct Latencies {
    values: Vec<u64>,
    seen: u64,
}

impl Latencies {
    const KEEP: usize = 1 << 16;

    pub fn add(&mut self, ns: u64) {
        self.seen += 1;
        if self.values.len() < Self::KEEP {
            self.values.push(ns);
        } else {
            // Deterministic reservoir (SplitMix64 of the count).
            let r =
                (crate::rng::splitmix64_mix(self.seen.wrapping_mul(crate::rng::SPLITMIX_GAMMA)) % self.seen) as usize;
            if r < Self::KEEP {
                self.values[r] = ns;
            }
        }
    }

    /// The q-quantile (0..=1) in ns, or 0 without data.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.values.is_empty() {
            return 0;
        }
        let mut v = self.values.clone();
        v.sort_unstable();
        v[((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
    }

    pub fn count(&self) -> u64 {
        self.seen
    }

    pub fn clear(&mut self) {
        self.values.clear();
        self.seen = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequences_count_gaps_duplicates_and_restarts() {
        let mut t = SequenceTracker::default();
        let e = |inc, seq| Envelope { incarnation: inc, sequence: seq, ..Default::default() };
        assert_eq!(t.see(&e(1, 0)), Seen::NewSender);
        assert_eq!(t.see(&e(1, 1)), Seen::InOrder);
        assert_eq!(t.see(&e(1, 4)), Seen::AfterGap { missing: 2 });
        assert_eq!(t.see(&e(1, 3)), Seen::Duplicate);
        assert_eq!(t.see(&e(2, 9)), Seen::NewSender);
        assert_eq!((t.gaps, t.duplicates, t.restarts), (2, 1, 1));
    }

    #[test]
    fn latency_quantiles() {
        let mut l = Latencies::default();
        for v in 1..=100 {
            l.add(v);
        }
        assert_eq!(l.quantile(0.5), 51);
        assert_eq!(l.quantile(0.99), 99);
        assert_eq!(Latencies::default().quantile(0.5), 0);
    }
}
