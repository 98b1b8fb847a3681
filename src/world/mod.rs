//! The world: what the agent does not know and never reads. The arm's forward kinematics
//! ([`arm`]), the tactile body and its skin ([`body`]), and the fused explorer that executes babbling through
//! them ([`explore`]), and the body in force at each sample of a run ([`schedule`]: the world's
//! scheduled changes).
//!
//! Positions of fingertips exist only here. They leave the world as *truth*, for evaluation and
//! pictures (`pipeline`, `eval`, the collector), never for the agent side (`motor`, `babble`,
//! `contacts`, `map`, `metric`, `plan`): a test (`tests/layers`) fails when an agent-side module
//! names this one.

pub mod arm;
pub mod body;
pub mod explore;
pub mod schedule;

pub use arm::{Scalar, Trig, TrigLanes};
pub use body::{Body, Tips};
pub use explore::{explore, explore_each, explore_each_world, explore_world};
pub use schedule::BodySchedule;
