//! The soak's verdict: the checks (the ledger balanced with nothing lost, memory flat after the
//! warm-up, quality not falling, every killed process back within 2 s, a damaged snapshot found,
//! no process given up), the summary table and `soak.json`'s content (the files: `files.rs`).

use serde_json::{json, Value};

use super::monitor::{Monitor, Row, PROCESSES};
use crate::ipc::service::Role;
use crate::process::AgentError;

/// Memory may grow this much over the run after its warm-up.
pub const MEMORY_GROWTH_LIMIT: f64 = 0.05;
/// Quality may dip this much below its best so far (after the warm-up).
pub const QUALITY_DIP_LIMIT: f64 = 0.005;
/// A killed process must report again within this.
pub const BACK_LIMIT_S: f64 = 2.0;
/// Rows of a process that restarted less than this ago are left out of its memory check.
const SETTLED_S: f64 = 15.0;
/// Memory is judged over at least this much of the run after its warm-up (a shorter soak says
/// "too short to judge").
pub const MEMORY_SPAN_S: f64 = 60.0;

/// One check of the soak.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Check {
    pub name: String,
    pub passed: bool,
    pub detail: String,
}

/// What the soak found.
#[derive(Debug, Clone)]
pub struct SoakSummary {
    pub checks: Vec<Check>,
    pub table: String,
    pub json: Value,
}

impl SoakSummary {
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.passed)
    }
}

/// Memory growth of process `k` after the warm-up: the 90th percentile of the resident memory
/// over the last half of its settled rows against that of the first half, minus one (None: too
/// few rows). A high quantile, not a mean: a process whose memory is bounded but breathes (the
/// body's retained batches) comes back to the same high level, one that leaks passes it; and not
/// the largest value, which a moment's work (a measure of the map) sets.
pub(super) fn memory_growth(rows: &[Row], k: usize, warmup_s: f64) -> Option<(f64, f64, f64)> {
    let after: Vec<&Row> = rows.iter().filter(|r| r.t_s >= warmup_s).collect();
    let span = after.last().map_or(0.0, |r| r.t_s) - after.first().map_or(0.0, |r| r.t_s);
    let settled: Vec<f64> =
        after.iter().filter(|r| r.uptime_s[k] >= SETTLED_S).filter_map(|r| r.costs[k].map(|c| c.rss_mib)).collect();
    if settled.len() < 4 || span < MEMORY_SPAN_S {
        return None;
    }
    let half = settled.len() / 2;
    let (first, last) = (high(&settled[..half]), high(&settled[half..]));
    Some((first, last, last / first - 1.0))
}

/// The 90th percentile of `values`.
fn high(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v.get((v.len().saturating_sub(1) * 9) / 10).copied().unwrap_or(f64::NAN)
}

/// The deepest dip of `values` below their running best (0 when they never fall).
pub(super) fn deepest_dip(values: &[f64]) -> f64 {
    let mut best = f64::NEG_INFINITY;
    let mut dip: f64 = 0.0;
    for &v in values.iter().filter(|v| v.is_finite()) {
        best = best.max(v);
        dip = dip.max(best - v);
    }
    dip
}

