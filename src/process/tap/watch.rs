//! `sm-tap watch`: one service's rates, sequence gaps, and its latest header and first record.

use std::fmt::Debug;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use crate::ipc::qos::{attach, Port};
use crate::ipc::service::{self, names, Role, Srv};
use crate::ipc::service::{Agent, IpcError};
use crate::ipc::wire::*;
use crate::process::{quiet_iceoryx, AgentError, Seen, SequenceTracker};

/// One line about a message: the envelope, then the rest of the header.
fn envelope_line(e: &Envelope) -> String {
    format!("protocol {} scenario {:016x} from {:016x} seq {}", e.protocol, e.fingerprint, e.incarnation, e.sequence)
}

struct Rates {
    messages: u64,
    records: u64,
    bytes: u64,
    tracker: SequenceTracker,
    last: String,
}

fn watch_generic<F: FnMut(&mut Rates) -> bool>(
    node: &Node<Srv>,
    name: &str,
    seconds: f64,
    mut poll: F,
) -> Result<(), AgentError> {
    let started = Instant::now();
    let mut tick = Instant::now();
    let mut r = Rates { messages: 0, records: 0, bytes: 0, tracker: SequenceTracker::default(), last: String::new() };
    crate::say!("{}\n", format_args!("watching {name} (Ctrl-C to stop)"));
    while seconds <= 0.0 || started.elapsed().as_secs_f64() < seconds {
        while poll(&mut r) {}
        let dt = tick.elapsed().as_secs_f64();
        if dt >= 1.0 {
            crate::say!(
                "{}\n",
                format_args!(
                    "{name}: {:.0} msg/s  {:.0} records/s  {:.2} MB/s  gaps {}  duplicates {}\n  last: {}",
                    r.messages as f64 / dt,
                    r.records as f64 / dt,
                    r.bytes as f64 / dt / 1e6,
                    r.tracker.gaps,
                    r.tracker.duplicates,
                    if r.last.is_empty() { "(nothing yet)" } else { &r.last }
                )
            );
            r.messages = 0;
            r.records = 0;
            r.bytes = 0;
            tick = Instant::now();
        }
        if node.wait(Duration::from_millis(5)).is_err() {
            break;
        }
    }
    Ok(())
}

fn watch_slices<T: Debug + ZeroCopySend + 'static, H: Debug + ZeroCopySend + 'static>(
    node: &Node<Srv>,
    name: &str,
    seconds: f64,
    envelope: fn(&H) -> Envelope,
    describe: fn(&H) -> String,
) -> Result<(), AgentError> {
    let factory = service::open_existing_slices::<T, H>(node, name)?;
    let sub = attach(node, &factory, name, Port::Subscriber, || {
        factory.subscriber_builder().create().map_err(|e| IpcError::Port {
            name: name.to_string(),
            port: "subscriber",
            detail: e.to_string(),
        })
    })?;
    watch_generic(node, name, seconds, |r| match sub.receive() {
        Ok(Some(s)) => {
            let h = s.user_header();
            if let Seen::AfterGap { .. } = r.tracker.see(&envelope(h)) {}
            r.messages += 1;
            r.records += s.payload().len() as u64;
            r.bytes += (std::mem::size_of_val(s.payload()) + std::mem::size_of::<H>()) as u64;
            let text = format!(
                "{} | {} | {} records{}",
                envelope_line(&envelope(h)),
                describe(h),
                s.payload().len(),
                s.payload().first().map_or(String::new(), |x| format!(", first {x:?}"))
            );
            r.last = if text.len() > 500 {
                format!(
                    "{}...",
                    &text[..text.char_indices().take_while(|(i, _)| *i < 500).last().map_or(0, |(i, _)| i)]
                )
            } else {
                text
            };
            true
        }
        _ => false,
    })
}

