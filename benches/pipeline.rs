//! Throughput and memory of the pipeline's stages, printed as a table (a bench binary:
//! `cargo bench --bench pipeline`, add `-- full` for the paper's 10^8 samples and N = 10 000).
//!
//! Numbers go to stdout as Markdown; nothing here asserts a time.

use std::sync::atomic::AtomicU64;
use std::time::Instant;

use sensorimotor::config::Config;
use sensorimotor::map::online::OnlineMapper;
use sensorimotor::metric::{self, SquareMatrix};
use sensorimotor::pipeline::{self, Mapper, Progress, RunOptions};
use sensorimotor::world::Body;
use sensorimotor::{embed, map, report, world};

fn config(sets: &[&str]) -> Config {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sphere-one-finger.toml");
    Config::load(&path, &sets).expect("the reference scenario loads")
}

fn row(what: &str, value: String, note: String) {
    println!("| {what} | {value} | {note} |");
}

fn time<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let out = f();
    (out, t.elapsed().as_secs_f64())
}

/// Distances of n random points on a unit sphere (a stand-in rho for size scaling).
fn synthetic_rho(n: usize) -> SquareMatrix {
    let pts: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let a = i as f32 * 2.399_963;
            [r * a.cos(), r * a.sin(), z]
        })
        .collect();
    let mut m = SquareMatrix::filled(n, 0.0);
    for i in 0..n {
        for j in 0..n {
            let d: f32 = (0..3).map(|k| (pts[i][k] - pts[j][k]).powi(2)).sum::<f32>().sqrt();
            m.values[i * n + j] = d * (1.0 + 0.3 * ((i * 7 + j * 13) % 5) as f32 / 5.0);
        }
    }
    for i in 0..n {
        for j in i + 1..n {
            let v = m.values[i * n + j].min(m.values[j * n + i]);
            m.set_sym(i, j, v);
        }
    }
    m
}

