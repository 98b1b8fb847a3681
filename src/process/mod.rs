//! The agent as separate OS processes on iceoryx2: one module per process, each with a
//! `run(config, options)` that its thin binary calls.
//!
//! - [`body`] (`sm-body`): the world. Executes every motor command batch it receives and
//!   publishes sample batches (contacts + count) and, separately, truth.
//! - [`babble`]: motor babbling (Eq. 9), issued by the planner process in explore mode.
//! - [`plan_index`]: the planner's planning index (`plan::Index` tagged with its map version).
//! - [`mapper`] (`sm-mapper`): the online mapper behind a credit-controlled sample stream; the
//!   map-change feed, snapshots to late joiners, snapshots on disk, restart from them.
//! - [`planner`] (`sm-planner`): a copy of the map from the feed ([`replica`]), goals, Algorithm 2,
//!   plan execution through the body, results.
//! - [`collect`] (`sm-collect`): the evaluation side and report writer: progress line, the task
//!   (two farthest targets, chosen with truth), the run folder.
//! - [`tap`] (`sm-tap`) and [`goal`] (`sm-goal`): tools that attach to a running agent; [`mod@bench`]
//!   (`sm-bench`): the throughput and latency table; [`cli`]: the arguments all binaries share.
//!
//! Flow control (the mapper never misses a sample; nothing waits forever on a dead process):
//! every iceoryx2 service keeps safe overflow on, so no send ever blocks in iceoryx2; the two
//! streams that must be lossless are credited on top. The babbler/planner keeps at most
//! `flow::COMMAND_WINDOW` command batches unanswered by the body (answers are the sample batches,
//! which carry the command sequence they answer); the body publishes a sample batch only within
//! the credit of the mapper's latest `SampleAck` (`next_expected + window`), keeps every batch
//! that is not yet in a mapper snapshot on disk (`durable`) and replays from `next_expected` when
//! a restarted mapper reports an older position. Waits are short timed waits on a wake-up event
//! in a loop that also checks for SIGINT/SIGTERM, for the launcher's death and for the peer's
//! liveness, so a dead peer makes a process wait (visibly, state "waiting") but never hang.

pub mod babble;
pub mod bench;
pub mod body;
pub mod cli;
pub mod collect;
mod error;
pub mod goal;
pub mod hostile;
pub mod ledger;
pub mod lives;
mod log;
pub mod mapper;
pub mod plan_index;
pub mod planner;
pub mod record;
pub mod replay;
pub mod replica;
pub mod role_status;
mod runtime;
mod sequence;
pub mod soak;
pub mod startup;
pub mod tap;

pub use error::AgentError;
pub use log::{log_level, peak_memory_kib, quiet_iceoryx, uptime_secs, DEBUG, ERROR, INFO, WARN};
pub use runtime::{ParentWatch, Peers, Runtime};
pub use sequence::{Latencies, Seen, SequenceTracker};

use std::path::PathBuf;

/// Options every process shares.
#[derive(Debug, Clone)]
pub struct CommonOptions {
    /// The agent (iceoryx2 prefix `sm_NAME_`).
    pub agent: String,
    /// iceoryx2 configuration file (default: `config/iceoryx2.toml`).
    pub iceoryx_config: Option<PathBuf>,
    /// Exit when the launching process dies (run.sh, tests).
    pub exit_with_parent: bool,
    /// Where the scenario came from, for messages.
    pub config_source: String,
}

impl Default for CommonOptions {
    fn default() -> Self {
        CommonOptions {
            agent: "default".into(),
            iceoryx_config: None,
            exit_with_parent: false,
            config_source: "(defaults)".into(),
        }
    }
}

/// Why a process loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// SIGINT or SIGTERM.
    Signal,
    /// The launching process died.
    ParentGone,
    /// The process's work is done.
    Done,
}
