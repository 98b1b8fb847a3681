//! The member net's error: explores the reference sphere (one tip) once, feeds its contacts to
//! the exact online mapper (`map.net_members = 0`) and to a mapper with each net size asked for,
//! on one core in 4096-contact batches, and prints per net size the members kept, the largest,
//! the 99th-percentile and the mean |rho_net − rho_exact| over every pair of kernel sets, the
//! stated bound (twice the largest net radius), the pairs where rho_net exceeds rho_exact +
//! R_i + R_j or falls below rho_exact (both must be 0), and the ingest time of each mapper.
//!
//! ```text
//! cargo bench --bench net_error -- 100000 [64 128 256] [KEY=VALUE ...]
//! ```
//!
//! The first argument is `explore.steps` (100 walks: 100 000 gives 10^7 samples, 1 000 000 the
//! paper's 10^8); the next integers are the net sizes (64 by default); the rest are `--set`
//! overrides.

use std::sync::atomic::AtomicU64;
use std::time::Instant;

use sensorimotor::config::Config;
use sensorimotor::contacts::Contacts;
use sensorimotor::map::online::OnlineMapper;
use sensorimotor::world;
use sensorimotor::world::Body;

const BATCH: usize = 4096;

fn fed(config: &Config, contacts: &Contacts) -> anyhow::Result<(OnlineMapper, f64)> {
    let mut mapper = OnlineMapper::new(config)?;
    mapper.set_record_events(false);
    mapper.set_threads(1);
    let start = Instant::now();
    mapper.ingest_contacts(contacts, BATCH)?;
    mapper.finish_calibration();
    Ok((mapper, start.elapsed().as_secs_f64()))
}

fn main() -> anyhow::Result<()> {
    // `cargo bench` adds `--bench` to the arguments: not ours.
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let steps: u64 = args.first().map_or(Ok(100_000), |a| a.parse())?;
    let mut sizes: Vec<usize> = Vec::new();
    let mut sets = vec![format!("explore.steps={steps}")];
    for a in args.iter().skip(1) {
        match a.parse::<usize>() {
            Ok(k) if k > 0 => sizes.push(k),
            _ => sets.push(a.clone()),
        }
    }
    if sizes.is_empty() {
        sizes.push(64);
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sphere-one-finger.toml");
    let exact_config = Config::load(&path, &[sets.clone(), vec!["map.net_members=0".into()]].concat())?;
    let contacts = world::explore(
        &Body::new(&exact_config),
        exact_config.seed,
        &exact_config.explore,
        sensorimotor::threads::default_threads(),
        &AtomicU64::new(0),
    );
    let (exact, exact_s) = fed(&exact_config, &contacts)?;
    let rho_exact = exact.rho();
    let n = rho_exact.n;
    println!(
        "{} samples, {} contacts, {} kernel sets; exact: {} members kept, ingest {:.2} s on one core",
        exact_config.explore.walks * exact_config.explore.steps,
        contacts.len(),
        n,
        exact.members(),
        exact_s
    );
    println!();
    println!("| net size K | members kept | max abs(rho_net - rho) | p99 | mean | stated bound 2 max R | pairs over R_i + R_j or under rho | ingest, one core |");
    println!("|---|---|---|---|---|---|---|---|");
    for k in sizes {
        let config = Config::load(&path, &[sets.clone(), vec![format!("map.net_members={k}")]].concat())?;
        let (net, s) = fed(&config, &contacts)?;
        let rho = net.rho();
        let radii = net.net_radii();
        let mut errors = Vec::with_capacity(n * n / 2);
        let mut outside = 0usize;
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (rho_exact.get(i, j), rho.get(i, j));
                if !(a.is_finite() && b.is_finite()) {
                    continue;
                }
                // f32 sums: allow the rounding of a distance.
                let slack = 1e-5 * (1.0 + a);
                if b < a - slack || b > a + radii[i] + radii[j] + slack {
                    outside += 1;
                }
                errors.push((b - a).abs());
            }
        }
        errors.sort_unstable_by(f32::total_cmp);
        let max = errors.last().copied().unwrap_or(0.0);
        let p99 = errors.get(errors.len() * 99 / 100).copied().unwrap_or(0.0);
        let mean = errors.iter().map(|&e| e as f64).sum::<f64>() / errors.len().max(1) as f64;
        println!(
            "| {k} | {} | {max:.4} | {p99:.4} | {mean:.5} | {:.3} | {outside} | {s:.2} s |",
            net.members(),
            net.rho_error_bound().unwrap_or(f64::NAN)
        );
    }
    Ok(())
}
