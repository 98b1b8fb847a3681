//! Learns the shape of a tactile body from touch alone: the reference sphere (one fingertip) is
//! explored by motor babbling, the contacts become kernel sets, rho and rho~ their distances, and
//! rho~'s classical MDS the learned representation, which is then compared with the truth (the
//! fingertip positions the agent never saw) by trustworthiness and continuity.
//!
//! ```text
//! cargo run --release --example learn_a_body
//! ```

use std::path::Path;
use std::sync::atomic::AtomicU64;

use anyhow::{ensure, Context};
use sensorimotor::config::Config;
use sensorimotor::world::{self, Body};
use sensorimotor::{embed, eval, map, metric, pipeline, threads};

fn main() -> anyhow::Result<()> {
    // The reference scenario, explored briefly: 10 walks of 100 000 steps, 300 kernel sets.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sphere-one-finger.toml");
    let sets = ["explore.walks=10", "explore.steps=100000", "map.targets=300", "map.rho_members=16"];
    let config = Config::load(&path, &sets.map(String::from)).context("loading the scenario")?;
    let threads = threads::default_threads();

    // The world executes the babbling; the agent keeps what it felt (motor configuration + sensation).
    let body = Body::new(&config);
    let mut contacts = world::explore(&body, config.seed, &config.explore, threads, &AtomicU64::new(0));
    pipeline::perceive_contacts(&config, &mut contacts);
    println!("{} motor samples, {} contacts", config.explore.samples(), contacts.len());
    ensure!(contacts.len() >= 2, "too few contacts to build a map");

    // Algorithm 1: kernel sets; then rho between sets and rho~ its shortest paths.
    let map = map::build_kernel_sets(&contacts, config.map.targets, config.map.delta);
    let metric = metric::compute(&map, config.map.rho_members, threads);
    let n = map.len();
    println!("{n} kernel sets, {} members, delta {:.4}", map.members.len(), map.delta);

    // The learned representation: rho~ embedded in 3-D by classical MDS.
    let dim = config.embed.dim;
    let embedding = embed::classical_mds(&metric.rho_tilde.to_f64(), n, dim);

    // Against the truth: the targets' fingertip positions (for evaluation only).
    let truth = pipeline::target_truth(&body, &map);
    let truth_distances = embed::distance_matrix(&truth, n, 3);
    let learned_distances = embed::distance_matrix(&embedding, n, dim);
    let k = 10;
    let trust = eval::trustworthiness(&truth_distances, &learned_distances, n, k);
    let cont = eval::continuity(&truth_distances, &learned_distances, n, k);
    println!("MDS of rho~: trustworthiness {trust:.4}, continuity {cont:.4} (k = {k})");
    Ok(())
}
