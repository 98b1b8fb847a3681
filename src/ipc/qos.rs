//! The settings of every publish-subscribe service, and the places on it: each service's
//! publisher and subscriber limit is the places the agent's own processes need plus a stated
//! number for everyone else (taps, recorders, `sm-goal`, `sm-hostile`, a user's subscriber, the
//! Python package).
//!
//! iceoryx2 has one limit per service and port kind, first come, first served: without a rule, a
//! few taps could take the place a restarted mapper needs and make it fail at start. The rule:
//! a process whose node is one of the agent's own ([`OWN_NODES`]) attaches as before; any other
//! process attaches through [`attach`], which counts the ports of the service held by nodes that
//! are not the agent's own (through the service's dynamic config: every port with its node id,
//! the service's nodes with their names) and refuses, naming the service and its limit, when the
//! outsiders' places are taken. It counts again once attached and gives its place back if it
//! finds itself one too many, so that two outsiders attaching at the same instant cannot keep an
//! own place: both may then be refused (one may retry), and for the microseconds between their
//! attaching and letting go, an own process that attaches at that same instant could still find
//! the service full. A program that attaches without [`attach`] is not held by the rule.

use std::fmt::Debug;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;

use super::service::{flow, IpcError, Srv};

/// Node names of the agent's own processes (`sm-replay` joins its own agent as `sm-body`).
pub const OWN_NODES: &[&str] = &["sm-body", "sm-mapper", "sm-mapper-rx", "sm-planner", "sm-collect"];

/// Is `node` one of the agent's own processes?
pub fn is_own(node: &str) -> bool {
    OWN_NODES.contains(&node)
}

/// Places of one port kind on one service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Places {
    /// What the agent's own processes hold at most (one process per role).
    pub own: usize,
    /// What every other process together may hold.
    pub outside: usize,
}

impl Places {
    /// The service's iceoryx2 limit.
    pub const fn max(&self) -> usize {
        self.own + self.outside
    }
}

const fn places(own: usize, outside: usize) -> Places {
    Places { own, outside }
}

/// Nodes a service admits beyond one per place: openers that hold no port yet (an outsider
/// checking, or refused and letting go).
pub const NODE_SPARE: usize = 8;

/// The settings of one publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub buffer: usize,
    pub history: usize,
    pub publishers: Places,
    pub subscribers: Places,
}

impl Qos {
    /// Every node holds at least one place, plus [`NODE_SPARE`].
    pub const fn max_nodes(&self) -> usize {
        self.publishers.max() + self.subscribers.max() + NODE_SPARE
    }
}

/// Buffer 2x the command window: credits keep the body's queue at most half full. Own: the
/// planner publishes, the body subscribes.
pub const COMMANDS: Qos =
    Qos { buffer: 2 * flow::COMMAND_WINDOW as usize, history: 0, publishers: places(1, 1), subscribers: places(1, 2) };
/// Buffer 2x the sample window (mapper); the planner needs at most the command window. Own: the
/// body (or `sm-replay`) publishes, the mapper and the planner subscribe; `sm-hostile` is the
/// outside publisher.
pub const SAMPLES: Qos =
    Qos { buffer: 2 * flow::SAMPLE_WINDOW as usize, history: 0, publishers: places(1, 1), subscribers: places(2, 6) };
/// Own: the body publishes, the collector subscribes.
pub const TRUTH: Qos = Qos { buffer: 64, history: 0, publishers: places(1, 1), subscribers: places(1, 3) };
/// History 1: a (re)started body sees the mapper's latest credit at once. Own: the mapper
/// publishes, the body subscribes.
pub const SAMPLE_ACK: Qos = Qos { buffer: 4, history: 1, publishers: places(1, 1), subscribers: places(1, 3) };
/// Own: the mapper publishes, the planner's and the collector's map copies subscribe.
pub const MAP_CHANGES: Qos = Qos { buffer: 64, history: 0, publishers: places(1, 1), subscribers: places(2, 4) };
/// Own: the planner's and the collector's copies publish, the mapper subscribes; outside
/// publishers: `sm-record --config` (its copy of the map).
pub const SNAPSHOT_REQUESTS: Qos = Qos { buffer: 16, history: 0, publishers: places(2, 6), subscribers: places(1, 2) };
/// Own: the mapper publishes, the planner's and the collector's copies subscribe.
pub const SNAPSHOT: Qos =
    Qos { buffer: 2 * flow::SNAPSHOT_WINDOW as usize, history: 0, publishers: places(1, 1), subscribers: places(2, 4) };
/// Own: the collector publishes (its demonstration move), the planner subscribes; outside
/// publishers: `sm-goal`.
pub const GOALS: Qos = Qos { buffer: 16, history: 0, publishers: places(1, 7), subscribers: places(1, 3) };
/// Own: the planner publishes, the collector subscribes; outside subscribers: `sm-goal`, taps.
pub const PLAN_RESULTS: Qos = Qos { buffer: 16, history: 1, publishers: places(1, 1), subscribers: places(1, 7) };
/// Changes of the world asked for at run time. Own: the body and the collector subscribe; outside
/// publishers: `sm-body change` (no own process publishes: a change comes from outside).
pub const WORLD_CHANGES: Qos = Qos { buffer: 16, history: 0, publishers: places(0, 2), subscribers: places(2, 3) };
/// History 1: a late reader gets the last status at once. Own: the role publishes, each of the
/// other three roles subscribes.
pub const STATUS: Qos = Qos { buffer: 4, history: 1, publishers: places(1, 1), subscribers: places(3, 6) };

