//! `sm-soak` (`scripts/soak.sh`): the agent left learning for a long time, under faults, with
//! what it costs written down and checked. It launches the process set itself (body, mapper with
//! a snapshot, planner; a tap on the sample and map streams; with `hostile` in the faults, a
//! stranger flooding the sample stream) and restarts what dies as `scripts/run.sh` does
//! ([`children`]). With `--minutes M` the babbling never ends (`explore.walks` = 2^40) and the
//! soak stops after M minutes; without it the scenario's exploration is run to its end. The
//! mapper runs bounded (`map.member_cap` 64 unless the scenario caps it), since an unbounded map
//! grows with every new member.
//!
//! While it runs ([`monitor`]): every `--sample-s` seconds each process's resident memory and CPU
//! (from `/proc`) and the agent's progress into `soak.csv`; every `--quality-s` seconds the map
//! as it stands, measured against the truth (trustworthiness, continuity), into `quality.csv`;
//! the faults at their seeded times ([`faults`]), each into `faults.csv` with how long the killed
//! process took to be back. At the end: the babbling stopped, the stream drained, the final map
//! (`kernel_sets.csv`: id, size, target sensation), the ledger, the checks ([`checks`]), a
//! summary table (`summary.txt`, and stdout), `soak.json`, and `memory.png` and `quality.png`
//! with the faults marked. The soak fails (exit 1) when a check does.

mod checks;
mod children;
mod faults;
mod files;
mod inject;
mod monitor;
mod probe;

pub use checks::{Check, SoakSummary};
pub use faults::{Fault, FaultPlan, Scheduled, Target};

use std::path::PathBuf;
use std::time::Duration;

use crate::config::Config;
use crate::process::AgentError;

/// `explore.walks` of a soak that never ends.
pub const ENDLESS_WALKS: u64 = 1 << 40;
/// `map.net_members` of a soak whose scenario turned both the net and the member cap off (an
/// unbounded mapper cannot soak).
pub const SOAK_NET_MEMBERS: u64 = 64;

/// What to soak, how long, with which faults.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    pub config_file: PathBuf,
    pub sets: Vec<String>,
    pub agent: String,
    pub iceoryx_config: Option<PathBuf>,
    pub out: PathBuf,
    /// Where the agent's binaries are.
    pub bin_dir: PathBuf,
    /// Endless babbling for this long (None: the scenario's exploration, to its end).
    pub duration: Option<Duration>,
    pub faults: FaultPlan,
    pub seed: u64,
    pub sample_every: Duration,
    /// The mapper's snapshot interval (`sm-mapper --snapshot-every`).
    pub snapshot_every: Duration,
    pub quality_every: Duration,
    /// Failures in a row within 5 s of a start before a process is given up.
    pub max_fast_fails: u32,
    /// Share of the run, from its start, left out of the memory and quality checks.
    pub warmup_fraction: f64,
}

/// The overrides the soak adds to the scenario's: endless babbling, a bounded mapper.
pub fn soak_sets(config_file: &std::path::Path, sets: &[String], endless: bool) -> Result<Vec<String>, AgentError> {
    let mut all = sets.to_vec();
    if endless {
        all.push(format!("explore.walks={ENDLESS_WALKS}"));
    }
    let config = Config::load(config_file, &all)?;
    if config.map.member_cap.is_none() && config.map.net_members.is_none() {
        all.push(format!("map.net_members={SOAK_NET_MEMBERS}"));
    }
    Ok(all)
}

/// Runs the soak; its summary, with every check (the caller fails when one did).
pub fn run(options: &SoakOptions) -> Result<SoakSummary, AgentError> {
    let sets = soak_sets(&options.config_file, &options.sets, options.duration.is_some())?;
    let config = Config::load(&options.config_file, &sets)?;
    let mut m = monitor::Monitor::start(options, &config, &sets)?;
    let outcome = m.watch();
    let end = m.wind_down();
    m.stop_all();
    let failure = outcome.and(end).err().map(|e| e.to_string());
    let summary = m.summarise(failure);
    drop(m);
    if let Ok(agent) = crate::ipc::service::Agent::new(&options.agent, options.iceoryx_config.as_deref()) {
        let _ = crate::ipc::service::remove_agent_leftovers(&agent);
    }
    summary
}