impl Monitor<'_> {
    /// Checks, table, files.
    pub(super) fn summarise(&self, failure: Option<String>) -> Result<SoakSummary, AgentError> {
        let total_s = self.t_s();
        let warmup_s = self.options.warmup_fraction * total_s;
        let mut checks = Vec::new();
        let ledger = self.ledger.clone();
        checks.push(match &ledger {
            Some(l) => Check { name: "ledger".into(), passed: l.balanced && l.lost == 0, detail: l.summary() },
            None => Check { name: "ledger".into(), passed: false, detail: "no final statuses".into() },
        });
        // A killed process starts its memory again, and a killed mapper makes the body hold more
        // until the next one's snapshot: memory is judged on soaks that kill no process of the agent.
        let killed = self.faults.iter().any(|f| f.waited_for);
        for (k, name) in PROCESSES.iter().enumerate().filter(|(_, n)| **n != "tap") {
            checks.push(match memory_growth(&self.rows, k, warmup_s) {
                Some((first, last, growth)) => Check {
                    name: format!("memory {name}"),
                    passed: killed || growth <= MEMORY_GROWTH_LIMIT,
                    detail: format!(
                        "90th percentile {first:.1} -> {last:.1} MiB, first half to second half after warm-up ({:+.1}%){}",
                        100.0 * growth,
                        if killed { "; not judged: processes of the agent were killed" } else { "" }
                    ),
                },
                None => Check {
                    name: format!("memory {name}"),
                    passed: true,
                    detail: format!("not judged: under {MEMORY_SPAN_S:.0} s of settled rows after warm-up"),
                },
            });
        }
        let late: Vec<_> = self.quality.iter().filter(|q| q.t_s >= warmup_s).collect();
        let t: Vec<f64> = late.iter().map(|q| q.point.trustworthiness).collect();
        let c: Vec<f64> = late.iter().map(|q| q.point.continuity).collect();
        let dip = deepest_dip(&t).max(deepest_dip(&c));
        checks.push(Check {
            name: "quality".into(),
            passed: late.len() < 2 || dip <= QUALITY_DIP_LIMIT,
            detail: match (late.first(), late.last()) {
                (Some(a), Some(b)) if late.len() >= 2 => format!(
                    "{} measures after warm-up: trustworthiness {:.4} -> {:.4}, continuity {:.4} -> {:.4}, deepest dip {dip:.4}",
                    late.len(),
                    a.point.trustworthiness,
                    b.point.trustworthiness,
                    a.point.continuity,
                    b.point.continuity
                ),
                _ => format!("{} measures after warm-up: too few to judge", late.len()),
            },
        });
        let kills: Vec<_> = self.faults.iter().filter(|f| f.waited_for).collect();
        let slowest = kills.iter().map(|f| f.back_s.unwrap_or(f64::INFINITY)).fold(0.0, f64::max);
        checks.push(Check {
            name: "back within 2 s".into(),
            passed: slowest <= BACK_LIMIT_S,
            detail: if kills.is_empty() {
                "no process killed".into()
            } else {
                format!("{} processes killed, the slowest back in {slowest:.2} s", kills.len())
            },
        });
        for f in self.faults.iter().filter(|f| f.fault.starts_with("corrupt") && f.detail.starts_with("64 bytes")) {
            checks.push(Check {
                name: "damaged snapshot".into(),
                passed: f.detail.contains("was found"),
                detail: f.detail.clone(),
            });
        }
        checks.push(Check {
            name: "ran its course".into(),
            passed: failure.is_none() && !self.interrupted,
            detail: failure
                .clone()
                .unwrap_or_else(|| if self.interrupted { "interrupted".into() } else { "yes".into() }),
        });
        let table = self.table(&checks, total_s);
        let json = self.to_json(&checks, total_s, warmup_s);
        let summary = SoakSummary { checks, table, json };
        self.write_files(&summary)?;
        Ok(summary)
    }

    fn table(&self, checks: &[Check], total_s: f64) -> String {
        let samples = self.rows.last().map_or(0, |r| r.samples);
        let mut s = format!(
            "soak of {} (agent {}): {:.1} min, {} samples babbled ({:.2} M/s), {} faults, {} bad batches from a stranger\n",
            self.config.name,
            self.options.agent,
            total_s / 60.0,
            samples,
            samples as f64 / total_s.max(1e-9) / 1e6,
            self.faults.len(),
            self.hostile_sent.map_or("no".into(), |n| n.to_string()),
        );
        s += "  process   rss first -> last (MiB)   peak (MiB)   cpu mean %   restarts\n";
        let restarts = self.restarts();
        for (k, name) in PROCESSES.iter().enumerate() {
            let rss: Vec<f64> = self.rows.iter().filter_map(|r| r.costs[k].map(|c| c.rss_mib)).collect();
            let cpu: Vec<f64> =
                self.rows.iter().filter_map(|r| r.costs[k].map(|c| c.cpu_percent)).filter(|v| v.is_finite()).collect();
            s += &format!(
                "  {name:<8}  {:>8.1} -> {:>8.1}      {:>8.1}     {:>8.1}     {}\n",
                rss.first().copied().unwrap_or(f64::NAN),
                rss.last().copied().unwrap_or(f64::NAN),
                rss.iter().copied().fold(f64::NAN, f64::max),
                cpu.iter().sum::<f64>() / cpu.len().max(1) as f64,
                restarts.get(k).map_or("-".into(), |n| n.to_string()),
            );
        }
        for c in checks {
            s += &format!("  [{}] {}: {}\n", if c.passed { " ok " } else { "FAIL" }, c.name, c.detail);
        }
        s
    }

    fn to_json(&self, checks: &[Check], total_s: f64, warmup_s: f64) -> Value {
        let memory: Value = PROCESSES
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let g = memory_growth(&self.rows, k, warmup_s);
                (
                    name.to_string(),
                    json!({ "first_mib": g.map(|g| g.0), "last_mib": g.map(|g| g.1), "growth": g.map(|g| g.2) }),
                )
            })
            .collect::<serde_json::Map<_, _>>()
            .into();
        let finals: serde_json::Map<String, Value> = [Role::Body, Role::Mapper, Role::Planner]
            .iter()
            .zip(&self.final_statuses)
            .map(|(r, s)| {
                let counters = s.map_or(Value::Null, |s| {
                    s.counters().into_iter().map(|(k, v)| (k, json!(v))).collect::<serde_json::Map<_, _>>().into()
                });
                (r.name().to_string(), counters)
            })
            .collect();
        json!({
            "name": self.config.name,
            "agent": self.options.agent,
            "seconds": total_s,
            "warmup_seconds": warmup_s,
            "samples": self.rows.last().map_or(0, |r| r.samples),
            "passed": checks.iter().all(|c| c.passed),
            "checks": checks,
            "ledger": self.ledger,
            "restarts": self.lives.to_json(),
            "memory": memory,
            "quality": self.quality.last().map(|q| json!({ "trustworthiness": q.point.trustworthiness, "continuity": q.point.continuity, "samples": q.point.samples })),
            "faults": self.faults.iter().map(|f| json!({ "t_s": f.t_s, "fault": f.fault, "back_s": f.back_s, "detail": f.detail })).collect::<Vec<_>>(),
            "hostile_sent": self.hostile_sent,
            "foreign_refused": self.ledger.as_ref().map(|l| l.foreign.envelope + l.foreign.other_publisher),
            "final_statuses": finals,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::soak::probe::Cost;

    fn row(t_s: f64, rss: f64, up: f64) -> Row {
        Row {
            t_s,
            samples: 0,
            ingested: 0,
            kernel_sets: 0,
            members: 0,
            costs: [Some(Cost { rss_mib: rss, cpu_percent: 1.0 }); 5],
            uptime_s: [up; 5],
        }
    }

    #[test]
    fn memory_that_levels_off_passes_and_memory_that_climbs_fails() {
        let flat: Vec<Row> =
            (0..60).map(|i| row(2.0 * i as f64, 100.0 + if i < 20 { i as f64 } else { 20.0 }, 100.0)).collect();
        let (_, _, g) = memory_growth(&flat, 1, 40.0).unwrap();
        assert!(g.abs() < 1e-9, "{g}");
        let climbing: Vec<Row> = (0..60).map(|i| row(2.0 * i as f64, 100.0 + i as f64, 100.0)).collect();
        let (_, _, g) = memory_growth(&climbing, 1, 40.0).unwrap();
        assert!(g > MEMORY_GROWTH_LIMIT, "{g}");
        // A process that just restarted is left out until it settles.
        let restarted: Vec<Row> = (0..60)
            .map(|i| row(2.0 * i as f64, if i > 50 { 10.0 } else { 100.0 }, if i > 50 { 2.0 } else { 100.0 }))
            .collect();
        let (_, last, _) = memory_growth(&restarted, 1, 40.0).unwrap();
        assert_eq!(last, 100.0);
        // A moment's spike is not growth.
        let spiked: Vec<Row> =
            (0..60).map(|i| row(2.0 * i as f64, if i == 55 { 200.0 } else { 100.0 }, 100.0)).collect();
        let (_, _, g) = memory_growth(&spiked, 1, 40.0).unwrap();
        assert!(g.abs() < 1e-9, "{g}");
        // Too short after the warm-up to judge.
        assert!(memory_growth(&flat[..40], 1, 40.0).is_none());
    }

    #[test]
    fn a_dip_is_measured_from_the_best_so_far() {
        assert_eq!(deepest_dip(&[0.9, 0.95, 0.96]), 0.0);
        assert!((deepest_dip(&[0.9, 0.99, 0.97, 0.995]) - 0.02).abs() < 1e-12);
        assert_eq!(deepest_dip(&[f64::NAN, 0.5]), 0.0);
    }
}
