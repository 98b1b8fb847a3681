//! `sm-batch`: the whole method in one process (docs/design.md#command-lines). Thin over `pipeline::run`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use sensorimotor::config::Config;
use sensorimotor::pipeline::{self, Mapper, Progress, RunOptions};
use sensorimotor::process::cli;

#[derive(clap::Parser, Debug)]
#[command(
    name = "sm-batch",
    version,
    about = "Explore, map, embed, evaluate and plan in one process; writes a run folder."
)]
struct Args {
    /// Scenario file (TOML, docs/design.md#configuration).
    #[arg(long)]
    config: PathBuf,
    /// Run folder to write.
    #[arg(long)]
    out: PathBuf,
    /// Override one key: --set explore.steps=100000 (dotted path, TOML value).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Which mapper builds the kernel sets.
    #[arg(long, value_enum, default_value = "batch")]
    mapper: MapperArg,
    /// Worker threads (default: every core, or SM_THREADS).
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum MapperArg {
    Batch,
    Online,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-batch", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let config = &Config::load(&args.config, &args.sets)?;
    let options = RunOptions {
        out: args.out.clone(),
        mapper: match args.mapper {
            MapperArg::Batch => Mapper::Batch,
            MapperArg::Online => Mapper::Online,
        },
        threads: args.threads.unwrap_or_else(sensorimotor::threads::default_threads),
    };
    let progress = Arc::new(Progress::default());
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let bar_thread = (!args.quiet).then(|| {
        let (progress, done) = (progress.clone(), done.clone());
        let total = config.explore.samples();
        std::thread::Builder::new()
            .name("progress".into())
            .spawn(move || {
                let bar = indicatif::ProgressBar::new(total);
                bar.set_style(
                    indicatif::ProgressStyle::with_template(
                        "{spinner} {msg:12} [{bar:40}] {human_pos}/{human_len} samples {per_sec} eta {eta}",
                    )
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                );
                while !done.load(std::sync::atomic::Ordering::Relaxed) {
                    bar.set_position(progress.samples_done.load(std::sync::atomic::Ordering::Relaxed));
                    if let Ok(stage) = progress.stage.lock() {
                        bar.set_message(stage.clone());
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
                bar.finish_and_clear();
            })
            .ok()
    });
    let result = pipeline::run(config, &options, &progress);
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    if let Some(Some(t)) = bar_thread {
        let _ = t.join();
    }
    let m = result?;
    let e = &m.embedding;
    println!("{} ({} mapper) -> {}", m.name, m.mapper, args.out.display());
    println!(
        "  samples {}  contacts {} ({:.3}%)  kernel sets {}  members {}  delta {:.4}",
        m.samples,
        m.contacts,
        100.0 * m.contacts as f64 / m.samples as f64,
        m.kernel_sets,
        m.members,
        m.delta
    );
    println!("  kernel size min/median/max {}/{}/{}", m.kernel_size.min, m.kernel_size.median, m.kernel_size.max);
    println!(
        "  embedding {} {}-D: trustworthiness {:.4}  continuity {:.4}  residual {:.4} d_body   (MDS {:.4}/{:.4}, CCA {:.4}/{:.4}, CCA of rho~ {:.4}/{:.4})",
        e.method,
        e.dim,
        e.trustworthiness,
        e.continuity,
        e.residual_rms_over_size,
        e.mds.trustworthiness,
        e.mds.continuity,
        e.cca.trustworthiness,
        e.cca.continuity,
        e.cca_rho_tilde.trustworthiness,
        e.cca_rho_tilde.continuity
    );
    println!("  intrinsic dimension {:.2} (truth {:.2})", m.intrinsic_dimension, m.intrinsic_dimension_truth);
    if let Some(p) = &m.plan {
        println!(
            "  plan ({}): {} -> {} over {} kernel sets, {} commands, {:.1}% in contact, largest step {:.1} mm, final distance {:.4} -> {}",
            p.variant, p.start_kernel, p.goal_kernel, p.kernel_path_length, p.steps, 100.0 * p.contact_fraction, p.max_step_mm, p.final_sensation_distance,
            if p.reached { "reached" } else { "NOT reached" }
        );
        if p.practice_moves > 0 {
            println!(
                "  after {} practice moves ({} commands, {:.1}% in contact; {} hops felt in contact, {} that lost it)",
                p.practice_moves,
                p.practice_commands,
                100.0 * (1.0 - p.practice_out_of_contact as f64 / p.practice_commands.max(1) as f64),
                p.practice_hops_felt,
                p.practice_hops_lost
            );
        }
    }
    let t = &m.timings_s;
    let line: Vec<String> = t.iter().map(|(k, v)| format!("{k} {v:.3}")).collect();
    println!("  timings (s): {}", line.join(", "));
    println!("  {:.1} M samples/s exploring, peak memory {:.0} MiB", m.samples_per_second / 1e6, m.peak_memory_mib);
    Ok(())
}
