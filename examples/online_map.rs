//! Grows a map online while the arm explores: each walk's contacts go to the online mapper as
//! soon as the walk is done (in walk order), and the map's growth is printed walk by walk (kernel
//! sets and members kept), then its final state.
//!
//! ```text
//! cargo run --release --example online_map
//! ```

use std::path::Path;
use std::sync::atomic::AtomicU64;

use anyhow::Context;
use sensorimotor::config::Config;
use sensorimotor::map::online::OnlineMapper;
use sensorimotor::world::{self, Body};
use sensorimotor::{pipeline, threads};

fn main() -> anyhow::Result<()> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sphere-one-finger.toml");
    // δ = "auto" is fixed from the first 2000 contacts (map.calibration_contacts): no kernel sets
    // before that, then the sets grow members as contacts arrive.
    let sets = ["explore.walks=12", "explore.steps=100000", "map.targets=300", "map.calibration_contacts=2000"];
    let config = Config::load(&path, &sets.map(String::from)).context("loading the scenario")?;
    let body = Body::new(&config);

    let mut mapper = OnlineMapper::new(&config)?;
    mapper.set_record_events(false);
    let mut contacts = 0usize;
    let mut failure = None;
    println!("| walk | contacts | kernel sets | members |");
    println!("|---|---|---|---|");
    // The sink runs on this thread, in walk order, chunk by chunk; `last` closes a walk.
    let progress = AtomicU64::new(0);
    world::explore_each(
        &body,
        config.seed,
        &config.explore,
        threads::default_threads(),
        &progress,
        |walk, mut c, last| {
            if failure.is_some() {
                return;
            }
            pipeline::perceive_contacts(&config, &mut c);
            contacts += c.len();
            if let Err(e) = mapper.ingest_contacts(&c, 4096) {
                failure = Some(e);
            } else if last {
                println!("| {} | {contacts} | {} | {} |", walk + 1, mapper.len(), mapper.members());
            }
        },
    );
    if let Some(e) = failure {
        return Err(e).context("feeding the online mapper");
    }
    mapper.finish_calibration();
    let rho = mapper.rho();
    let finite = (0..rho.n).map(|i| (i + 1..rho.n).filter(|&j| rho.get(i, j).is_finite()).count()).sum::<usize>();
    println!("final map: {} kernel sets, {} members, {finite} pairs with a finite rho", mapper.len(), mapper.members());
    println!("delta: {}", mapper.delta_rule());
    Ok(())
}
