//! Diagnosis of the two-tip cube map (issue 2): explores once (contacts cached in a file), then
//! builds maps under variants of the map keys and reports T / C, and per-target diagnostics.
//!
//! ```text
//! cargo run --release --example c2_diag -- --config config/cube-two-fingers.toml --contacts /tmp/c2.contacts \
//!     --variant "" --variant "map.targets=1500"
//! ```

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use sensorimotor::body::{Body, JOINTS};
use sensorimotor::config::Config;
use sensorimotor::explore::Contacts;
use sensorimotor::map::KernelMap;
use sensorimotor::{embed, explore, map, metric, pipeline};

#[derive(Parser, Debug)]
struct Args {
    #[arg(long)]
    config: PathBuf,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Contacts cache: loaded if it exists, else explored and saved.
    #[arg(long)]
    contacts: PathBuf,
    /// A variant: comma-separated KEY=VALUE overrides on top of --set ("" = the base).
    #[arg(long = "variant")]
    variants: Vec<String>,
    /// Per-target diagnostics for each variant.
    #[arg(long)]
    diag: bool,
    #[arg(long)]
    threads: Option<usize>,
    /// Dump these sets' members (truth, motor distance to the target, sensation distance).
    #[arg(long)]
    alt: bool,
    #[arg(long = "dump")]
    dump: Vec<usize>,
}

fn save_contacts(path: &Path, c: &Contacts) -> anyhow::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    f.write_all(&(c.fields as u64).to_le_bytes())?;
    f.write_all(&(c.len() as u64).to_le_bytes())?;
    for q in &c.motor {
        for v in q {
            f.write_all(&v.to_le_bytes())?;
        }
    }
    for v in &c.sensation {
        f.write_all(&v.to_le_bytes())?;
    }
    for v in &c.sample_index {
        f.write_all(&v.to_le_bytes())?;
    }
    f.flush()?;
    Ok(())
}

fn load_contacts(path: &Path) -> anyhow::Result<Contacts> {
    let mut b = Vec::new();
    std::fs::File::open(path)?.read_to_end(&mut b)?;
    let u = |at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap()) as usize;
    let fields = u(0);
    let n = u(8);
    let mut at = 16;
    let mut c = Contacts::new(fields);
    let f = |at: usize| f32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    let motor_at = at;
    at += n * JOINTS * 4;
    let sens_at = at;
    at += n * fields * 4;
    let idx_at = at;
    for i in 0..n {
        let q: [f32; JOINTS] = std::array::from_fn(|p| f(motor_at + 4 * (i * JOINTS + p)));
        let s: Vec<f32> = (0..fields).map(|p| f(sens_at + 4 * (i * fields + p))).collect();
        c.push(q, &s, u(idx_at + 8 * i) as u64);
    }
    Ok(c)
}

/// Per point: the trustworthiness penalty Σ (r_true(i, j) - k) over embedding neighbours j that
/// are not true neighbours; and the continuity penalty.
fn per_point_penalty(truth: &[f64], emb: &[f64], n: usize, k: usize) -> (Vec<u64>, Vec<u64>) {
    let ranks = |d: &[f64]| -> Vec<Vec<u32>> {
        (0..n)
            .map(|i| {
                let row = &d[i * n..(i + 1) * n];
                let mut idx: Vec<usize> = (0..n).filter(|&j| j != i).collect();
                idx.sort_by(|&a, &b| row[a].total_cmp(&row[b]).then(a.cmp(&b)));
                let mut r = vec![0u32; n];
                for (p, &j) in idx.iter().enumerate() {
                    r[j] = p as u32 + 1;
                }
                r
            })
            .collect()
    };
    let rt = ranks(truth);
    let re = ranks(emb);
    let mut t = vec![0u64; n];
    let mut c = vec![0u64; n];
    for i in 0..n {
        for j in 0..n {
            if j == i {
                continue;
            }
            if re[i][j] as usize <= k && rt[i][j] as usize > k {
                t[i] += rt[i][j] as u64 - k as u64;
            }
            if rt[i][j] as usize <= k && re[i][j] as usize > k {
                c[i] += re[i][j] as u64 - k as u64;
            }
        }
    }
    (t, c)
}