fn watch_single<T: Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<Srv>,
    name: &str,
    seconds: f64,
    envelope: fn(&T) -> Envelope,
) -> Result<(), AgentError> {
    let factory = service::open_existing_single::<T>(node, name)?;
    let sub = attach(node, &factory, name, Port::Subscriber, || {
        factory.subscriber_builder().create().map_err(|e| IpcError::Port {
            name: name.to_string(),
            port: "subscriber",
            detail: e.to_string(),
        })
    })?;
    watch_generic(node, name, seconds, |r| match sub.receive() {
        Ok(Some(s)) => {
            let v = *s.payload();
            r.tracker.see(&envelope(&v));
            r.messages += 1;
            r.records += 1;
            r.bytes += std::mem::size_of::<T>() as u64;
            let text = format!("{v:?}");
            r.last = if text.len() > 600 {
                format!(
                    "{}...",
                    &text[..text.char_indices().take_while(|(i, _)| *i < 600).last().map_or(0, |(i, _)| i)]
                )
            } else {
                text
            };
            true
        }
        _ => false,
    })
}

/// The services `watch` knows, by short or full name.
pub const WATCHABLE: &[&str] = &[
    "commands",
    "samples",
    "truth",
    "ack",
    "changes",
    "requests",
    "snapshot",
    "goals",
    "results",
    "status/body",
    "status/mapper",
    "status/planner",
    "status/collect",
];

/// Watches one service for `seconds` (0: until interrupted).
pub fn watch(agent: &Agent, which: &str, seconds: f64) -> Result<(), AgentError> {
    quiet_iceoryx();
    let node = agent.node("sm-tap")?;
    let short = which.trim_start_matches("sm/");
    match short {
        "commands" | "motor/commands" => watch_slices::<MotorCommand, CommandHeader>(
            &node,
            names::COMMANDS,
            seconds,
            |h| h.envelope,
            |h| format!("origin {} walk {} first step {} count {}", h.origin, h.walk, h.first_step, h.count),
        ),
        "samples" | "body/samples" => watch_slices::<SampleRecord, SampleHeader>(
            &node,
            names::SAMPLES,
            seconds,
            |h| h.envelope,
            |h| {
                format!(
                    "answers command {} ({} executed, {} contacts, walk {} step {})",
                    h.command_sequence, h.executed, h.contacts, h.walk, h.first_step
                )
            },
        ),
        "truth" | "body/truth" => watch_slices::<TruthRecord, TruthHeader>(
            &node,
            names::TRUTH,
            seconds,
            |h| h.envelope,
            |h| format!("command {} origin {} ({} executed)", h.command_sequence, h.origin, h.executed),
        ),
        "ack" | "mapper/ack" => watch_single::<SampleAck>(&node, names::SAMPLE_ACK, seconds, |v| v.envelope),
        "changes" | "map/changes" => watch_slices::<MapChange, MapHeader>(
            &node,
            names::MAP_CHANGES,
            seconds,
            |h| h.envelope,
            |h| {
                format!(
                    "{} sets, {} members, delta {:.4}, {} batches ingested",
                    h.kernel_sets, h.members, h.delta, h.ingested_batches
                )
            },
        ),
        "requests" | "map/requests" => {
            watch_single::<SnapshotRequest>(&node, names::SNAPSHOT_REQUESTS, seconds, |v| v.envelope)
        }
        "snapshot" | "map/snapshot" => watch_slices::<MapChange, SnapshotHeader>(
            &node,
            names::SNAPSHOT,
            seconds,
            |h| h.envelope,
            |h| format!("request {:016x} part {}/{} ({} sets)", h.request_id, h.part + 1, h.parts, h.kernel_sets),
        ),
        "goals" | "plan/goals" => watch_single::<Goal>(&node, names::GOALS, seconds, |v| v.envelope),
        "results" | "plan/results" => watch_slices::<PlanStep, PlanResultHeader>(
            &node,
            names::PLAN_RESULTS,
            seconds,
            |h| h.envelope,
            |h| {
                format!(
                    "request {} status {} {} -> {} contact {:.2}",
                    h.request_id, h.status, h.start_set, h.goal_set, h.contact_fraction
                )
            },
        ),
        s if s.starts_with("status/") => match Role::parse(&s["status/".len()..]) {
            Some(r) => watch_single::<Status>(&node, &names::status(r), seconds, |v| v.envelope),
            None => Err(AgentError::UnknownRole(s["status/".len()..].to_string())),
        },
        _ => Err(AgentError::UnknownService { name: which.to_string(), known: WATCHABLE.join(", ") }),
    }
}
