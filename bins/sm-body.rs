//! `sm-body`: the world as a process (executes motor commands, publishes samples and truth).
//! Thin over `process::body::run`.

use std::process::ExitCode;

use clap::Parser;
use sensorimotor::process::{body, cli};

#[derive(Parser, Debug)]
#[command(
    name = "sm-body",
    version,
    about = "The tactile body: executes every motor command batch it receives; publishes sample batches and truth."
)]
struct Args {
    #[command(flatten)]
    common: cli::CommonArgs,
    /// The most contact samples kept for replay to a restarted mapper.
    #[arg(long, default_value_t = 1 << 20)]
    retain_contacts: usize,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-body", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let (config, common) = args.common.load()?;
    body::run(&config, &body::BodyOptions { common, retain_contacts: args.retain_contacts })?;
    Ok(())
}
