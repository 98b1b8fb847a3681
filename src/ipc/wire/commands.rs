//! Motor commands, agent to body: [`MotorCommand`] slices under a [`CommandHeader`].

#![allow(clippy::derivable_impls)]

use super::Envelope;
use crate::motor::JOINTS;
use iceoryx2::prelude::ZeroCopySend;

/// One absolute motor configuration q1..q6, rad.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::MotorCommand")]
pub struct MotorCommand {
    pub q: [f64; JOINTS],
}

/// Header of a command batch: the body executes the slice in order.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::CommandHeader")]
pub struct CommandHeader {
    pub envelope: Envelope,
    /// [`Origin`] as u32.
    pub origin: u32,
    pub _reserved: u32,
    /// The planner's request (0 for babbling).
    pub request_id: u64,
    /// Babbling: the walk and the index of the slice's first step in it (for sample indices).
    pub walk: u64,
    pub first_step: u64,
    /// Commands in the slice (checked against the slice length).
    pub count: u64,
}

impl Default for CommandHeader {
    fn default() -> Self {
        CommandHeader {
            envelope: Envelope::default(),
            origin: 0,
            _reserved: 0,
            request_id: 0,
            walk: 0,
            first_step: 0,
            count: 0,
        }
    }
}
