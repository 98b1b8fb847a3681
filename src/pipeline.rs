//! The whole method in one process (`sm-batch`): exploration, kernel sets, rho and rho~,
//! embedding and evaluation, one planned move, and the run folder.
//!
//! The agent-side stages (explore → map → metric → plan) never see a fingertip position; the
//! evaluation stage asks the body for the truth of the targets and of the executed commands, for
//! measures and pictures only.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use std::sync::atomic::AtomicU64;
use std::sync::Mutex;
use std::time::Instant;

use crate::config::{Config, Delta, Shape};
use crate::contacts::Contacts;
use crate::embed;
use crate::map::{self, online::OnlineMapper, KernelMap};
use crate::metric::{self, Metric};
use crate::motor::Motor;
use crate::plan::{self, Execution, Plan, World};
use crate::report::{self, figures, Csv, EmbeddingMetrics, EmbeddingQuality, Metrics, PlanMetrics, SizeSummary};
use crate::world;
use crate::world::{Body, Tips};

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

/// The body as the planner's world, in process: it returns the sensation as the agent perceives
/// it (`map.sensation_exponent`, [`map::perceive`]), as the map was built from.
pub struct BodyWorld<'a> {
    pub body: &'a Body,
    pub sensation_exponent: f64,
}

impl<'a> BodyWorld<'a> {
    pub fn new(config: &Config, body: &'a Body) -> BodyWorld<'a> {
        BodyWorld { body, sensation_exponent: config.map.sensation_exponent }
    }
}

impl World for BodyWorld<'_> {
    fn execute(&mut self, q: &Motor) -> Vec<f32> {
        let mut s = vec![0f32; self.body.fields()];
        self.body.sense(q, &mut s);
        map::perceive(&mut s, self.sensation_exponent);
        s
    }
}

/// The contacts as the agent perceives them: every sensation through [`map::perceive`]
/// (`map.sensation_exponent`; nothing changes at 1).
pub fn perceive_contacts(config: &Config, contacts: &mut Contacts) {
    map::perceive(&mut contacts.sensation, config.map.sensation_exponent);
}

/// The embeddings of rho~ and their evaluation against the truth.
#[derive(Debug, Clone)]
pub struct Evaluation {
    pub metrics: EmbeddingMetrics,
    /// The reported embedding, aligned over the truth (n × truth dim; NaN if not alignable).
    pub aligned: Vec<f64>,
    /// True fingertip positions of the targets (n × 3 per tip, tips in the order matched).
    pub truth: Vec<f64>,
    pub intrinsic_dimension: f64,
    pub intrinsic_dimension_truth: f64,
}

/// The targets' truth: their fingertips, n × (3 · tips).
pub fn target_truth(body: &Body, map: &KernelMap) -> Vec<f64> {
    map.target_motor
        .iter()
        .flat_map(|q| {
            let tips = body.tips(&q.map(|v| v as f64));
            tips.tips().iter().flatten().copied().collect::<Vec<f64>>()
        })
        .collect()
}

/// CCA's input space: rho~'s classical MDS in this many times the output dimension (6 for one
/// tip, 12 for two). CCA reduces points of an input space, and rho~ is far from Euclidean: about
/// half the eigenvalues of its double-centred matrix are negative, the most negative a tenth of
/// the largest, as large as the 4th–8th positive ones. CCA of rho~ itself follows that local
/// distortion and lost to MDS everywhere (two-tip cube 0.9891 / 0.9869 against MDS 0.9897 /
/// 0.9926); of these coordinates it gives 0.9902 / 0.9925, and the two-tip sphere 0.9941 /
/// 0.9933 (MDS 0.9934 / 0.9931). (Measured on the walks before the random-number change of
/// `rng`; on the present ones: two-tip cube 0.9894 / 0.9923 against MDS 0.9888 / 0.9921.) Exactly the signal rank (the eigenvalue gap after 3 components
/// for one tip, after 8 for two: the tips' midpoint and the symmetric square of their offset)
/// keeps too little local detail (two-tip cube 0.9898 with 9); 16 gives 0.9904 at twice the MDS
/// cost. CCA of rho~ itself is computed as well and wins once rho~ is cleaner: on the two-tip
/// cube with perceived sensations (`map.sensation_exponent = 0.2`) it gives 0.9926 / 0.9936
/// against 0.9889 / 0.9912 for CCA of these coordinates.
pub const CCA_INPUT_DIMS_PER_OUTPUT: usize = 2;

