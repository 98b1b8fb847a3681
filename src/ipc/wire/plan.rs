//! Goals and plan results: [`Goal`] to the planner, [`PlanStep`] slices under a
//! [`PlanResultHeader`] back.

#![allow(clippy::derivable_impls)]

use super::Envelope;
use crate::config::MAX_FIELDS;
use crate::motor::JOINTS;
use iceoryx2::prelude::ZeroCopySend;

/// [`Goal::kind`] values.
pub mod goal {
    /// Reach kernel set `goal_set`.
    pub const SET: u32 = 1;
    /// Reach the kernel set whose target is nearest to `sensation`.
    pub const SENSATION: u32 = 2;
    /// `start_set` value: start from the set nearest to the arm's last commanded configuration.
    pub const FROM_CURRENT: u32 = u32::MAX;
}

/// A goal for the planner.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::Goal")]
pub struct Goal {
    pub envelope: Envelope,
    pub request_id: u64,
    pub kind: u32,
    pub start_set: u32,
    pub goal_set: u32,
    pub fields: u32,
    pub sensation: [f32; MAX_FIELDS],
}

impl Default for Goal {
    fn default() -> Self {
        Goal {
            envelope: Envelope::default(),
            request_id: 0,
            kind: 0,
            start_set: goal::FROM_CURRENT,
            goal_set: 0,
            fields: 0,
            sensation: [0.0; MAX_FIELDS],
        }
    }
}

/// [`PlanResultHeader::status`] values.
pub mod plan_status {
    pub const REACHED: u32 = 1;
    pub const NOT_REACHED: u32 = 2;
    /// No route, an empty or unknown set, or no map yet.
    pub const NO_PLAN: u32 = 3;
    /// The body did not answer every command in time (it may have died).
    pub const NO_FEEDBACK: u32 = 4;
}

/// One executed planned command and what the planner observed.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::PlanStep")]
pub struct PlanStep {
    pub kernel: u32,
    pub contact: u32,
    /// Distance of the observed sensation to the goal's target sensation.
    pub goal_distance: f32,
    pub _reserved: u32,
    pub q: [f64; JOINTS],
}

impl Default for PlanStep {
    fn default() -> Self {
        PlanStep { kernel: 0, contact: 0, goal_distance: 0.0, _reserved: 0, q: [0.0; JOINTS] }
    }
}

/// The outcome of a goal; the slice holds every executed command.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::PlanResultHeader")]
pub struct PlanResultHeader {
    pub envelope: Envelope,
    pub request_id: u64,
    pub status: u32,
    pub start_set: u32,
    pub goal_set: u32,
    /// 1 published, 2 member-path.
    pub variant: u32,
    pub neighbors: u32,
    pub route_sets: u32,
    pub route_rho: f64,
    pub max_motor_jump: f64,
    pub contact_fraction: f64,
    pub final_sensation_distance: f64,
    pub map_kernel_sets: u32,
    /// Contact losses a closed-loop move recovered from (moves back and replanned routes).
    pub recoveries: u32,
    pub map_members: u64,
    /// Goal received -> plan computed, and goal received -> first command sent.
    pub plan_ns: u64,
    pub first_command_ns: u64,
    /// First command sent -> last sensation received.
    pub execute_ns: u64,
    /// The command batch that carried the plan (the truth stream is matched on it).
    pub command_incarnation: u64,
    pub command_sequence: u64,
}

impl Default for PlanResultHeader {
    fn default() -> Self {
        PlanResultHeader {
            envelope: Envelope::default(),
            request_id: 0,
            status: 0,
            start_set: 0,
            goal_set: 0,
            variant: 0,
            neighbors: 0,
            route_sets: 0,
            route_rho: 0.0,
            max_motor_jump: 0.0,
            contact_fraction: 0.0,
            final_sensation_distance: f64::INFINITY,
            map_kernel_sets: 0,
            recoveries: 0,
            map_members: 0,
            plan_ns: 0,
            first_command_ns: 0,
            execute_ns: 0,
            command_incarnation: 0,
            command_sequence: 0,
        }
    }
}
