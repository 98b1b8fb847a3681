//! The end of the run: the final statuses (once the body's samples are all acknowledged), the
//! evaluation of the final map as `sm-batch` does it, the planned move with the body's truth, and
//! the run folder with `metrics.json` (`lost`, the loss, every process's counters).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use super::counter;
use super::plan_run::{plan_run_of, plan_status_name};
use super::step::{CollectState, Ports};
use crate::config::Delta;
use crate::ipc::service::Role;
use crate::ipc::wire::{plan_status, state, Status, TruthRecord};
use crate::metric::{self, Metric};
use crate::pipeline;
use crate::process::ledger::Ledger;
use crate::process::{AgentError, Peers, Runtime};
use crate::report::{self, Metrics};

impl CollectState<'_> {
    /// Evaluates the final map, writes the run folder and publishes the last status (done);
    /// gives the metrics written.
    pub(super) fn finish(self, rt: &mut Runtime, peers: &mut Peers, ports: &Ports) -> Result<Metrics, AgentError> {
        let CollectState {
            config,
            options,
            started,
            world,
            body,
            total,
            mut growth,
            truth_tracker,
            plan_truth,
            final_map,
            result,
            mut timings,
            explore_done_at,
            live_refreshes,
            mut lives,
            ..
        } = self;
        let follower = &ports.follower;
        let Some((map, rho, snapshot)) = final_map else {
            return Err(AgentError::NoMap);
        };
        if map.len() < 2 {
            return Err(AgentError::Pipeline(pipeline::PipelineError::TooFewContacts(snapshot.contacts as usize)));
        }
        let [body_status, mapper_status, planner_status] = final_statuses(rt, peers);
        lives.see([body_status.as_ref(), mapper_status.as_ref(), planner_status.as_ref()]);

        // Evaluation, as sm-batch.
        let t = Instant::now();
        let metric =
            Metric { rho_tilde: metric::shortest_paths(&rho, options.threads), rho, members_used: map.members.len() };
        timings.insert("rho_tilde".into(), t.elapsed().as_secs_f64());
        let mut last = pipeline::growth_point(
            config,
            &body,
            &map,
            &metric.rho,
            total,
            snapshot.contacts as usize,
            options.threads,
        );
        last.body = world.len() - 1;
        growth.push(last);
        let evaluation = pipeline::evaluate(config, &body, &map, &metric, &mut timings);
        let world_fit = (!config.changes.is_empty() || counter(body_status.as_ref(), "world_changes") > 0)
            .then(|| pipeline::world_fit(config, &body, &map));
        let plan_run = result
            .as_ref()
            .filter(|(h, _)| h.status == plan_status::REACHED || h.status == plan_status::NOT_REACHED)
            .map(|(h, steps)| {
                let records = move_truth(&plan_truth, h.request_id, h.command_sequence, steps.len());
                plan_run_of(config, &body, h, steps, records.as_ref())
            });

        // From the first body's first babbling batch (a body restarted later starts its own clock).
        let babble_start = match lives.first_babble_unix_ns {
            0 => counter(body_status.as_ref(), "babble_start_unix_ns"),
            t => t,
        };
        let babble_end = counter(body_status.as_ref(), "babble_end_unix_ns");
        let mapped_at = counter(mapper_status.as_ref(), "mapped_unix_ns");
        let motor_seconds = (babble_end.saturating_sub(babble_start)) as f64 / 1e9;
        let end_to_end_seconds = (mapped_at.saturating_sub(babble_start)) as f64 / 1e9;
        timings.insert("explore".into(), motor_seconds);
        timings.insert("explore_and_map".into(), end_to_end_seconds);
        if let Some((h, _)) = result.as_ref() {
            timings.insert("plan".into(), h.plan_ns as f64 / 1e9);
            timings.insert("plan_execute".into(), h.execute_ns as f64 / 1e9);
        }
        let lost = counter(body_status.as_ref(), "samples_unacked");
        let mut ledger = Ledger::from_statuses(body_status.as_ref(), mapper_status.as_ref());
        ledger.samples_produced += lives.earlier_total(Role::Body, "samples");
        ledger.recovered.body_restarts = lives.restarts(Role::Body);
        ledger.recovered.planner_restarts = lives.restarts(Role::Planner);
        let calibration = counter(mapper_status.as_ref(), "calibration_contacts");
        let net_radius = counter(mapper_status.as_ref(), "net_radius_e9") as f64 / 1e9;
        let delta_rule = match config.map.delta {
            Delta::Fixed(_) => "config".to_string(),
            Delta::Auto => format!("auto: the smallest distance between the farthest-point targets of the first {calibration} contacts (map.calibration_contacts)"),
        };
        let mut extra: BTreeMap<String, Value> = BTreeMap::new();
        extra.insert("runtime".into(), json!("agent"));
        extra.insert("agent".into(), json!(rt.agent.name));
        extra.insert("outcome".into(), json!("complete"));
        extra.insert("lost".into(), json!(lost));
        if let Some(fit) = world_fit {
            extra.insert("world".into(), fit);
        }
        extra.insert("restarts".into(), lives.to_json());
        extra.insert("ledger".into(), json!(ledger));
        extra.insert(
            "loss".into(),
            json!({
                "samples_not_acknowledged_by_mapper": lost,
                "sample_batches_given_up_by_body": counter(body_status.as_ref(), "given_up_batches"),
                "sample_batch_gaps_at_mapper": counter(mapper_status.as_ref(), "stream_gaps"),
                "command_batch_gaps_at_body": counter(body_status.as_ref(), "command_gaps"),
                "map_feed_batch_gaps_at_planner": counter(planner_status.as_ref(), "map_feed_gaps"),
                "truth_batch_gaps_at_collect": truth_tracker.gaps,
                "refused": {
                    "commands_at_body": counter(body_status.as_ref(), "refused_commands") + counter(body_status.as_ref(), "malformed_commands"),
                    "samples_at_mapper": counter(mapper_status.as_ref(), "refused_batches") + counter(mapper_status.as_ref(), "foreign_envelope") + counter(mapper_status.as_ref(), "foreign_publisher"),
                    "goals_at_planner": counter(planner_status.as_ref(), "refused_goals"),
                },
            }),
        );
        extra.insert(
            "processes".into(),
            json!({
                "body": counters_json(body_status.as_ref()),
                "mapper": counters_json(mapper_status.as_ref()),
                "planner": counters_json(planner_status.as_ref()),
                "collect": { "growth_points": growth.len(), "live_refreshes": live_refreshes, "truth_batches": truth_tracker.received, "truth_gaps": truth_tracker.gaps, "map_snapshots": follower.counters.snapshots, "peak_memory_kib": crate::process::peak_memory_kib() },
            }),
        );
        extra.insert(
            "online".into(),
            json!({
                "contacts": counter(mapper_status.as_ref(), "contacts"),
                "members": map.members.len(),
                "outside_sets": counter(mapper_status.as_ref(), "outside_sets"),
                "dropped_by_net": counter(mapper_status.as_ref(), "dropped_by_net"),
                "thinned_by_net": counter(mapper_status.as_ref(), "thinned_by_net"),
                "net_members": config.map.net_members.unwrap_or(0),
                "net_radius": net_radius,
                "rho_error_bound": crate::map::online::rho_error_bound(config.map.member_cap, net_radius),
                "dropped_by_cap": counter(mapper_status.as_ref(), "dropped_by_cap"),
                "replaced_by_cap": counter(mapper_status.as_ref(), "replaced_by_cap"),
                "rho_updates": counter(mapper_status.as_ref(), "rho_updates"),
                "calibration_contacts": calibration,
                "missing_batches": counter(mapper_status.as_ref(), "stream_gaps"),
                "duplicate_batches": counter(mapper_status.as_ref(), "duplicate_batches"),
            }),
        );
        extra.insert(
            "throughput".into(),
            json!({
                "motor_samples_per_second": total as f64 / motor_seconds,
                "end_to_end_samples_per_second": total as f64 / end_to_end_seconds,
                "mapper_contacts_per_second": snapshot.contacts as f64 / end_to_end_seconds,
                "sample_batch_latency_ns": { "p50": counter(mapper_status.as_ref(), "latency_p50_ns"), "p99": counter(mapper_status.as_ref(), "latency_p99_ns") },
            }),
        );
        if let Some((h, _)) = result.as_ref() {
            extra.insert(
                "plan_latency_ms".into(),
                json!({ "plan": h.plan_ns as f64 / 1e6, "goal_to_first_command": h.first_command_ns as f64 / 1e6, "execute": h.execute_ns as f64 / 1e6, "map_kernel_sets": h.map_kernel_sets, "map_members": h.map_members, "status": plan_status_name(h.status) }),
            );
        }
        let peak_kib = [body_status.as_ref(), mapper_status.as_ref(), planner_status.as_ref()]
            .iter()
            .map(|s| counter(*s, "peak_memory_kib"))
            .sum::<u64>()
            + crate::process::peak_memory_kib();
        let mut metrics = Metrics {
            mapper: "online".into(),
            samples: total,
            contacts: snapshot.contacts as usize,
            samples_per_second: total as f64 / motor_seconds,
            threads: options.threads,
            peak_memory_mib: peak_kib as f64 / 1024.0,
            extra,
            ..pipeline::map_metrics(config, &map, delta_rule, &metric, &evaluation, plan_run.as_ref())
        };
        pipeline::write_tables(config, &options.out, &map, &evaluation, plan_run.as_ref())?;
        pipeline::write_growth(config, &options.out, &growth)?;
        pipeline::write_figures(config, &body, &options.out, &map, &evaluation, plan_run.as_ref(), &metrics)?;
        timings.insert("total".into(), started.elapsed().as_secs_f64());
        if let Some(t) = explore_done_at {
            timings.insert("report".into(), t.elapsed().as_secs_f64());
        }
        metrics.timings_s = timings;
        report::write_json(&options.out.join("metrics.json"), &metrics)?;
        if !ledger.balanced {
            return Err(AgentError::LedgerUnbalanced(ledger.summary()));
        }
        rt.publish_status(state::DONE, &[("growth_points", growth.len() as u64)], Duration::ZERO, true);
        Ok(metrics)
    }
}

