//! `sm-hostile`: joins a running agent's sample stream as a stranger and floods it with broken
//! and forged batches (seeded), for soak tests and for checking that every receiver refuses and
//! counts them. Thin over `process::hostile`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use sensorimotor::config::Config;
use sensorimotor::ipc::service::Agent;
use sensorimotor::process::{cli, hostile, AgentError};

#[derive(Parser, Debug)]
#[command(
    name = "sm-hostile",
    version,
    about = "Flood a running agent's sample stream with broken and forged batches."
)]
struct Args {
    /// The agent (iceoryx2 prefix sm_NAME_).
    #[arg(long, default_value = "default")]
    agent: String,
    /// iceoryx2 configuration file (default: config/iceoryx2.toml).
    #[arg(long)]
    iceoryx_config: Option<PathBuf>,
    /// The agent's scenario (its fingerprint and sensation width make the batches look right).
    #[arg(long)]
    config: PathBuf,
    /// Overrides of the scenario, as for the agent.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Seconds to flood (0: until SIGINT or SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    seconds: f64,
    /// Batches a second.
    #[arg(long, default_value_t = 200.0)]
    rate_hz: f64,
    /// Seed of the defects and sequence numbers.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-hostile", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    sensorimotor::process::quiet_iceoryx();
    let config = Config::load(&args.config, &args.sets)?;
    if !(args.seconds >= 0.0 && args.seconds.is_finite()) {
        return Err(cli::bad_argument("--seconds", "must be >= 0").into());
    }
    if !(args.rate_hz > 0.0 && args.rate_hz.is_finite()) {
        return Err(cli::bad_argument("--rate-hz", "must be > 0").into());
    }
    let agent = Agent::new(&args.agent, args.iceoryx_config.as_deref()).map_err(AgentError::from)?;
    let sent = hostile::flood(&agent, &config, args.seconds, args.rate_hz, args.seed).map_err(AgentError::from)?;
    println!("sm-hostile: {sent} batches sent to agent {}", args.agent);
    Ok(())
}
