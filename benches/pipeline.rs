//! Bench binary (in progress).
use std::sync::atomic::AtomicU64;
use sensorimotor::{body::Body, config::Config, explore};
fn main() {
    let mut c = Config::default();
    c.explore.walks = 20; c.explore.steps = 1_000_000;
    let body = Body::new(&c);
    for threads in [1, 2] {
        let t = std::time::Instant::now();
        let contacts = explore::explore(&body, 1, &c.explore, threads, &AtomicU64::new(0));
        let s = t.elapsed().as_secs_f64();
        println!("threads {threads}: {:.1} M samples/s, contacts {} ({:.3}%)", c.explore.samples() as f64 / s / 1e6, contacts.len(), contacts.len() as f64 / c.explore.samples() as f64 * 100.0);
    }
}
