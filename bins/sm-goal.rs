//! `sm-goal`: gives a goal (a kernel-set id or a target sensation), or a series of random goals,
//! to a running agent's planner and prints the result or the latency table. Thin over
//! `process::goal`.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use sensorimotor::process::{cli, goal};

#[derive(Parser, Debug)]
#[command(name = "sm-goal", version, about = "Send goals to a running agent's planner and print the results.")]
struct Args {
    #[command(flatten)]
    common: cli::CommonArgs,
    /// Goal: reach this kernel set.
    #[arg(long, conflicts_with_all = ["sensation", "random"])]
    set_id: Option<u32>,
    /// Goal: reach the kernel set nearest to this sensation (S comma-separated values).
    #[arg(long, value_delimiter = ',', conflicts_with = "random")]
    sensation: Option<Vec<f32>>,
    /// Start from this kernel set (default: from the arm's last commanded configuration).
    #[arg(long)]
    start: Option<u32>,
    /// Send this many random set-to-set goals and print the latency table.
    #[arg(long)]
    random: Option<usize>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seconds to wait for each result.
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-goal", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let (config, common) = args.common.load()?;
    let spec = match (&args.set_id, &args.sensation, &args.random) {
        (Some(g), None, None) => goal::GoalSpec::Set { start: args.start, goal: *g },
        (None, Some(s), None) => goal::GoalSpec::Sensation { start: args.start, sensation: s.clone() },
        (None, None, Some(n)) if *n > 0 => goal::GoalSpec::Random { count: *n, seed: args.seed },
        _ => {
            let reason = "give one of --set-id N, --sensation v1,..,vS or --random N (N > 0)";
            return Err(cli::bad_argument("the goal", reason).into());
        }
    };
    if !(args.timeout > 0.0 && args.timeout.is_finite()) {
        return Err(cli::bad_argument("--timeout", "must be > 0 seconds").into());
    }
    let answers = goal::run(&config, &common, &spec, Duration::from_secs_f64(args.timeout))?;
    sensorimotor::say!("{}", goal::report(&answers));
    Ok(())
}