/// MDS of rho~ and CCA of its MDS coordinates in [`CCA_INPUT_DIMS_PER_OUTPUT`] × dim (started
/// from the MDS), aligned over the truth and measured (trustworthiness, continuity at k = 10,
/// Horn/Umeyama residual); the better of the two by T + C is reported.
pub fn evaluate(
    config: &Config,
    body: &Body,
    map: &KernelMap,
    metric: &Metric,
    timer_out: &mut BTreeMap<String, f64>,
) -> Evaluation {
    evaluate_rho_tilde(config, body.fingertip_count(), &metric.rho_tilde.to_f64(), target_truth(body, map), timer_out)
}

/// [`evaluate`] from rho~ (n × n) and the targets' truth (n × 3 · `tips`, as [`target_truth`]
/// gives it): the embedding stage alone, for re-running it on a saved map.
pub fn evaluate_rho_tilde(
    config: &Config,
    tips: usize,
    rho_tilde: &[f64],
    truth: Vec<f64>,
    timer_out: &mut BTreeMap<String, f64>,
) -> Evaluation {
    let truth_dim = 3 * tips;
    let n = truth.len() / truth_dim.max(1);
    let dim = config.embed.dim;
    let rho_tilde = &rho_tilde[..(n * n).min(rho_tilde.len())];
    let truth_distances =
        if tips == 1 { embed::distance_matrix(&truth, n, 3) } else { embed::unordered_pair_distance_matrix(&truth, n) };
    let t = Instant::now();
    let mds = embed::classical_mds(rho_tilde, n, dim);
    timer_out.insert("mds".into(), t.elapsed().as_secs_f64());
    let t = Instant::now();
    // CCA reduces points, so it is given rho~'s MDS coordinates in twice the output dimension.
    let cca_input = embed::mds_distances(rho_tilde, n, CCA_INPUT_DIMS_PER_OUTPUT * dim);
    let cca = embed::cca(&cca_input, n, dim, &mds, config.embed.cca_epochs, config.seed);
    timer_out.insert("cca".into(), t.elapsed().as_secs_f64());
    // And CCA of rho~ itself (the paper's step 5): see [`CCA_INPUT_DIMS_PER_OUTPUT`].
    let t = Instant::now();
    let cca_rho = embed::cca(rho_tilde, n, dim, &mds, config.embed.cca_epochs, config.seed);
    timer_out.insert("cca_rho_tilde".into(), t.elapsed().as_secs_f64());
    let t = Instant::now();
    let k = 10;
    let measure = |points: &[f64]| -> (EmbeddingQuality, Vec<f64>, Vec<f64>) {
        let d = embed::distance_matrix(points, n, dim);
        let trust = embed::trustworthiness(&truth_distances, &d, n, k);
        let cont = embed::continuity(&truth_distances, &d, n, k);
        // Align in the truth's dimension (pad with zeros if the embedding has fewer).
        if dim > truth_dim {
            return (
                EmbeddingQuality {
                    trustworthiness: trust,
                    continuity: cont,
                    residual_rms_over_size: f64::NAN,
                    mirrored: false,
                },
                vec![f64::NAN; n * truth_dim],
                truth.clone(),
            );
        }
        let padded: Vec<f64> =
            (0..n).flat_map(|i| (0..truth_dim).map(move |c| if c < dim { points[i * dim + c] } else { 0.0 })).collect();
        let (alignment, matched_truth) = if tips == 1 {
            (embed::align_similarity(&padded, &truth, n, truth_dim, true), truth.clone())
        } else {
            let (a, swapped) = embed::align_unordered_pairs(&padded, &truth, n, true);
            let matched: Vec<f64> = (0..n)
                .flat_map(|i| {
                    let row = &truth[i * 6..i * 6 + 6];
                    if swapped[i] {
                        [row[3], row[4], row[5], row[0], row[1], row[2]]
                    } else {
                        [row[0], row[1], row[2], row[3], row[4], row[5]]
                    }
                })
                .collect();
            (a, matched)
        };
        (
            EmbeddingQuality {
                trustworthiness: trust,
                continuity: cont,
                residual_rms_over_size: alignment.residual_rms / config.body.size_mm,
                mirrored: alignment.mirrored,
            },
            alignment.aligned,
            matched_truth,
        )
    };
    // The best by T + C; on a tie the earlier (MDS, then CCA of its coordinates).
    let mut candidates = vec![("mds", measure(&mds)), ("cca", measure(&cca)), ("cca-rho~", measure(&cca_rho))];
    let score = |q: &EmbeddingQuality| q.trustworthiness + q.continuity;
    let mut best_at = 0;
    for (i, c) in candidates.iter().enumerate() {
        if score(&c.1 .0) > score(&candidates[best_at].1 .0) {
            best_at = i;
        }
    }
    let (q_mds, q_cca, q_cca_rho) =
        (candidates[0].1 .0.clone(), candidates[1].1 .0.clone(), candidates[2].1 .0.clone());
    let (method, (best, aligned, matched_truth)) = candidates.swap_remove(best_at);
    let metrics = EmbeddingMetrics {
        dim,
        method: method.into(),
        trustworthiness: best.trustworthiness,
        continuity: best.continuity,
        residual_rms_over_size: best.residual_rms_over_size,
        mds: q_mds,
        cca: q_cca,
        cca_rho_tilde: q_cca_rho,
    };
    let intrinsic_dimension = embed::correlation_dimension(rho_tilde, n, 0.01, 0.1);
    let intrinsic_dimension_truth = embed::correlation_dimension(&truth_distances, n, 0.01, 0.1);
    timer_out.insert("evaluate".into(), t.elapsed().as_secs_f64());
    Evaluation { metrics, aligned, truth: matched_truth, intrinsic_dimension, intrinsic_dimension_truth }
}

