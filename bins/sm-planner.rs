//! `sm-planner`: motor babbling (explore mode) and planning on the learned map, as a process.
//! Thin over `process::planner::run`.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use sensorimotor::process::{cli, planner};

#[derive(Parser, Debug)]
#[command(
    name = "sm-planner",
    version,
    about = "The planner: babbles (Eq. 9) in explore mode, follows the map, plans goals with Algorithm 2 and executes them through the body."
)]
struct Args {
    #[command(flatten)]
    common: cli::CommonArgs,
    /// Do not babble; only plan goals.
    #[arg(long)]
    no_explore: bool,
    /// Commands per babbling batch.
    #[arg(long, default_value_t = 16_384)]
    batch_steps: usize,
    /// Milliseconds between babbling batches (0: as fast as credits allow).
    #[arg(long, default_value_t = 0.0)]
    babble_interval_ms: f64,
    /// Seconds a planned move may wait for the body's answer.
    #[arg(long, default_value_t = 10.0)]
    feedback_timeout: f64,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-planner", run(args)),
        Err(code) => code,
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let (config, common) = args.common.load()?;
    if args.batch_steps == 0 {
        return Err(cli::bad_argument("--batch-steps", "must be > 0").into());
    }
    if !(args.babble_interval_ms >= 0.0 && args.babble_interval_ms.is_finite()) {
        return Err(cli::bad_argument("--babble-interval-ms", "must be >= 0").into());
    }
    if !(args.feedback_timeout > 0.0 && args.feedback_timeout.is_finite()) {
        return Err(cli::bad_argument("--feedback-timeout", "must be > 0 seconds").into());
    }
    let options = planner::PlannerOptions {
        common,
        explore: !args.no_explore,
        batch_steps: args.batch_steps,
        babble_interval: Duration::from_secs_f64(args.babble_interval_ms / 1e3),
        feedback_timeout: Duration::from_secs_f64(args.feedback_timeout),
        ..Default::default()
    };
    planner::run(&config, &options)?;
    Ok(())
}
