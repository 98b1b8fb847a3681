//! sensorimotor: a naive agent learns the shape of its tactile body from touch alone and plans
//! arm movements on what it learned (Marcel, Argentieri, Gas, *Building a Sensorimotor
//! Representation of a Naive Agent's Tactile Space*).
//!
//! One module per concept; see ARCHITECTURE.md for the code map and the invariants.

// Index loops over lanes and coordinates mirror the vector kernels they stand beside (the same
// lanes, the same order of operations), which iterator chains would hide.
#![allow(clippy::needless_range_loop)]

pub mod agent;
pub mod body;
pub mod config;
pub mod embed;
pub mod explore;
pub mod ipc;
pub mod lanes;
pub mod map;
pub mod metric;
pub mod pipeline;
pub mod plan;
pub mod report;
pub mod rng;
