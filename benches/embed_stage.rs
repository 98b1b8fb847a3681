//! Runs a scenario's exploration and kernel sets once and saves the map to a file, or loads such
//! a file and re-runs only what follows the map: rho, rho~, the embeddings and their evaluation
//! against the truth (`pipeline::evaluate`), as `sm-batch` does. Embedding variants can so be
//! compared without re-exploring 10^9 samples.
//!
//! ```text
//! cargo bench --bench embed_stage -- --config config/cube-two-fingers.toml --save /tmp/c2.map
//! cargo bench --bench embed_stage -- --config config/cube-two-fingers.toml --load /tmp/c2.map
//! ```
//!
//! The file (little endian): fields, n, members (u64), δ (f64), targets (n · fields f32), target
//! motor configurations (n · 6 f32), set offsets (n + 1 u64), members (members · 6 f32). The
//! configuration must be the one the map was made with (the truth comes from its body).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Parser;
use sensorimotor::codec::{Reader, Writer};
use sensorimotor::config::Config;
use sensorimotor::map::KernelMap;
use sensorimotor::motor::JOINTS;
use sensorimotor::world::Body;
use sensorimotor::{map, metric, pipeline, world};

#[derive(Parser, Debug)]
struct Args {
    #[arg(long)]
    config: PathBuf,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Explore, build the map and save it here.
    #[arg(long)]
    save: Option<PathBuf>,
    /// Load the map from here instead of exploring.
    #[arg(long)]
    load: Option<PathBuf>,
    #[arg(long)]
    threads: Option<usize>,
}

fn save(path: &Path, m: &KernelMap) -> anyhow::Result<()> {
    let mut w = Writer::new();
    w.u64(m.fields as u64).u64(m.len() as u64).u64(m.members.len() as u64).f64(m.delta).f32s(&m.targets);
    for q in m.target_motor.iter() {
        w.f32s(q);
    }
    for &o in &m.set_offsets {
        w.u64(o as u64);
    }
    for q in m.members.iter() {
        w.f32s(q);
    }
    std::fs::write(path, w.into_bytes()).with_context(|| path.display().to_string())
}

fn load(path: &Path) -> anyhow::Result<KernelMap> {
    let bytes = std::fs::read(path).with_context(|| path.display().to_string())?;
    let mut r = Reader::new(&bytes);
    let truncated = || anyhow::anyhow!("{}: truncated map file", path.display());
    let limit = bytes.len();
    let (fields, n, members) = (
        r.len_at_most(limit).ok_or_else(truncated)?,
        r.len_at_most(limit).ok_or_else(truncated)?,
        r.len_at_most(limit).ok_or_else(truncated)?,
    );
    let delta = r.f64().ok_or_else(truncated)?;
    let targets = n.checked_mul(fields).and_then(|k| r.f32s(k)).ok_or_else(truncated)?;
    let target_motor = (0..n).map(|_| r.f32_array::<JOINTS>()).collect::<Option<Vec<_>>>().ok_or_else(truncated)?;
    let set_offsets = (0..=n).map(|_| r.len_at_most(members)).collect::<Option<Vec<_>>>().ok_or_else(truncated)?;
    let members = (0..members).map(|_| r.f32_array::<JOINTS>()).collect::<Option<Vec<_>>>().ok_or_else(truncated)?;
    if !r.is_done()
        || set_offsets.first() != Some(&0)
        || set_offsets.last() != Some(&members.len())
        || set_offsets.windows(2).any(|w| w[0] > w[1])
    {
        bail!("{}: inconsistent map file", path.display());
    }
    Ok(KernelMap { fields, delta, targets, target_motor, set_offsets, members })
}

fn main() -> anyhow::Result<()> {
    // `cargo bench` adds `--bench` to the arguments: not ours.
    let args = Args::parse_from(std::env::args().filter(|a| a != "--bench"));
    let config = Config::load(&args.config, &args.sets)?;
    let threads = args.threads.unwrap_or_else(|| std::thread::available_parallelism().map(|p| p.get()).unwrap_or(1));
    let body = Body::new(&config);
    let kmap = match &args.load {
        Some(path) => load(path)?,
        None => {
            let contacts = world::explore(&body, config.seed, &config.explore, threads, &AtomicU64::new(0));
            map::build_kernel_sets(&contacts, config.map.targets, config.map.delta)
        }
    };
    if let Some(path) = &args.save {
        save(path, &kmap)?;
    }
    let t = Instant::now();
    let metric = metric::compute(&kmap, config.map.rho_members, threads);
    let rho_seconds = t.elapsed().as_secs_f64();
    let mut timings = BTreeMap::new();
    let e = pipeline::evaluate(&config, &body, &kmap, &metric, &mut timings);
    let m = &e.metrics;
    println!(
        "{} kernel sets, {} members, δ {:.4}, dim {}; rho + rho~ {:.3} s",
        kmap.len(),
        kmap.members.len(),
        kmap.delta,
        m.dim,
        rho_seconds
    );
    for (name, q) in [("mds", &m.mds), ("cca", &m.cca), ("cca_rho_tilde", &m.cca_rho_tilde)] {
        println!(
            "{name}: T {:.4} C {:.4} residual/size {:.3}, {:.3} s",
            q.trustworthiness,
            q.continuity,
            q.residual_rms_over_size,
            timings.get(name).copied().unwrap_or(f64::NAN)
        );
    }
    println!("reported {}: T {:.4} C {:.4}", m.method, m.trustworthiness, m.continuity);
    Ok(())
}
