//! `sm-tap echo`: one service's messages decoded, one JSON object a line (`{"service", "header",
//! "records", "count"}`), for a person or for `jq`. Decoding goes through the wire layout table,
//! so every field is shown by its name. At the end it says on stderr how many messages it printed
//! and how many it missed (a reader slower than the stream loses its own oldest messages).

use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::ipc::raw;
use crate::ipc::service::Agent;
use crate::ipc::wire::{decode, layouts};
use crate::process::{quiet_iceoryx, AgentError, Seen, SequenceTracker};

/// What `echo` prints of each message.
#[derive(Debug, Clone, Copy)]
pub struct EchoLimits {
    /// Stop after this many messages (0: no limit).
    pub count: u64,
    /// Print at most this many records of a message (the line says how many it had).
    pub records: usize,
    /// Stop after this long (0: no limit).
    pub seconds: f64,
}

/// Prints `which` decoded until a limit is reached or the tap is interrupted.
pub fn echo(agent: &Agent, which: &str, limits: EchoLimits) -> Result<(), AgentError> {
    quiet_iceoryx();
    let spec = super::hz::services(std::slice::from_ref(&which.to_string()))?.remove(0);
    let node = agent.node("sm-tap-echo")?;
    let mut sub = raw::subscribe(&node, &spec, None)?;
    let table = layouts();
    let (mut printed, mut missed, mut tracker) = (0u64, 0u64, SequenceTracker::default());
    let started = Instant::now();
    let done = |printed: u64| {
        (limits.count > 0 && printed >= limits.count)
            || (limits.seconds > 0.0 && started.elapsed().as_secs_f64() >= limits.seconds)
    };
    while !done(printed) {
        while !done(printed)
            && sub.receive_with(&mut |v| {
                if let Seen::AfterGap { missing } = tracker.see(&v.envelope) {
                    missed += missing;
                }
                let records: Vec<Value> = match spec.record {
                    Some(t) if v.count > 0 => v
                        .records
                        .chunks_exact(v.records.len() / v.count)
                        .take(limits.records)
                        .map(|r| decode(table, t, r))
                        .collect(),
                    _ => Vec::new(),
                };
                let line = json!({
                    "service": spec.name,
                    "header": decode(table, spec.header, v.header),
                    "count": v.count,
                    "records": records,
                });
                crate::say!("{}\n", line);
                printed += 1;
            })?
        {}
        if node.wait(Duration::from_millis(2)).is_err() {
            break;
        }
    }
    eprintln!("{}: {printed} messages printed, {missed} missed", spec.name);
    Ok(())
}