/// Final statuses: wait until the body's samples are all acknowledged (the plan's included); the
/// body's, the mapper's and the planner's last statuses.
pub(super) fn final_statuses(rt: &Runtime, peers: &mut Peers) -> [Option<Status>; 3] {
    let settle = Instant::now();
    while settle.elapsed() < Duration::from_secs(2) {
        peers.poll_mismatch(rt.fingerprint);
        if peers.get(Role::Body, Duration::from_millis(300)).is_some_and(|s| s.counter("samples_unacked") == Some(0)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(150));
    peers.poll_mismatch(rt.fingerprint);
    let body_status = peers.get_any(Role::Body).copied();
    let mapper_status = peers.get_any(Role::Mapper).copied();
    let planner_status = peers.get_any(Role::Planner).copied();
    [body_status, mapper_status, planner_status]
}

pub(super) fn counters_json(s: Option<&Status>) -> Value {
    match s {
        None => Value::Null,
        Some(s) => {
            let mut m = serde_json::Map::new();
            m.insert("pid".into(), json!(s.pid));
            m.insert("state".into(), json!(state::name(s.state)));
            for (k, v) in s.counters() {
                m.insert(k, json!(v));
            }
            Value::Object(m)
        }
    }
}

/// The truth of a planned move: the truth batches of `request_id` up to the move's last command
/// batch (`last`), in order, each record's index counted from the move's first command. A move
/// executed closed loop sends its `commands` one batch each; an open-loop one, one batch.
fn move_truth(
    plan_truth: &BTreeMap<(u64, u64), Vec<TruthRecord>>,
    request_id: u64,
    last: u64,
    commands: usize,
) -> Option<Vec<TruthRecord>> {
    let first = last.saturating_sub(commands.saturating_sub(1) as u64);
    let mut records: Vec<TruthRecord> = Vec::new();
    for batch in plan_truth.range((request_id, first)..=(request_id, last)).map(|(_, b)| b) {
        let offset = records.len() as u32;
        records.extend(batch.iter().map(|r| TruthRecord { index: r.index + offset, ..*r }));
    }
    (!records.is_empty()).then_some(records)
}
