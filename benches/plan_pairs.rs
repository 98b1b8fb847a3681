//! Planned moves over many start/goal pairs of one map, executed through the body open loop
//! (`plan::execute`) and closed loop (`plan::Index::execute`), with the figures sm-batch reports
//! for its one move (contact fraction, commands, largest fingertip step, goal reached).
//!
//! ```text
//! cargo bench --bench plan_pairs -- --config config/cube-one-finger.toml \
//!     --set explore.steps=100000 [--pairs 41] [--seed 7] [--rows]
//! ```
//!
//! The pairs: the evaluation's farthest pair of targets (sm-batch's move), then pairs of distinct
//! non-empty kernel sets drawn at random (xorshift from `--seed`). The map is the batch mapper's
//! (Algorithm 1 on the whole exploration) and the planner sees the capped map, as in sm-batch.
//! Truth (fingertip positions) is used for the measures only.
//!
//! With `--snapshot FILE` (a mapper's snapshot, e.g. `RUN/agent/mapper.snapshot` of a process
//! set), the map is that one instead, and with `--goals N --goal-seed S` the pairs are those
//! `sm-goal --random N --seed S` sends (drawn over the map's kernel sets), executed one after
//! the other on one index, as the planner process does: what `sm-batch`'s closed loop reaches
//! on the map the process set planned on.

use std::path::PathBuf;
use std::sync::atomic::AtomicU64;

use clap::Parser;
use sensorimotor::config::Config;
use sensorimotor::pipeline::{self, BodyWorld};
use sensorimotor::plan::{self, Plan};
use sensorimotor::world::Body;
use sensorimotor::{map, metric, world};

#[derive(Parser, Debug)]
struct Args {
    #[arg(long)]
    config: PathBuf,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    #[arg(long, default_value_t = 41)]
    pairs: usize,
    #[arg(long, default_value_t = 7)]
    seed: u64,
    #[arg(long)]
    threads: Option<usize>,
    /// One line per pair.
    #[arg(long)]
    rows: bool,
    /// Practice moves (`plan::Index::practice`, goals from `--seed`) executed before the measured
    /// ones, which then plan on what their hops showed.
    #[arg(long, default_value_t = 0)]
    practice: usize,
    /// Plan on this mapper snapshot's map instead of the batch mapper's.
    #[arg(long)]
    snapshot: Option<PathBuf>,
    /// The pairs `sm-goal --random GOALS --seed GOAL_SEED` sends (instead of `--pairs`).
    #[arg(long)]
    goals: Option<usize>,
    #[arg(long, default_value_t = 1)]
    goal_seed: u64,
}

/// The pairs `sm-goal --random count --seed seed` sends to a planner whose map has `sets` kernel
/// sets (`process::goal`).
fn sm_goal_pairs(sets: usize, count: usize, seed: u64) -> Vec<(usize, usize)> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let a = rng.random_range(0..sets as u32);
            let mut b = rng.random_range(0..sets as u32);
            if b == a {
                b = (a + 1) % sets as u32;
            }
            (a as usize, b as usize)
        })
        .collect()
}

/// One executed move.
#[derive(Debug, Clone, Copy, Default)]
struct Move {
    commands: usize,
    contact: f64,
    step_mm: f64,
    reached: bool,
    recoveries: usize,
    /// Commands without contact.
    lost: usize,
}

fn measure(body: &Body, executed: &Plan, execution: &plan::Execution, recoveries: usize) -> Move {
    let tips: Vec<_> = executed.commands.iter().map(|c| body.tips(&c.q)).collect();
    Move {
        commands: executed.commands.len(),
        contact: execution.contact_fraction,
        step_mm: pipeline::largest_step_mm(&tips),
        reached: execution.reached,
        recoveries,
        lost: execution.contact.iter().filter(|&&c| !c).count(),
    }
}

fn summary(name: &str, moves: &[Move]) {
    let n = moves.len().max(1) as f64;
    let mean = |f: &dyn Fn(&Move) -> f64| moves.iter().map(f).sum::<f64>() / n;
    let worst = moves.iter().map(|m| m.contact).fold(f64::INFINITY, f64::min);
    let largest = moves.iter().map(|m| m.step_mm).fold(0.0, f64::max);
    println!(
        "{name:<12} pairs {:>3}  contact mean {:>5.1}%  worst {:>5.1}%  >=95%: {:>3}  reached {:>3}  commands mean {:>5.0}  largest step mean {:.2} mm (max {:.2})  out of contact mean {:.1}  recoveries mean {:.1}",
        moves.len(),
        100.0 * mean(&|m| m.contact),
        100.0 * worst,
        moves.iter().filter(|m| m.contact >= 0.95).count(),
        moves.iter().filter(|m| m.reached).count(),
        mean(&|m| m.commands as f64),
        mean(&|m| m.step_mm),
        largest,
        mean(&|m| m.lost as f64),
        mean(&|m| m.recoveries as f64),
    );
}

