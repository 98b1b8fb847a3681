//! `sm-collect`: the evaluation side of a multi-process run — progress line, growth record, the
//! task (two farthest targets, by truth), the run folder. Thin over `process::collect::run`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use sensorimotor::process::ledger::Ledger;
use sensorimotor::process::{cli, collect};

#[derive(Parser, Debug)]
#[command(
    name = "sm-collect",
    version,
    about = "Follows a running agent, evaluates its map, runs the planned move between the two farthest targets and writes the run folder."
)]
struct Args {
    #[command(flatten)]
    common: cli::CommonArgs,
    /// Run folder to write.
    #[arg(long)]
    out: PathBuf,
    /// No progress line.
    #[arg(long)]
    quiet: bool,
    /// No planned move.
    #[arg(long)]
    no_plan: bool,
    /// While the agent explores, rewrite growth.csv and growth.png every this many seconds with
    /// the map as it stands (0: only at the end).
    #[arg(long, default_value_t = 0.0)]
    live: f64,
    /// Threads for rho~ and the embedding (default: every core, or SM_THREADS).
    #[arg(long)]
    threads: Option<usize>,
    /// Seconds to wait for the planner's result.
    #[arg(long, default_value_t = 120.0)]
    plan_timeout: f64,
    /// Seconds a process may stay silent before the run is given up (a crashed mapper restarted
    /// by run.sh comes back well within it).
    #[arg(long, default_value_t = 30.0)]
    peer_timeout: f64,
    /// Seconds a role may have no live process before the run is given up.
    #[arg(long, default_value_t = 10.0)]
    gone_after: f64,
    /// When stopped by a signal, read the reason from this file (the launcher writes it) into the
    /// failed run's metrics.json.
    #[arg(long)]
    reason_file: Option<PathBuf>,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-collect", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let (config, common) = args.common.load()?;
    if !(args.live >= 0.0 && args.live.is_finite()) {
        return Err(cli::bad_argument("--live", "must be >= 0 seconds").into());
    }
    for (argument, seconds) in [
        ("--plan-timeout", args.plan_timeout),
        ("--peer-timeout", args.peer_timeout),
        ("--gone-after", args.gone_after),
    ] {
        if !(seconds > 0.0 && seconds.is_finite()) {
            return Err(cli::bad_argument(argument, "must be > 0 seconds").into());
        }
    }
    let options = collect::CollectOptions {
        common,
        out: args.out.clone(),
        progress: !args.quiet,
        plan: !args.no_plan,
        threads: args.threads.unwrap_or_else(sensorimotor::threads::default_threads),
        plan_timeout: Duration::from_secs_f64(args.plan_timeout),
        peer_timeout: Duration::from_secs_f64(args.peer_timeout),
        gone_after: Duration::from_secs_f64(args.gone_after),
        reason_file: args.reason_file.clone(),
        live: (args.live > 0.0).then(|| Duration::from_secs_f64(args.live)),
    };
    let m = collect::run(&config, &options)?;
    let e = &m.embedding;
    sensorimotor::say!("{}\n", format_args!("{} (agent, online mapper) -> {}", m.name, args.out.display()));
    sensorimotor::say!(
        "{}\n",
        format_args!(
            "  samples {}  contacts {}  kernel sets {}  members {}  delta {:.4}  lost {}",
            m.samples,
            m.contacts,
            m.kernel_sets,
            m.members,
            m.delta,
            m.extra.get("lost").cloned().unwrap_or_default()
        )
    );
    sensorimotor::say!(
        "{}\n",
        format_args!(
            "  embedding {} {}-D: trustworthiness {:.4}  continuity {:.4}  residual {:.4} d_body",
            e.method, e.dim, e.trustworthiness, e.continuity, e.residual_rms_over_size
        )
    );
    if let Some(l) = m.extra.get("ledger").and_then(|v| serde_json::from_value::<Ledger>(v.clone()).ok()) {
        sensorimotor::say!("{}\n", format_args!("  {}", l.summary()));
    }
    if let Some(p) = &m.plan {
        println!(
            "  plan ({}): {} -> {} over {} kernel sets, {} commands, {:.1}% in contact, largest step {:.1} mm, final distance {:.4} -> {}",
            p.variant, p.start_kernel, p.goal_kernel, p.kernel_path_length, p.steps, 100.0 * p.contact_fraction, p.max_step_mm, p.final_sensation_distance,
            if p.reached { "reached" } else { "NOT reached" }
        );
    }
    if let Some(t) = m.extra.get("throughput") {
        sensorimotor::say!("{}\n", format_args!("  throughput {t}"));
    }
    Ok(())
}
