//! `sm-tap`: attaches to a running agent — lists its services and nodes, prints the processes'
//! status, watches one service, measures all of them (`hz`), prints one decoded (`echo`) — and holds the launcher's helpers (ready handshake, cleanup of
//! what crashed runs left). Thin over `process::tap`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use sensorimotor::ipc::service::{self, Agent, Role};
use sensorimotor::process::{cli, tap, AgentError};

#[derive(Parser, Debug)]
#[command(
    name = "sm-tap",
    version,
    about = "Attach to a running agent: services, nodes, status, rates and contents of one service."
)]
struct Args {
    /// The agent (iceoryx2 prefix sm_NAME_).
    #[arg(long, default_value = "default", global = true)]
    agent: String,
    /// iceoryx2 configuration file (default: config/iceoryx2.toml).
    #[arg(long, global = true)]
    iceoryx_config: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The agent's services and nodes.
    List,
    /// Every process's status and counters.
    Status,
    /// Rates and contents of one service (commands, samples, truth, ack, changes, requests,
    /// snapshot, goals, results, status/ROLE).
    Watch {
        service: String,
        /// Seconds to watch (0: until Ctrl-C).
        #[arg(long, default_value_t = 0.0)]
        seconds: f64,
    },
    /// Every service measured at once (or the ones named): messages, records and motor samples
    /// per second, MB/s, latency from the publisher's timestamp (p50/p99/max), messages missed.
    Hz {
        /// Services (short names as for watch); none: all of them.
        services: Vec<String>,
        /// Seconds to measure (0: until Ctrl-C).
        #[arg(long, default_value_t = 0.0)]
        seconds: f64,
        /// Seconds per printed table.
        #[arg(long, default_value_t = 1.0)]
        interval: f64,
    },
    /// One service's messages decoded, a JSON object a line (header and records by field name).
    Echo {
        service: String,
        /// Stop after this many messages (0: no limit).
        #[arg(long, default_value_t = 0)]
        count: u64,
        /// Records printed per message (the line's "count" says how many it had).
        #[arg(long, default_value_t = usize::MAX, hide_default_value = true)]
        records: usize,
        /// Seconds to print (0: until Ctrl-C or --count).
        #[arg(long, default_value_t = 0.0)]
        seconds: f64,
    },
    /// Waits until the given processes report ready (the launcher's handshake).
    WaitReady {
        /// Comma-separated roles: body, mapper, planner, collect.
        #[arg(long, default_value = "body,mapper,planner")]
        roles: String,
        #[arg(long, default_value_t = 60.0)]
        timeout: f64,
    },
    /// Files of this agent in /dev/shm and under the iceoryx2 root.
    Files,
    /// Removes what this agent's dead processes left (refused while one is alive).
    Cleanup,
    /// Removes what dead agents left, whatever their name: every agent on disk with no live
    /// process whose launch lock ($TMPDIR/sensorimotor-agents/NAME.lock) is not held; prints
    /// what it did per agent, exit 1 when it left one it should have removed.
    Sweep,
    /// The wire types' layouts as JSON (type names, sizes, alignments, field offsets and sizes)
    /// and the constants they use, for mirrors in other languages.
    Layout,
    /// Checks a scenario (exit 2 with the file and key on error) and prints its fingerprint.
    Check {
        #[arg(long)]
        config: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-tap", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    sensorimotor::process::quiet_iceoryx();
    if let Command::Layout = &args.command {
        let json = serde_json::json!({
            "types": sensorimotor::ipc::wire::layouts(),
            "constants": sensorimotor::ipc::wire::constants(),
        });
        let json = serde_json::to_string_pretty(&json)?;
        sensorimotor::say!("{}\n", json);
        return Ok(());
    }
    let agent = Agent::new(&args.agent, args.iceoryx_config.as_deref()).map_err(AgentError::from)?;
    if let Command::Check { config, sets } = &args.command {
        let c = sensorimotor::config::Config::load(config, sets)?;
        sensorimotor::say!("{}\n", format_args!("{} {:016x}", c.name, c.fingerprint()));
        return Ok(());
    }
    // A tap on an agent that is not running must not leave the agent's files behind.
    let was_running = service::list_nodes(&agent).map(|n| n.iter().any(|x| x.alive)).unwrap_or(true);
    let result: Result<(), AgentError> = (|| {
        match &args.command {
            Command::List => sensorimotor::say!("{}", tap::list(&agent)?),
            Command::Status => {
                sensorimotor::say!("{}", tap::format_statuses(&tap::statuses(&agent, Duration::from_millis(400))?))
            }
            Command::Watch { service, seconds } => tap::watch(&agent, service, *seconds)?,
            Command::Hz { services, seconds, interval } => tap::hz(&agent, services, *seconds, interval.max(0.05))?,
            Command::Echo { service, count, records, seconds } => {
                let limits = tap::EchoLimits { count: *count, records: *records, seconds: *seconds };
                tap::echo(&agent, service, limits)?
            }
            Command::WaitReady { roles, timeout } => {
                let mut list = Vec::new();
                for r in roles.split(',').filter(|s| !s.is_empty()) {
                    list.push(Role::parse(r.trim()).ok_or_else(|| AgentError::UnknownRole(r.trim().to_string()))?);
                }
                tap::wait_ready(&agent, &list, Duration::from_secs_f64(timeout.max(0.0)))?;
            }
            Command::Files => {
                for f in service::files_of(&agent) {
                    sensorimotor::say!("{}\n", format_args!("{}", f.display()));
                }
            }
            Command::Cleanup => {
                let left = service::remove_agent_leftovers(&agent)?;
                for f in &left {
                    sensorimotor::say!("{}\n", format_args!("left: {}", f.display()));
                }
                if !left.is_empty() {
                    return Err(AgentError::LeftBehind { agent: args.agent.clone(), files: left.len() });
                }
            }
            Command::Check { .. } | Command::Layout => {}
            Command::Sweep => tap::sweep(args.iceoryx_config.as_deref(), &agent)?,
        }
        Ok(())
    })();
    let tidy = !was_running
        && matches!(
            args.command,
            Command::List
                | Command::Status
                | Command::Watch { .. }
                | Command::Hz { .. }
                | Command::Echo { .. }
                | Command::Files
        );
    if tidy {
        let _ = service::remove_agent_leftovers(&agent);
    }
    Ok(result?)
}
