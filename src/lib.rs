//! sensorimotor: a naive agent learns the shape of its tactile body from touch alone and plans
//! arm movements on what it learned (Marcel, Argentieri, Gas, *Building a Sensorimotor
//! Representation of a Naive Agent's Tactile Space*).
//!
//! One module per concept; see ARCHITECTURE.md for the code map and the invariants.

// Index loops over lanes and coordinates mirror the vector kernels they stand beside (the same
// lanes, the same order of operations), which iterator chains would hide.
#![allow(clippy::needless_range_loop)]

pub mod babble;
pub mod codec;
pub mod config;
pub mod contacts;
pub mod embed;
pub mod eval;
pub mod ipc;
pub mod isa;
pub mod lanes;
pub mod map;
pub mod metric;
pub mod motor;
pub mod pipeline;
pub mod plan;
pub mod process;
pub mod recording;
pub mod report;
pub mod rng;
pub mod threads;
pub mod world;
