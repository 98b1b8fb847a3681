//! The multi-process agent's benchmark (`sm-bench`): throughput of the process set against the
//! in-process pipeline at the same scale, one-way latency of a sample batch from the body to the
//! mapper under full load and idle, and the planner's goal-to-first-command latency on a map of
//! N = 1000 kernel sets. It launches the real binaries (found next to its own executable) under
//! agent names of its own, prints a Markdown table and returns the figures. Nothing here asserts
//! a time.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::AtomicU64;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::config::Config;
use crate::ipc::service::{self, Agent, Role};
use crate::map::online::OnlineMapper;
use crate::process::{goal, tap, AgentError, CommonOptions};
use crate::world;
use crate::world::Body;

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub config: PathBuf,
    /// Overrides of the throughput runs (default: the paper's 10^8 samples with a member cap).
    pub throughput_sets: Vec<String>,
    /// Also time the in-process online mapper alone on the whole exploration, after it.
    pub in_process_mapper: bool,
    /// Random goals for the planner latency.
    pub goals: usize,
    pub threads: usize,
    /// Where the binaries are (default: next to this executable).
    pub bin_dir: Option<PathBuf>,
    pub iceoryx_config: Option<PathBuf>,
    /// Niceness of the mapper process (as run.sh starts it).
    pub mapper_nice: i32,
    /// In-process / process-set pairs to run (the machine may be shared: the best ratio is kept).
    pub repeat: usize,
    /// Only the throughput rows.
    pub throughput_only: bool,
    /// Extra arguments of `sm-mapper` in the throughput runs.
    pub mapper_args: Vec<String>,
}

/// The figures of a bench run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct BenchReport {
    pub samples: u64,
    pub in_process_explore_samples_per_second: f64,
    pub in_process_map_seconds: Option<f64>,
    /// The in-process pipeline doing the process set's work: exploration streamed into the
    /// online mapper as it runs (as `sm-batch --mapper online` does), samples per second.
    pub in_process_streamed_samples_per_second: f64,
    pub process_set_motor_samples_per_second: f64,
    pub process_set_end_to_end_samples_per_second: f64,
    pub motor_rate_over_in_process: f64,
    /// Process set end to end (mapper done) over the in-process streamed pipeline.
    pub end_to_end_over_in_process: f64,
    pub lost: u64,
    pub latency_full_load_us: (f64, f64),
    pub latency_idle_us: (f64, f64),
    pub planner: Vec<PlannerLatency>,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct PlannerLatency {
    pub variant: String,
    pub kernel_sets: u32,
    pub members: u64,
    pub goals: usize,
    pub reached: usize,
    pub first_command_ms_p50: f64,
    pub first_command_ms_p99: f64,
    pub plan_ms_p50: f64,
}

struct Set {
    agent: String,
    children: Vec<Child>,
}

impl Drop for Set {
    fn drop(&mut self) {
        for c in &self.children {
            let _ = Command::new("kill").arg("-TERM").arg(c.id().to_string()).status();
        }
        for c in self.children.iter_mut() {
            let until = Instant::now() + Duration::from_secs(10);
            while Instant::now() < until && matches!(c.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        if let Ok(a) = Agent::new(&self.agent, None) {
            let _ = service::remove_agent_leftovers(&a);
        }
    }
}

fn bin_dir(o: &BenchOptions) -> PathBuf {
    o.bin_dir.clone().unwrap_or_else(|| {
        std::env::current_exe()
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf))
            .unwrap_or_else(|| PathBuf::from("target/release"))
    })
}

