//! Naming and opening the agent's services: one iceoryx2 prefix per agent, one place that fixes
//! each service's payload and QoS.
//!
//! Isolation: every process of agent `NAME` uses an iceoryx2 configuration whose `global.prefix`
//! is `sm_NAME_` (set here over the file `config/iceoryx2.toml`), so two agents, or parallel
//! tests, never see each other's nodes, services or shared memory. Service names are the same in
//! every agent (`sm/body/samples`, ...).
//!
//! QoS: every service is opened with [`open_or_create`](iceoryx2) and the same explicit settings,
//! whichever process comes first. All publish-subscribe services keep iceoryx2's safe overflow ON:
//! a publisher never blocks in iceoryx2, whoever subscribes. The streams that must not lose
//! anything (commands to the body, samples to the mapper) are made lossless by credits on top
//! (`agent` module docs): a sender never has more batches outstanding than the receiver's buffer
//! holds, so the receiver's queue cannot overflow, while an analysis subscriber that falls behind
//! only loses its own oldest samples, detects the gap by sequence number and reports it.

use std::path::{Path, PathBuf};

use iceoryx2::config::Config as IoxConfig;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

/// The iceoryx2 service flavour of every process (inter-process, single-threaded ports).
pub type Srv = ipc::Service;

/// Why a service or a port could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("agent name {0:?}: use 1 to 40 characters of [A-Za-z0-9-]")]
    BadAgentName(String),
    #[error("{path}: iceoryx2 configuration: {detail}")]
    Config { path: PathBuf, detail: String },
    #[error("iceoryx2 node {name}: {detail}")]
    Node { name: String, detail: String },
    #[error("service {name}: {detail} (a service of another build or with other settings may be running under this agent name; stop it, or use another --agent)")]
    Service { name: String, detail: String },
    #[error("service {name}: cannot create a {port}: {detail}")]
    Port { name: String, port: &'static str, detail: String },
    #[error("service {name}: {detail}")]
    Io { name: String, detail: String },
    #[error("service {name}: no {port} place left for a tool: its {outside} places for processes other than the agent's own are taken ({own} more are kept for the agent's own processes)")]
    NoPlace { name: String, port: &'static str, outside: usize, own: usize },
}

/// Process roles; each has a status service and a wake-up event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Body,
    Mapper,
    Planner,
    Collect,
}

impl Role {
    pub const ALL: [Role; 4] = [Role::Body, Role::Mapper, Role::Planner, Role::Collect];

    pub fn name(&self) -> &'static str {
        match self {
            Role::Body => "body",
            Role::Mapper => "mapper",
            Role::Planner => "planner",
            Role::Collect => "collect",
        }
    }

    pub fn parse(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.name() == name)
    }
}

/// Service names (the same under every agent prefix).
pub mod names {
    pub const COMMANDS: &str = "sm/motor/commands";
    pub const SAMPLES: &str = "sm/body/samples";
    pub const TRUTH: &str = "sm/body/truth";
    pub const SAMPLE_ACK: &str = "sm/mapper/ack";
    pub const MAP_CHANGES: &str = "sm/map/changes";
    pub const SNAPSHOT_REQUESTS: &str = "sm/map/requests";
    pub const SNAPSHOT: &str = "sm/map/snapshot";
    pub const GOALS: &str = "sm/plan/goals";
    pub const PLAN_RESULTS: &str = "sm/plan/results";
    pub const WORLD_CHANGES: &str = "sm/body/world-changes";

    pub fn status(role: super::Role) -> String {
        format!("sm/status/{}", role.name())
    }
    pub fn wake(role: super::Role) -> String {
        format!("sm/wake/{}", role.name())
    }
}

/// Flow-control constants shared by both ends of a credited stream.
pub mod flow {
    /// Command batches the babbler/planner may have outstanding at the body.
    pub const COMMAND_WINDOW: u64 = 16;
    /// Sample batches the body may have outstanding at the mapper.
    pub const SAMPLE_WINDOW: u64 = 32;
    /// Snapshot parts a requester asks for at once.
    pub const SNAPSHOT_WINDOW: u32 = 8;
    /// Records per snapshot part and the most per map-change batch.
    pub const MAP_RECORDS_PER_BATCH: usize = 4096;
}

