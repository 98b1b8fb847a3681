//! The progress line for the whole agent on stderr, from the processes' statuses: redrawn in
//! place every 200 ms on a terminal, a new line every 5 s otherwise.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use super::counter;
use super::phase::Phase;
use crate::ipc::wire::Status;

/// The progress line's state.
pub(super) struct Progress {
    /// Show the line at all (`CollectOptions::progress`).
    enabled: bool,
    last: Instant,
    terminal: bool,
    /// Babbling rate: when measured, samples then, samples per second.
    rate: (Instant, u64, f64),
}

impl Progress {
    pub(super) fn new(enabled: bool) -> Progress {
        Progress {
            enabled,
            last: Instant::now() - Duration::from_secs(10),
            terminal: std::io::stderr().is_terminal(),
            rate: (Instant::now(), 0u64, 0.0f64),
        }
    }

    /// Ends the line redrawn in place, before anything else is written (on a terminal).
    pub(super) fn end_line(&self) {
        if self.enabled && self.terminal {
            eprintln!();
        }
    }

    /// Shows the line if it is time.
    pub(super) fn show(
        &mut self,
        agent: &str,
        total: u64,
        body: Option<&Status>,
        mapper: Option<&Status>,
        phase: Phase,
    ) {
        if self.enabled && self.last.elapsed() >= Duration::from_millis(if self.terminal { 200 } else { 5000 }) {
            self.last = Instant::now();
            let samples = counter(body, "samples");
            let babble_start = counter(body, "babble_start_unix_ns");
            let babble_end = counter(body, "babble_end_unix_ns");
            if babble_end > babble_start {
                self.rate = (Instant::now(), samples, samples as f64 / ((babble_end - babble_start) as f64 / 1e9));
            }
            let line = format!(
                "agent {}: samples {}/{} ({:.0}%)  contacts {}  kernel sets {}  {} samples/s  mapper queue {}  unacked {}  [{}]",
                agent,
                human(samples as f64),
                human(total as f64),
                100.0 * samples as f64 / total.max(1) as f64,
                human(counter(mapper, "contacts") as f64),
                counter(mapper, "kernel_sets"),
                human(self.rate.2),
                counter(mapper, "pending"),
                counter(body, "samples_unacked"),
                match phase {
                    Phase::Exploring => "exploring",
                    Phase::FinalSnapshot => "taking the map",
                    Phase::WaitPlanner | Phase::Planning { .. } | Phase::PlanTruth { .. } => "planned move",
                    Phase::Done => "done",
                }
            );
            if self.terminal {
                eprint!("\r{line:<150}");
                let _ = std::io::stderr().flush();
            } else {
                eprintln!("{line}");
            }
        }
    }
}

/// A compact number: 12.3k, 4.56M.
fn human(v: f64) -> String {
    if v >= 1e9 {
        format!("{:.2}G", v / 1e9)
    } else if v >= 1e6 {
        format!("{:.2}M", v / 1e6)
    } else if v >= 1e3 {
        format!("{:.1}k", v / 1e3)
    } else {
        format!("{v:.0}")
    }
}
