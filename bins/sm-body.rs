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
    let args: Args = match cli::parse() {
        Ok(a) => a,
        Err(code) => return code,
    };
    let (config, common) = match args.common.load("sm-body") {
        Ok(c) => c,
        Err(code) => return code,
    };
    match body::run(&config, &body::BodyOptions { common, retain_contacts: args.retain_contacts }) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => cli::fail("sm-body", &e),
    }
}