pub use super::qos::{self, Qos};
use super::qos::{attach, Port};

/// Everything a process needs to join agent `name`.
#[derive(Debug, Clone)]
pub struct Agent {
    pub name: String,
    pub iceoryx: IoxConfig,
}

/// The iceoryx2 configuration file used when none is given: `config/iceoryx2.toml` relative to the
/// working directory (where iceoryx2 itself looks first), or `SM_ICEORYX_CONFIG`.
pub fn default_iceoryx_config_path() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("SM_ICEORYX_CONFIG") {
        return Some(PathBuf::from(p));
    }
    let local = PathBuf::from("config/iceoryx2.toml");
    local.exists().then_some(local)
}

/// Is `name` usable as an agent name (it becomes part of file names; no `_`, which separates the
/// prefix from iceoryx2's own names)?
pub fn valid_agent_name(name: &str) -> bool {
    !name.is_empty() && name.len() <= 40 && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-')
}

/// Opens an existing publish-subscribe service of slices, never creating one (analysis tools).
pub fn open_existing_slices<T, H>(node: &Node<Srv>, name: &str) -> Result<PortFactory<Srv, [T], H>, IpcError>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
    H: std::fmt::Debug + ZeroCopySend + 'static,
{
    let service_name =
        ServiceName::new(name).map_err(|e| IpcError::Service { name: name.into(), detail: format!("{e:?}") })?;
    node.service_builder(&service_name)
        .publish_subscribe::<[T]>()
        .user_header::<H>()
        .open()
        .map_err(|e| IpcError::Service { name: name.into(), detail: format!("{e:?}") })
}

/// Opens an existing publish-subscribe service of single messages, never creating one.
pub fn open_existing_single<T>(node: &Node<Srv>, name: &str) -> Result<PortFactory<Srv, T, ()>, IpcError>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
{
    let service_name =
        ServiceName::new(name).map_err(|e| IpcError::Service { name: name.into(), detail: format!("{e:?}") })?;
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        .open()
        .map_err(|e| IpcError::Service { name: name.into(), detail: format!("{e:?}") })
}

/// The directory under which iceoryx2 keeps its node and service files.
pub fn iceoryx_root(iceoryx: &IoxConfig) -> PathBuf {
    PathBuf::from(String::from_utf8_lossy(iceoryx.global.root_path().as_bytes()).into_owned())
}

/// Agents with files in /dev/shm or under the iceoryx2 root (`sm_<name>_...`).
pub fn agents_on_disk(iceoryx: &IoxConfig) -> Vec<String> {
    let mut names = std::collections::BTreeSet::new();
    let mut visit = |dir: &Path| {
        let mut stack = vec![(dir.to_path_buf(), 3usize)];
        while let Some((d, depth)) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(&d) else { continue };
            for e in entries.flatten() {
                let path = e.path();
                if path.is_dir() {
                    if depth > 0 {
                        stack.push((path, depth - 1));
                    }
                    continue;
                }
                if let Some(name) = path.file_name().and_then(|n| n.to_str()) {
                    if let Some(rest) = name.strip_prefix("sm_") {
                        if let Some((agent, _)) = rest.split_once('_') {
                            if valid_agent_name(agent) {
                                names.insert(agent.to_string());
                            }
                        }
                    }
                }
            }
        }
    };
    visit(Path::new("/dev/shm"));
    visit(&iceoryx_root(iceoryx));
    names.into_iter().collect()
}

