//! `sm-soak`: the agent left learning, under faults, its cost and its map's quality written down
//! and checked; exit 1 when a check fails. Thin over `process::soak` (`scripts/soak.sh` builds
//! and runs it).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use sensorimotor::process::soak::{self, FaultPlan, SoakOptions};
use sensorimotor::process::{cli, AgentError};

#[derive(Parser, Debug)]
#[command(
    name = "sm-soak",
    version,
    about = "Runs the agent for a long time under faults; samples each process's memory and CPU and the map's quality; checks them."
)]
struct Args {
    /// The scenario.
    #[arg(long)]
    config: PathBuf,
    /// Override a key of the scenario.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Babble without end for this many minutes (default: the scenario's exploration, to its end).
    #[arg(long)]
    minutes: Option<f64>,
    /// The soak folder.
    #[arg(long)]
    out: PathBuf,
    /// none, default, or KIND:TARGET[*COUNT],... (kill:body|mapper|planner|tap, stop:tap,
    /// corrupt:snapshot, hostile).
    #[arg(long, default_value = "none")]
    faults: String,
    /// Seed of the faults' times.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seconds between two looks at the processes (soak.csv).
    #[arg(long, default_value_t = 2.0)]
    sample_s: f64,
    /// Seconds between two snapshots of the mapper on disk.
    #[arg(long, default_value_t = 2.0)]
    snapshot_every: f64,
    /// Seconds between two measures of the map (quality.csv).
    #[arg(long, default_value_t = 20.0)]
    quality_s: f64,
    /// Share of the run, from its start, left out of the memory and quality checks.
    #[arg(long, default_value_t = 1.0 / 3.0)]
    warmup: f64,
    /// The agent's name (default: soak-PID).
    #[arg(long)]
    agent: Option<String>,
    /// iceoryx2 configuration file (default: config/iceoryx2.toml).
    #[arg(long)]
    iceoryx_config: Option<PathBuf>,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-soak", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    sensorimotor::process::quiet_iceoryx();
    let positive = |argument: &'static str, v: f64| {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(cli::bad_argument(argument, "must be > 0"))
        }
    };
    positive("--sample-s", args.sample_s)?;
    positive("--quality-s", args.quality_s)?;
    positive("--snapshot-every", args.snapshot_every)?;
    if let Some(m) = args.minutes {
        positive("--minutes", m)?;
    }
    if !(0.0..0.9).contains(&args.warmup) {
        return Err(cli::bad_argument("--warmup", "must be in [0, 0.9)").into());
    }
    let faults =
        FaultPlan::parse(&args.faults, args.minutes.unwrap_or(1.0)).map_err(|e| cli::bad_argument("--faults", e))?;
    let exe = std::env::current_exe()?;
    let options = SoakOptions {
        config_file: args.config.clone(),
        sets: args.sets.clone(),
        agent: args.agent.clone().unwrap_or_else(|| format!("soak-{}", std::process::id())),
        iceoryx_config: args.iceoryx_config.clone(),
        out: args.out.clone(),
        bin_dir: exe.parent().map(PathBuf::from).unwrap_or_default(),
        duration: args.minutes.map(|m| Duration::from_secs_f64(m * 60.0)),
        faults,
        seed: args.seed,
        sample_every: Duration::from_secs_f64(args.sample_s),
        snapshot_every: Duration::from_secs_f64(args.snapshot_every),
        quality_every: Duration::from_secs_f64(args.quality_s),
        max_fast_fails: std::env::var("SM_MAX_FAST_FAILS").ok().and_then(|v| v.parse().ok()).unwrap_or(5),
        warmup_fraction: args.warmup,
    };
    let summary = soak::run(&options)?;
    sensorimotor::say!("{}", summary.table);
    if summary.passed() {
        Ok(())
    } else {
        let failed: Vec<&str> = summary.checks.iter().filter(|c| !c.passed).map(|c| c.name.as_str()).collect();
        Err(AgentError::SoakFailed(failed.join(", ")).into())
    }
}
