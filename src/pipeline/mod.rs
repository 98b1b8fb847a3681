//! The whole method in one process (`sm-batch`): exploration, kernel sets, rho and rho~,
//! embedding and evaluation, one planned move, and the run folder.
//!
//! The agent-side stages (explore → map → metric → plan) never see a fingertip position; the
//! evaluation stage asks the body for the truth of the targets and of the executed commands, for
//! measures and pictures only.
//!
//! The files: [`evaluate`] (the embeddings of rho~ against the truth), [`growth`] (the mappers
//! and the growth record), [`execute`] (the body as the planner's world, one planned move) and
//! [`run_folder`] (the tables, figures and `metrics.json`); this one runs the stages in order.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicU64;
use std::sync::Mutex;
use std::time::Instant;

use crate::config::Config;
use crate::contacts::Contacts;
use crate::map;
use crate::metric::{self, Metric};
use crate::report::{self, figures, Metrics};
use crate::world;
use crate::world::BodySchedule;

pub mod evaluate;
pub mod execute;
pub mod growth;
pub mod run_folder;

pub use evaluate::{
    evaluate, evaluate_rho_tilde, farthest_targets, measure_embedding, target_truth, world_fit, Evaluation,
    CCA_INPUT_DIMS_PER_OUTPUT,
};
pub use execute::{largest_step_mm, plan_and_execute, plan_and_execute_with, planning_map, BodyWorld, PlanRun};
pub use growth::{
    build_batch, explore_online, growth_point, growth_point_in_world, growth_point_with_mds, BuiltMap, GrowthMds,
    GrowthPoint, GROWTH_RHO_MEMBERS,
};
pub use run_folder::{map_metrics, write_figures, write_growth, write_representation, write_tables};

/// Which mapper builds the kernel sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mapper {
    /// Algorithm 1 on the whole exploration.
    Batch,
    /// The online mapper, fed the contacts in arrival order.
    Online,
}

impl Mapper {
    pub fn name(&self) -> &'static str {
        match self {
            Mapper::Batch => "batch",
            Mapper::Online => "online",
        }
    }
}

/// Where a run stands, for a progress display on another thread.
#[derive(Debug, Default)]
pub struct Progress {
    pub samples_done: AtomicU64,
    pub stage: Mutex<String>,
}

