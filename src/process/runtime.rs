//! What every role's process holds while it runs ([`Runtime`]: node, wake-up inbox, status
//! publisher, identity, stop conditions) and how it follows the other roles ([`Peers`]: their
//! statuses, the check that they run the same scenario).

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::config::Config;
use crate::ipc::service::{self, names, qos, Agent, Role, Srv};
use crate::ipc::wire::{self, Envelope, Kind, Status};
use crate::process::{quiet_iceoryx, uptime_secs, AgentError, CommonOptions, Stop};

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
        let status = service::single_publisher(&node, &factory, &name)?;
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
            subscribers.push((r, service::subscriber(&self.node, &factory, &name, qos::STATUS)?));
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
