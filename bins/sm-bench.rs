//! `sm-bench`: the multi-process agent's throughput and latency table (see `process::bench`). Thin
//! over `process::bench::run`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use sensorimotor::process::{bench, cli};

#[derive(Parser, Debug)]
#[command(
    name = "sm-bench",
    version,
    about = "Throughput of the process set against the in-process pipeline, sample-batch latency, planner latency."
)]
struct Args {
    #[arg(long, default_value = "config/sphere-one-finger.toml")]
    config: PathBuf,
    /// Overrides of the throughput runs (default: none, the paper's 10^8 samples).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Also time the in-process online mapper on the whole exploration.
    #[arg(long)]
    in_process_mapper: bool,
    /// Random goals for the planner latency.
    #[arg(long, default_value_t = 20)]
    goals: usize,
    #[arg(long)]
    threads: Option<usize>,
    /// Niceness of the mapper process (run.sh starts it at 0).
    #[arg(long, default_value_t = 0)]
    mapper_nice: i32,
    /// In-process / process-set pairs (the best ratio is reported).
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// An extra argument of sm-mapper in the throughput runs (repeat it), e.g.
    /// `--mapper-arg=--ingest-nice=0`.
    #[arg(long = "mapper-arg", value_name = "ARG", allow_hyphen_values = true)]
    mapper_args: Vec<String>,
    /// Only the throughput rows.
    #[arg(long)]
    throughput_only: bool,
    /// Write the figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-bench", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let sets = args.sets.clone();
    let options = bench::BenchOptions {
        config: args.config.clone(),
        throughput_sets: sets,
        in_process_mapper: args.in_process_mapper,
        goals: args.goals.max(1),
        threads: args.threads.unwrap_or_else(sensorimotor::threads::default_threads),
        bin_dir: None,
        iceoryx_config: None,
        mapper_nice: args.mapper_nice,
        repeat: args.repeat,
        throughput_only: args.throughput_only,
        mapper_args: args.mapper_args.clone(),
    };
    let report = bench::run(&options)?;
    if let Some(p) = &args.json {
        sensorimotor::report::write_json(p, &report)?;
    }
    Ok(())
}
