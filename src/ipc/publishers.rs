//! Who publishes on a service: whether a given publisher (by the id iceoryx2 writes in every
//! sample's header, which no sender chooses) is still there and its process alive. A receiver
//! that follows one sender's stream uses it to tell a restarted sender, which takes the stream
//! over once the old one is gone, from a stranger joining while it lives.

use iceoryx2::identifiers::{UniqueNodeId, UniquePublisherId};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;

use super::service::{Agent, Srv};

/// The name of the node of `publisher` on the service, if it is registered and its node alive.
pub fn publisher_node_name<T, H>(
    factory: &PortFactory<Srv, [T], H>,
    agent: &Agent,
    publisher: UniquePublisherId,
) -> Option<String>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
    H: std::fmt::Debug + ZeroCopySend + 'static,
{
    let node = node_of(factory, publisher)?;
    let mut name = None;
    let _ = Node::<Srv>::list(&agent.iceoryx, |state| {
        if let NodeState::Alive(view) = &state {
            if *view.id() == node {
                name = view.details().as_ref().map(|d| d.name().to_string());
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    name
}

fn node_of<T, H>(factory: &PortFactory<Srv, [T], H>, publisher: UniquePublisherId) -> Option<UniqueNodeId>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
    H: std::fmt::Debug + ZeroCopySend + 'static,
{
    let mut node: Option<UniqueNodeId> = None;
    factory.dynamic_config().list_publishers(|p| {
        if p.publisher_id == publisher {
            node = Some(p.node_id);
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    node
}

/// True while `publisher` is registered on the service and its node is not known dead.
pub fn publisher_alive<T, H>(factory: &PortFactory<Srv, [T], H>, agent: &Agent, publisher: UniquePublisherId) -> bool
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
    H: std::fmt::Debug + ZeroCopySend + 'static,
{
    let Some(node) = node_of(factory, publisher) else { return false };
    let mut dead = false;
    let _ = Node::<Srv>::list(&agent.iceoryx, |state| {
        if let NodeState::Dead(view) = &state {
            if *view.id() == node {
                dead = true;
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    !dead
}