/// The evaluation's choice of task: the two targets whose fingertips lie farthest apart (two
/// tips: by the unordered-pair distance).
pub fn farthest_targets(body: &Body, map: &KernelMap) -> (usize, usize) {
    let n = map.len();
    let truth = target_truth(body, map);
    let d = if body.fingertip_count() == 1 {
        embed::distance_matrix(&truth, n, 3)
    } else {
        embed::unordered_pair_distance_matrix(&truth, n)
    };
    let mut best = (0, 0, -1.0);
    for i in 0..n {
        for j in i + 1..n {
            if d[i * n + j] > best.2 && map.set_size(i) > 0 && map.set_size(j) > 0 {
                best = (i, j, d[i * n + j]);
            }
        }
    }
    (best.0, best.1)
}

/// A plan executed through the body, with the truth of every command (for evaluation).
#[derive(Debug, Clone)]
pub struct PlanRun {
    /// The move as executed: every command sent to the body, in order (for the member-path
    /// variant, the moves back after a lost contact included).
    pub plan: Plan,
    /// The sensations of `plan.commands`, one for one.
    pub execution: Execution,
    pub tips: Vec<Tips>,
    pub metrics: PlanMetrics,
}

/// The largest fingertip step (mm) between consecutive configurations (two tips: the larger).
pub fn largest_step_mm(tips: &[Tips]) -> f64 {
    tips.windows(2)
        .map(|w| {
            w[0].tips()
                .iter()
                .zip(w[1].tips())
                .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

/// The map the planner sees, or the map itself when no set is over its cap. Published variant:
/// the members rho was computed over (at most `map.rho_members` per set). Member-path variant: at
/// most [`plan::PLANNING_MEMBERS`] per set (or `map.rho_members` if more), spread the same way —
/// the longer the exploration, the denser the member graph and the shorter its hops.
pub fn planning_map<'m>(config: &Config, map: &'m KernelMap) -> std::borrow::Cow<'m, KernelMap> {
    let cap = match config.plan.variant {
        crate::config::PlanVariant::Published => config.map.rho_members,
        crate::config::PlanVariant::MemberPath => config.map.rho_members.map(|c| c.max(plan::PLANNING_MEMBERS)),
    };
    match cap {
        Some(cap) if (0..map.len()).any(|i| map.set_size(i) > cap) => std::borrow::Cow::Owned(map.spread_capped(cap)),
        _ => std::borrow::Cow::Borrowed(map),
    }
}

/// Plans from kernel set `start` to `goal` and executes the plan through the body. The planner
/// sees [`planning_map`].
pub fn plan_and_execute(
    config: &Config,
    body: &Body,
    map: &KernelMap,
    metric: &Metric,
    start: usize,
    goal: usize,
) -> Result<PlanRun, plan::PlanError> {
    let map = planning_map(config, map);
    let index = plan::Index::new(&map, &metric.rho, &config.plan);
    plan_and_execute_with(config, body, &index, start, goal)
}

/// Mixed into the scenario's seed for the practice moves' goals (`plan.practice_moves`).
const PRACTICE_SEED: u64 = 0x7072_6163_7469_6365;

/// Plans from kernel set `start` to `goal` with a planning index built once (see
/// [`plan::Index`]) and executes the plan through the body with [`plan::Index::execute`]: closed
/// loop for the member-path variant (retreat and replan on a lost contact), open loop for the
/// published one. First, `plan.practice_moves` practice moves between random kernel sets
/// ([`plan::Index::practice`]): the reported move plans on what their hops showed. Everything
/// reported describes the commands of the reported move; the practice is summed up in
/// `practice_*`.
pub fn plan_and_execute_with(
    config: &Config,
    body: &Body,
    index: &plan::Index,
    start: usize,
    goal: usize,
) -> Result<PlanRun, plan::PlanError> {
    let practice =
        index.practice(config.plan.practice_moves, config.seed ^ PRACTICE_SEED, &mut BodyWorld::new(config, body));
    let planned = index.plan(start, goal, 16)?;
    let monitored = index.execute(&planned, goal, &mut BodyWorld::new(config, body));
    let (plan, execution) = (monitored.executed, monitored.execution);
    let tips: Vec<Tips> = plan.commands.iter().map(|c| body.tips(&c.q)).collect();
    let metrics = PlanMetrics {
        variant: match config.plan.variant {
            crate::config::PlanVariant::Published => "published",
            crate::config::PlanVariant::MemberPath => "member-path",
        }
        .into(),
        start_kernel: start,
        goal_kernel: goal,
        neighbors: plan.neighbors,
        steps: plan.commands.len(),
        planned_steps: planned.commands.len(),
        kernel_path_length: plan.route.len(),
        kernel_path_rho: plan.route_rho,
        contact_fraction: execution.contact_fraction,
        commands_out_of_contact: execution.contact.iter().filter(|&&c| !c).count(),
        max_step_mm: largest_step_mm(&tips),
        max_motor_jump: plan.max_jump,
        final_sensation_distance: execution.final_sensation_distance,
        reached: execution.reached,
        recoveries: monitored.recoveries,
        retreat_commands: monitored.retreat_commands,
        practice_moves: practice.moves,
        practice_commands: practice.commands,
        practice_out_of_contact: practice.out_of_contact,
        practice_hops_felt: practice.hops_felt,
        practice_hops_lost: practice.hops_lost,
    };
    Ok(PlanRun { plan, execution, tips, metrics })
}

/// What `metrics.json` says of the map, its embedding and the plan, the same whoever made them
/// (`sm-batch` or the process set's report writer); the caller adds how the run went (mapper,
/// samples, contacts, rate, threads, memory, timings, extra sections).
pub fn map_metrics(
    config: &Config,
    map: &KernelMap,
    delta_rule: String,
    metric: &Metric,
    evaluation: &Evaluation,
    plan_run: Option<&PlanRun>,
) -> Metrics {
    let sizes: Vec<usize> = (0..map.len()).map(|i| map.set_size(i)).collect();
    Metrics {
        name: config.name.clone(),
        kernel_sets: map.len(),
        delta: map.delta,
        delta_rule,
        members: map.members.len(),
        rho_members: metric.members_used,
        kernel_size: SizeSummary::of(&sizes),
        embedding: evaluation.metrics.clone(),
        intrinsic_dimension: evaluation.intrinsic_dimension,
        intrinsic_dimension_truth: evaluation.intrinsic_dimension_truth,
        plan: plan_run.map(|p| p.metrics.clone()),
        ..Metrics::default()
    }
}

/// One row of growth.csv: the map after `samples` motor samples.
#[derive(Debug, Clone, PartialEq)]
pub struct GrowthPoint {
    pub samples: u64,
    pub contacts: usize,
    pub kernel_sets: usize,
    pub members: usize,
    /// Pairs of sets with a finite rho.
    pub rho_edges: usize,
    /// Of the MDS embedding of rho~ against the truth (k = 10).
    pub trustworthiness: f64,
    pub continuity: f64,
}

/// Measures a map for growth.csv (MDS only: it is the cheap one).
pub fn growth_point(
    config: &Config,
    body: &Body,
    map: &KernelMap,
    rho: &metric::SquareMatrix,
    samples: u64,
    contacts: usize,
    threads: usize,
) -> GrowthPoint {
    let n = map.len();
    let rho_edges = (0..n).map(|i| (i + 1..n).filter(|&j| rho.get(i, j).is_finite()).count()).sum();
    let (trust, cont) = if n > 25 {
        let rho_tilde = metric::shortest_paths(rho, threads).to_f64();
        let mds = embed::classical_mds(&rho_tilde, n, config.embed.dim);
        let truth = target_truth(body, map);
        let truth_d = if body.fingertip_count() == 1 {
            embed::distance_matrix(&truth, n, 3)
        } else {
            embed::unordered_pair_distance_matrix(&truth, n)
        };
        let d = embed::distance_matrix(&mds, n, config.embed.dim);
        (embed::trustworthiness(&truth_d, &d, n, 10), embed::continuity(&truth_d, &d, n, 10))
    } else {
        (f64::NAN, f64::NAN)
    };
    GrowthPoint {
        samples,
        contacts,
        kernel_sets: n,
        members: map.members.len(),
        rho_edges,
        trustworthiness: trust,
        continuity: cont,
    }
}

/// Members per set entering rho at the intermediate growth points of a batch run.
pub const GROWTH_RHO_MEMBERS: usize = 16;

/// The map built by the chosen mapper, how δ was fixed, and the growth record.
pub struct BuiltMap {
    pub map: KernelMap,
    pub delta_rule: String,
    pub growth: Vec<GrowthPoint>,
    /// rho as the mapper kept it (online), or None (computed afterwards).
    pub rho: Option<metric::SquareMatrix>,
    /// Contact samples the map was built from.
    pub contacts: usize,
}

/// Algorithm 1 on the whole exploration, with growth points on its prefixes.
pub fn build_batch(config: &Config, body: &Body, contacts: &Contacts, threads: usize) -> BuiltMap {
    let mut growth = Vec::new();
    for m in config.explore.growth_milestones() {
        // Contacts are in arrival order: a prefix is the exploration up to m samples.
        let c = contacts.sample_index.partition_point(|&i| i < m);
        if c < 2 || m == config.explore.samples() {
            continue;
        }
        let prefix = contacts.prefix(c);
        let map = map::build_kernel_sets(&prefix, config.map.targets, config.map.delta);
        // A growth point is a picture of the trend: rho over at most 16 members per set.
        let rho = metric::compute(&map, Some(GROWTH_RHO_MEMBERS), threads).rho;
        growth.push(growth_point(config, body, &map, &rho, m, c, threads));
    }
    let map = map::build_kernel_sets(contacts, config.map.targets, config.map.delta);
    let delta_rule = match config.map.delta {
        Delta::Fixed(_) => "config".to_string(),
        Delta::Auto => format!(
            "auto: the smallest distance between the {} farthest-point targets of all {} contacts",
            map.len(),
            contacts.len()
        ),
    };
    BuiltMap { map, delta_rule, growth, rho: None, contacts: contacts.len() }
}

/// Explores and maps at once: each walk's contacts go to the online mapper as soon as the walk
/// is done, in walk order, so memory holds the map and the walks in flight, not the exploration.
/// With `snapshot`, the final state of the mapper is saved there (a restartable map).
pub fn explore_online(
    config: &Config,
    body: &Body,
    threads: usize,
    progress: &Progress,
    snapshot: Option<&Path>,
    extra: &mut BTreeMap<String, serde_json::Value>,
) -> Result<BuiltMap, PipelineError> {
    let mut online = OnlineMapper::new(config)?;
    online.set_record_events(false);
    online.set_threads(threads);
    let milestones = config.explore.growth_milestones();
    let mut next_milestone = 0;
    let mut growth = Vec::new();
    let mut contacts = 0usize;
    let mut failure = None;
    world::explore_each(body, config.seed, &config.explore, threads, &progress.samples_done, |walk, mut c, last| {
        if failure.is_some() {
            return;
        }
        perceive_contacts(config, &mut c);
        contacts += c.len();
        if let Err(e) = online.ingest_contacts(&c, 4096) {
            failure = Some(e);
            return;
        }
        if !last {
            return;
        }
        let done = (walk + 1) * config.explore.steps;
        while next_milestone < milestones.len() && milestones[next_milestone] <= done {
            let m = milestones[next_milestone];
            if m < config.explore.samples() && online.len() >= 2 {
                growth.push(growth_point(config, body, &online.to_kernel_map(), &online.rho(), m, contacts, threads));
            }
            next_milestone += 1;
        }
    });
    if let Some(e) = failure {
        return Err(e.into());
    }
    online.finish_calibration();
    if let Some(path) = snapshot {
        online.save(path)?;
    }
    extra.insert("online".into(), serde_json::to_value(online.stats()).unwrap_or_default());
    Ok(BuiltMap {
        map: online.to_kernel_map(),
        delta_rule: online.delta_rule(),
        growth,
        rho: Some(online.rho()),
        contacts,
    })
}

/// Runs the whole method and writes the run folder; returns the metrics written.
pub fn run(config: &Config, options: &RunOptions, progress: &Progress) -> Result<Metrics, PipelineError> {
    report::create_dir(&options.out)?;
    report::write_atomic(&options.out.join("config.toml"), config.to_toml().as_bytes())?;
    let body = Body::new(config);
    let mut timer = Timer::default();
    let started = Instant::now();

    let mut extra = BTreeMap::new();
    let built = match options.mapper {
        Mapper::Batch => {
            progress.stage("explore");
            let mut contacts = timer.time("explore", || {
                world::explore(&body, config.seed, &config.explore, options.threads, &progress.samples_done)
            });
            perceive_contacts(config, &mut contacts);
            if contacts.len() < 2 {
                return Err(PipelineError::TooFewContacts(contacts.len()));
            }
            progress.stage("kernel sets");
            timer.time("kernel_sets", || build_batch(config, &body, &contacts, options.threads))
        }
        Mapper::Online => {
            progress.stage("explore+map");
            let built = timer.time("explore_and_online_map", || {
                explore_online(
                    config,
                    &body,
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
    growth.push(growth_point(config, &body, &map, &metric.rho, config.explore.samples(), contacts, options.threads));
    progress.stage("embedding");
    let evaluation = evaluate(config, &body, &map, &metric, &mut timer.timings);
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

/// kernel_sets.csv and plan.csv.
pub fn write_tables(
    config: &Config,
    out: &Path,
    map: &KernelMap,
    evaluation: &Evaluation,
    plan_run: Option<&PlanRun>,
) -> Result<(), PipelineError> {
    let tips = config.fingertips.count();
    let truth_dim = 3 * tips;
    let mut header = vec!["id".to_string(), "size".to_string()];
    header.extend(report::numbered("s", map.fields));
    if tips == 1 {
        header.extend(["x", "y", "z"].map(String::from));
    } else {
        header.extend(["x1", "y1", "z1", "x2", "y2", "z2"].map(String::from));
    }
    let aligned_dim = if evaluation.aligned.len() == map.len() * truth_dim { truth_dim } else { 0 };
    header.extend(report::numbered("e", aligned_dim));
    let mut csv = Csv::new(&header);
    for i in 0..map.len() {
        let mut row = vec![i.to_string(), map.set_size(i).to_string()];
        // The target sensation as the body gave it (the map holds it as perceived).
        let mut target = map.target(i).to_vec();
        map::unperceive(&mut target, config.map.sensation_exponent);
        row.extend(target.iter().map(|&v| report::num(v as f64)));
        row.extend(evaluation.truth[i * truth_dim..(i + 1) * truth_dim].iter().map(|&v| report::num(v)));
        row.extend(evaluation.aligned[i * aligned_dim..(i + 1) * aligned_dim].iter().map(|&v| report::num(v)));
        csv.row(&row);
    }
    csv.write(&out.join("kernel_sets.csv"))?;

    if let Some(p) = plan_run {
        let mut header = vec!["step".to_string(), "kernel".to_string()];
        header.extend(report::numbered("q", 6));
        header.push("contact".into());
        if tips == 1 {
            header.extend(["x", "y", "z"].map(String::from));
        } else {
            header.extend(["x1", "y1", "z1", "x2", "y2", "z2"].map(String::from));
        }
        let mut csv = Csv::new(&header);
        for (step, c) in p.plan.commands.iter().enumerate() {
            let mut row = vec![step.to_string(), c.kernel.to_string()];
            row.extend(c.q.iter().map(|&v| report::num(v)));
            row.push(u8::from(p.execution.contact[step]).to_string());
            row.extend(p.tips[step].tips().iter().flatten().map(|&v| report::num(v)));
            csv.row(&row);
        }
        csv.write(&out.join("plan.csv"))?;
    }
    Ok(())
}

/// growth.csv and growth.png.
pub fn write_growth(config: &Config, out: &Path, growth: &[GrowthPoint]) -> Result<(), PipelineError> {
    let header: Vec<String> =
        ["samples", "contacts", "kernel_sets", "members", "rho_edges", "trustworthiness", "continuity"]
            .map(String::from)
            .to_vec();
    let mut csv = Csv::new(&header);
    for g in growth {
        csv.row(&[
            g.samples.to_string(),
            g.contacts.to_string(),
            g.kernel_sets.to_string(),
            g.members.to_string(),
            g.rho_edges.to_string(),
            report::num(g.trustworthiness),
            report::num(g.continuity),
        ]);
    }
    csv.write(&out.join("growth.csv"))?;
    let samples: Vec<f64> = growth.iter().map(|g| g.samples as f64).collect();
    let series: Vec<(&str, Vec<f64>)> = vec![
        ("kernel sets", growth.iter().map(|g| g.kernel_sets as f64).collect()),
        ("members", growth.iter().map(|g| g.members as f64).collect()),
        ("rho edges", growth.iter().map(|g| g.rho_edges as f64).collect()),
        ("trustworthiness (MDS)", growth.iter().map(|g| g.trustworthiness).collect()),
        ("continuity (MDS)", growth.iter().map(|g| g.continuity).collect()),
    ];
    figures::growth(&out.join("growth.png"), &format!("{}: growth of the map", config.name), &samples, &series)?;
    Ok(())
}

fn outline(config: &Config) -> figures::BodyOutline {
    match config.body.shape {
        Shape::Sphere => {
            figures::BodyOutline::Sphere { center: config.body.center_mm, radius: config.body.size_mm / 2.0 }
        }
        Shape::Cube => {
            figures::BodyOutline::Cube { center: config.body.center_mm, half_edge: config.body.size_mm / 2.0 }
        }
    }
}

/// representation.png (Fig. 5 / 6) and plan.png (Fig. 8).
pub fn write_figures(
    config: &Config,
    body: &Body,
    out: &Path,
    map: &KernelMap,
    evaluation: &Evaluation,
    plan_run: Option<&PlanRun>,
    metrics: &Metrics,
) -> Result<(), PipelineError> {
    let n = map.len();
    let outline = outline(config);
    let e = &metrics.embedding;
    let title = format!(
        "{}: {} kernel sets, {} embedding, trustworthiness {:.3}, continuity {:.3}, residual {:.3} d_body",
        config.name,
        n,
        e.method.to_uppercase(),
        e.trustworthiness,
        e.continuity,
        e.residual_rms_over_size
    );
    let t = &evaluation.truth;
    let a = &evaluation.aligned;
    if body.fingertip_count() == 1 {
        let truth: Vec<[f64; 3]> = (0..n).map(|i| [t[3 * i], t[3 * i + 1], t[3 * i + 2]]).collect();
        let embedded: Vec<[f64; 3]> = (0..n).map(|i| [a[3 * i], a[3 * i + 1], a[3 * i + 2]]).collect();
        figures::representation_one_tip(&out.join("representation.png"), &title, &truth, &embedded, &outline)?;
    } else {
        let pair =
            |v: &[f64], i: usize| [[v[6 * i], v[6 * i + 1], v[6 * i + 2]], [v[6 * i + 3], v[6 * i + 4], v[6 * i + 5]]];
        let truth: Vec<[[f64; 3]; 2]> = (0..n).map(|i| pair(t, i)).collect();
        let embedded: Vec<[[f64; 3]; 2]> = (0..n).map(|i| pair(a, i)).collect();
        figures::representation_two_tips(&out.join("representation.png"), &title, &truth, &embedded, &outline)?;
    }
    if let Some(p) = plan_run {
        let m = &p.metrics;
        let title = format!(
            "{}: planned move ({}), {} steps over {} kernel sets, {:.0}% in contact, largest step {:.1} mm, {}",
            config.name,
            m.variant,
            m.steps,
            m.kernel_path_length,
            100.0 * m.contact_fraction,
            m.max_step_mm,
            if m.reached { "goal reached" } else { "goal NOT reached" }
        );
        let tips: Vec<Vec<[f64; 3]>> = p.tips.iter().map(|t| t.tips().to_vec()).collect();
        let targets: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                [
                    t[3 * body.fingertip_count() * i],
                    t[3 * body.fingertip_count() * i + 1],
                    t[3 * body.fingertip_count() * i + 2],
                ]
            })
            .collect();
        figures::planned_trajectory(
            &out.join("plan.png"),
            &title,
            &tips,
            &p.execution.contact,
            &targets,
            &p.execution.goal_distance,
            &outline,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PlanVariant;

    /// A small map of `scenario` (~150 kernel sets) and its rho.
    fn small(scenario: &str, variant: &str) -> (Config, Body, KernelMap, Metric) {
        let sets: Vec<String> = [
            "explore.walks=4",
            "explore.steps=50000",
            "map.targets=150",
            "map.rho_members=8",
            &format!("plan.variant=\"{variant}\""),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config").join(scenario);
        let config = Config::load(&path, &sets).unwrap();
        let body = Body::new(&config);
        let contacts = world::explore(&body, config.seed, &config.explore, 2, &AtomicU64::new(0));
        let map = map::build_kernel_sets(&contacts, config.map.targets, config.map.delta);
        let metric = metric::compute(&map, config.map.rho_members, 2);
        (config, body, map, metric)
    }

    /// What is reported describes the commands executed, the moves back included: each
    /// command's contact is what the body feels there, and the measures are computed over them.
    #[test]
    fn the_reported_move_is_the_executed_one() {
        for scenario in ["sphere-one-finger.toml", "cube-one-finger.toml"] {
            for variant in ["member-path", "published"] {
                let (config, body, map, metric) = small(scenario, variant);
                let (start, goal) = farthest_targets(&body, &map);
                let run = plan_and_execute(&config, &body, &map, &metric, start, goal).unwrap();
                let m = &run.metrics;
                let n = run.plan.commands.len();
                assert_eq!((m.steps, run.execution.contact.len(), run.tips.len()), (n, n, n), "{scenario} {variant}");
                for (c, &contact) in run.plan.commands.iter().zip(&run.execution.contact) {
                    let mut s = vec![0f32; body.fields()];
                    assert_eq!(body.sense(&c.q, &mut s), contact);
                }
                let touching = run.execution.contact.iter().filter(|&&c| c).count();
                assert_eq!(m.contact_fraction, touching as f64 / n as f64);
                assert_eq!(m.commands_out_of_contact, n - touching);
                assert_eq!(m.max_step_mm, largest_step_mm(&run.tips));
                assert_eq!(m.reached, run.execution.reached);
                if config.plan.variant == PlanVariant::Published {
                    assert_eq!(
                        (m.recoveries, m.retreat_commands, m.planned_steps),
                        (0, 0, n),
                        "{scenario}: the published variant runs open loop"
                    );
                } else if m.recoveries == 0 {
                    assert_eq!((m.retreat_commands, m.planned_steps), (0, n), "{scenario}");
                } else {
                    // Each recovery follows a command without contact and moves back at least once.
                    assert!(m.retreat_commands >= m.recoveries && m.retreat_commands < n, "{scenario} {m:?}");
                    assert!(run.execution.contact.iter().filter(|&&c| !c).count() >= m.recoveries, "{scenario}");
                }
            }
        }
    }

    /// The published variant plans over the members rho was computed over; the member-path
    /// variant over up to `plan::PLANNING_MEMBERS` per set, a superset of them.
    #[test]
    fn each_variant_plans_over_its_members() {
        let (config, _, map, _) = small("cube-one-finger.toml", "published");
        let sizes = |m: &KernelMap| (0..m.len()).map(|i| m.set_size(i)).collect::<Vec<_>>();
        let published = planning_map(&config, &map);
        assert!(sizes(&published).iter().zip(sizes(&map)).all(|(&p, s)| p == s.min(8)));
        assert!(sizes(&map).iter().any(|&s| s > 8), "the test needs sets over the rho cap");
        let mut member_path = config.clone();
        member_path.plan.variant = PlanVariant::MemberPath;
        let planned = planning_map(&member_path, &map);
        assert!(sizes(&planned).iter().zip(sizes(&map)).all(|(&p, s)| p == s.min(crate::plan::PLANNING_MEMBERS)));
        for i in 0..map.len() {
            assert!(published.set(i).iter().all(|q| planned.set(i).contains(q)), "set {i}");
        }
    }
}
