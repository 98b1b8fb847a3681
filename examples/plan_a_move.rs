//! Plans a move on a learned map and executes it through the body: a small map of the reference
//! sphere is learned, the planner goes from one kernel set to the one farthest from it (as the
//! truth says, for the choice of task only), and the commands are sent to the body, which answers
//! with sensations; the outcome is measured against the true fingertip positions.
//!
//! ```text
//! cargo run --release --example plan_a_move
//! ```

use std::path::Path;
use std::sync::atomic::AtomicU64;

use anyhow::{ensure, Context};
use sensorimotor::config::Config;
use sensorimotor::world::{self, Body};
use sensorimotor::{map, metric, pipeline, threads};

fn main() -> anyhow::Result<()> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sphere-one-finger.toml");
    let sets = ["explore.walks=10", "explore.steps=100000", "map.targets=300", "map.rho_members=16"];
    let config = Config::load(&path, &sets.map(String::from)).context("loading the scenario")?;
    let threads = threads::default_threads();

    // Learn a map: explore, kernel sets, rho.
    let body = Body::new(&config);
    let mut contacts = world::explore(&body, config.seed, &config.explore, threads, &AtomicU64::new(0));
    pipeline::perceive_contacts(&config, &mut contacts);
    ensure!(contacts.len() >= 2, "too few contacts to build a map");
    let map = map::build_kernel_sets(&contacts, config.map.targets, config.map.delta);
    let metric = metric::compute(&map, config.map.rho_members, threads);
    println!("map: {} kernel sets from {} contacts", map.len(), contacts.len());

    // The task: the two kernel sets whose fingertips lie farthest apart.
    let (start, goal) = pipeline::farthest_targets(&body, &map);

    // Plan on the map, execute through the body (closed loop for the member-path variant).
    let run = pipeline::plan_and_execute(&config, &body, &map, &metric, start, goal).context("planning the move")?;
    let m = &run.metrics;
    println!("move from kernel set {start} to {goal} ({} variant):", m.variant);
    println!(
        "  {} commands over {} kernel sets, {} out of contact",
        m.steps, m.kernel_path_length, m.commands_out_of_contact
    );
    println!("  {:.1}% in contact, largest fingertip step {:.2} mm", 100.0 * m.contact_fraction, m.max_step_mm);
    println!(
        "  goal {} (final sensation distance {:.4})",
        if m.reached { "reached" } else { "NOT reached" },
        m.final_sensation_distance
    );
    Ok(())
}