fn unordered(p: &[f64], q: &[f64]) -> f64 {
    let mut same = 0.0;
    let mut swap = 0.0;
    for c in 0..3 {
        same += (p[c] - q[c]).powi(2) + (p[c + 3] - q[c + 3]).powi(2);
        swap += (p[c] - q[c + 3]).powi(2) + (p[c + 3] - q[c]).powi(2);
    }
    same.min(swap).sqrt()
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let threads = args.threads.unwrap_or(2);
    let base = Config::load(&args.config, &args.sets)?;
    let body = Body::new(&base);
    let contacts = if args.contacts.exists() {
        load_contacts(&args.contacts).context("load contacts")?
    } else {
        let t = Instant::now();
        let c = explore::explore(&body, base.seed, &base.explore, threads, &AtomicU64::new(0));
        eprintln!("explored: {} contacts in {:.1} s", c.len(), t.elapsed().as_secs_f64());
        save_contacts(&args.contacts, &c)?;
        c
    };
    let variants = if args.variants.is_empty() { vec![String::new()] } else { args.variants.clone() };
    for v in &variants {
        let mut sets = args.sets.clone();
        let v_sets = v.split_once('|').map(|x| x.1).unwrap_or(v.as_str());
        sets.extend(
            v_sets
                .split(',')
                .filter(|s| !s.is_empty() && !s.starts_with("tr=") && !s.starts_with("rf="))
                .map(String::from),
        );
        let config = Config::load(&args.config, &sets)?;
        let t = Instant::now();
        let tr = v.split(',').find_map(|x| x.strip_prefix("tr=")).unwrap_or("").to_string();
        let rf: f64 = v.split(',').find_map(|x| x.strip_prefix("rf=")).map(|x| x.parse().unwrap()).unwrap_or(1.0);
        let transformed;
        let contacts_used = if tr.is_empty() {
            &contacts
        } else {
            let mut c = contacts.clone();
            let f: Box<dyn Fn(f32) -> f32> = if let Some(g) = tr.strip_prefix("pow:") {
                let g: f32 = g.parse()?;
                Box::new(move |x: f32| x.max(0.0).powf(g))
            } else if let Some(sc) = tr.strip_prefix("log:") {
                let sc: f32 = sc.parse()?;
                let k = config.body.gain as f32;
                Box::new(move |x: f32| sc * (-(x.max(1e-30)).ln() / k))
            } else {
                anyhow::bail!("unknown transform {tr}")
            };
            for x in c.sensation.iter_mut() {
                *x = f(*x);
            }
            transformed = c;
            &transformed
        };
        let kmap = if rf == 1.0 {
            map::build_kernel_sets(contacts_used, config.map.targets, config.map.delta)
        } else {
            let sel = map::farthest_point_selection(contacts_used, config.map.targets, config.map.delta);
            let delta = match config.map.delta {
                sensorimotor::config::Delta::Fixed(d) => d,
                sensorimotor::config::Delta::Auto => map::smallest_pairwise_distance(contacts_used, &sel.chosen),
            };
            // Membership radius rf · δ/2 around the nearest target (disjoint: nearest only).
            let mut k = map::kernel_sets_from_selection(contacts_used, &sel, delta * rf);
            k.delta = delta;
            k
        };
        let metric = metric::compute(&kmap, config.map.rho_members, threads);
        let mut timings = BTreeMap::new();
        let e = pipeline::evaluate(&config, &body, &kmap, &metric, &mut timings);
        let m = &e.metrics;
        let sizes: Vec<usize> = (0..kmap.len()).map(|i| kmap.set_size(i)).collect();
        let mut s2 = sizes.clone();
        s2.sort();
        println!(
            "[{v}] N {} δ {:.4} members {} size min/med/max {}/{}/{} | MDS T {:.4} C {:.4} | CCA T {:.4} C {:.4} | {:.1} s",
            kmap.len(),
            kmap.delta,
            kmap.members.len(),
            s2[0],
            s2[s2.len() / 2],
            s2[s2.len() - 1],
            m.mds.trustworthiness,
            m.mds.continuity,
            m.cca.trustworthiness,
            m.cca.continuity,
            t.elapsed().as_secs_f64()
        );
        if args.diag {
            diagnose(&config, &body, &kmap, &metric, &contacts);
        }
        if args.alt {
            alt_embed(&config, &body, &kmap, &metric);
        }
        for &i in &args.dump {
            dump_set(&body, &kmap, i);
        }
    }
    Ok(())
}

