//! `sm-mapper`: the online mapper as a process (kernel sets, rho, change feed, snapshots).
//! Thin over `process::mapper::run`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use sensorimotor::process::{cli, mapper};

#[derive(Parser, Debug)]
#[command(
    name = "sm-mapper",
    version,
    about = "The online mapper: ingests the body's samples, publishes map changes, serves snapshots, resumes from its snapshot file."
)]
struct Args {
    #[command(flatten)]
    common: cli::CommonArgs,
    /// Snapshot file: resumed from if present, written periodically and on shutdown.
    #[arg(long)]
    snapshot: Option<PathBuf>,
    /// Seconds between snapshots.
    #[arg(long, default_value_t = 2.0)]
    snapshot_every: f64,
    /// The most received sample batches waiting to be ingested.
    #[arg(long, default_value_t = 64)]
    pending_batches: usize,
    /// Keep the map at each growth milestone for the report writer (sm-collect) to pull.
    #[arg(long)]
    growth: bool,
    /// Niceness of the ingesting thread (0: as the process); the receiving thread keeps the
    /// process's, so credits stay prompt. A positive value lets the motor loop go first, which
    /// pays only with a long --pending-batches queue.
    #[arg(long, default_value_t = 0)]
    ingest_nice: i32,
    /// Threads of the flush's queries (1: the ingesting thread's own; a flush with little work
    /// stays on it); the map is the same whatever the number.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=256))]
    flush_threads: u16,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-mapper", run(args)),
        Err(code) => code,
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let (config, common) = args.common.load()?;
    if !(args.snapshot_every.is_finite() && args.snapshot_every > 0.0) {
        return Err(cli::bad_argument("--snapshot-every", "must be > 0 seconds").into());
    }
    if args.pending_batches == 0 {
        return Err(cli::bad_argument("--pending-batches", "must be > 0").into());
    }
    let options = mapper::MapperOptions {
        common,
        snapshot: args.snapshot,
        snapshot_every: Duration::from_secs_f64(args.snapshot_every),
        pending_batches: args.pending_batches,
        growth: args.growth,
        ingest_nice: args.ingest_nice,
        flush_threads: args.flush_threads as usize,
    };
    mapper::run(&config, &options)?;
    Ok(())
}
