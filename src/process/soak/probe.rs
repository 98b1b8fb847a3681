//! What each process costs, read from `/proc`: resident memory (`VmRSS`) and CPU time (user and
//! system, as a percentage of one core since the last look).

use std::collections::HashMap;
use std::time::Instant;

/// One look at a process.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Cost {
    pub(super) rss_mib: f64,
    /// Percent of one core since the previous look at the same PID (NaN at the first).
    pub(super) cpu_percent: f64,
}

/// Looks at processes, remembering each PID's CPU time for the next look.
#[derive(Debug, Default)]
pub(super) struct Probe {
    last: HashMap<u32, (u64, Instant)>,
}

impl Probe {
    /// The cost of `pid`, None if it is not there.
    pub(super) fn look(&mut self, pid: u32) -> Option<Cost> {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
        let rss_kib: f64 = status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())?;
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
        let ticks = cpu_ticks(&stat)?;
        let now = Instant::now();
        let cpu_percent = match self.last.insert(pid, (ticks, now)) {
            Some((before, at)) if now > at => {
                let seconds = (ticks.saturating_sub(before)) as f64 / ticks_per_second();
                100.0 * seconds / (now - at).as_secs_f64()
            }
            _ => f64::NAN,
        };
        Some(Cost { rss_mib: rss_kib / 1024.0, cpu_percent })
    }
}

/// utime + stime of a `/proc/PID/stat` line (fields 14 and 15; the command name, in parentheses,
/// may hold spaces).
fn cpu_ticks(stat: &str) -> Option<u64> {
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // After the name come the state (field 3) and on: utime is field 14, stime 15.
    let utime: u64 = fields.get(11)?.parse().ok()?;
    let stime: u64 = fields.get(12)?.parse().ok()?;
    Some(utime + stime)
}

fn ticks_per_second() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_is_read_past_a_name_with_spaces() {
        let stat = "4242 (a (strange) name) S 1 2 3 4 5 6 7 8 9 10 250 17 0 0 20 0 1 0";
        assert_eq!(cpu_ticks(stat), Some(267));
        assert_eq!(cpu_ticks("garbage"), None);
    }

    #[test]
    fn this_process_is_seen_and_a_busy_loop_costs_cpu() {
        let mut p = Probe::default();
        let me = std::process::id();
        let first = p.look(me).expect("this process");
        assert!(first.rss_mib > 0.5 && first.cpu_percent.is_nan(), "{first:?}");
        // Busy until this process has used 0.1 s more of CPU, however loaded the machine is.
        let ticks = || cpu_ticks(&std::fs::read_to_string(format!("/proc/{me}/stat")).unwrap()).unwrap();
        let start = ticks();
        let mut x = 0u64;
        while ticks() < start + (ticks_per_second() / 10.0).ceil() as u64 {
            for _ in 0..100_000 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
            }
        }
        std::hint::black_box(x);
        let second = p.look(me).unwrap();
        assert!(second.cpu_percent > 0.0 && second.cpu_percent.is_finite(), "{second:?}");
        assert!(p.look(u32::MAX).is_none());
    }
}