fn main() -> anyhow::Result<()> {
    // `cargo bench` adds `--bench` to the arguments: not ours.
    let args = Args::parse_from(std::env::args().filter(|a| a != "--bench"));
    let config = Config::load(&args.config, &args.sets)?;
    let threads = args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |t| t.get()));
    let body = Body::new(&config);
    let t = std::time::Instant::now();
    let (full, rho) = match &args.snapshot {
        Some(path) => {
            let mapper = map::online::OnlineMapper::load(path, &config)?;
            (mapper.to_kernel_map(), mapper.rho())
        }
        None => {
            let mut contacts = world::explore(&body, config.seed, &config.explore, threads, &AtomicU64::new(0));
            pipeline::perceive_contacts(&config, &mut contacts);
            let full = map::build_kernel_sets(&contacts, config.map.targets, config.map.delta);
            let rho = metric::compute(&full, config.map.rho_members, threads).rho;
            (full, rho)
        }
    };
    let (farthest_start, farthest_goal) = pipeline::farthest_targets(&body, &full);
    let planning = pipeline::planning_map(&config, &full);
    let index = plan::Index::new(&planning, &rho, &config.plan);
    eprintln!(
        "{}: {} samples, {} kernel sets, {} members planned over; map and index in {:.1} s",
        config.name,
        config.explore.samples(),
        planning.len(),
        planning.members.len(),
        t.elapsed().as_secs_f64()
    );

    let usable: Vec<usize> = (0..planning.len()).filter(|&i| planning.set_size(i) > 0).collect();
    let mut state = args.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut next = move |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n as u64) as usize
    };
    let mut pairs = match args.goals {
        Some(n) => sm_goal_pairs(planning.len(), n, args.goal_seed),
        None => vec![(farthest_start, farthest_goal)],
    };
    while args.goals.is_none() && pairs.len() < args.pairs && usable.len() >= 2 {
        let (s, g) = (usable[next(usable.len())], usable[next(usable.len())]);
        if s != g {
            pairs.push((s, g));
        }
    }
    if args.practice > 0 {
        let p = index.practice(args.practice, args.seed ^ 0x5bd1_e995, &mut BodyWorld::new(&config, &body));
        println!(
            "practice: {} moves, {} commands, {} out of contact; {} hops felt in contact, {} that lost it",
            p.moves, p.commands, p.out_of_contact, p.hops_felt, p.hops_lost
        );
    }
    let (mut open, mut closed) = (Vec::new(), Vec::new());
    let mut failed = 0;
    let mut plan_ms: Vec<f64> = Vec::new();
    for &(s, g) in &pairs {
        let t = std::time::Instant::now();
        let planned = index.plan(s, g, 16);
        plan_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let planned = match planned {
            Ok(p) => p,
            Err(e) => {
                eprintln!("{s} -> {g}: {e}");
                failed += 1;
                continue;
            }
        };
        let o =
            measure(&body, &planned, &plan::execute(&planned, &planning, g, &mut BodyWorld::new(&config, &body)), 0);
        let run = index.execute(&planned, g, &mut BodyWorld::new(&config, &body));
        let c = measure(&body, &run.executed, &run.execution, run.recoveries);
        if args.rows {
            println!(
                "{s:>4} -> {g:>4}  open {:>5.1}% {:>4} cmds {:.2} mm {}  closed {:>5.1}% {:>4} cmds {:.2} mm {} ({} recoveries)",
                100.0 * o.contact,
                o.commands,
                o.step_mm,
                if o.reached { "reached" } else { "NOT reached" },
                100.0 * c.contact,
                c.commands,
                c.step_mm,
                if c.reached { "reached" } else { "NOT reached" },
                c.recoveries
            );
        }
        open.push(o);
        closed.push(c);
    }
    let variant = format!("{:?}", config.plan.variant);
    println!(
        "{} ({variant}, {} samples): {} pairs, {failed} without a plan",
        config.name,
        config.explore.samples(),
        pairs.len()
    );
    summary("open loop", &open);
    summary("closed loop", &closed);
    plan_ms.sort_by(f64::total_cmp);
    let q = |f: f64| plan_ms.get(((plan_ms.len() as f64 - 1.0) * f).round() as usize).copied().unwrap_or(0.0);
    println!("planning (Index::plan) p50 {:.2} ms  p99 {:.2} ms  max {:.2} ms", q(0.5), q(0.99), q(1.0));
    Ok(())
}
