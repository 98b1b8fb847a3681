//! The mappers as the run uses them, with the growth record: Algorithm 1 on the whole exploration
//! (growth points on its prefixes) or the online mapper fed walk by walk while the exploration
//! runs (growth points at the milestones), each growth point measured against the truth.

use std::collections::BTreeMap;
use std::path::Path;

use crate::config::{Config, Delta};
use crate::contacts::Contacts;
use crate::embed;
use crate::eval;
use crate::map::{self, online::OnlineMapper, KernelMap};
use crate::metric;
use crate::world;
use crate::world::{Body, BodySchedule};

use super::{perceive_contacts, target_truth, PipelineError, Progress};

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
    /// The body the point was measured against, the one in force: 0 the first, k after the
    /// k-th scheduled change.
    pub body: usize,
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
    growth_point_with_mds(config, body, map, rho, samples, contacts, threads).0
}

/// The MDS embedding a growth point was measured on, with the truth it was measured against.
pub struct GrowthMds {
    /// n × `embed.dim`.
    pub points: Vec<f64>,
    /// n × 3 · tips, and its n × n distances.
    pub truth: Vec<f64>,
    pub truth_distances: Vec<f64>,
}

/// [`growth_point`], and the embedding it measured (None below 26 kernel sets, where it measures
/// nothing).
pub fn growth_point_with_mds(
    config: &Config,
    body: &Body,
    map: &KernelMap,
    rho: &metric::SquareMatrix,
    samples: u64,
    contacts: usize,
    threads: usize,
) -> (GrowthPoint, Option<GrowthMds>) {
    let n = map.len();
    let rho_edges = (0..n).map(|i| (i + 1..n).filter(|&j| rho.get(i, j).is_finite()).count()).sum();
    let mut point = GrowthPoint {
        samples,
        contacts,
        kernel_sets: n,
        members: map.members.len(),
        rho_edges,
        trustworthiness: f64::NAN,
        continuity: f64::NAN,
        body: 0,
    };
    if n <= 25 {
        return (point, None);
    }
    let rho_tilde = metric::shortest_paths(rho, threads).to_f64();
    let points = embed::classical_mds(&rho_tilde, n, config.embed.dim);
    let truth = target_truth(body, map);
    let truth_distances = if body.fingertip_count() == 1 {
        embed::distance_matrix(&truth, n, 3)
    } else {
        embed::unordered_pair_distance_matrix(&truth, n)
    };
    let d = embed::distance_matrix(&points, n, config.embed.dim);
    point.trustworthiness = eval::trustworthiness(&truth_distances, &d, n, 10);
    point.continuity = eval::continuity(&truth_distances, &d, n, 10);
    (point, Some(GrowthMds { points, truth, truth_distances }))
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

/// [`growth_point`] against the body in force once `samples` samples are executed (the truth of
/// a changing world is the current body's), marked with that body.
pub fn growth_point_in_world(
    config: &Config,
    world: &BodySchedule,
    map: &KernelMap,
    rho: &metric::SquareMatrix,
    samples: u64,
    contacts: usize,
    threads: usize,
) -> GrowthPoint {
    let mut point = growth_point(config, world.body_after(samples), map, rho, samples, contacts, threads);
    point.body = world.index_at(samples.saturating_sub(1));
    point
}

/// Contacts `start..end` of `c`, in order.
fn contacts_between(c: &Contacts, start: usize, end: usize) -> Contacts {
    let mut out = Contacts::new(c.fields);
    for i in start..end {
        out.push(c.motor[i], c.sensation_of(i), c.sample_index[i]);
    }
    out
}

/// Algorithm 1 on the whole exploration, with growth points on its prefixes (each against the
/// body in force at its milestone).
pub fn build_batch(config: &Config, world: &BodySchedule, contacts: &Contacts, threads: usize) -> BuiltMap {
    let mut growth = Vec::new();
    for m in config.growth_milestones() {
        // Contacts are in arrival order: a prefix is the exploration up to m samples.
        let c = contacts.sample_index.partition_point(|&i| i < m);
        if c < 2 || m == config.explore.samples() {
            continue;
        }
        let prefix = contacts.prefix(c);
        let map = map::build_kernel_sets(&prefix, config.map.targets, config.map.delta);
        // A growth point is a picture of the trend: rho over at most 16 members per set.
        let rho = metric::compute(&map, Some(GROWTH_RHO_MEMBERS), threads).rho;
        growth.push(growth_point_in_world(config, world, &map, &rho, m, c, threads));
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
/// With `snapshot`, the final state of the mapper is saved there (a restartable map). A growth
/// point of a decade milestone is taken at the end of the walk that holds it, one of a change's
/// milestones at its sample exactly; each against the body in force then.
pub fn explore_online(
    config: &Config,
    world: &BodySchedule,
    threads: usize,
    progress: &Progress,
    snapshot: Option<&Path>,
    extra: &mut BTreeMap<String, serde_json::Value>,
) -> Result<BuiltMap, PipelineError> {
    let mut online = OnlineMapper::new(config)?;
    online.set_record_events(false);
    online.set_threads(threads);
    let milestones = config.growth_milestones();
    // The milestones of a change are taken at their sample exactly (the chunk that holds one is
    // ingested in two parts); the decade ones, as always, at the end of the walk that holds them.
    let decades = config.explore.growth_milestones();
    let exact = |m: u64| !decades.contains(&m);
    let mut next_milestone = 0;
    let mut growth = Vec::new();
    let mut contacts = 0usize;
    let mut failure = None;
    let measure = |online: &OnlineMapper, m: u64, at: u64, contacts: usize, growth: &mut Vec<GrowthPoint>| {
        if m < config.explore.samples() && online.len() >= 2 {
            let mut point = growth_point(
                config,
                world.body_after(at),
                &online.to_kernel_map(),
                &online.rho(),
                m,
                contacts,
                threads,
            );
            point.body = world.index_at(at.saturating_sub(1));
            growth.push(point);
        }
    };
    world::explore_each_world(
        world,
        config.seed,
        &config.explore,
        threads,
        &progress.samples_done,
        |walk, mut c, last| {
            if failure.is_some() {
                return;
            }
            perceive_contacts(config, &mut c);
            let mut start = 0;
            while next_milestone < milestones.len() && exact(milestones[next_milestone]) {
                let m = milestones[next_milestone];
                let cut = c.sample_index.partition_point(|&i| i < m);
                if cut == c.len() {
                    break;
                }
                if let Err(e) = online.ingest_contacts(&contacts_between(&c, start, cut), 4096) {
                    failure = Some(e);
                    return;
                }
                measure(&online, m, m, contacts + cut, &mut growth);
                start = cut;
                next_milestone += 1;
            }
            let rest = if start == 0 { None } else { Some(contacts_between(&c, start, c.len())) };
            if let Err(e) = online.ingest_contacts(rest.as_ref().unwrap_or(&c), 4096) {
                failure = Some(e);
                return;
            }
            contacts += c.len();
            if !last {
                return;
            }
            let done = (walk + 1) * config.explore.steps;
            while next_milestone < milestones.len() && milestones[next_milestone] <= done {
                let m = milestones[next_milestone];
                measure(&online, m, if exact(m) { m } else { done }, contacts, &mut growth);
                next_milestone += 1;
            }
        },
    );
    if let Some(e) = failure {
        return Err(e.into());
    }
    online.finish_calibration();
    if let Some(path) = snapshot {
        online.save(path)?;
    }
    extra.insert("online".into(), online.report_json());
    Ok(BuiltMap {
        map: online.to_kernel_map(),
        delta_rule: online.delta_rule(),
        growth,
        rho: Some(online.rho()),
        contacts,
    })
}