/// Files of agent `name` in /dev/shm and under the iceoryx2 root.
pub fn files_of(agent: &Agent) -> Vec<PathBuf> {
    let prefix = agent.prefix();
    let mut out = Vec::new();
    let mut stack = vec![(PathBuf::from("/dev/shm"), 0usize), (iceoryx_root(&agent.iceoryx), 3usize)];
    while let Some((d, depth)) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for e in entries.flatten() {
            let path = e.path();
            if path.is_dir() {
                if depth > 0 {
                    stack.push((path, depth - 1));
                }
            } else if path.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with(&prefix)) {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

/// Removes what is left of agent `name` once none of its processes is alive: dead nodes and
/// their resources (iceoryx2's cleanup), then the global management segment iceoryx2 keeps.
/// Returns the files still there afterwards; refuses while a node is alive.
pub fn remove_agent_leftovers(agent: &Agent) -> Result<Vec<PathBuf>, IpcError> {
    let nodes = list_nodes(agent)?;
    if let Some(alive) = nodes.iter().find(|n| n.alive) {
        return Err(IpcError::Io {
            name: agent.prefix(),
            detail: format!(
                "node {} (pid {}) is alive",
                alive.name,
                alive.pid.map_or_else(|| "unknown".to_string(), |p| p.to_string())
            ),
        });
    }
    cleanup_dead(agent);
    // No process of the agent is alive: whatever still carries its prefix (a port or service
    // of a process killed mid-creation, management files) belongs to nobody.
    for f in files_of(agent) {
        let _ = std::fs::remove_file(&f);
    }
    Ok(files_of(agent))
}

impl Agent {
    /// Joins agent `name`, with the iceoryx2 configuration of `iceoryx_config` (or the default
    /// file, or iceoryx2's built-in defaults) and the agent's own prefix.
    pub fn new(name: &str, iceoryx_config: Option<&Path>) -> Result<Agent, IpcError> {
        if !valid_agent_name(name) {
            return Err(IpcError::BadAgentName(name.to_string()));
        }
        let path = iceoryx_config.map(Path::to_path_buf).or_else(default_iceoryx_config_path);
        let mut iceoryx = match &path {
            Some(p) => {
                let bad = |detail: String| IpcError::Config { path: p.clone(), detail };
                let text = p.to_str().ok_or_else(|| bad("the path is not UTF-8".into()))?;
                let file = FilePath::new(text.as_bytes()).map_err(|e| bad(format!("invalid path: {e:?}")))?;
                IoxConfig::from_file(&file).map_err(|e| bad(format!("{e}")))?
            }
            None => IoxConfig::default(),
        };
        let prefix = format!("sm_{name}_");
        iceoryx.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|e| IpcError::BadAgentName(format!("{name} ({e:?})")))?;
        Ok(Agent { name: name.to_string(), iceoryx })
    }

    /// The iceoryx2 prefix of this agent's files.
    pub fn prefix(&self) -> String {
        format!("sm_{}_", self.name)
    }

    /// A node for this process (`sm-<role>`), with iceoryx2's SIGINT/SIGTERM handling; cleans up
    /// the nodes of dead processes of this agent on creation (so a run after a crash starts clean).
    pub fn node(&self, node_name: &str) -> Result<Node<Srv>, IpcError> {
        let err = |detail: String| IpcError::Node { name: node_name.to_string(), detail };
        let name = NodeName::new(node_name).map_err(|e| err(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&self.iceoryx)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Srv>()
            .map_err(|e| err(format!("{e}")))?;
        // The first wait installs iceoryx2's termination handlers.
        let _ = node.wait(std::time::Duration::ZERO);
        Ok(node)
    }
}

/// Opens (or creates) a publish-subscribe service of slices with a user header.
pub fn open_slices<T, H>(node: &Node<Srv>, name: &str, q: Qos) -> Result<PortFactory<Srv, [T], H>, IpcError>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
    H: std::fmt::Debug + ZeroCopySend + 'static,
{
    let service_name =
        ServiceName::new(name).map_err(|e| IpcError::Service { name: name.into(), detail: format!("{e:?}") })?;
    node.service_builder(&service_name)
        .publish_subscribe::<[T]>()
        .user_header::<H>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(q.buffer)
        .history_size(q.history)
        .max_publishers(q.publishers.max())
        .max_subscribers(q.subscribers.max())
        .max_nodes(q.max_nodes())
        .subscriber_max_borrowed_samples(2)
        .open_or_create()
        .map_err(|e| IpcError::Service { name: name.into(), detail: format!("{e:?}") })
}

/// Opens (or creates) a publish-subscribe service of single messages.
pub fn open_single<T>(node: &Node<Srv>, name: &str, q: Qos) -> Result<PortFactory<Srv, T, ()>, IpcError>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
{
    let service_name =
        ServiceName::new(name).map_err(|e| IpcError::Service { name: name.into(), detail: format!("{e:?}") })?;
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(q.buffer)
        .history_size(q.history)
        .max_publishers(q.publishers.max())
        .max_subscribers(q.subscribers.max())
        .max_nodes(q.max_nodes())
        .subscriber_max_borrowed_samples(2)
        .open_or_create()
        .map_err(|e| IpcError::Service { name: name.into(), detail: format!("{e:?}") })
}

/// A slice publisher that may grow its loans (power-of-two reallocation); a process other than
/// the agent's own gets one only while an outsiders' place is free (`qos::attach`).
pub fn slice_publisher<T, H>(
    node: &Node<Srv>,
    factory: &PortFactory<Srv, [T], H>,
    name: &str,
    initial_len: usize,
    max_loans: usize,
) -> Result<Publisher<Srv, [T], H>, IpcError>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
    H: std::fmt::Debug + ZeroCopySend + 'static,
{
    attach(node, factory, name, Port::Publisher, || {
        factory
            .publisher_builder()
            .initial_max_slice_len(initial_len.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(max_loans.max(1))
            .create()
            .map_err(|e| IpcError::Port { name: name.into(), port: "publisher", detail: format!("{e}") })
    })
}

/// A publisher of single messages (same places rule).
pub fn single_publisher<T>(
    node: &Node<Srv>,
    factory: &PortFactory<Srv, T, ()>,
    name: &str,
) -> Result<Publisher<Srv, T, ()>, IpcError>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
{
    attach(node, factory, name, Port::Publisher, || {
        factory.publisher_builder().max_loaned_samples(2).create().map_err(|e| IpcError::Port {
            name: name.into(),
            port: "publisher",
            detail: format!("{e}"),
        })
    })
}

/// A subscriber with the buffer of `q` (same places rule).
pub fn subscriber<T, H>(
    node: &Node<Srv>,
    factory: &PortFactory<Srv, T, H>,
    name: &str,
    q: Qos,
) -> Result<Subscriber<Srv, T, H>, IpcError>
where
    T: std::fmt::Debug + IceoryxSend + ?Sized + 'static,
    H: std::fmt::Debug + ZeroCopySend + 'static,
{
    attach(node, factory, name, Port::Subscriber, || {
        factory.subscriber_builder().buffer_size(q.buffer).create().map_err(|e| IpcError::Port {
            name: name.into(),
            port: "subscriber",
            detail: format!("{e}"),
        })
    })
}

/// Opens the wake-up event of `role`.
pub fn open_wake(
    node: &Node<Srv>,
    role: Role,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Srv>, IpcError> {
    let name = names::wake(role);
    let service_name =
        ServiceName::new(&name).map_err(|e| IpcError::Service { name: name.clone(), detail: format!("{e:?}") })?;
    node.service_builder(&service_name)
        .event()
        .max_notifiers(16)
        .max_listeners(8)
        .max_nodes(24)
        .open_or_create()
        .map_err(|e| IpcError::Service { name, detail: format!("{e:?}") })
}

/// A notifier that wakes `role`'s process.
pub fn waker(node: &Node<Srv>, role: Role) -> Result<Notifier<Srv>, IpcError> {
    open_wake(node, role)?.notifier_builder().create().map_err(|e| IpcError::Port {
        name: names::wake(role),
        port: "notifier",
        detail: format!("{e}"),
    })
}

/// The listener on which `role`'s process sleeps.
pub fn inbox(node: &Node<Srv>, role: Role) -> Result<Listener<Srv>, IpcError> {
    open_wake(node, role)?.listener_builder().create().map_err(|e| IpcError::Port {
        name: names::wake(role),
        port: "listener",
        detail: format!("{e}"),
    })
}

/// Wake-up notifiers of several roles (a failed notify is harmless: the receiver also polls).
pub struct Wakers(Vec<Notifier<Srv>>);

impl Wakers {
    pub fn new(node: &Node<Srv>, roles: &[Role]) -> Result<Wakers, IpcError> {
        roles.iter().map(|r| waker(node, *r)).collect::<Result<Vec<_>, _>>().map(Wakers)
    }
    pub fn notify(&self) {
        for n in &self.0 {
            let _ = n.notify();
        }
    }
}

/// One service of an agent, as listed by [`list_services`].
#[derive(Debug, Clone)]
pub struct ServiceInfo {
    pub name: String,
    pub pattern: String,
    /// Payload and header type names (publish-subscribe).
    pub payload: String,
    pub header: String,
    pub nodes: usize,
}

/// One node of an agent.
#[derive(Debug, Clone)]
pub struct NodeInfo {
    pub name: String,
    pub pid: Option<i32>,
    pub alive: bool,
}

/// The agent's services (read-only: nothing is opened).
pub fn list_services(agent: &Agent) -> Result<Vec<ServiceInfo>, IpcError> {
    let mut out = Vec::new();
    Srv::list(&agent.iceoryx, |details| {
        let s = &details.static_details;
        let pattern = format!("{:?}", s.messaging_pattern());
        let (payload, header) = if pattern.starts_with("PublishSubscribe") {
            let t = s.publish_subscribe().message_type_details();
            (t.payload.type_name().to_string(), t.user_header.type_name().to_string())
        } else {
            (String::new(), String::new())
        };
        out.push(ServiceInfo {
            name: s.name().to_string(),
            pattern: pattern.split('(').next().unwrap_or("").to_string(),
            payload,
            header,
            nodes: details.dynamic_details.as_ref().map_or(0, |d| d.nodes.len()),
        });
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Io { name: "service list".into(), detail: format!("{e:?}") })?;
    out.sort_by(|a, b| (a.name.as_str(), a.pattern.as_str()).cmp(&(b.name.as_str(), b.pattern.as_str())));
    Ok(out)
}

/// The agent's nodes, alive or dead.
pub fn list_nodes(agent: &Agent) -> Result<Vec<NodeInfo>, IpcError> {
    use iceoryx2::node::NodeView;
    let mut out = Vec::new();
    Node::<Srv>::list(&agent.iceoryx, |state| {
        let (alive, details) = match &state {
            NodeState::Alive(v) => (true, v.details().clone()),
            NodeState::Dead(v) => (false, v.details().clone()),
            _ => (false, None),
        };
        out.push(NodeInfo {
            name: details.as_ref().map_or_else(|| "?".to_string(), |d| d.name().to_string()),
            pid: details.as_ref().map(|d| d.process_id().value()),
            alive,
        });
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Io { name: "node list".into(), detail: format!("{e:?}") })?;
    Ok(out)
}

/// Removes what dead processes of this agent left behind (nodes, ports, shared memory).
/// Returns (cleaned, failed).
pub fn cleanup_dead(agent: &Agent) -> (u64, u64) {
    let mut cleaned = 0;
    let mut failed = 0;
    let _ = Node::<Srv>::list(&agent.iceoryx, |state| {
        if let NodeState::Dead(view) = state {
            match view.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(_) => failed += 1,
            }
        }
        CallbackProgression::Continue
    });
    (cleaned, failed)
}

/// Whether any process of this agent other than `except_pid` is alive with a node named `name`.
pub fn alive_node(agent: &Agent, name: &str, except_pid: u32) -> bool {
    list_nodes(agent)
        .map(|nodes| nodes.iter().any(|n| n.alive && n.name == name && n.pid != Some(except_pid as i32)))
        .unwrap_or(false)
}

/// Sends one message that has a user header and a slice; returns false on a failed loan or send
/// (the caller counts it).
pub fn send_slice<T, H>(publisher: &Publisher<Srv, [T], H>, header: H, items: &[T]) -> bool
where
    T: std::fmt::Debug + ZeroCopySend + Copy + 'static,
    H: std::fmt::Debug + ZeroCopySend + Default + 'static,
{
    let Ok(mut sample) = publisher.loan_slice_uninit(items.len()) else { return false };
    *sample.user_header_mut() = header;
    let sample = sample.write_from_slice(items);
    sample.send().is_ok()
}

/// Sends one single message.
pub fn send_single<T>(publisher: &Publisher<Srv, T, ()>, value: T) -> bool
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
{
    publisher.send_copy(value).is_ok()
}
