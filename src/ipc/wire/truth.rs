//! Truth, body to analysis only: [`TruthRecord`] slices (fingertip positions) under a
//! [`TruthHeader`]. The agent side never names these types (a test keeps it so).

#![allow(clippy::derivable_impls)]

use super::Envelope;
use iceoryx2::prelude::ZeroCopySend;

/// Where the fingertips were for one executed command, mm, base frame. Truth: only analysis and
/// evaluation may read it.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::TruthRecord")]
pub struct TruthRecord {
    pub index: u32,
    pub tips: u32,
    pub tip_mm: [[f64; 3]; 2],
}

impl Default for TruthRecord {
    fn default() -> Self {
        TruthRecord { index: 0, tips: 0, tip_mm: [[0.0; 3]; 2] }
    }
}

/// Header of a truth batch: the same sequence number as the sample batch it belongs to. Records:
/// every contact of a babbling batch, every command of a planned batch.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sm::TruthHeader")]
pub struct TruthHeader {
    pub envelope: Envelope,
    pub command_sequence: u64,
    pub origin: u32,
    pub tips: u32,
    pub request_id: u64,
    pub first_step: u64,
    pub executed: u64,
}

impl Default for TruthHeader {
    fn default() -> Self {
        TruthHeader {
            envelope: Envelope::default(),
            command_sequence: 0,
            origin: 0,
            tips: 0,
            request_id: 0,
            first_step: 0,
            executed: 0,
        }
    }
}
