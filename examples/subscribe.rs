//! Your own subscriber on a running agent: joins the agent's services, reads the body's sample
//! batches (what the agent felt) and the mapper's change feed, and prints once a second the
//! batches, motor samples and contacts it saw, the median latency from command to sample, the
//! mean touch, and the map's new kernel sets and members. It reads with the services' overflow,
//! so a slow reader loses its own samples (counted below as missed batches) and never holds the
//! agent back.
//!
//! ```text
//! scripts/run.sh config/sphere-one-finger.toml --out runs/agent --agent demo &
//! cargo run --release --example subscribe -- demo 10
//! ```
//!
//! Arguments: the agent's name (its processes' `--agent`), the seconds to watch, and optionally a
//! number of motor samples after which it stops (once the map's feed has then been quiet for a
//! second). It ends with a line of totals.

use std::time::{Duration, Instant};

use anyhow::Context;
use sensorimotor::ipc::service::{self, names, qos, Agent};
use sensorimotor::ipc::wire::{self, change, MapChange, MapHeader, SampleHeader, SampleRecord};

#[derive(Default)]
struct Totals {
    batches: u64,
    executed: u64,
    contacts: u64,
    missed: u64,
    kernel_sets: u64,
    members: u64,
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "demo".to_string());
    let seconds: f64 = args.next().map_or(Ok(10.0), |s| s.parse()).context("seconds")?;
    let stop_after: Option<u64> = args.next().map(|s| s.parse()).transpose().context("samples")?;

    let agent = Agent::new(&name, None)?;
    let node = agent.node("my-subscriber")?;
    // `service::subscriber` takes one of the places the agent leaves to other programs, or says
    // that none is left.
    let samples_service = service::open_existing_slices::<SampleRecord, SampleHeader>(&node, names::SAMPLES)
        .context("is the agent running? (sm/body/samples)")?;
    let samples = service::subscriber(&node, &samples_service, names::SAMPLES, qos::SAMPLES)?;
    let changes_service = service::open_existing_slices::<MapChange, MapHeader>(&node, names::MAP_CHANGES)?;
    let changes = service::subscriber(&node, &changes_service, names::MAP_CHANGES, qos::MAP_CHANGES)?;
    println!("subscribed to agent {name}");

    let started = Instant::now();
    let mut total = Totals::default();
    let (mut next_sequence, mut map_quiet_since) = (None, Instant::now());
    while started.elapsed().as_secs_f64() < seconds {
        let (before, mut touch, mut latency_ms) = ((total.batches, total.executed, total.contacts), 0.0, Vec::new());
        let (sets_before, members_before) = (total.kernel_sets, total.members);
        let second = Instant::now();
        while second.elapsed() < Duration::from_secs(1) {
            while let Some(sample) = samples.receive()? {
                let header = sample.user_header();
                // Sequence numbers count the body's batches: a jump is batches this reader missed.
                let sequence = header.envelope.sequence;
                total.missed += next_sequence.map_or(0, |next: u64| sequence.saturating_sub(next));
                next_sequence = Some(sequence + 1);
                total.batches += 1;
                total.executed += header.executed;
                total.contacts += sample.payload().len() as u64;
                let fields = header.fields as usize;
                for record in sample.payload() {
                    touch += record.sensation[..fields].iter().map(|&v| v as f64).sum::<f64>();
                }
                latency_ms.push(wire::now_unix_ns().saturating_sub(header.command_sent_unix_ns) as f64 / 1e6);
            }
            while let Some(sample) = changes.receive()? {
                map_quiet_since = Instant::now();
                for c in sample.payload() {
                    total.kernel_sets += u64::from(c.kind == change::TARGET);
                    total.members += u64::from(c.kind == change::MEMBER);
                }
            }
            let done = stop_after.is_some_and(|n| total.executed >= n);
            if (done && map_quiet_since.elapsed() > Duration::from_secs(1))
                || node.wait(Duration::from_millis(5)).is_err()
            {
                return print_totals(&total);
            }
        }
        latency_ms.sort_by(f64::total_cmp);
        let p50 = latency_ms.get(latency_ms.len() / 2).map_or("-".to_string(), |v| format!("{v:.1} ms"));
        let contacts = total.contacts - before.2;
        let mean_touch = if contacts > 0 { touch / contacts as f64 } else { 0.0 };
        println!(
            "{} batches, {} motor samples, {contacts} contacts (mean touch {mean_touch:.3}), latency p50 {p50}; \
             map: {} new kernel sets, {} members",
            total.batches - before.0,
            total.executed - before.1,
            total.kernel_sets - sets_before,
            total.members - members_before,
        );
    }
    print_totals(&total)
}

fn print_totals(t: &Totals) -> anyhow::Result<()> {
    println!(
        "total: {} batches, {} motor samples, {} contacts, {} missed batches; map: {} kernel sets, {} members",
        t.batches, t.executed, t.contacts, t.missed, t.kernel_sets, t.members
    );
    Ok(())
}
