//! The agent's inter-process communication on iceoryx2: the wire types ([`wire`], the only place
//! where types cross a process boundary) and the services, their names, QoS and per-agent prefix
//! ([`service`]).

pub mod publishers;
pub mod qos;
pub mod raw;
pub mod service;
pub mod wire;
