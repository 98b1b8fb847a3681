//! `sm-planner`: the agent's motion. In explore mode it babbles (Eq. 9, `babble::BabbleThread`:
//! the walk generated ahead on a thread of its own); it keeps its own copy of the map from the
//! mapper's change feed ([`MapFollower`]); on a goal (a kernel-set id or a target sensation, from
//! the run script's evaluation side or from `sm-goal`) it plans with Algorithm 2 on the current map
//! — which may still be growing — through a planning index (`plan::Index`, the same plans as
//! `plan::plan` with the graphs built once per map version, in the background once the map has
//! settled), streams the commands to the body, watches the resulting sensations (`plan::execute`
//! over the sensations the body sent back) and publishes the result. It never reads truth.
//!
//! Commands are credited: at most `flow::COMMAND_WINDOW` batches are sent and not yet answered by
//! a sample batch, so the body's queue never overflows and, if the body (or, behind it, the mapper)
//! stops, the planner stops sending and waits, still answering signals and goals.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use crate::agent_log;
use crate::config::{Config, PlanVariant};
use crate::ipc::service::{self, flow, names, qos, Role, Wakers};
use crate::ipc::wire::{
    self, goal, plan_status, state, CommandHeader, Goal, Kind, MotorCommand, Origin, PlanResultHeader, PlanStep,
    SampleHeader, SampleRecord,
};
use crate::map::KernelMap;
use crate::motor::{motor_distance, Motor};
use crate::plan::{self, Plan, World};
use crate::process::babble::BabbleThread;
use crate::process::plan_index::PlanIndex;
use crate::process::replica::MapFollower;
use crate::process::startup;
use crate::process::{peak_memory_kib, AgentError, CommonOptions, Runtime, Stop, DEBUG, INFO, WARN};

/// How long a goal may be planned on an index older than the map (the map keeps growing from
/// every contact, including the planned moves' own; rebuilding the member graph costs ~1 s at
/// 3·10^4 members).
const INDEX_STALENESS: Duration = Duration::from_secs(2);

/// Options of `sm-planner`.
#[derive(Debug, Clone)]
pub struct PlannerOptions {
    pub common: CommonOptions,
    /// Babble the scenario's exploration (Eq. 9) at start.
    pub explore: bool,
    /// Commands per babbling batch.
    pub batch_steps: usize,
    /// Pause between babbling batches (0: as fast as the credits allow; > 0 for light load).
    pub babble_interval: Duration,
    /// How long a planned move may wait for the body's answer.
    pub feedback_timeout: Duration,
    /// How long a goal may wait for a map.
    pub map_timeout: Duration,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        PlannerOptions {
            common: CommonOptions::default(),
            explore: true,
            batch_steps: 16_384,
            babble_interval: Duration::ZERO,
            feedback_timeout: Duration::from_secs(10),
            map_timeout: Duration::from_secs(30),
        }
    }
}

/// The sensations the body sent back, replayed command by command to `plan::execute`.
struct Replay {
    sensations: VecDeque<Vec<f32>>,
    fields: usize,
}

impl World for Replay {
    fn execute(&mut self, _q: &Motor) -> Vec<f32> {
        self.sensations.pop_front().unwrap_or_else(|| vec![0.0; self.fields])
    }
}

/// A planned move waiting for the body's answer.
struct Active {
    goal: Goal,
    map: KernelMap,
    plan: Plan,
    start: usize,
    target: usize,
    command_sequence: u64,
    plan_ns: u64,
    first_command_ns: u64,
    sent: Instant,
    /// The body's answer: (index, sensation) of each contact.
    feedback: Option<Vec<(u32, Vec<f32>)>>,
    /// The version of the planning index that made `plan`.
    index_version: u64,
}

/// Counters of the planner.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PlannerCounters {
    /// Hops of the member graph whose outcome the body's answers recorded (`plan.remember_hops`).
    pub hops_remembered: u64,
    pub babble_batches: u64,
    pub babble_samples: u64,
    pub command_batches: u64,
    pub answered_batches: u64,
    pub goals: u64,
    pub refused_goals: u64,
    pub plans: u64,
    pub reached: u64,
    pub no_plan: u64,
    pub no_feedback: u64,
    pub refused_samples: u64,
    pub failed_sends: u64,
    pub index_builds: u64,
    pub last_index_build_ns: u64,
    /// Time spent generating babbling batches and following the map.
    pub babble_ns: u64,
    pub map_ns: u64,
}