fn start(
    o: &BenchOptions,
    agent: &str,
    sets: &[String],
    planner_extra: &[&str],
    mapper_extra: &[&str],
) -> Result<Set, AgentError> {
    let dir = bin_dir(o);
    let mut common: Vec<String> = vec!["--config".into(), o.config.display().to_string()];
    for s in sets {
        common.push("--set".into());
        common.push(s.clone());
    }
    common.extend(["--agent".into(), agent.into(), "--exit-with-parent".into()]);
    if let Some(c) = &o.iceoryx_config {
        common.extend(["--iceoryx-config".into(), c.display().to_string()]);
    }
    let mut set = Set { agent: agent.into(), children: Vec::new() };
    for (name, extra) in [("sm-body", &[][..]), ("sm-mapper", mapper_extra), ("sm-planner", planner_extra)] {
        let mut cmd = if name == "sm-mapper" && o.mapper_nice != 0 {
            let mut c = Command::new("nice");
            c.arg("-n").arg(o.mapper_nice.to_string()).arg(dir.join(name));
            c
        } else {
            Command::new(dir.join(name))
        };
        let child = cmd
            .args(&common)
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|source| AgentError::Spawn { program: dir.join(name), source })?;
        set.children.push(child);
    }
    Ok(set)
}

fn status_of(agent: &Agent, role: Role) -> Option<crate::ipc::wire::Status> {
    tap::statuses(agent, Duration::from_millis(300)).ok()?.into_iter().find(|(r, _)| *r == role).map(|(_, s)| s)
}