fn diagnose(config: &Config, body: &Body, kmap: &KernelMap, metric: &metric::Metric, _contacts: &Contacts) {
    let n = kmap.len();
    let truth = pipeline::target_truth(body, kmap);
    let td = embed::unordered_pair_distance_matrix(&truth, n);
    let rt = metric.rho_tilde.to_f64();
    let mds = embed::classical_mds(&rt, n, config.embed.dim);
    let ed = embed::distance_matrix(&mds, n, config.embed.dim);
    let k = 10;
    let (tp, cp) = per_point_penalty(&td, &ed, n, k);
    let (tp_rt, _) = per_point_penalty(&td, &rt, n, k);
    let norm = 2.0 / (n as f64 * k as f64 * (2.0 * n as f64 - 3.0 * k as f64 - 1.0));
    let ttot: u64 = tp.iter().sum();
    let ctot: u64 = cp.iter().sum();
    println!(
        "  MDS T = {:.4} (penalty {}), C = {:.4}; rho~ itself T = {:.4}",
        1.0 - norm * ttot as f64,
        ttot,
        1.0 - norm * ctot as f64,
        1.0 - norm * tp_rt.iter().sum::<u64>() as f64
    );

    // Geometry of each target: per tip, distance to the nearest cube edge (in the face plane) and
    // the face(s).
    let c = config.body.center_mm;
    let h = config.body.size_mm / 2.0;
    let tip_info = |p: &[f64]| -> (usize, f64) {
        // face: the axis with the largest |offset|; edge distance: h - second largest |offset|.
        let o = [(p[0] - c[0]).abs(), (p[1] - c[1]).abs(), (p[2] - c[2]).abs()];
        let mut ax = [0usize, 1, 2];
        ax.sort_by(|&a, &b| o[b].total_cmp(&o[a]));
        let face = ax[0] * 2 + usize::from(p[ax[0]] > c[ax[0]]);
        (face, h - o[ax[1]])
    };
    // Member spread in truth: the largest unordered distance of a member's tips to the target's.
    let mut spread = vec![0f64; n];
    let mut spread_q90 = vec![0f64; n];
    for i in 0..n {
        let t = &truth[i * 6..i * 6 + 6];
        let mut ds: Vec<f64> = kmap
            .set(i)
            .iter()
            .map(|q| {
                let tips = body.tips(&q.map(|v| v as f64));
                let m: Vec<f64> = tips.tips().iter().flatten().copied().collect();
                unordered(t, &m)
            })
            .collect();
        ds.sort_by(f64::total_cmp);
        if !ds.is_empty() {
            spread[i] = ds[ds.len() - 1];
            spread_q90[i] = ds[ds.len() * 9 / 10];
        }
    }
    // Targets' true nearest-neighbour distance (k-th).
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| tp[b].cmp(&tp[a]));
    println!("  worst targets by T penalty: id size penalty(T) penalty(C) spread_max spread_q90 faces edge_dist1 edge_dist2 d_true_10nn");
    for &i in order.iter().take(25) {
        let t = &truth[i * 6..i * 6 + 6];
        let (f1, e1) = tip_info(&t[..3]);
        let (f2, e2) = tip_info(&t[3..]);
        let mut row: Vec<f64> = (0..n).filter(|&j| j != i).map(|j| td[i * n + j]).collect();
        row.sort_by(f64::total_cmp);
        println!(
            "   {:4} {:5} {:6} {:6} {:6.1} {:6.1} {}/{} {:5.1} {:5.1} {:5.1}",
            i,
            kmap.set_size(i),
            tp[i],
            cp[i],
            spread[i],
            spread_q90[i],
            f1,
            f2,
            e1,
            e2,
            row[9]
        );
    }
    // Penalty by class: both tips on one face; tips on two faces.
    let mut classes: BTreeMap<String, (usize, u64, u64)> = BTreeMap::new();
    for i in 0..n {
        let t = &truth[i * 6..i * 6 + 6];
        let (f1, e1) = tip_info(&t[..3]);
        let (f2, e2) = tip_info(&t[3..]);
        let near = e1.min(e2) < 10.0;
        let key = format!(
            "{}{}",
            if f1 == f2 { "same face" } else { "two faces" },
            if near { ", a tip <10mm from an edge" } else { "" }
        );
        let e = classes.entry(key).or_default();
        e.0 += 1;
        e.1 += tp[i];
        e.2 += cp[i];
    }
    for (k, (cnt, t, c)) in &classes {
        println!(
            "  class {k}: {cnt} targets, T penalty {t} ({:.1}%, {:.1}/target), C penalty {c}",
            100.0 * *t as f64 / ttot as f64,
            *t as f64 / *cnt as f64
        );
    }
    // Correlations: penalty vs set size and spread.
    let mut by_size: Vec<usize> = (0..n).collect();
    by_size.sort_by_key(|&i| kmap.set_size(i));
    for q in 0..5 {
        let part = &by_size[q * n / 5..(q + 1) * n / 5];
        let t: u64 = part.iter().map(|&i| tp[i]).sum();
        let sp: f64 = part.iter().map(|&i| spread[i]).sum::<f64>() / part.len() as f64;
        println!(
            "  size quintile {q}: sizes {}..{}, T penalty {:.1}%, mean spread {:.1} mm",
            kmap.set_size(part[0]),
            kmap.set_size(*part.last().unwrap()),
            100.0 * t as f64 / ttot as f64,
            sp
        );
    }
    let mut by_spread: Vec<usize> = (0..n).collect();
    by_spread.sort_by(|&a, &b| spread[a].total_cmp(&spread[b]));
    for q in 0..5 {
        let part = &by_spread[q * n / 5..(q + 1) * n / 5];
        let t: u64 = part.iter().map(|&i| tp[i]).sum();
        println!(
            "  spread quintile {q}: {:.1}..{:.1} mm, T penalty {:.1}%",
            spread[part[0]],
            spread[*part.last().unwrap()],
            100.0 * t as f64 / ttot as f64
        );
    }
    // The intruders themselves: for the worst pairs (embedding neighbour, true rank high), the
    // true distance and rho~.
    let mut pairs = Vec::new();
    for i in 0..n {
        let mut ei: Vec<usize> = (0..n).filter(|&j| j != i).collect();
        ei.sort_by(|&a, &b| ed[i * n + a].total_cmp(&ed[i * n + b]));
        let mut ti: Vec<usize> = (0..n).filter(|&j| j != i).collect();
        ti.sort_by(|&a, &b| td[i * n + a].total_cmp(&td[i * n + b]));
        let rank_t = |j: usize| ti.iter().position(|&x| x == j).unwrap() + 1;
        for &j in &ei[..k] {
            let r = rank_t(j);
            if r > k {
                pairs.push((r - k, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| b.cmp(a));
    println!("  worst intruders: i j rank-k d_true rho rho~ d_emb | i's 10th true-nn d, i's 10th rho~");
    for &(p, i, j) in pairs.iter().take(20) {
        let mut rrow: Vec<f64> = (0..n).filter(|&x| x != i).map(|x| rt[i * n + x]).collect();
        rrow.sort_by(f64::total_cmp);
        let mut trow: Vec<f64> = (0..n).filter(|&x| x != i).map(|x| td[i * n + x]).collect();
        trow.sort_by(f64::total_cmp);
        println!(
            "   {:4} {:4} {:4} {:6.1} {:.4} {:.4} {:.4} | {:5.1} {:.4}",
            i,
            j,
            p,
            td[i * n + j],
            metric.rho.get(i, j),
            rt[i * n + j],
            ed[i * n + j],
            trow[9],
            rrow[9]
        );
    }
    let total_pairs = pairs.len();
    let big = pairs.iter().filter(|p| p.0 > 50).map(|p| p.0 as u64).sum::<u64>();
    println!("  intruder pairs {total_pairs}, penalty from rank-k > 50: {:.1}%", 100.0 * big as f64 / ttot as f64);
}

fn dump_set(body: &Body, kmap: &KernelMap, i: usize) {
    let tq = kmap.target_motor[i];
    let tt: Vec<f64> = body.tips(&tq.map(|v| v as f64)).tips().iter().flatten().copied().collect();
    println!(
        "  set {i}: size {}, target tips ({:.0} {:.0} {:.0}) ({:.0} {:.0} {:.0}), target sensation {:?}",
        kmap.set_size(i),
        tt[0],
        tt[1],
        tt[2],
        tt[3],
        tt[4],
        tt[5],
        kmap.target(i).iter().map(|v| (v * 1000.0).round() / 1000.0).collect::<Vec<_>>()
    );
    let set = kmap.set(i);
    let mut rows: Vec<(f64, f32, Vec<f64>)> = set
        .iter()
        .map(|q| {
            let m: Vec<f64> = body.tips(&q.map(|v| v as f64)).tips().iter().flatten().copied().collect();
            (unordered(&tt, &m), metric::motor_distance(q, &tq), m)
        })
        .collect();
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    let step = (rows.len() / 30).max(1);
    for r in rows.iter().step_by(step) {
        println!(
            "    d_true {:5.1}  d_motor {:.3}  tips ({:.0} {:.0} {:.0}) ({:.0} {:.0} {:.0})",
            r.0, r.1, r.2[0], r.2[1], r.2[2], r.2[3], r.2[4], r.2[5]
        );
    }
    // Motor-space connected components of the set at a few linkage radii.
    for eps in [0.1f32, 0.2, 0.3, 0.5] {
        let n = set.len();
        let mut comp = vec![usize::MAX; n];
        let mut sizes = Vec::new();
        for s in 0..n {
            if comp[s] != usize::MAX {
                continue;
            }
            let id = sizes.len();
            let mut stack = vec![s];
            comp[s] = id;
            let mut c = 0;
            while let Some(a) = stack.pop() {
                c += 1;
                for b in 0..n {
                    if comp[b] == usize::MAX && metric::motor_distance(&set[a], &set[b]) < eps {
                        comp[b] = id;
                        stack.push(b);
                    }
                }
            }
            sizes.push(c);
        }
        sizes.sort_by(|a, b| b.cmp(a));
        println!("    components at motor linkage {eps}: {} {:?}", sizes.len(), &sizes[..sizes.len().min(8)]);
    }
}

fn alt_embed(config: &Config, body: &Body, kmap: &KernelMap, metric: &metric::Metric) {
    let n = kmap.len();
    let dim = config.embed.dim;
    let truth = pipeline::target_truth(body, kmap);
    let td = embed::unordered_pair_distance_matrix(&truth, n);
    let rt = metric.rho_tilde.to_f64();
    let q = |d: &[f64]| (embed::trustworthiness(&td, d, n, 10), embed::continuity(&td, d, n, 10));
    let (t0, c0) = q(&rt);
    print!("  rho~ itself T {t0:.4} C {c0:.4};");
    let mds = embed::classical_mds(&rt, n, dim);
    let (t, c) = q(&embed::distance_matrix(&mds, n, dim));
    print!(" MDS{dim} {t:.4}/{c:.4};");
    for r in [8usize, 9, 10, 12, 16, 24] {
        let md = embed::mds_distances(&rt, n, r);
        let (t, c) = q(&md);
        print!(" MDS{r} {t:.4}/{c:.4};");
    }
    println!();
    for r in [12usize, 18, 24] {
        let input = embed::mds_distances(&rt, n, r);
        let y = embed::cca(&input, n, dim, &mds, config.embed.cca_epochs, config.seed);
        let (t, c) = q(&embed::distance_matrix(&y, n, dim));
        print!("  CCA(MDS{r}) {t:.4}/{c:.4};");
    }
    let y = embed::cca(&rt, n, dim, &mds, config.embed.cca_epochs, config.seed);
    let (t, c) = q(&embed::distance_matrix(&y, n, dim));
    println!("  CCA(rho~) {t:.4}/{c:.4}");
}