fn variant_code(v: PlanVariant) -> u32 {
    match v {
        PlanVariant::Published => 1,
        PlanVariant::MemberPath => 2,
    }
}

/// The kernel set whose members lie nearest (motor distance) to `q`.
fn nearest_set(map: &KernelMap, q: &Motor) -> Option<usize> {
    let q32 = q.map(|v| v as f32);
    (0..map.len())
        .filter(|&i| map.set_size(i) > 0)
        .map(|i| (i, map.set(i).iter().map(|m| motor_distance(m, &q32)).fold(f32::INFINITY, f32::min)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

/// Runs `sm-planner` until SIGINT/SIGTERM or the launcher's death.
pub fn run(config: &Config, options: &PlannerOptions) -> Result<PlannerCounters, AgentError> {
    let (mut rt, mut peers) = startup::join(Role::Planner, config, &options.common)?;

    let node = &rt.node;
    let commands_factory = service::open_slices::<MotorCommand, CommandHeader>(node, names::COMMANDS, qos::COMMANDS)?;
    let commands = service::slice_publisher(&commands_factory, names::COMMANDS, options.batch_steps.max(1024), 2)?;
    let samples_factory = service::open_slices::<SampleRecord, SampleHeader>(node, names::SAMPLES, qos::SAMPLES)?;
    let samples = service::subscriber(&samples_factory, names::SAMPLES, qos::SAMPLES)?;
    let goals_factory = service::open_single::<Goal>(node, names::GOALS, qos::GOALS)?;
    let goals = service::subscriber(&goals_factory, names::GOALS, qos::GOALS)?;
    let results_factory =
        service::open_slices::<PlanStep, PlanResultHeader>(node, names::PLAN_RESULTS, qos::PLAN_RESULTS)?;
    let results = service::slice_publisher(&results_factory, names::PLAN_RESULTS, 1024, 2)?;
    let mut follower = MapFollower::new(node, config, "planner", rt.incarnation, true)?;
    let wake_body = Wakers::new(node, &[Role::Body])?;
    let wake_collect = Wakers::new(node, &[Role::Collect])?;
    let _ = samples.has_samples();
    let _ = goals.has_samples();

    let fields = config.fields();
    let mut babbler = match options.explore {
        true => Some(
            BabbleThread::spawn(config, options.batch_steps, &config.explore.growth_milestones(), 8)
                .map_err(|source| AgentError::Thread { thread: "babbling", source })?,
        ),
        false => None,
    };
    let mut c = PlannerCounters::default();
    let mut sequence = 0u64;
    let mut answered = 0u64;
    let mut last_commanded: Option<Motor> = None;
    let mut queue: VecDeque<(Goal, Instant)> = VecDeque::new();
    let mut active: Option<Active> = None;
    let mut last_babble = Instant::now();
    let mut body_ready = false;
    let mut result_sequence = 0u64;
    let mut last_plan = (0u64, 0u64);
    let mut warned_refusal = false;
    let mut index: Option<PlanIndex> = None;
    let mut building: Option<crossbeam_channel::Receiver<PlanIndex>> = None;
    let mut diverged_since: Option<Instant> = None;
    let mut last_version = 0u64;
    let mut last_change = Instant::now();
    let mut pending_babble: Option<(crate::process::babble::BatchInfo, Vec<MotorCommand>)> = None;
    startup::announce_ready(&rt, if options.explore { "explore mode" } else { "goals only" });

    let stop = loop {
        if let Some(stop) = rt.should_stop() {
            break stop;
        }
        let mut busy = false;
        // The body's answers: credits, and the sensations of a planned move.
        while let Ok(Some(sample)) = samples.receive() {
            let h = *sample.user_header();
            if let Err(e) = h.envelope.check(Kind::Samples, rt.fingerprint) {
                c.refused_samples += 1;
                if !warned_refusal {
                    warned_refusal = true;
                    agent_log!(WARN, "planner", "refused a sample batch: {e}");
                }
                continue;
            }
            if h.command_incarnation != rt.incarnation {
                continue;
            }
            busy = true;
            if h.command_sequence + 1 > answered {
                c.answered_batches += h.command_sequence + 1 - answered;
                answered = h.command_sequence + 1;
            }
            if let Some(a) = active.as_mut() {
                if h.command_sequence == a.command_sequence && a.feedback.is_none() {
                    let records = sample.payload();
                    // As the agent perceives them (`map.sensation_exponent`), as its map holds them.
                    a.feedback = Some(
                        records
                            .iter()
                            .filter(|r| (r.index as u64) < h.executed)
                            .map(|r| {
                                let mut s = r.sensation[..fields].to_vec();
                                crate::map::perceive(&mut s, config.map.sensation_exponent);
                                (r.index, s)
                            })
                            .collect(),
                    );
                }
            }
        }
        // The map, and its planning index.
        let t_poll = Instant::now();
        if follower.poll() {
            busy = true;
        }
        c.map_ns += t_poll.elapsed().as_nanos() as u64;
        let version = follower.replica().version;
        if version != last_version {
            last_version = version;
            last_change = Instant::now();
        }
        if index.as_ref().is_some_and(|i| i.version != version) && diverged_since.is_none() {
            diverged_since = Some(Instant::now());
        }
        if let Some(rx) = building.as_ref() {
            if let Ok(built) = rx.try_recv() {
                building = None;
                c.index_builds += 1;
                c.last_index_build_ns = built.build_ns;
                diverged_since = (built.version != version).then(Instant::now);
                index = Some(built);
            }
        }
        // Rebuild in the background once the map has settled, when babbling does not need the
        // cores (a goal during babbling builds it on the spot).
        let babbling = babbler.as_ref().is_some_and(|b| !b.done());
        if !babbling
            && building.is_none()
            && follower.synced()
            && !follower.replica().is_empty()
            && index.as_ref().is_none_or(|i| i.version != version)
            && last_change.elapsed() > Duration::from_millis(200)
        {
            let (tx, rx) = crossbeam_channel::bounded(1);
            let (map, rho, spec) = (follower.replica().to_kernel_map(), follower.replica().rho(), config.plan);
            let spawned = std::thread::Builder::new().name("plan-index".into()).spawn(move || {
                let _ = tx.send(PlanIndex::build(map, rho, &spec, version));
            });
            if spawned.is_ok() {
                building = Some(rx);
            }
        }
        // Goals.
        while let Ok(Some(sample)) = goals.receive() {
            let g = *sample.payload();
            match g.envelope.check(Kind::Goal, rt.fingerprint) {
                Ok(())
                    if (g.kind == goal::SET || g.kind == goal::SENSATION)
                        && (g.kind != goal::SENSATION || g.fields as usize == fields) =>
                {
                    c.goals += 1;
                    queue.push_back((g, Instant::now()));
                }
                Ok(()) => {
                    c.refused_goals += 1;
                    agent_log!(WARN, "planner", "refused a malformed goal (kind {}, {} fields)", g.kind, g.fields);
                }
                Err(e) => {
                    c.refused_goals += 1;
                    agent_log!(WARN, "planner", "refused a goal: {e}");
                }
            }
        }
        // Is the body there to take commands? (Its status, history 1.)
        peers.poll_mismatch(rt.fingerprint);
        if !body_ready {
            body_ready = peers
                .get(Role::Body, Duration::from_secs(2))
                .is_some_and(|s| s.state != state::STARTING && s.state != state::STOPPING);
        }
        let outstanding = sequence - answered.min(sequence);
        // A planned move finished (or timed out)?
        if let Some(a) = active.as_ref() {
            let timed_out = a.sent.elapsed() > options.feedback_timeout;
            if a.feedback.is_some() || timed_out {
                let Some(a) = active.take() else { continue };
                busy = true;
                let version = a.index_version;
                if let Some((plan, contact)) =
                    finish_plan(&rt, a, fields, config, &results, &mut result_sequence, &mut c, &mut last_plan)
                {
                    // What the body's answers showed of each hop, for the next goals planned on
                    // the same index (`plan.remember_hops`).
                    if let Some(ix) = index.as_ref().filter(|i| i.version == version) {
                        c.hops_remembered += ix.remember_open_loop(&plan, &contact) as u64;
                    }
                }
                wake_collect.notify();
            }
        }
        // Next goal.
        if active.is_none() && outstanding < flow::COMMAND_WINDOW && body_ready {
            if let Some((g, received)) = queue.front().copied() {
                let replica = follower.replica();
                if !follower.synced() || replica.is_empty() {
                    if received.elapsed() > options.map_timeout {
                        queue.pop_front();
                        agent_log!(WARN, "planner", "goal {}: no map after {:?}", g.request_id, options.map_timeout);
                        publish_no_plan(&rt, &g, &results, &mut result_sequence, &mut c);
                        wake_collect.notify();
                    }
                } else {
                    queue.pop_front();
                    busy = true;
                    // The planning index: current, or younger than the staleness bound; otherwise
                    // (re)built now (waiting for a build in flight if there is one).
                    let version = replica.version;
                    let fresh_enough = index.as_ref().is_some_and(|i| {
                        i.version == version || diverged_since.is_some_and(|t| t.elapsed() < INDEX_STALENESS)
                    });
                    if !fresh_enough {
                        let built = match building.take() {
                            Some(rx) => rx.recv().ok().filter(|i: &PlanIndex| i.version == version),
                            None => None,
                        };
                        let built = built.unwrap_or_else(|| {
                            PlanIndex::build(replica.to_kernel_map(), replica.rho(), &config.plan, version)
                        });
                        c.index_builds += 1;
                        c.last_index_build_ns = built.build_ns;
                        index = Some(built);
                        diverged_since = None;
                    }
                    let Some(ix) = index.as_ref() else { continue };
                    let map = ix.map().clone();
                    let start = match g.start_set {
                        goal::FROM_CURRENT => last_commanded.and_then(|q| nearest_set(&map, &q)),
                        s => Some(s as usize),
                    };
                    let target = match g.kind {
                        goal::SENSATION => {
                            let mut s = g.sensation[..fields].to_vec();
                            crate::map::perceive(&mut s, config.map.sensation_exponent);
                            map.nearest_target(&s).map(|(i, _)| i)
                        }
                        _ => Some(g.goal_set as usize),
                    };
                    let planned = match (start, target) {
                        (Some(s), Some(t)) => ix.plan(s, t, 16).map(|p| (s, t, p)).map_err(|e| e.to_string()),
                        _ => Err("no start (no command sent yet) or no goal set".to_string()),
                    };
                    let plan_ns = received.elapsed().as_nanos() as u64;
                    match planned {
                        Ok((s, t, p)) => {
                            let header = CommandHeader {
                                envelope: rt.envelope(Kind::Commands, sequence),
                                origin: Origin::Plan as u32,
                                _reserved: 0,
                                request_id: g.request_id,
                                walk: 0,
                                first_step: 0,
                                count: p.commands.len() as u64,
                            };
                            let cmds: Vec<MotorCommand> = p.commands.iter().map(|c| MotorCommand { q: c.q }).collect();
                            if service::send_slice(&commands, header, &cmds) {
                                let first_command_ns = received.elapsed().as_nanos() as u64;
                                wake_body.notify();
                                last_commanded = p.commands.last().map(|c| c.q);
                                c.command_batches += 1;
                                agent_log!(
                                    DEBUG,
                                    "planner",
                                    "goal {}: {s} -> {t}, {} commands, planned in {:.2} ms",
                                    g.request_id,
                                    p.commands.len(),
                                    plan_ns as f64 / 1e6
                                );
                                active = Some(Active {
                                    goal: g,
                                    map,
                                    plan: p,
                                    start: s,
                                    target: t,
                                    command_sequence: sequence,
                                    plan_ns,
                                    first_command_ns,
                                    sent: Instant::now(),
                                    feedback: None,
                                    index_version: ix.version,
                                });
                                sequence += 1;
                            } else {
                                c.failed_sends += 1;
                                publish_no_plan(&rt, &g, &results, &mut result_sequence, &mut c);
                            }
                        }
                        Err(e) => {
                            agent_log!(WARN, "planner", "goal {}: {e}", g.request_id);
                            publish_no_plan(&rt, &g, &results, &mut result_sequence, &mut c);
                            wake_collect.notify();
                        }
                    }
                }
            }
        }
        // Babbling, when no planned move is using the arm.
        let outstanding = sequence - answered.min(sequence);
        if active.is_none()
            && queue.is_empty()
            && body_ready
            && outstanding < flow::COMMAND_WINDOW
            && last_babble.elapsed() >= options.babble_interval
        {
            if let Some(b) = babbler.as_mut() {
                // The next batch, generated ahead by the babbling thread; copied into the loan in
                // one go. A batch that could not be sent stays pending: the walk never skips a step.
                let t_babble = Instant::now();
                if pending_babble.is_none() {
                    // Waiting briefly for the generator rather than sleeping on the inbox: the body
                    // is idle until this batch goes out.
                    pending_babble = if b.exhausted() { None } else { b.next_timeout(Duration::from_millis(2)) };
                    busy |= pending_babble.is_none() && !b.done();
                }
                if let Some((info, batch)) = pending_babble.take() {
                    let header = CommandHeader {
                        envelope: rt.envelope(Kind::Commands, sequence),
                        origin: Origin::Babble as u32,
                        _reserved: 0,
                        request_id: 0,
                        walk: info.walk,
                        first_step: info.first_step,
                        count: info.count as u64,
                    };
                    if service::send_slice(&commands, header, &batch) {
                        c.babble_ns += t_babble.elapsed().as_nanos() as u64;
                        sequence += 1;
                        c.babble_batches += 1;
                        c.command_batches += 1;
                        c.babble_samples += info.count as u64;
                        last_commanded = batch.last().map(|m| m.q);
                        b.issued(info.count);
                        b.recycle(batch);
                        wake_body.notify();
                        busy = true;
                        last_babble = Instant::now();
                        if b.done() {
                            agent_log!(
                                INFO,
                                "planner",
                                "babbling issued: {} walks, {} samples",
                                b.walks_done(),
                                b.issued
                            );
                        }
                    } else {
                        c.failed_sends += 1;
                        pending_babble = Some((info, batch));
                        agent_log!(WARN, "planner", "a babbling batch could not be sent; retrying");
                        rt.sleep(Duration::from_millis(10));
                    }
                }
            }
        }
        let outstanding = sequence - answered.min(sequence);
        let babbling_done = babbler.as_ref().is_none_or(|b| b.done()) && pending_babble.is_none();
        let replica = follower.replica();
        rt.publish_status(
            if !body_ready {
                state::READY
            } else if babbling_done && outstanding == 0 && active.is_none() && queue.is_empty() {
                state::DONE
            } else {
                state::RUNNING
            },
            &[
                ("babble_samples", c.babble_samples),
                ("babble_batches", c.babble_batches),
                ("walks_issued", babbler.as_ref().map_or(0, |b| b.walks_done())),
                ("command_batches", c.command_batches),
                ("commands_outstanding", outstanding),
                ("goals", c.goals),
                ("plans", c.plans),
                ("reached", c.reached),
                ("no_plan", c.no_plan),
                ("no_feedback", c.no_feedback),
                ("refused_goals", c.refused_goals),
                ("refused_samples", c.refused_samples),
                ("failed_sends", c.failed_sends),
                ("last_plan_ns", last_plan.0),
                ("index_builds", c.index_builds),
                ("hops_remembered", c.hops_remembered),
                ("babble_ns", c.babble_ns),
                ("map_ns", c.map_ns),
                ("last_index_build_ns", c.last_index_build_ns),
                ("index_current", index.as_ref().is_some_and(|i| i.version == follower.replica().version) as u64),
                ("last_first_command_ns", last_plan.1),
                ("map_synced", follower.synced() as u64),
                ("map_kernel_sets", replica.len() as u64),
                ("map_members", replica.members() as u64),
                ("map_feed_batches", follower.counters.feed_batches),
                ("map_feed_gaps", follower.counters.feed_gaps),
                ("map_resyncs", follower.counters.resyncs),
                ("map_snapshots", follower.counters.snapshots),
                ("map_malformed", follower.counters.malformed),
                ("refused_peers", peers.refused),
                ("peak_memory_kib", peak_memory_kib()),
            ],
            Duration::from_millis(100),
            false,
        );
        if !busy {
            let timeout = if babbler.as_ref().is_some_and(|b| !b.done()) && !options.babble_interval.is_zero() {
                options.babble_interval.min(Duration::from_millis(20))
            } else {
                Duration::from_millis(20)
            };
            rt.sleep(timeout);
        }
    };
    rt.publish_status(
        state::STOPPING,
        &[("babble_samples", c.babble_samples), ("plans", c.plans)],
        Duration::ZERO,
        true,
    );
    agent_log!(
        INFO,
        "planner",
        "stopping ({}): {} babbling samples, {} plans ({} reached)",
        if stop == Stop::Signal { "signal" } else { "launcher gone" },
        c.babble_samples,
        c.plans,
        c.reached
    );
    Ok(c)
}

fn publish_no_plan(
    rt: &Runtime,
    g: &Goal,
    results: &iceoryx2::port::publisher::Publisher<service::Srv, [PlanStep], PlanResultHeader>,
    result_sequence: &mut u64,
    c: &mut PlannerCounters,
) {
    let h = PlanResultHeader {
        envelope: rt.envelope(Kind::PlanResult, *result_sequence),
        request_id: g.request_id,
        status: plan_status::NO_PLAN,
        start_set: g.start_set,
        goal_set: g.goal_set,
        ..Default::default()
    };
    *result_sequence += 1;
    c.no_plan += 1;
    if !service::send_slice(results, h, &[]) {
        c.failed_sends += 1;
    }
}

#[allow(clippy::too_many_arguments)]
/// Publishes the result of a planned move; returns the plan and the contact flag of each of its
/// commands when the body answered.
fn finish_plan(
    rt: &Runtime,
    a: Active,
    fields: usize,
    config: &Config,
    results: &iceoryx2::port::publisher::Publisher<service::Srv, [PlanStep], PlanResultHeader>,
    result_sequence: &mut u64,
    c: &mut PlannerCounters,
    last_plan: &mut (u64, u64),
) -> Option<(Plan, Vec<bool>)> {
    let execute_ns = a.sent.elapsed().as_nanos() as u64;
    let n = a.plan.commands.len();
    let mut header = PlanResultHeader {
        envelope: rt.envelope(Kind::PlanResult, *result_sequence),
        request_id: a.goal.request_id,
        status: plan_status::NO_FEEDBACK,
        start_set: a.start as u32,
        goal_set: a.target as u32,
        variant: variant_code(config.plan.variant),
        neighbors: a.plan.neighbors as u32,
        route_sets: a.plan.route.len() as u32,
        route_rho: a.plan.route_rho,
        max_motor_jump: a.plan.max_jump,
        map_kernel_sets: a.map.len() as u32,
        map_members: a.map.members.len() as u64,
        plan_ns: a.plan_ns,
        first_command_ns: a.first_command_ns,
        execute_ns,
        command_incarnation: rt.incarnation,
        command_sequence: a.command_sequence,
        ..Default::default()
    };
    *result_sequence += 1;
    c.plans += 1;
    *last_plan = (a.plan_ns, a.first_command_ns);
    let mut contact_flags = None;
    let mut steps: Vec<PlanStep> = a
        .plan
        .commands
        .iter()
        .map(|cmd| PlanStep { kernel: cmd.kernel as u32, q: cmd.q, ..Default::default() })
        .collect();
    match a.feedback {
        Some(contacts) => {
            let mut sensations: Vec<Vec<f32>> = vec![vec![0.0; fields]; n];
            for (index, s) in contacts {
                if let Some(slot) = sensations.get_mut(index as usize) {
                    *slot = s;
                }
            }
            let execution =
                plan::execute(&a.plan, &a.map, a.target, &mut Replay { sensations: sensations.into(), fields });
            for (k, step) in steps.iter_mut().enumerate() {
                step.contact = execution.contact[k] as u32;
                step.goal_distance = execution.goal_distance[k] as f32;
            }
            header.contact_fraction = execution.contact_fraction;
            contact_flags = Some(execution.contact.clone());
            header.final_sensation_distance = execution.final_sensation_distance;
            header.status = if execution.reached { plan_status::REACHED } else { plan_status::NOT_REACHED };
            if execution.reached {
                c.reached += 1;
            }
            agent_log!(
                INFO,
                "planner",
                "goal {}: {} -> {}, {} commands, {:.0}% in contact, final distance {:.4} ({}), planned in {:.1} ms, first command after {:.1} ms",
                a.goal.request_id,
                a.start,
                a.target,
                n,
                100.0 * execution.contact_fraction,
                execution.final_sensation_distance,
                if execution.reached { "reached" } else { "not reached" },
                a.plan_ns as f64 / 1e6,
                a.first_command_ns as f64 / 1e6
            );
        }
        None => {
            c.no_feedback += 1;
            agent_log!(WARN, "planner", "goal {}: the body did not answer the planned move in time", a.goal.request_id);
        }
    }
    if !service::send_slice(results, header, &steps) {
        c.failed_sends += 1;
    }
    let _ = wire::now_unix_ns();
    contact_flags.map(|flags| (a.plan, flags))
}