fn wait_for(
    agent: &Agent,
    timeout: Duration,
    what: &str,
    ok: impl Fn(&crate::ipc::wire::Status, &crate::ipc::wire::Status, &crate::ipc::wire::Status) -> bool,
) -> Result<(crate::ipc::wire::Status, crate::ipc::wire::Status, crate::ipc::wire::Status), AgentError> {
    let until = Instant::now() + timeout;
    loop {
        if let Ok(list) = tap::statuses(agent, Duration::from_millis(300)) {
            let get = |r: Role| list.iter().find(|(x, _)| *x == r).map(|(_, s)| *s);
            if let (Some(b), Some(m), Some(p)) = (get(Role::Body), get(Role::Mapper), get(Role::Planner)) {
                if ok(&b, &m, &p) {
                    return Ok((b, m, p));
                }
            }
        }
        if Instant::now() > until {
            return Err(AgentError::TimedOut { what: what.to_string() });
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn c(s: &crate::ipc::wire::Status, name: &str) -> u64 {
    s.counter(name).unwrap_or(0)
}

/// Runs the benchmark, printing the table as it goes.
pub fn run(o: &BenchOptions) -> Result<BenchReport, AgentError> {
    crate::process::quiet_iceoryx();
    let config = Config::load(&o.config, &o.throughput_sets)?;
    let total = config.explore.samples();
    let mut report = BenchReport { samples: total, ..Default::default() };
    crate::say!("{}\n", format_args!("| measure | value | note |\n|---|---|---|"));

    for round in 0..o.repeat.max(1) {
        let r = throughput_round(o, &config, round)?;
        let better = r.end_to_end_over_in_process > report.end_to_end_over_in_process;
        if better {
            report.in_process_streamed_samples_per_second = r.in_process_streamed_samples_per_second;
            report.end_to_end_over_in_process = r.end_to_end_over_in_process;
            report.in_process_explore_samples_per_second = r.in_process_explore_samples_per_second;
            report.in_process_map_seconds = r.in_process_map_seconds;
            report.process_set_motor_samples_per_second = r.process_set_motor_samples_per_second;
            report.process_set_end_to_end_samples_per_second = r.process_set_end_to_end_samples_per_second;
            report.motor_rate_over_in_process = r.motor_rate_over_in_process;
            report.latency_full_load_us = r.latency_full_load_us;
        }
        report.lost += r.lost;
    }
    if o.throughput_only {
        return Ok(report);
    }
    // Idle: a trickle of small batches.
    let idle_name = format!("bench-idle-{}", std::process::id());
    let idle_agent = Agent::new(&idle_name, o.iceoryx_config.as_deref())?;
    {
        let sets =
            vec!["explore.walks=1".to_string(), "explore.steps=400000".to_string(), "map.targets=200".to_string()];
        let _set = start(o, &idle_name, &sets, &["--batch-steps", "1024", "--babble-interval-ms", "10"], &[])?;
        wait_for(&idle_agent, Duration::from_secs(60), "idle batches", |_, m, _| c(m, "batches_received") >= 200)?;
        let m = status_of(&idle_agent, Role::Mapper)
            .ok_or_else(|| AgentError::TimedOut { what: "the mapper's status".into() })?;
        report.latency_idle_us = (c(&m, "latency_p50_ns") as f64 / 1e3, c(&m, "latency_p99_ns") as f64 / 1e3);
        crate::say!("{}\n", format_args!("| sample batch body -> mapper, idle | p50 {:.0} µs, p99 {:.0} µs | one batch of 1024 commands every 10 ms |", report.latency_idle_us.0, report.latency_idle_us.1));
    }

    // Planner latency on a map of N = 1000 kernel sets (10^7 samples), both variants.
    for variant in ["member-path", "published"] {
        let name = format!("bench-plan-{variant}-{}", std::process::id());
        let a = Agent::new(&name, o.iceoryx_config.as_deref())?;
        let sets = vec!["explore.steps=100000".to_string(), format!("plan.variant=\"{variant}\"")];
        let cfg = Config::load(&o.config, &sets)?;
        let _set = start(o, &name, &sets, &[], &[])?;
        wait_for(&a, Duration::from_secs(600), "the 10^7 map", |_, m, p| {
            c(m, "exploration_complete") == 1
                && c(m, "pending") == 0
                && c(p, "map_synced") == 1
                && c(p, "map_kernel_sets") == c(m, "kernel_sets")
                && c(p, "map_members") == c(m, "members")
        })?;
        let common = CommonOptions {
            agent: name.clone(),
            iceoryx_config: o.iceoryx_config.clone(),
            exit_with_parent: false,
            config_source: o.config.display().to_string(),
        };
        let answers =
            goal::run(&cfg, &common, &goal::GoalSpec::Random { count: o.goals, seed: 7 }, Duration::from_secs(60))?;
        let mut first = crate::process::Latencies::default();
        let mut plan = crate::process::Latencies::default();
        for x in &answers {
            first.add(x.header.first_command_ns);
            plan.add(x.header.plan_ns);
        }
        let l = PlannerLatency {
            variant: variant.into(),
            kernel_sets: answers.first().map_or(0, |x| x.header.map_kernel_sets),
            members: answers.first().map_or(0, |x| x.header.map_members),
            goals: answers.len(),
            reached: answers.iter().filter(|x| x.header.status == crate::ipc::wire::plan_status::REACHED).count(),
            first_command_ms_p50: first.quantile(0.5) as f64 / 1e6,
            first_command_ms_p99: first.quantile(0.99) as f64 / 1e6,
            plan_ms_p50: plan.quantile(0.5) as f64 / 1e6,
        };
        crate::say!("{}\n", format_args!(
            "| planner goal -> first command ({variant}) | p50 {:.1} ms, p99 {:.1} ms | N = {}, {} members, {} random goals, {} reached |",
            l.first_command_ms_p50, l.first_command_ms_p99, l.kernel_sets, l.members, l.goals, l.reached
        ));
        report.planner.push(l);
    }
    Ok(report)
}

/// One in-process exploration and one process-set run of the same scenario, back to back.
fn throughput_round(o: &BenchOptions, config: &Config, round: usize) -> Result<BenchReport, AgentError> {
    let total = config.explore.samples();
    let mut report = BenchReport { samples: total, ..Default::default() };
    // In process: the fused exploration on every thread (what sm-batch does).
    let body = Body::new(config);
    let t = Instant::now();
    let contacts = world::explore(&body, config.seed, &config.explore, o.threads, &AtomicU64::new(0));
    let explore_s = t.elapsed().as_secs_f64();
    report.in_process_explore_samples_per_second = total as f64 / explore_s;
    crate::say!(
        "{}\n",
        format_args!(
            "| in-process exploration | {:.1} M samples/s | {} samples, {} contacts, {} threads, {:.2} s |",
            total as f64 / explore_s / 1e6,
            total,
            contacts.len(),
            o.threads,
            explore_s
        )
    );
    if o.in_process_mapper {
        let mut m = OnlineMapper::new(config)?;
        m.set_record_events(false);
        let t = Instant::now();
        m.ingest_contacts(&contacts, 128)?;
        m.finish_calibration();
        let s = t.elapsed().as_secs_f64();
        report.in_process_map_seconds = Some(s);
        crate::say!("{}\n", format_args!("| in-process online mapper | {s:.2} s | {} kernel sets, {} members; exploration + mapping = {:.1} M samples/s |", m.len(), m.members(), total as f64 / (explore_s + s) / 1e6));
    }
    drop(contacts);
    // In process, the same work as the process set: the exploration streamed into the online
    // mapper as it runs.
    {
        let mut m = OnlineMapper::new(config)?;
        m.set_record_events(false);
        let mut failure = None;
        let t = Instant::now();
        world::explore_each(&body, config.seed, &config.explore, o.threads, &AtomicU64::new(0), |_, c, _| {
            if failure.is_none() {
                failure = m.ingest_contacts(&c, 4096).err();
            }
        });
        m.finish_calibration();
        if let Some(e) = failure {
            return Err(e.into());
        }
        let s = t.elapsed().as_secs_f64();
        report.in_process_streamed_samples_per_second = total as f64 / s;
        crate::say!("{}\n", format_args!("| in-process exploration streamed into the online mapper | {:.1} M samples/s | {s:.2} s; {} kernel sets, {} members |", total as f64 / s / 1e6, m.len(), m.members()));
    }

    // The process set at the same scale.
    let agent_name = format!("bench-{}-{round}", std::process::id());
    let agent = Agent::new(&agent_name, o.iceoryx_config.as_deref())?;
    {
        let mapper_args: Vec<&str> = o.mapper_args.iter().map(String::as_str).collect();
        let _set = start(o, &agent_name, &o.throughput_sets, &[], &mapper_args)?;
        let (b, _, _) = wait_for(&agent, Duration::from_secs(3600), "the babbling", |b, _, p| {
            c(p, "babble_samples") == total && c(b, "samples") >= total && c(p, "commands_outstanding") == 0
        })?;
        let motor_s = (c(&b, "babble_end_unix_ns").saturating_sub(c(&b, "babble_start_unix_ns"))) as f64 / 1e9;
        let full_load = status_of(&agent, Role::Mapper)
            .map(|m| (c(&m, "latency_p50_ns") as f64 / 1e3, c(&m, "latency_p99_ns") as f64 / 1e3))
            .unwrap_or_default();
        let (b, m, _) = wait_for(&agent, Duration::from_secs(7200), "the mapper", |b, m, _| {
            c(m, "exploration_complete") == 1 && c(m, "pending") == 0 && c(b, "samples_unacked") == 0
        })?;
        let end_s = (c(&m, "mapped_unix_ns").saturating_sub(c(&b, "babble_start_unix_ns"))) as f64 / 1e9;
        report.process_set_motor_samples_per_second = total as f64 / motor_s;
        report.process_set_end_to_end_samples_per_second = total as f64 / end_s;
        report.motor_rate_over_in_process =
            report.process_set_motor_samples_per_second / report.in_process_explore_samples_per_second;
        report.end_to_end_over_in_process =
            report.process_set_end_to_end_samples_per_second / report.in_process_streamed_samples_per_second;
        report.lost = c(&b, "samples_unacked") + c(&b, "given_up_batches");
        report.latency_full_load_us = full_load;
        crate::say!(
            "{}\n",
            format_args!(
                "| process set, body executing babbling | {:.1} M samples/s | {:.0}% of in process; {:.2} s; lost {} |",
                report.process_set_motor_samples_per_second / 1e6,
                100.0 * report.motor_rate_over_in_process,
                motor_s,
                report.lost
            )
        );
        crate::say!("{}\n", format_args!(
            "| process set, end to end (mapper done) | {:.1} M samples/s | {:.0}% of in process streamed; {:.2} s; {} kernel sets, {} members |",
            report.process_set_end_to_end_samples_per_second / 1e6,
            100.0 * report.end_to_end_over_in_process,
            end_s,
            c(&m, "kernel_sets"),
            c(&m, "members")
        ));
        crate::say!("{}\n", format_args!("| sample batch body -> mapper, full load | p50 {:.0} µs, p99 {:.0} µs | batches of 16384 commands (~115 contacts) |", full_load.0, full_load.1));
    }

    Ok(report)
}
