//! The run folder's files written from a run's results: `kernel_sets.csv` and `plan.csv`
//! ([`write_tables`]), `growth.csv` and `growth.png` ([`write_growth`]), `representation.png` and
//! `plan.png` ([`write_figures`]), and what `metrics.json` says of the map ([`map_metrics`]).

use std::path::Path;

use crate::config::{Config, Shape};
use crate::map::{self, KernelMap};
use crate::metric::Metric;
use crate::report::{self, figures, Csv, Metrics, SizeSummary};
use crate::world::Body;

use super::{Evaluation, GrowthPoint, PipelineError, PlanRun};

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

/// growth.csv and growth.png. The quality of a row is measured against the body in force at its
/// milestone (column `body`: 0 the first, k after the k-th scheduled change); each change is a
/// dashed line on the figure.
pub fn write_growth(config: &Config, out: &Path, growth: &[GrowthPoint]) -> Result<(), PipelineError> {
    let header: Vec<String> =
        ["samples", "contacts", "kernel_sets", "members", "rho_edges", "trustworthiness", "continuity", "body"]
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
            g.body.to_string(),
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
    let changes: Vec<f64> = config.changes.iter().map(|c| c.at_samples as f64).collect();
    let title = if changes.is_empty() {
        format!("{}: growth of the map", config.name)
    } else {
        let keys: Vec<String> =
            config.changes.iter().map(|c| format!("{} at {:.3e}", c.keys.join(", "), c.at_samples as f64)).collect();
        format!("{}: growth of the map; the world changes: {}", config.name, keys.join("; "))
    };
    figures::growth(&out.join("growth.png"), &title, &samples, &series, &changes)?;
    Ok(())
}

/// The outline of the body as it is (at the end of a run whose world changed).
fn outline(body: &Body) -> figures::BodyOutline {
    match body.shape() {
        Shape::Sphere => figures::BodyOutline::Sphere { center: body.center_mm(), radius: body.size_mm() / 2.0 },
        Shape::Cube => figures::BodyOutline::Cube { center: body.center_mm(), half_edge: body.size_mm() / 2.0 },
    }
}

/// representation.png alone (Fig. 5 / 6): `aligned` (the embedding aligned over the truth) laid
/// over `truth` (n × 3 · tips, in the order matched).
pub fn write_representation(
    body: &Body,
    out: &Path,
    truth: &[f64],
    aligned: &[f64],
    title: &str,
) -> Result<(), PipelineError> {
    let outline = outline(body);
    let (t, a) = (truth, aligned);
    let path = out.join("representation.png");
    if body.fingertip_count() == 1 {
        let n = t.len() / 3;
        let truth: Vec<[f64; 3]> = (0..n).map(|i| [t[3 * i], t[3 * i + 1], t[3 * i + 2]]).collect();
        let embedded: Vec<[f64; 3]> = (0..n).map(|i| [a[3 * i], a[3 * i + 1], a[3 * i + 2]]).collect();
        figures::representation_one_tip(&path, title, &truth, &embedded, &outline)?;
    } else {
        let n = t.len() / 6;
        let pair =
            |v: &[f64], i: usize| [[v[6 * i], v[6 * i + 1], v[6 * i + 2]], [v[6 * i + 3], v[6 * i + 4], v[6 * i + 5]]];
        let truth: Vec<[[f64; 3]; 2]> = (0..n).map(|i| pair(t, i)).collect();
        let embedded: Vec<[[f64; 3]; 2]> = (0..n).map(|i| pair(a, i)).collect();
        figures::representation_two_tips(&path, title, &truth, &embedded, &outline)?;
    }
    Ok(())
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
    let outline = outline(body);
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
    write_representation(body, out, &evaluation.truth, &evaluation.aligned, &title)?;
    let t = &evaluation.truth;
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
