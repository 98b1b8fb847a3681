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
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Parser;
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
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    for v in [m.fields, m.len(), m.members.len()] {
        f.write_all(&(v as u64).to_le_bytes())?;
    }
    f.write_all(&m.delta.to_le_bytes())?;
    let motor = |q: &[[f32; JOINTS]]| q.iter().flatten().copied().collect::<Vec<f32>>();
    for v in m.targets.iter().chain(&motor(&m.target_motor)) {
        f.write_all(&v.to_le_bytes())?;
    }
    for &o in &m.set_offsets {
        f.write_all(&(o as u64).to_le_bytes())?;
    }
    for v in motor(&m.members) {
        f.write_all(&v.to_le_bytes())?;
    }
    f.flush()?;
    Ok(())
}

/// Reads a byte buffer front to back.
struct Reader {
    bytes: Vec<u8>,
    at: usize,
}

impl Reader {
    fn take(&mut self, len: usize) -> anyhow::Result<&[u8]> {
        let s = self.bytes.get(self.at..self.at + len).context("truncated map file")?;
        self.at += len;
        Ok(s)
    }

    fn u64s(&mut self, k: usize) -> anyhow::Result<Vec<usize>> {
        Ok(self
            .take(8 * k)?
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap_or_default()) as usize)
            .collect())
    }

    fn f32s(&mut self, k: usize) -> anyhow::Result<Vec<f32>> {
        Ok(self.take(4 * k)?.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap_or_default())).collect())
    }

    fn motor(&mut self, k: usize) -> anyhow::Result<Vec<[f32; JOINTS]>> {
        Ok(self.f32s(k * JOINTS)?.chunks_exact(JOINTS).map(|c| c.try_into().unwrap_or_default()).collect())
    }
}

fn load(path: &Path) -> anyhow::Result<KernelMap> {
    let mut bytes = Vec::new();
    std::fs::File::open(path).with_context(|| path.display().to_string())?.read_to_end(&mut bytes)?;
    let mut r = Reader { bytes, at: 0 };
    let head = r.u64s(3)?;
    let (fields, n, members) = (head[0], head[1], head[2]);
    let delta = f64::from_le_bytes(r.take(8)?.try_into()?);
    let targets = r.f32s(n * fields)?;
    let target_motor = r.motor(n)?;
    let set_offsets = r.u64s(n + 1)?;
    let members = r.motor(members)?;
    if set_offsets.first() != Some(&0)
        || set_offsets.last() != Some(&members.len())
        || set_offsets.windows(2).any(|w| w[0] > w[1])
    {
        bail!("inconsistent map file");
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
