//! `sm-collect`: the evaluation side and report writer of a multi-process run. It is the only
//! process besides the body that may use truth: it reads the truth service and evaluates with the
//! scenario's body model, exactly as `sm-batch` does (`pipeline::evaluate`).
//!
//! It shows one progress line for the whole agent (from the processes' status services), records
//! the map's growth (a snapshot at each milestone of `ExploreSpec::growth_milestones`), waits until the
//! mapper has ingested the whole exploration, takes the final map, evaluates it, chooses the task
//! (the two farthest targets, by truth), sends it to the planner as a goal, receives the result and
//! the truth of the executed commands, and writes the run folder
//! (docs/design.md#the-run-folder, the same files as `sm-batch`) with, in `metrics.json`, `lost` and the counters of every process.

mod evaluate;
mod failed;
mod live;
mod phase;
mod plan_run;
mod progress;
mod step;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::agent_log;
use crate::config::Config;
use crate::ipc::service::Role;
use crate::ipc::wire::Status;
use crate::process::startup;
use crate::process::{AgentError, CommonOptions, Stop, INFO, WARN};
use crate::report::{self, Metrics};

/// Options of `sm-collect`.
#[derive(Debug, Clone)]
pub struct CollectOptions {
    pub common: CommonOptions,
    /// The run folder.
    pub out: PathBuf,
    /// Show the progress line on stderr.
    pub progress: bool,
    /// Run the planned move between the two farthest targets.
    pub plan: bool,
    /// Threads for rho~ and the embedding.
    pub threads: usize,
    /// How long to wait for the planner's result.
    pub plan_timeout: Duration,
    /// How long a process may stay silent (no status) before the run is given up.
    pub peer_timeout: Duration,
    /// How long a role may have no live process before the run is given up.
    pub gone_after: Duration,
    /// When stopped by a signal, the reason is read from this file if it exists (the launcher
    /// writes why it stopped the run there).
    pub reason_file: Option<PathBuf>,
    /// While the agent explores, rewrite `growth.csv` and `growth.png` this often with the map
    /// as it stands (None: only at the end).
    pub live: Option<Duration>,
}

impl Default for CollectOptions {
    fn default() -> Self {
        CollectOptions {
            common: CommonOptions::default(),
            out: PathBuf::from("runs/agent"),
            progress: true,
            plan: true,
            threads: 2,
            plan_timeout: Duration::from_secs(120),
            peer_timeout: Duration::from_secs(30),
            gone_after: Duration::from_secs(10),
            reason_file: None,
            live: None,
        }
    }
}

/// A counter of a process's status; 0 if there is no status or no such counter.
fn counter(s: Option<&Status>, name: &str) -> u64 {
    s.and_then(|s| s.counter(name)).unwrap_or(0)
}

/// Runs `sm-collect` to the end of the run; returns the metrics written.
pub fn run(config: &Config, options: &CollectOptions) -> Result<Metrics, AgentError> {
    let started = Instant::now();
    // The run folder is made, probed and its space checked before joining the agent; the estimate
    // counts the mapper's snapshot, which scripts/run.sh keeps in the folder's agent/.
    report::preflight::prepare(&options.out, report::preflight::estimate_bytes(config, true))?;
    let (mut rt, mut peers) = startup::join(Role::Collect, config, &options.common)?;
    report::write_atomic(&options.out.join("config.toml"), config.to_toml().as_bytes())?;
    let mut ports = step::Ports::open(&rt.node, config, rt.incarnation)?;
    let mut collect = step::CollectState::new(config, options, started);
    agent_log!(INFO, "collect", "collecting agent {} into {}", rt.agent.name, options.out.display());
    let outcome = (|| loop {
        if let Some(stop) = rt.should_stop() {
            return Err(AgentError::StoppedEarly {
                reason: if stop == Stop::Signal { "signal" } else { "launcher gone" },
            });
        }
        if !collect.step(&mut rt, &mut peers, &mut ports)? {
            return Ok(());
        }
        rt.sleep(Duration::from_millis(10));
    })();
    collect.progress.end_line();
    if let Err(e) = outcome {
        let reason = match (&e, options.reason_file.as_deref().and_then(|f| std::fs::read_to_string(f).ok())) {
            (AgentError::StoppedEarly { .. }, Some(why)) => format!("stopped by the launcher: {}", why.trim()),
            _ => e.to_string(),
        };
        agent_log!(WARN, "collect", "the run failed: {reason}");
        if let Err(w) =
            failed::write_failed_run(config, &rt, &mut peers, &collect.lives, &options.out, &reason, started)
        {
            agent_log!(WARN, "collect", "could not write the failed run's metrics.json: {w}");
        }
        return Err(e);
    }
    collect.finish(&mut rt, &mut peers, &ports).inspect_err(|e| {
        // An unbalanced ledger is reported in a complete folder; any other failure leaves none.
        if !matches!(e, AgentError::LedgerUnbalanced(_)) {
            let _ = report::preflight::abandon(&options.out);
        }
    })
}
