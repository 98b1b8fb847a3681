//! `sm-tap hz`: every service of the agent (or the ones named) measured at once, interval by
//! interval: messages, records and motor samples per second, MB/s, the latency from the
//! publisher's timestamp to this reader (p50, p99, max), and the messages this reader missed
//! (gaps in the sender's sequence numbers). It borrows each message and copies nothing, and
//! sleeps on the node between polls, so it costs little; like every reader it subscribes with the
//! services' overflow, so a stopped or slow tap loses its own messages and never the agent's.

use std::time::{Duration, Instant};

use crate::ipc::raw::{self, RawSubscriber, ServiceSpec};
use crate::ipc::service::{Agent, IpcError, Srv};
use crate::ipc::wire::{now_unix_ns, values_from, SampleHeader, WireValue};
use crate::process::{quiet_iceoryx, AgentError, Seen, SequenceTracker};
use iceoryx2::prelude::*;

/// One service over one interval.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HzRow {
    pub service: String,
    pub messages: u64,
    pub records: u64,
    /// Motor samples the messages account for (the body's sample batches only).
    pub samples: u64,
    pub bytes: u64,
    pub missed: u64,
    /// Publisher's timestamp to receipt, ns, one per message (sorted by `take`).
    pub latency_ns: Vec<u64>,
}

impl HzRow {
    /// The `q`-quantile of the latencies, ms (NaN with no message).
    pub fn latency_ms(&self, q: f64) -> f64 {
        if self.latency_ns.is_empty() {
            return f64::NAN;
        }
        let i = ((self.latency_ns.len() - 1) as f64 * q).round() as usize;
        self.latency_ns[i] as f64 / 1e6
    }
}

struct Metered {
    sub: Box<dyn RawSubscriber>,
    tracker: SequenceTracker,
    row: HzRow,
}

/// Subscribers on a set of services and their figures since the last `take`.
pub struct Meter {
    wanted: Vec<ServiceSpec>,
    open: Vec<Metered>,
    /// Services that refused this reader a place (see `qos::attach`).
    refused: Vec<String>,
}

impl Meter {
    pub fn new(wanted: Vec<ServiceSpec>) -> Meter {
        Meter { wanted, open: Vec::new(), refused: Vec::new() }
    }

    /// Subscribes to the wanted services that exist now (an agent's services appear as its
    /// processes start).
    pub fn open_new(&mut self, node: &Node<Srv>) {
        for spec in &self.wanted {
            if self.open.iter().any(|m| m.sub.spec() == spec) {
                continue;
            }
            match raw::subscribe(node, spec, None) {
                Ok(sub) => {
                    let row = HzRow { service: spec.name.clone(), ..HzRow::default() };
                    self.open.push(Metered { sub, tracker: SequenceTracker::default(), row });
                    self.refused.retain(|r| r != &spec.name);
                }
                // No place for one more tool: said once (a place may free up: tried again).
                Err(e @ IpcError::NoPlace { .. }) if !self.refused.contains(&spec.name) => {
                    eprintln!("sm-tap hz: {spec_name} not measured: {e}", spec_name = spec.name);
                    self.refused.push(spec.name.clone());
                }
                Err(_) => {}
            }
        }
        let order = |m: &Metered| self.wanted.iter().position(|w| w == m.sub.spec());
        self.open.sort_by_key(order);
    }

    /// Takes every waiting message; returns how many.
    pub fn poll(&mut self) -> Result<u64, AgentError> {
        let mut taken = 0;
        for m in &mut self.open {
            let is_samples = m.sub.spec().header == SampleHeader::TYPE_NAME;
            let (row, tracker) = (&mut m.row, &mut m.tracker);
            while m.sub.receive_with(&mut |v| {
                row.messages += 1;
                row.records += v.count as u64;
                row.bytes += (v.header.len() + v.records.len()) as u64;
                if let Seen::AfterGap { missing } = tracker.see(&v.envelope) {
                    row.missed += missing;
                }
                if v.envelope.sent_unix_ns > 0 {
                    row.latency_ns.push(now_unix_ns().saturating_sub(v.envelope.sent_unix_ns));
                }
                if is_samples {
                    row.samples += values_from::<SampleHeader>(v.header).map_or(0, |h| h[0].executed);
                }
            })? {
                taken += 1;
            }
        }
        Ok(taken)
    }

