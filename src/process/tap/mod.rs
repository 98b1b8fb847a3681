//! `sm-tap`: attaches to a running agent without disturbing it. It lists the agent's services and
//! nodes, prints every process's status, and watches one service: messages, records and bytes per
//! second, sequence gaps, and the latest header and first record. It only ever opens existing
//! services and subscribes; all services keep safe overflow on, so a tap that falls behind loses
//! its own oldest samples (reported as gaps) and never slows the agent.
//!
//! `hz` measures every service at once (messages, records and bytes per second, the latency from
//! the publisher's timestamp, messages missed) and `echo` prints one service's messages decoded,
//! a JSON object a line. It also holds the launcher's helpers: waiting for the processes' ready
//! handshake, and removing what crashed runs left behind (`sweep`: every dead agent).

use std::time::{Duration, Instant};

use crate::ipc::qos::{attach, Port};
use crate::ipc::service::{self, names, Agent, IpcError, Role, Srv};
use crate::ipc::wire::*;
use crate::process::{quiet_iceoryx, AgentError};

mod echo;
mod hz;
mod sweep;
mod watch;

pub use echo::{echo, EchoLimits};
pub use hz::{format_rows, hz, services, HzRow, Meter};
pub use sweep::{launch_lock_held, lock_dir, sweep, sweep_one, Swept};
pub use watch::{watch, WATCHABLE};

/// A listing of the agent: services then nodes.
pub fn list(agent: &Agent) -> Result<String, AgentError> {
    let mut out = String::new();
    let services = service::list_services(agent)?;
    out.push_str(&format!("agent {} (iceoryx2 prefix {}): {} services\n", agent.name, agent.prefix(), services.len()));
    for s in &services {
        if s.pattern.starts_with("PublishSubscribe") {
            out.push_str(&format!(
                "  {:<22} publish-subscribe  payload {:<18} header {:<20} nodes {}\n",
                s.name, s.payload, s.header, s.nodes
            ));
        } else {
            out.push_str(&format!("  {:<22} {:<18} nodes {}\n", s.name, s.pattern.to_lowercase(), s.nodes));
        }
    }
    let nodes = service::list_nodes(agent)?;
    out.push_str(&format!("{} nodes\n", nodes.len()));
    for n in &nodes {
        out.push_str(&format!(
            "  {:<14} pid {:<8} {}\n",
            n.name,
            n.pid.map_or("?".to_string(), |p| p.to_string()),
            if n.alive { "alive" } else { "dead" }
        ));
    }
    Ok(out)
}

/// The latest status of each role that publishes one (waits up to `wait` for them).
pub fn statuses(agent: &Agent, wait: Duration) -> Result<Vec<(Role, Status)>, AgentError> {
    quiet_iceoryx();
    let node = agent.node("sm-tap")?;
    let mut subs = Vec::new();
    for r in Role::ALL {
        if let Ok(f) = service::open_existing_single::<Status>(&node, &names::status(r)) {
            subs.push((r, status_subscriber(&node, &f, r)?));
        }
    }
    let mut latest: Vec<(Role, Status)> = Vec::new();
    let until = Instant::now() + wait;
    while Instant::now() < until && latest.len() < subs.len() {
        for (r, s) in &subs {
            while let Ok(Some(sample)) = s.receive() {
                let st = *sample.payload();
                latest.retain(|(x, _)| x != r);
                latest.push((*r, st));
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    latest.sort_by_key(|(r, _)| Role::ALL.iter().position(|x| x == r));
    Ok(latest)
}

/// Prints the statuses.
pub fn format_statuses(list: &[(Role, Status)]) -> String {
    let mut out = String::new();
    for (r, s) in list {
        out.push_str(&format!(
            "{} (pid {}, scenario {:016x}, {}):\n",
            r.name(),
            s.pid,
            s.envelope.fingerprint,
            state::name(s.state)
        ));
        for (k, v) in s.counters() {
            out.push_str(&format!("    {k:<24} {v}\n"));
        }
    }
    out
}

type StatusSubscriber = iceoryx2::port::subscriber::Subscriber<Srv, Status, ()>;

/// A subscriber to `role`'s status with its last message, within the outsiders' places.
fn status_subscriber(
    node: &iceoryx2::node::Node<Srv>,
    factory: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<Srv, Status, ()>,
    role: Role,
) -> Result<StatusSubscriber, IpcError> {
    let name = names::status(role);
    attach(node, factory, &name, Port::Subscriber, || {
        factory.subscriber_builder().history_request(1).create().map_err(|e| IpcError::Port {
            name: name.clone(),
            port: "subscriber",
            detail: e.to_string(),
        })
    })
}

/// Waits until every role in `roles` reports a state past "starting" (the ready handshake).
pub fn wait_ready(agent: &Agent, roles: &[Role], timeout: Duration) -> Result<(), AgentError> {
    quiet_iceoryx();
    let node = agent.node("sm-tap")?;
    let until = Instant::now() + timeout;
    let mut subs: Vec<(Role, Option<StatusSubscriber>)> = roles.iter().map(|r| (*r, None)).collect();
    let mut ready = vec![false; roles.len()];
    while Instant::now() < until {
        for (i, (r, sub)) in subs.iter_mut().enumerate() {
            if sub.is_none() {
                if let Ok(f) = service::open_existing_single::<Status>(&node, &names::status(*r)) {
                    // A place refused is an answer; a service not there yet is not.
                    match status_subscriber(&node, &f, *r) {
                        Ok(s) => *sub = Some(s),
                        Err(e @ IpcError::NoPlace { .. }) => return Err(e.into()),
                        Err(_) => {}
                    }
                }
            }
            if let Some(s) = sub {
                while let Ok(Some(sample)) = s.receive() {
                    let st = sample.payload().state;
                    ready[i] = st != state::STARTING && st != state::STOPPING;
                }
            }
        }
        if ready.iter().all(|&r| r) {
            return Ok(());
        }
        if node.wait(Duration::from_millis(20)).is_err() {
            return Err(AgentError::Interrupted);
        }
    }
    let missing: Vec<&str> = roles.iter().zip(&ready).filter(|(_, r)| !**r).map(|(r, _)| r.name()).collect();
    Err(AgentError::NotReady { timeout, missing: missing.join(", ") })
}