impl Progress {
    fn stage(&self, name: &str) {
        if let Ok(mut s) = self.stage.lock() {
            *s = name.to_string();
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Report(#[from] report::ReportError),
    #[error("the exploration found {0} contacts: too few to build a map (explore longer, or check that the arm reaches the body)")]
    TooFewContacts(usize),
    #[error(transparent)]
    Map(#[from] map::online::MapError),
    #[error(transparent)]
    Figure(#[from] figures::FigureError),
}

impl PipelineError {
    /// The user's to fix (exit status 2): a run folder that cannot be written where `--out` says.
    pub fn is_usage(&self) -> bool {
        matches!(self, PipelineError::Report(e) if e.is_usage())
    }
}

/// Options of a run beyond the scenario.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub out: PathBuf,
    pub mapper: Mapper,
    pub threads: usize,
}

/// Timings of the stages, in order.
#[derive(Debug, Default)]
struct Timer {
    timings: BTreeMap<String, f64>,
}

impl Timer {
    fn time<T>(&mut self, stage: &str, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let out = f();
        self.timings.insert(stage.to_string(), t.elapsed().as_secs_f64());
        out
    }
}

/// The contacts as the agent perceives them: every sensation through [`map::perceive`]
/// (`map.sensation_exponent`; nothing changes at 1).
pub fn perceive_contacts(config: &Config, contacts: &mut Contacts) {
    map::perceive(&mut contacts.sensation, config.map.sensation_exponent);
}

/// Runs the whole method and writes the run folder; returns the metrics written. Before any work
/// the folder is made, probed and its free space checked ([`report::preflight`]); after a
/// failure it holds no `metrics.json`, the mark of a complete folder.
pub fn run(config: &Config, options: &RunOptions, progress: &Progress) -> Result<Metrics, PipelineError> {
    let snapshot = matches!(options.mapper, Mapper::Online);
    report::preflight::prepare(&options.out, report::preflight::estimate_bytes(config, snapshot))?;
    run_prepared(config, options, progress).inspect_err(|_| {
        let _ = report::preflight::abandon(&options.out);
    })
}

fn run_prepared(config: &Config, options: &RunOptions, progress: &Progress) -> Result<Metrics, PipelineError> {
    report::write_atomic(&options.out.join("config.toml"), config.to_toml().as_bytes())?;
    // The body in force at each sample (the scenario's scheduled changes); what is measured at the
    // end is measured against the body as it is then.
    let world = BodySchedule::new(config);
    let body = world.last().clone();
    let mut timer = Timer::default();
    let started = Instant::now();

    let mut extra = BTreeMap::new();
    let built = match options.mapper {
        Mapper::Batch => {
            progress.stage("explore");
            let mut contacts = timer.time("explore", || {
                world::explore_world(&world, config.seed, &config.explore, options.threads, &progress.samples_done)
            });
            perceive_contacts(config, &mut contacts);
            if contacts.len() < 2 {
                return Err(PipelineError::TooFewContacts(contacts.len()));
            }
            progress.stage("kernel sets");
            timer.time("kernel_sets", || build_batch(config, &world, &contacts, options.threads))
        }
        Mapper::Online => {
            progress.stage("explore+map");
            let built = timer.time("explore_and_online_map", || {
                explore_online(
                    config,
                    &world,
                    options.threads,
                    progress,
                    Some(&options.out.join("map.snapshot")),
                    &mut extra,
                )
            })?;
            if built.map.len() < 2 {
                return Err(PipelineError::TooFewContacts(built.contacts));
            }
            built
        }
    };
    let contacts = built.contacts;
    let (map, delta_rule, mut growth, built_rho) = (built.map, built.delta_rule, built.growth, built.rho);
    progress.stage("rho");
    let metric = timer.time("rho_and_rho_tilde", || match built_rho {
        // The online mapper keeps rho itself; only rho~ is computed here.
        Some(rho) => {
            Metric { rho_tilde: metric::shortest_paths(&rho, options.threads), rho, members_used: map.members.len() }
        }
        None => metric::compute(&map, config.map.rho_members, options.threads),
    });
    growth.push(growth_point_in_world(
        config,
        &world,
        &map,
        &metric.rho,
        config.explore.samples(),
        contacts,
        options.threads,
    ));
    progress.stage("embedding");
    let evaluation = evaluate(config, &body, &map, &metric, &mut timer.timings);
    if !config.changes.is_empty() {
        extra.insert("world".into(), world_fit(config, &body, &map));
    }
    progress.stage("plan");
    let (start, goal) = farthest_targets(&body, &map);
    let plan_run = timer.time("plan", || plan_and_execute(config, &body, &map, &metric, start, goal)).ok();
    let agent_seconds = started.elapsed().as_secs_f64();

    progress.stage("report");
    let mut metrics = Metrics {
        mapper: options.mapper.name().into(),
        samples: config.explore.samples(),
        contacts,
        samples_per_second: config.explore.samples() as f64
            / timer.timings.get("explore").or(timer.timings.get("explore_and_online_map")).copied().unwrap_or(f64::NAN),
        threads: options.threads,
        extra,
        ..map_metrics(config, &map, delta_rule, &metric, &evaluation, plan_run.as_ref())
    };
    write_tables(config, &options.out, &map, &evaluation, plan_run.as_ref())?;
    write_growth(config, &options.out, &growth)?;
    write_figures(config, &body, &options.out, &map, &evaluation, plan_run.as_ref(), &metrics)?;
    timer.timings.insert("total_agent".into(), agent_seconds);
    timer.timings.insert("total".into(), started.elapsed().as_secs_f64());
    metrics.timings_s = timer.timings;
    metrics.peak_memory_mib = report::peak_memory_mib();
    report::write_json(&options.out.join("metrics.json"), &metrics)?;
    Ok(metrics)
}
