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

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::agent_log;
use crate::config::{Config, Delta, PlanVariant};
use crate::ipc::service::{self, names, qos, Role, Wakers};
use crate::ipc::wire::{
    self, goal, plan_status, state, Goal, Kind, Origin, PlanResultHeader, PlanStep, Status, TruthHeader, TruthRecord,
};
use crate::map::KernelMap;
use crate::metric::{self, Metric};
use crate::motor::JOINTS;
use crate::pipeline::{self, GrowthPoint, PlanRun};
use crate::plan::{Command, Execution, Plan};
use crate::process::replica::MapFollower;
use crate::process::startup;
use crate::process::{AgentError, CommonOptions, Seen, SequenceTracker, Stop, INFO, WARN};
use crate::report::{self, Metrics, PlanMetrics};
use crate::world::{Body, Tips};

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
        }
    }
}

/// Where the run stands.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Exploring,
    FinalSnapshot,
    WaitPlanner,
    Planning { request_id: u64, sent: Instant },
    PlanTruth { until: Instant },
    Done,
}

fn counters_json(s: Option<&Status>) -> Value {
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

fn counter(s: Option<&Status>, name: &str) -> u64 {
    s.and_then(|s| s.counter(name)).unwrap_or(0)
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

/// Runs `sm-collect` to the end of the run; returns the metrics written.
pub fn run(config: &Config, options: &CollectOptions) -> Result<Metrics, AgentError> {
    let started = Instant::now();
    let (mut rt, mut peers) = startup::join(Role::Collect, config, &options.common)?;
    report::create_dir(&options.out)?;
    report::write_atomic(&options.out.join("config.toml"), config.to_toml().as_bytes())?;

    let node = &rt.node;
    // Subscribed to right before the planned move: the babbling's truth is not needed here.
    let truth_factory = service::open_slices::<TruthRecord, TruthHeader>(node, names::TRUTH, qos::TRUTH)?;
    let mut truth: Option<iceoryx2::port::subscriber::Subscriber<service::Srv, [TruthRecord], TruthHeader>> = None;
    let results_factory =
        service::open_slices::<PlanStep, PlanResultHeader>(node, names::PLAN_RESULTS, qos::PLAN_RESULTS)?;
    let results = service::subscriber(&results_factory, names::PLAN_RESULTS, qos::PLAN_RESULTS)?;
    let goals_factory = service::open_single::<Goal>(node, names::GOALS, qos::GOALS)?;
    let goals = service::single_publisher(&goals_factory, names::GOALS)?;
    let wake_planner = Wakers::new(node, &[Role::Planner])?;
    let mut follower = MapFollower::new(node, config, "collect", rt.incarnation, false)?;
    let _ = results.has_samples();

    let body = Body::new(config);
    let total = config.explore.samples();
    let milestones = config.explore.growth_milestones();
    let mut next_milestone = 0usize;
    let mut growth: Vec<GrowthPoint> = Vec::new();
    let mut growth_pending = false;
    let mut phase = Phase::Exploring;
    let mut truth_tracker = SequenceTracker::default();
    let mut plan_truth: BTreeMap<(u64, u64), Vec<TruthRecord>> = BTreeMap::new();
    let mut final_map: Option<(KernelMap, metric::SquareMatrix, wire::SnapshotHeader)> = None;
    let mut result: Option<(PlanResultHeader, Vec<PlanStep>)> = None;
    let mut timings: BTreeMap<String, f64> = BTreeMap::new();
    let mut last_progress = Instant::now() - Duration::from_secs(10);
    let terminal = std::io::stderr().is_terminal();
    let mut rate = (Instant::now(), 0u64, 0.0f64);
    let mut explore_done_at: Option<Instant> = None;
    agent_log!(INFO, "collect", "collecting agent {} into {}", rt.agent.name, options.out.display());

    loop {
        if let Some(stop) = rt.should_stop() {
            if options.progress && terminal {
                eprintln!();
            }
            return Err(AgentError::StoppedEarly {
                reason: if stop == Stop::Signal { "signal" } else { "launcher gone" },
            });
        }
        peers.poll_mismatch(rt.fingerprint);
        // Truth of planned moves (babbling truth is only counted).
        while let Some(Ok(Some(sample))) = truth.as_ref().map(|t| t.receive()) {
            let h = *sample.user_header();
            if h.envelope.check(Kind::Truth, rt.fingerprint).is_err() {
                continue;
            }
            if let Seen::AfterGap { missing } = truth_tracker.see(&h.envelope) {
                agent_log!(WARN, "collect", "{missing} truth batches lost (this reader fell behind)");
            }
            if h.origin == Origin::Plan as u32 {
                plan_truth.insert((h.request_id, h.command_sequence), sample.payload().to_vec());
            }
        }
        follower.poll();
        let body_status = peers.get_any(Role::Body).copied();
        let mapper_status = peers.get_any(Role::Mapper).copied();
        let planner_status = peers.get_any(Role::Planner).copied();
        // Nothing waits forever on a process that died: a peer silent for too long ends the run.
        if phase != Phase::Done {
            for role in [Role::Body, Role::Mapper, Role::Planner] {
                let silent = peers.get(role, options.peer_timeout).is_none();
                if silent && started.elapsed() > options.peer_timeout {
                    if options.progress && terminal {
                        eprintln!();
                    }
                    return Err(AgentError::PeerSilent { role: role.name(), silent_for: options.peer_timeout });
                }
            }
        }
        // The progress line.
        if options.progress && last_progress.elapsed() >= Duration::from_millis(if terminal { 200 } else { 5000 }) {
            last_progress = Instant::now();
            let samples = counter(body_status.as_ref(), "samples");
            let babble_start = counter(body_status.as_ref(), "babble_start_unix_ns");
            let babble_end = counter(body_status.as_ref(), "babble_end_unix_ns");
            if babble_end > babble_start {
                rate = (Instant::now(), samples, samples as f64 / ((babble_end - babble_start) as f64 / 1e9));
            }
            let line = format!(
                "agent {}: samples {}/{} ({:.0}%)  contacts {}  kernel sets {}  {} samples/s  mapper queue {}  unacked {}  [{}]",
                rt.agent.name,
                human(samples as f64),
                human(total as f64),
                100.0 * samples as f64 / total.max(1) as f64,
                human(counter(mapper_status.as_ref(), "contacts") as f64),
                counter(mapper_status.as_ref(), "kernel_sets"),
                human(rate.2),
                counter(mapper_status.as_ref(), "pending"),
                counter(body_status.as_ref(), "samples_unacked"),
                match phase {
                    Phase::Exploring => "exploring",
                    Phase::FinalSnapshot => "taking the map",
                    Phase::WaitPlanner | Phase::Planning { .. } | Phase::PlanTruth { .. } => "planned move",
                    Phase::Done => "done",
                }
            );
            if terminal {
                eprint!("\r{line:<150}");
                let _ = std::io::stderr().flush();
            } else {
                eprintln!("{line}");
            }
        }
        match phase {
            Phase::Exploring => {
                // The mapper's records of its map at each growth milestone, pulled in order.
                let recorded = counter(mapper_status.as_ref(), "growth_recorded") as usize;
                let complete = counter(mapper_status.as_ref(), "exploration_complete") == 1
                    && counter(mapper_status.as_ref(), "pending") == 0;
                if growth_pending && !follower.loading() {
                    growth_pending = false;
                    if let Some(h) = follower.last_snapshot().copied() {
                        let map = follower.replica().to_kernel_map();
                        if h.request_id == wire::GROWTH_SNAPSHOT | next_milestone as u64 && map.len() >= 2 {
                            growth.push(pipeline::growth_point(
                                config,
                                &body,
                                &map,
                                &follower.replica().rho(),
                                h.samples,
                                h.contacts as usize,
                                options.threads,
                            ));
                        }
                    }
                    next_milestone += 1;
                } else if growth_pending && follower.stalled_for() > Duration::from_secs(2) {
                    // Not recorded (fewer than two sets then): skip it.
                    follower.cancel();
                    growth_pending = false;
                    next_milestone += 1;
                }
                if !growth_pending && next_milestone < recorded.min(milestones.len().saturating_sub(1)) {
                    follower.request_id(wire::GROWTH_SNAPSHOT | next_milestone as u64);
                    growth_pending = true;
                } else if complete
                    && !growth_pending
                    && next_milestone >= recorded.min(milestones.len().saturating_sub(1))
                {
                    explore_done_at = Some(Instant::now());
                    follower.request();
                    phase = Phase::FinalSnapshot;
                }
            }
            Phase::FinalSnapshot => {
                if !follower.loading() {
                    if let Some(h) = follower.last_snapshot().copied() {
                        if h.exploration_complete == 1 {
                            let map = follower.replica().to_kernel_map();
                            let rho = follower.replica().rho();
                            agent_log!(
                                INFO,
                                "collect",
                                "map: {} kernel sets, {} members, delta {:.4}",
                                map.len(),
                                map.members.len(),
                                map.delta
                            );
                            final_map = Some((map, rho, h));
                            phase = if options.plan { Phase::WaitPlanner } else { Phase::Done };
                        } else {
                            follower.request();
                        }
                    }
                }
            }
            Phase::WaitPlanner => {
                let Some((map, _, _)) = final_map.as_ref() else { break };
                // The planner has the final map, and (within 20 s) its planning index for it.
                let synced = counter(planner_status.as_ref(), "map_synced") == 1
                    && counter(planner_status.as_ref(), "map_kernel_sets") == map.len() as u64
                    && counter(planner_status.as_ref(), "map_members") == map.members.len() as u64
                    && (counter(planner_status.as_ref(), "index_current") == 1
                        || explore_done_at.is_some_and(|t| t.elapsed() > Duration::from_secs(20)));
                if synced && map.len() >= 2 && truth.is_none() {
                    let t = service::subscriber(&truth_factory, names::TRUTH, qos::TRUTH)?;
                    let _ = t.has_samples();
                    truth = Some(t);
                } else if synced && map.len() >= 2 {
                    let (start, target) = pipeline::farthest_targets(&body, map);
                    let request_id = rt.incarnation ^ 0x5a5a;
                    let g = Goal {
                        envelope: rt.envelope(Kind::Goal, 0),
                        request_id,
                        kind: goal::SET,
                        start_set: start as u32,
                        goal_set: target as u32,
                        ..Default::default()
                    };
                    if service::send_single(&goals, g) {
                        wake_planner.notify();
                        agent_log!(INFO, "collect", "task: kernel set {start} -> {target} (the two farthest targets)");
                        phase = Phase::Planning { request_id, sent: Instant::now() };
                    }
                } else if map.len() < 2 {
                    phase = Phase::Done;
                }
            }
            Phase::Planning { request_id, sent } => {
                while let Ok(Some(sample)) = results.receive() {
                    let h = *sample.user_header();
                    if h.envelope.check(Kind::PlanResult, rt.fingerprint).is_ok() && h.request_id == request_id {
                        result = Some((h, sample.payload().to_vec()));
                    }
                }
                if let Some((h, _)) = result.as_ref() {
                    phase = if h.status == plan_status::NO_PLAN || h.status == plan_status::NO_FEEDBACK {
                        Phase::Done
                    } else {
                        Phase::PlanTruth { until: Instant::now() + Duration::from_secs(2) }
                    };
                } else if sent.elapsed() > options.plan_timeout {
                    agent_log!(WARN, "collect", "no plan result after {:?}", options.plan_timeout);
                    phase = Phase::Done;
                }
            }
            Phase::PlanTruth { until } => {
                let key = result.as_ref().map(|(h, _)| (h.request_id, h.command_sequence));
                if key.is_some_and(|k| plan_truth.contains_key(&k)) || Instant::now() > until {
                    phase = Phase::Done;
                }
            }
            Phase::Done => break,
        }
        rt.publish_status(
            state::RUNNING,
            &[("growth_points", growth.len() as u64), ("truth_gaps", truth_tracker.gaps)],
            Duration::from_millis(100),
            false,
        );
        rt.sleep(Duration::from_millis(10));
    }
    if options.progress && terminal {
        eprintln!();
    }
    let Some((map, rho, snapshot)) = final_map else {
        return Err(AgentError::NoMap);
    };
    if map.len() < 2 {
        return Err(AgentError::Pipeline(pipeline::PipelineError::TooFewContacts(snapshot.contacts as usize)));
    }
    // Final statuses: wait until the body's samples are all acknowledged (the plan's included).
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

    // Evaluation, as sm-batch.
    let t = Instant::now();
    let metric =
        Metric { rho_tilde: metric::shortest_paths(&rho, options.threads), rho, members_used: map.members.len() };
    timings.insert("rho_tilde".into(), t.elapsed().as_secs_f64());
    growth.push(pipeline::growth_point(
        config,
        &body,
        &map,
        &metric.rho,
        total,
        snapshot.contacts as usize,
        options.threads,
    ));
    let evaluation = pipeline::evaluate(config, &body, &map, &metric, &mut timings);
    let plan_run = result
        .as_ref()
        .filter(|(h, _)| h.status == plan_status::REACHED || h.status == plan_status::NOT_REACHED)
        .map(|(h, steps)| {
            let records = plan_truth.get(&(h.request_id, h.command_sequence));
            plan_run_of(config, &body, h, steps, records)
        });

    let babble_start = counter(body_status.as_ref(), "babble_start_unix_ns");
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
    let calibration = counter(mapper_status.as_ref(), "calibration_contacts");
    let delta_rule = match config.map.delta {
        Delta::Fixed(_) => "config".to_string(),
        Delta::Auto => format!("auto: the smallest distance between the farthest-point targets of the first {calibration} contacts (map.calibration_contacts)"),
    };
    let mut extra: BTreeMap<String, Value> = BTreeMap::new();
    extra.insert("runtime".into(), json!("agent"));
    extra.insert("agent".into(), json!(rt.agent.name));
    extra.insert("lost".into(), json!(lost));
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
                "samples_at_mapper": counter(mapper_status.as_ref(), "refused_batches") + counter(mapper_status.as_ref(), "malformed_batches"),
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
            "collect": { "growth_points": growth.len(), "truth_batches": truth_tracker.received, "truth_gaps": truth_tracker.gaps, "map_snapshots": follower.counters.snapshots, "peak_memory_kib": crate::process::peak_memory_kib() },
        }),
    );
    extra.insert(
        "online".into(),
        json!({
            "contacts": counter(mapper_status.as_ref(), "contacts"),
            "members": map.members.len(),
            "outside_sets": counter(mapper_status.as_ref(), "outside_sets"),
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
    rt.publish_status(state::DONE, &[("growth_points", growth.len() as u64)], Duration::ZERO, true);
    Ok(metrics)
}

fn plan_status_name(s: u32) -> &'static str {
    match s {
        plan_status::REACHED => "reached",
        plan_status::NOT_REACHED => "not reached",
        plan_status::NO_PLAN => "no plan",
        plan_status::NO_FEEDBACK => "no feedback",
        _ => "?",
    }
}

/// The planned move as `pipeline::PlanRun`, with the truth the body published (or, for commands
/// whose truth did not arrive, the body model's).
fn plan_run_of(
    config: &Config,
    body: &Body,
    h: &PlanResultHeader,
    steps: &[PlanStep],
    truth: Option<&Vec<TruthRecord>>,
) -> PlanRun {
    let commands: Vec<Command> = steps.iter().map(|s| Command { q: s.q, kernel: s.kernel as usize }).collect();
    let mut route: Vec<usize> = Vec::new();
    for c in &commands {
        if route.last() != Some(&c.kernel) {
            route.push(c.kernel);
        }
    }
    let plan = Plan {
        route,
        route_rho: h.route_rho,
        neighbors: h.neighbors as usize,
        commands,
        max_jump: h.max_motor_jump,
        max_set_jump: 0.0,
    };
    let execution = Execution {
        sensations: Vec::new(),
        contact: steps.iter().map(|s| s.contact != 0).collect(),
        goal_distance: steps.iter().map(|s| s.goal_distance as f64).collect(),
        contact_fraction: h.contact_fraction,
        final_sensation_distance: h.final_sensation_distance,
        reached: h.status == plan_status::REACHED,
    };
    let tips: Vec<Tips> = steps
        .iter()
        .enumerate()
        .map(|(k, s)| {
            match truth
                .and_then(|t| t.get(k))
                .filter(|r| r.index as usize == k && r.tips as usize == body.fingertip_count())
            {
                Some(r) => Tips { count: r.tips as usize, tip_in_base: r.tip_mm },
                None => body.tips(&s.q),
            }
        })
        .collect();
    let max_step_mm = crate::pipeline::largest_step_mm(&tips);
    let metrics = PlanMetrics {
        variant: match config.plan.variant {
            PlanVariant::Published => "published",
            PlanVariant::MemberPath => "member-path",
        }
        .into(),
        start_kernel: h.start_set as usize,
        goal_kernel: h.goal_set as usize,
        neighbors: h.neighbors as usize,
        steps: steps.len(),
        planned_steps: steps.len(),
        kernel_path_length: plan.route.len(),
        kernel_path_rho: h.route_rho,
        contact_fraction: h.contact_fraction,
        commands_out_of_contact: steps.iter().filter(|s| s.contact == 0).count(),
        max_step_mm,
        max_motor_jump: h.max_motor_jump,
        final_sensation_distance: h.final_sensation_distance,
        reached: h.status == plan_status::REACHED,
        recoveries: 0,
        retreat_commands: 0,
        ..PlanMetrics::default()
    };
    let _ = JOINTS;
    PlanRun { plan, execution, tips, metrics }
}
