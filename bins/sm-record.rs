//! `sm-record`: records a running agent's services into an MCAP file (numbered files when it
//! rotates) until SIGINT/SIGTERM or `--seconds`, and says what it recorded and missed. Thin over
//! `process::record`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use sensorimotor::config::Config;
use sensorimotor::ipc::raw;
use sensorimotor::ipc::service::Agent;
use sensorimotor::process::record::{self, RecordOptions};
use sensorimotor::process::{cli, tap, AgentError};
use sensorimotor::recording::RotatePolicy;

#[derive(Parser, Debug)]
#[command(name = "sm-record", version, about = "Record a running agent's services into an MCAP file.")]
struct Args {
    /// The agent (iceoryx2 prefix sm_NAME_).
    #[arg(long, default_value = "default")]
    agent: String,
    /// iceoryx2 configuration file (default: config/iceoryx2.toml).
    #[arg(long)]
    iceoryx_config: Option<PathBuf>,
    /// The recording (`recording.mcap`; with --rotate-mb, `recording-0000.mcap`, ... beside it).
    #[arg(long)]
    out: PathBuf,
    /// The agent's scenario, attached to the recording (what sm-replay starts its mapper with);
    /// with it the recorder also keeps a copy of the map and records a snapshot after a feed gap.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Overrides of the scenario, as for the agent: --set explore.steps=100000.
    #[arg(long = "set", value_name = "KEY=VALUE", requires = "config")]
    sets: Vec<String>,
    /// Start a new file once the current one holds this many MB.
    #[arg(long)]
    rotate_mb: Option<f64>,
    /// Seconds to record (0: until SIGINT or SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    seconds: f64,
    /// Comma-separated services (short names as for sm-tap); default: all but the motor commands.
    #[arg(long, value_delimiter = ',')]
    services: Vec<String>,
    /// Written once the recorder reads the body's samples (launchers start the babbling then).
    #[arg(long)]
    ready_file: Option<PathBuf>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
    /// Finish the recording when the launching process dies.
    #[arg(long)]
    exit_with_parent: bool,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-record", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    sensorimotor::process::quiet_iceoryx();
    let config = match &args.config {
        Some(path) => Some(Config::load(path, &args.sets)?),
        None => None,
    };
    let config_toml = config.as_ref().map(Config::to_toml);
    let services = if args.services.is_empty() {
        let mut services = record::default_services();
        if config.is_some() {
            // With the scenario the recorder recovers the map after a feed gap: the snapshot's
            // parts belong in the recording.
            services.extend(raw::find("snapshot"));
        }
        services
    } else {
        tap::services(&args.services)?
    };
    let rotate = match args.rotate_mb {
        Some(mb) if mb > 0.0 && mb.is_finite() => RotatePolicy { max_file_bytes: Some((mb * 1e6) as u64) },
        Some(_) => return Err(cli::bad_argument("--rotate-mb", "must be > 0").into()),
        None => RotatePolicy::default(),
    };
    if !(args.seconds >= 0.0 && args.seconds.is_finite()) {
        return Err(cli::bad_argument("--seconds", "must be >= 0").into());
    }
    let ready_when = services.iter().filter(|s| s.short == "samples").cloned().collect();
    let options = RecordOptions {
        out: args.out.clone(),
        rotate,
        seconds: args.seconds,
        config_toml,
        services,
        ready_file: args.ready_file.clone(),
        ready_when,
        exit_with_parent: args.exit_with_parent,
        follow: config,
    };
    let agent = Agent::new(&args.agent, args.iceoryx_config.as_deref()).map_err(AgentError::from)?;
    let report = record::record(&agent, &options)?;
    let recorded: u64 = report.counts.recorded.values().sum();
    let missed: u64 = report.counts.missed.values().sum();
    if args.json {
        let json = serde_json::json!({
            "files": report.files,
            "recorded": report.counts.recorded,
            "missed": report.counts.missed,
            "recovered": report.counts.recovered,
            "bytes": report.counts.bytes,
            "seconds": report.seconds,
            "peak_queue": report.peak_queue,
            "peak_memory_kib": report.peak_memory_kib,
        });
        sensorimotor::say!("{json}\n");
    } else {
        sensorimotor::say!(
            "{}\n",
            format_args!(
                "recorded {recorded} messages, missed {missed}, into {} file(s), {:.1} MB, in {:.1} s (peak queue {}, peak memory {} MiB)",
                report.files.len(),
                report.counts.bytes as f64 / 1e6,
                report.seconds,
                report.peak_queue,
                report.peak_memory_kib / 1024
            )
        );
        for (service, n) in &report.counts.recorded {
            let m = report.counts.missed.get(service).copied().unwrap_or(0);
            let r = match report.counts.recovered.get(service) {
                Some(r) => format!(" (the map recovered by {r} snapshot(s), recorded)"),
                None => String::new(),
            };
            sensorimotor::say!("{}\n", format_args!("  {service:<20} {n:>9} recorded {m:>6} missed{r}"));
        }
    }
    Ok(())
}
