//! Bench binary (in progress).
use std::sync::atomic::AtomicU64;
use sensorimotor::{body::Body, config::Config, explore, map, metric};
fn main() {
    let mut c = Config::default();
    let steps: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(100_000);
    c.explore.walks = 100; c.explore.steps = steps;
    let body = Body::new(&c);
    let t = std::time::Instant::now();
    let contacts = explore::explore(&body, 1, &c.explore, 2, &AtomicU64::new(0));
    println!("explore {:.2}s contacts {}", t.elapsed().as_secs_f64(), contacts.len());
    let t = std::time::Instant::now();
    let m = map::build_kernel_sets(&contacts, 1000, c.map.delta);
    let sizes: Vec<usize> = (0..m.len()).map(|i| m.set_size(i)).collect();
    let mut s2 = sizes.clone(); s2.sort();
    println!("map {:.2}s N {} delta {:.4} members {} size min {} med {} max {}", t.elapsed().as_secs_f64(), m.len(), m.delta, m.members.len(), s2[0], s2[s2.len()/2], s2[s2.len()-1]);
    if steps > 200_000 {
        let t = std::time::Instant::now();
        let met = metric::compute(&m, None, 2);
        println!("compute {:.3}s used {}", t.elapsed().as_secs_f64(), met.members_used);
        return;
    }
    let t = std::time::Instant::now();
    let rho = metric::rho_brute_force(&m);
    println!("rho brute {:.2}s", t.elapsed().as_secs_f64());
    let t = std::time::Instant::now();
    let d = metric::floyd_warshall(&rho);
    println!("fw {:.2}s", t.elapsed().as_secs_f64());
    // how often is the direct edge the shortest path?
    let n = rho.n; let mut direct = 0; let mut total = 0; let mut maxd = 0f32; let mut maxr = 0f32;
    let mut hist = [0usize; 10];
    for i in 0..n { for j in i+1..n { total += 1; if rho.get(i,j) <= d.get(i,j) * 1.000001 { direct += 1; hist[((d.get(i,j)/0.1) as usize).min(9)] += 1; } maxd = maxd.max(d.get(i,j)); maxr = maxr.max(rho.get(i,j)); } }
    println!("direct-is-shortest {direct}/{total}; max rho~ {maxd:.3} max rho {maxr:.3}; hist of rho~ for direct pairs by 0.1: {hist:?}");
    let t = std::time::Instant::now();
    let met = metric::compute(&m, None, 2);
    let ex = met.members_used;
    let mut maxerr = 0f32; for i in 0..n { for j in 0..n { maxerr = maxerr.max((met.rho_tilde.get(i,j) - d.get(i,j)).abs()); assert!((met.rho.get(i,j)-rho.get(i,j)).abs() < 1e-5); } }
    println!("compute {:.3}s used {} of {}, max |rho~ - fw| {maxerr:e}", t.elapsed().as_secs_f64(), ex, n*n);
    let t = std::time::Instant::now();
    let sp = metric::shortest_paths(&rho, 2);
    println!("shortest_paths {:.3}s", t.elapsed().as_secs_f64()); let _ = sp;
    let mut rs: Vec<f32> = (0..n).flat_map(|i| (i+1..n).map(move |j| (i,j))).map(|(i,j)| rho.get(i,j)).collect(); rs.sort_by(|a,b| a.total_cmp(b));
    println!("rho quantiles 1% {:.3} 10% {:.3} 50% {:.3} 90% {:.3}", rs[rs.len()/100], rs[rs.len()/10], rs[rs.len()/2], rs[rs.len()*9/10]);
}
fn _x() {}
