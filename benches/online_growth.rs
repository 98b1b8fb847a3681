//! The online mapper's batch cost as its map grows, without a member cap: explores the reference
//! sphere (one tip), then feeds the contacts to `OnlineMapper::ingest_batch` in 4096-contact
//! batches on one core, printing the cost of a batch each time the members kept grew by a
//! quarter (and the mean and largest cost of the batches since the previous row), and the
//! ingest rate over the whole run and over the last tenth of the contacts (members still arrive
//! there); the whole run's rate also in motor samples of the exploration (~0.7% are contacts).
//!
//! ```text
//! cargo bench --bench online_growth -- 3400000 [--steady=ROUNDS] [--threads=N] [--index-from=MEMBERS] [KEY=VALUE ...]
//! ```
//!
//! The argument is `explore.steps` (100 walks): 3 400 000 gives 3.4·10^8 samples and ~10^6
//! members; further arguments are `--set` overrides (e.g. `map.member_cap=64`). With
//! `--steady=ROUNDS` the same contacts are fed again ROUNDS times after the run (new sequence
//! numbers), and the rate of each round and of all is printed: with a keep-first cap whose sets
//! are all full the map no longer changes, the steady state of a soak run (a reservoir cap
//! keeps replacing members, fewer each round). With `--threads=N` the flush's queries (the plain
//! pass, then the cell index's) run on N threads (`OnlineMapper::set_threads`); by default on one
//! core (the rate a single mapper thread reaches). `--index-from=MEMBERS` moves the point where
//! the flush starts to use the cell index (`map::cells::INDEX_MIN_MEMBERS` by default).

use std::sync::atomic::AtomicU64;
use std::time::Instant;

use sensorimotor::config::Config;
use sensorimotor::map::online::OnlineMapper;
use sensorimotor::world;
use sensorimotor::world::Body;

const BATCH: usize = 4096;

fn main() -> anyhow::Result<()> {
    // `cargo bench` adds `--bench` to the arguments: not ours.
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let steps: u64 = args.first().map_or(Ok(100_000), |a| a.parse())?;
    let mut sets = vec![format!("explore.steps={steps}")];
    let mut steady_rounds = 0usize;
    let mut threads = 1usize;
    let mut index_from = None;
    for a in args.iter().skip(1) {
        if let Some(n) = a.strip_prefix("--steady=") {
            steady_rounds = n.parse()?;
        } else if let Some(n) = a.strip_prefix("--threads=") {
            threads = n.parse()?;
        } else if let Some(n) = a.strip_prefix("--index-from=") {
            index_from = Some(n.parse()?);
        } else {
            sets.push(a.clone());
        }
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sphere-one-finger.toml");
    let config = Config::load(&path, &sets)?;
    let contacts = world::explore(
        &Body::new(&config),
        config.seed,
        &config.explore,
        sensorimotor::threads::default_threads(),
        &AtomicU64::new(0),
    );
    let mut mapper = OnlineMapper::new(&config)?;
    // No change feed, as in `sm-batch` and the bench (recording and draining it each batch
    // measured the same, 27–31 ms a batch at 1.3·10^4–2.2·10^4 members; never drained, its
    // events would pile up: ~4·10^6 by 3·10^5 members).
    mapper.set_record_events(false);
    mapper.set_threads(threads);
    if let Some(members) = index_from {
        mapper.set_cell_index_min_members(members);
    }
    let start = Instant::now();
    let n = contacts.len();
    let mut next_report = 0usize;
    // The cost of the batches in the last tenth of the contacts (members may still arrive there;
    // `--steady` measures a full map).
    let tail_from = n - n / 10;
    let mut tail = (0usize, 0f64);
    println!("| batch | members kept | batch cost | mean (max) since the last row | elapsed |");
    println!("|---|---|---|---|---|");
    let mut window = (0usize, 0f64, 0f64);
    for (b, first) in (0..n).step_by(BATCH).enumerate() {
        let end = (first + BATCH).min(n);
        let t = Instant::now();
        mapper.ingest_batch(
            b as u64,
            &contacts.motor[first..end],
            &contacts.sensation[first * contacts.fields..end * contacts.fields],
        )?;
        let cost = t.elapsed().as_secs_f64();
        if first >= tail_from {
            tail = (tail.0 + (end - first), tail.1 + cost);
        }
        window = (window.0 + 1, window.1 + cost, window.2.max(cost));
        if mapper.members() >= next_report {
            println!(
                "| {b} | {} | {:.1} ms | {:.1} ms ({:.1}) | {:.1} s |",
                mapper.members(),
                cost * 1e3,
                window.1 / window.0 as f64 * 1e3,
                window.2 * 1e3,
                start.elapsed().as_secs_f64()
            );
            next_report = mapper.members() * 5 / 4 + 1;
            window = (0, 0.0, 0.0);
        }
    }
    let total = start.elapsed().as_secs_f64();
    println!(
        "\n{n} contacts, {} members kept, {total:.1} s: {:.0} contacts/s (the flush's queries on {threads} thread(s))",
        mapper.members(),
        n as f64 / total
    );
    let samples = config.explore.samples() as f64;
    println!(
        "the contacts of {samples:.0} motor samples ({:.2}% contacts): {:.2} M motor samples/s",
        100.0 * n as f64 / samples,
        samples / total / 1e6
    );
    if tail.1 > 0.0 {
        println!(
            "last tenth of the contacts: {} contacts in {:.3} s, {:.2} M contacts/s",
            tail.0,
            tail.1,
            tail.0 as f64 / tail.1 / 1e6
        );
    }
    if steady_rounds > 0 {
        let (members, mut sequence) = (mapper.members(), mapper.next_sequence());
        let t = Instant::now();
        for round in 1..=steady_rounds {
            let (t_round, replaced) = (Instant::now(), mapper.stats().replaced_by_cap);
            for first in (0..n).step_by(BATCH) {
                let end = (first + BATCH).min(n);
                mapper.ingest_batch(
                    sequence,
                    &contacts.motor[first..end],
                    &contacts.sensation[first * contacts.fields..end * contacts.fields],
                )?;
                sequence += 1;
            }
            let secs = t_round.elapsed().as_secs_f64();
            println!(
                "round {round}: {:.2} M contacts/s, {} members replaced",
                n as f64 / secs / 1e6,
                mapper.stats().replaced_by_cap - replaced
            );
        }
        let secs = t.elapsed().as_secs_f64();
        println!("steady state: {steady_rounds} more rounds of the {n} contacts in {secs:.3} s, {:.2} M contacts/s ({} members kept before, {} after)", (steady_rounds * n) as f64 / secs / 1e6, members, mapper.members());
    }
    Ok(())
}