/// The settings of the service `name` (`sm/status/ROLE` for every role), if it is the agent's.
pub fn of(name: &str) -> Option<Qos> {
    use super::service::names as n;
    Some(match name {
        n::COMMANDS => COMMANDS,
        n::SAMPLES => SAMPLES,
        n::TRUTH => TRUTH,
        n::SAMPLE_ACK => SAMPLE_ACK,
        n::MAP_CHANGES => MAP_CHANGES,
        n::SNAPSHOT_REQUESTS => SNAPSHOT_REQUESTS,
        n::SNAPSHOT => SNAPSHOT,
        n::GOALS => GOALS,
        n::PLAN_RESULTS => PLAN_RESULTS,
        n::WORLD_CHANGES => WORLD_CHANGES,
        s if s.starts_with("sm/status/") => STATUS,
        _ => return None,
    })
}

/// A port kind, for the places and the messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Port {
    Publisher,
    Subscriber,
}

impl Port {
    pub fn name(&self) -> &'static str {
        match self {
            Port::Publisher => "publisher",
            Port::Subscriber => "subscriber",
        }
    }
}

/// The places of `kind` on the open service `name`: own from the table, outside what the
/// service's limit leaves (the same as the table when this build created it).
pub fn places_of<T, H>(factory: &PortFactory<Srv, T, H>, name: &str, kind: Port) -> Places
where
    T: Debug + IceoryxSend + ?Sized,
    H: Debug + ZeroCopySend,
{
    let s = factory.static_config();
    let (max, own) = match kind {
        Port::Publisher => (s.max_publishers(), of(name).map_or(0, |q| q.publishers.own)),
        Port::Subscriber => (s.max_subscribers(), of(name).map_or(0, |q| q.subscribers.own)),
    };
    Places { own: own.min(max), outside: max.saturating_sub(own) }
}

/// Ports of `kind` on the service held by nodes other than the agent's own (a port whose node
/// cannot be named counts as an outsider's).
pub fn outsiders<T, H>(factory: &PortFactory<Srv, T, H>, kind: Port) -> usize
where
    T: Debug + IceoryxSend + ?Sized,
    H: Debug + ZeroCopySend,
{
    let mut own_ids = Vec::new();
    let _ = factory.nodes(|state| {
        let named = match &state {
            NodeState::Alive(v) => v.details().as_ref().map(|d| d.name().to_string()),
            NodeState::Dead(v) => v.details().as_ref().map(|d| d.name().to_string()),
            _ => None,
        };
        if named.as_deref().is_some_and(is_own) {
            own_ids.push(*state.node_id());
        }
        CallbackProgression::Continue
    });
    let mut count = 0;
    let dynamic = factory.dynamic_config();
    match kind {
        Port::Publisher => dynamic.list_publishers(|p| {
            count += usize::from(!own_ids.contains(&p.node_id));
            CallbackProgression::Continue
        }),
        Port::Subscriber => dynamic.list_subscribers(|p| {
            count += usize::from(!own_ids.contains(&p.node_id));
            CallbackProgression::Continue
        }),
    }
    count
}

/// Creates a port of `kind` on the service `name` with `create`: at once for the agent's own
/// processes, and for any other node only while an outsiders' place is free (see the module
/// docs); otherwise [`IpcError::NoPlace`].
pub fn attach<T, H, P>(
    node: &Node<Srv>,
    factory: &PortFactory<Srv, T, H>,
    name: &str,
    kind: Port,
    create: impl FnOnce() -> Result<P, IpcError>,
) -> Result<P, IpcError>
where
    T: Debug + IceoryxSend + ?Sized,
    H: Debug + ZeroCopySend,
{
    if is_own(&node.name().to_string()) {
        return create();
    }
    let p = places_of(factory, name, kind);
    let refused = || IpcError::NoPlace { name: name.to_string(), port: kind.name(), outside: p.outside, own: p.own };
    if outsiders(factory, kind) >= p.outside {
        return Err(refused());
    }
    let port = create()?;
    if outsiders(factory, kind) > p.outside {
        // Another outsider attached at the same time: give the place back.
        drop(port);
        return Err(refused());
    }
    Ok(port)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::service::{names, Role};

    #[test]
    fn every_service_has_its_table_entry_and_room_for_outsiders() {
        let all = [
            names::COMMANDS,
            names::SAMPLES,
            names::TRUTH,
            names::SAMPLE_ACK,
            names::MAP_CHANGES,
            names::SNAPSHOT_REQUESTS,
            names::SNAPSHOT,
            names::GOALS,
            names::PLAN_RESULTS,
        ];
        for n in all {
            let q = of(n).unwrap_or_else(|| panic!("{n}"));
            assert!(q.subscribers.outside >= 1 && q.publishers.own >= 1, "{n}: {q:?}");
            assert!(q.max_nodes() > q.publishers.max() + q.subscribers.max(), "{n}");
        }
        for r in Role::ALL {
            assert_eq!(of(&names::status(r)), Some(STATUS));
        }
        assert_eq!(of("sm/nothing"), None);
        assert_eq!(of(names::WORLD_CHANGES), Some(WORLD_CHANGES));
        let q = of(names::WORLD_CHANGES).unwrap();
        assert!(q.publishers.outside >= 1 && q.subscribers.own == 2, "{q:?}");
        assert!(is_own("sm-mapper-rx") && !is_own("sm-tap") && !is_own("sm-python"));
    }
}