    /// The figures since the last call, one row per open service; starts the next interval.
    pub fn take(&mut self) -> Vec<HzRow> {
        self.open
            .iter_mut()
            .map(|m| {
                let fresh = HzRow { service: m.row.service.clone(), ..HzRow::default() };
                let mut row = std::mem::replace(&mut m.row, fresh);
                row.latency_ns.sort_unstable();
                row
            })
            .collect()
    }
}

/// The table of one interval of `seconds`.
pub fn format_rows(rows: &[HzRow], seconds: f64) -> String {
    let mut out = format!(
        "{:<20} {:>8} {:>11} {:>11} {:>8} {:>26} {:>7}\n",
        "service", "msg/s", "records/s", "samples/s", "MB/s", "latency ms p50/p99/max", "missed"
    );
    for r in rows {
        let per_s = |n: u64| n as f64 / seconds;
        let latency = if r.latency_ns.is_empty() {
            "-".to_string()
        } else {
            format!("{:.3}/{:.3}/{:.3}", r.latency_ms(0.5), r.latency_ms(0.99), r.latency_ms(1.0))
        };
        let samples = if r.samples > 0 { format!("{:.0}", per_s(r.samples)) } else { "-".to_string() };
        out.push_str(&format!(
            "{:<20} {:>8.0} {:>11.0} {:>11} {:>8.2} {:>26} {:>7}\n",
            r.service,
            per_s(r.messages),
            per_s(r.records),
            samples,
            per_s(r.bytes) / 1e6,
            latency,
            r.missed
        ));
    }
    out
}

/// Measures `which` (every service when empty) and prints a table every `interval_s`, for
/// `seconds` (0: until interrupted).
pub fn hz(agent: &Agent, which: &[String], seconds: f64, interval_s: f64) -> Result<(), AgentError> {
    quiet_iceoryx();
    let wanted = if which.is_empty() { raw::catalogue() } else { services(which)? };
    let node = agent.node("sm-tap-hz")?;
    let mut meter = Meter::new(wanted);
    let started = Instant::now();
    let (mut tick, mut opened) = (Instant::now(), Instant::now());
    meter.open_new(&node);
    while seconds <= 0.0 || started.elapsed().as_secs_f64() < seconds {
        meter.poll()?;
        // Services appear as the agent's processes start: look for new ones twice a second.
        if opened.elapsed() >= Duration::from_millis(500) {
            meter.open_new(&node);
            opened = Instant::now();
        }
        let dt = tick.elapsed().as_secs_f64();
        if dt >= interval_s {
            crate::say!("{}\n", format_rows(&meter.take(), dt));
            tick = Instant::now();
        }
        if node.wait(Duration::from_millis(2)).is_err() {
            break;
        }
    }
    Ok(())
}

/// The catalogue entries of `names`; an unknown name is a usage error naming the known ones.
pub fn services(names: &[String]) -> Result<Vec<ServiceSpec>, AgentError> {
    raw::find_all(names).map_err(|(name, known)| AgentError::UnknownService { name, known })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_print_rates_per_second_and_latency_quantiles() {
        let row = HzRow {
            service: "sm/body/samples".into(),
            messages: 20,
            records: 140,
            samples: 20 * 16384,
            bytes: 2_000_000,
            missed: 3,
            latency_ns: (1..=100).map(|i| i * 10_000).collect(),
        };
        assert_eq!(row.latency_ms(0.5), 0.51);
        assert_eq!(row.latency_ms(1.0), 1.0);
        let table = format_rows(&[row, HzRow { service: "sm/map/changes".into(), ..HzRow::default() }], 2.0);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 3);
        let cells: Vec<&str> = lines[1].split_whitespace().collect();
        assert_eq!(cells, ["sm/body/samples", "10", "70", "163840", "1.00", "0.510/0.990/1.000", "3"]);
        assert!(lines[2].contains(" - "), "{}", lines[2]);
    }
}
