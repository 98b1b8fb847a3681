//! A run that fails still says what it knows: `metrics.json` with `outcome` "failed", the
//! reason, the ledger from the processes' last statuses, each role's restarts and every
//! process's counters. (A complete run's `metrics.json` says `outcome` "complete".)

use std::time::Instant;

use serde_json::json;

use super::evaluate::{counters_json, final_statuses};
use crate::config::Config;
use crate::process::ledger::Ledger;
use crate::process::lives::Lives;
use crate::process::{AgentError, Peers, Runtime};
use crate::report;

/// Writes the failed run's `metrics.json` into `out`.
pub(super) fn write_failed_run(
    config: &Config,
    rt: &Runtime,
    peers: &mut Peers,
    lives: &Lives,
    out: &std::path::Path,
    reason: &str,
    started: Instant,
) -> Result<(), AgentError> {
    let [body, mapper, planner] = final_statuses(rt, peers);
    let ledger = Ledger::from_statuses(body.as_ref(), mapper.as_ref());
    let metrics = json!({
        "name": config.name,
        "runtime": "agent",
        "agent": rt.agent.name,
        "outcome": "failed",
        "failure": reason,
        "ledger": ledger,
        "restarts": lives.to_json(),
        "samples": config.explore.samples(),
        "samples_ingested": mapper.as_ref().and_then(|s| s.counter("samples_ingested")).unwrap_or(0),
        "processes": {
            "body": counters_json(body.as_ref()),
            "mapper": counters_json(mapper.as_ref()),
            "planner": counters_json(planner.as_ref()),
        },
        "timings_s": { "total": started.elapsed().as_secs_f64() },
    });
    report::write_json(&out.join("metrics.json"), &metrics)?;
    Ok(())
}
