//! `sm-replay`: a recording back into a fresh agent (this process as the body, a new mapper and
//! collector), which writes a run folder; with `--set map.…`, another mapper setting on exactly
//! the same experience. Thin over `process::replay`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use sensorimotor::process::replay::{self, Pace, ReplayOptions};
use sensorimotor::process::{cli, AgentError};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum PaceArg {
    /// At the recorded times.
    Recorded,
    /// As fast as the mapper takes it.
    Full,
}

#[derive(Parser, Debug)]
#[command(
    name = "sm-replay",
    version,
    about = "Replay a recording into a fresh mapper and collector; writes a run folder."
)]
struct Args {
    /// The recording: a file, the first of a rotated set, or a run folder holding one.
    #[arg(long)]
    recording: PathBuf,
    /// The run folder to write.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, value_enum, default_value = "full")]
    pace: PaceArg,
    /// Override a key of the recorded scenario (map.*, embed.*, plan.*, seed).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// The scenario, for a recording made without --config.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The agent to run the replay under (default: replay-PID).
    #[arg(long)]
    agent: Option<String>,
    /// iceoryx2 configuration file (default: config/iceoryx2.toml).
    #[arg(long)]
    iceoryx_config: Option<PathBuf>,
    /// No progress line.
    #[arg(long)]
    quiet: bool,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-replay", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    sensorimotor::process::quiet_iceoryx();
    let exe = std::env::current_exe()?;
    let bin_dir = exe.parent().map(PathBuf::from).unwrap_or_default();
    let options = ReplayOptions {
        recording: args.recording.clone(),
        out: args.out.clone(),
        pace: match args.pace {
            PaceArg::Recorded => Pace::Recorded,
            PaceArg::Full => Pace::Full,
        },
        sets: args.sets.clone(),
        config: args.config.clone(),
        agent: args.agent.clone().unwrap_or_else(|| format!("replay-{}", std::process::id())),
        iceoryx_config: args.iceoryx_config.clone(),
        bin_dir,
        quiet: args.quiet,
    };
    let report = replay::replay(&options)?;
    let c = &report.counters;
    sensorimotor::say!(
        "{}\n",
        format_args!(
            "replayed {} sample batches ({} samples, {} contacts) and {} truth batches into {} in {:.1} s",
            c.sample_batches,
            c.samples,
            c.contacts,
            c.truth_batches,
            args.out.display(),
            report.seconds
        )
    );
    match report.collect {
        Some(s) if s.success() => Ok(()),
        other => Err(AgentError::StoppedEarly {
            reason: if other.is_some() { "sm-collect failed" } else { "sm-collect did not end" },
        }
        .into()),
    }
}
