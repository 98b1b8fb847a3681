//! `sm-body`: the world as a process (executes motor commands, publishes samples and truth).
//! Thin over `process::body::run`; `sm-body change KEY=VALUE` changes a running body's world
//! (`process::body::ask_change`).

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
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(clap::Subcommand, Debug)]
enum Command {
    /// Change the world of the running body: `sm-body --config F --agent NAME change arm.tool=50`
    /// (world keys, TOML values; applied at the body's next command batch; a bad key or value,
    /// or one the body refuses, exits 2).
    Change {
        /// KEY=VALUE, one or more (arm.*, end_effector.spacing, body.*).
        #[arg(required = true, value_name = "KEY=VALUE")]
        assignments: Vec<String>,
        /// How long to wait for the body's answer, seconds.
        #[arg(long, default_value_t = 10.0)]
        timeout_secs: f64,
    },
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-body", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let (config, common) = args.common.load()?;
    if let Some(Command::Change { assignments, timeout_secs }) = &args.command {
        let timeout = std::time::Duration::from_secs_f64(timeout_secs.clamp(0.1, 3600.0));
        let answer = body::ask_change(&config, &common, assignments, timeout)?;
        println!("the body took the change (runtime changes so far: {}); it applies at its next batch", answer.asked);
        return Ok(());
    }
    body::run(&config, &body::BodyOptions { common, retain_contacts: args.retain_contacts })?;
    Ok(())
}