fn main() {
    let full = std::env::args().any(|a| a == "full");
    let threads = sensorimotor::threads::default_threads();
    println!("machine: {} threads; `full` = {full}\n", threads);
    println!("| measure | value | note |");
    println!("|---|---|---|");

    // Exploration throughput.
    let c = config(&["explore.walks=20", "explore.steps=1000000"]);
    let body = Body::new(&c);
    for t in [1, threads] {
        let (contacts, s) = time(|| world::explore(&body, 1, &c.explore, t, &AtomicU64::new(0)));
        row(
            &format!("exploration, {t} thread(s)"),
            format!("{:.1} M samples/s", c.explore.samples() as f64 / s / 1e6),
            format!("{} samples, {} contacts", c.explore.samples(), contacts.len()),
        );
    }
    let c2 = config(&["explore.walks=20", "explore.steps=1000000", "end_effector.fingertips=2"]);
    let body2 = Body::new(&c2);
    let (_, s) = time(|| world::explore(&body2, 1, &c2.explore, threads, &AtomicU64::new(0)));
    row(
        "exploration, two fingertips",
        format!("{:.1} M samples/s", c2.explore.samples() as f64 / s / 1e6),
        String::new(),
    );

    // Whole pipeline, 10^7 (and 10^8 with `full`).
    let scales: &[u64] = if full { &[100_000, 1_000_000] } else { &[100_000] };
    for &steps in scales {
        let c = config(&[&format!("explore.steps={steps}")]);
        let dir = std::env::temp_dir().join(format!("sm-bench-{steps}"));
        let options = RunOptions { out: dir.clone(), mapper: Mapper::Batch, threads };
        let (m, s) = time(|| pipeline::run(&c, &options, &Progress::default()));
        match m {
            Ok(m) => {
                let stages: Vec<String> = m.timings_s.iter().map(|(k, v)| format!("{k} {v:.2}")).collect();
                row(
                    &format!("sm-batch pipeline, {:.0e} samples", c.explore.samples() as f64),
                    format!("{s:.2} s, peak {:.0} MiB", m.peak_memory_mib),
                    format!(
                        "T {:.4} C {:.4}; {}",
                        m.embedding.trustworthiness,
                        m.embedding.continuity,
                        stages.join(", ")
                    ),
                );
            }
            Err(e) => row("sm-batch pipeline", "failed".into(), e.to_string()),
        }
        let _ = std::fs::remove_dir_all(dir);
    }

    // rho~ and CCA at N = 1000 (real map) and N = 10 000 (synthetic, with `full`).
    let c = config(&["explore.steps=100000"]);
    let body = Body::new(&c);
    let contacts = world::explore(&body, 1, &c.explore, threads, &AtomicU64::new(0));
    let (kmap, s_fps) = time(|| map::build_kernel_sets(&contacts, 1000, c.map.delta));
    row(
        "kernel sets (farthest points + S^(i)), N = 1000",
        format!("{s_fps:.3} s"),
        format!("{} contacts", contacts.len()),
    );
    let (m, s) = time(|| metric::compute(&kmap, c.map.rho_members, threads));
    row("rho + rho~, N = 1000", format!("{s:.3} s"), format!("{} members", m.members_used));
    let (_, s) = time(|| metric::shortest_paths(&m.rho, threads));
    row("rho~ alone (Floyd-Warshall), N = 1000", format!("{s:.3} s"), String::new());
    let (_, s) = time(|| metric::shortest_paths(&m.rho, 1));
    row("rho~ alone (Floyd-Warshall), N = 1000, 1 thread", format!("{s:.3} s"), String::new());
    let d = m.rho_tilde.to_f64();
    let (mds, s) = time(|| embed::classical_mds(&d, 1000, 3));
    row("MDS, N = 1000, 3-D", format!("{s:.3} s"), String::new());
    let (_, s) = time(|| embed::cca(&embed::mds_distances(&d, 1000, 6), 1000, 3, &mds, 40, 1));
    row("CCA, N = 1000, 3-D, 40 epochs", format!("{s:.3} s"), "of the 6-D MDS distances, as in the pipeline".into());
    if full {
        let rho = synthetic_rho(10_000);
        let (rt, s) = time(|| metric::shortest_paths(&rho, threads));
        row("rho~ (Floyd-Warshall), N = 10 000", format!("{s:.1} s"), "synthetic rho".into());
        let d = rt.to_f64();
        let (mds, s) = time(|| embed::classical_mds(&d, 10_000, 3));
        row("MDS, N = 10 000", format!("{s:.1} s"), String::new());
        let (_, s) = time(|| embed::cca(&d, 10_000, 3, &mds, 10, 1));
        row("CCA, N = 10 000, 10 epochs", format!("{s:.1} s"), String::new());
    }

    // Online mapper ingest: contacts per second and the cost of a batch as the map grows.
    let c = config(&["explore.steps=100000", "map.calibration_contacts=20000"]);
    let mut online = OnlineMapper::new(&c).expect("mapper");
    online.set_record_events(false);
    let batch = 4096;
    let mut curve = Vec::new();
    let t0 = Instant::now();
    let mut start = 0;
    let mut seq = 0;
    while start < contacts.len() {
        let end = (start + batch).min(contacts.len());
        let t = Instant::now();
        let _ = online.ingest_batch(
            seq,
            &contacts.motor[start..end],
            &contacts.sensation[start * contacts.fields..end * contacts.fields],
        );
        curve.push((online.members(), t.elapsed().as_secs_f64() * 1e3));
        seq += 1;
        start = end;
    }
    let s = t0.elapsed().as_secs_f64();
    row(
        "online mapper ingest, 10^7-sample run",
        format!("{:.0} k contacts/s", contacts.len() as f64 / s / 1e3),
        format!("{} contacts, {} members, one core", contacts.len(), online.members()),
    );
    let picks: Vec<String> =
        curve.iter().step_by((curve.len() / 6).max(1)).map(|(m, ms)| format!("{m} members: {ms:.1} ms")).collect();
    row("online batch cost (4096 contacts) as the map grows", String::new(), picks.join("; "));
    // With a member cap, over the paper's 10^8 samples: the cap fills (each kept member costs a
    // pass over every kept member), then a batch costs a lookup per contact (and, with the
    // reservoir, a pass per replacement). The rate over the last half shows the steady state.
    let c = config(&["map.calibration_contacts=20000"]);
    let big = world::explore(&Body::new(&c), 1, &c.explore, threads, &AtomicU64::new(0));
    for (cap, policy) in [(64usize, "keep-first"), (64, "reservoir")] {
        let c = config(&[
            "map.calibration_contacts=20000",
            "map.net_members=0",
            &format!("map.member_cap={cap}"),
            &format!("map.cap_policy=\"{policy}\""),
        ]);
        let mut online = OnlineMapper::new(&c).expect("mapper");
        online.set_record_events(false);
        let half = big.len() / 2;
        let mut curve = Vec::new();
        let (mut start, mut seq) = (0, 0);
        let (mut first_s, mut second_s) = (0.0, 0.0);
        while start < big.len() {
            let end = (start + batch).min(big.len());
            let t = Instant::now();
            let _ =
                online.ingest_batch(seq, &big.motor[start..end], &big.sensation[start * big.fields..end * big.fields]);
            let s = t.elapsed().as_secs_f64();
            if start < half {
                first_s += s;
            } else {
                second_s += s;
            }
            curve.push((online.members(), s * 1e3));
            seq += 1;
            start = end;
        }
        // The steady state: the same contacts once more (new sequence numbers), the cap full.
        let t = Instant::now();
        for start in (0..big.len()).step_by(batch) {
            let end = (start + batch).min(big.len());
            let _ =
                online.ingest_batch(seq, &big.motor[start..end], &big.sensation[start * big.fields..end * big.fields]);
            seq += 1;
        }
        let again_s = t.elapsed().as_secs_f64();
        row(
            &format!("online ingest, 10^8 samples, member cap {cap} ({policy})"),
            format!(
                "{:.0} k contacts/s overall; {:.2} M/s over the last half; {:.2} M/s fed again",
                big.len() as f64 / (first_s + second_s) / 1e3,
                (big.len() - half) as f64 / second_s / 1e6,
                big.len() as f64 / again_s / 1e6
            ),
            format!("{} contacts, {} members kept, one core", big.len(), online.members()),
        );
        let picks: Vec<String> =
            curve.iter().step_by((curve.len() / 8).max(1)).map(|(m, ms)| format!("{m}: {ms:.2} ms")).collect();
        row(
            &format!("  batch cost (4096 contacts) by members kept, cap {cap} ({policy})"),
            String::new(),
            picks.join("; "),
        );
    }
    // rho~ on demand as the map grows by small batches (the last 2560 contacts of the 10^8 run,
    // 64 at a time, keep-first cap 64): whole when too much changed, else updated.
    {
        let c = config(&[
            "map.calibration_contacts=20000",
            "map.net_members=0",
            "map.member_cap=64",
            "map.cap_policy=\"keep-first\"",
        ]);
        let mut online = OnlineMapper::new(&c).expect("mapper");
        online.set_record_events(false);
        let tail = big.len().saturating_sub(2560);
        let mut seq = 0;
        for start in (0..tail).step_by(batch) {
            let end = (start + batch).min(tail);
            let _ =
                online.ingest_batch(seq, &big.motor[start..end], &big.sensation[start * big.fields..end * big.fields]);
            seq += 1;
        }
        let (_, whole_s) = time(|| online.rho_tilde(threads).n);
        // (calls, seconds) when nothing changed, when updated, when computed whole.
        let mut kinds = [(0u64, 0f64); 3];
        let mut folded = 0;
        for start in (tail..big.len()).step_by(64) {
            let end = (start + 64).min(big.len());
            let _ =
                online.ingest_batch(seq, &big.motor[start..end], &big.sensation[start * big.fields..end * big.fields]);
            seq += 1;
            let before = online.tilde_counts();
            let (_, s) = time(|| online.rho_tilde(threads).n);
            let after = online.tilde_counts();
            let kind = if after.full > before.full {
                2
            } else if after.incremental > before.incremental {
                1
            } else {
                0
            };
            folded += after.edges - before.edges;
            kinds[kind].0 += 1;
            kinds[kind].1 += s;
        }
        let ms = |(n, s): (u64, f64)| if n == 0 { 0.0 } else { s / n as f64 * 1e3 };
        row(
            "rho~ on demand after each 64-contact batch, N = 1000",
            format!("updated {:.2} ms, whole {:.1} ms", ms(kinds[1]), ms(kinds[2])),
            format!("{} calls: {} unchanged, {} updated ({} entries folded), {} whole (more than 32 entries or one rose); from scratch {:.1} ms", kinds.iter().map(|k| k.0).sum::<u64>(), kinds[0].0, kinds[1].0, folded, kinds[2].0, whole_s * 1e3),
        );
    }
    drop(big);
    row("peak memory of this bench", format!("{:.0} MiB", report::peak_memory_mib()), String::new());
}
