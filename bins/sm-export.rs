//! `sm-export`: a recording or a run folder as NumPy `.npy` arrays (motor, sensation, walk, step,
//! origin, truth; the map's sizes, target sensations, target positions and embedding). Thin over
//! `recording::export`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use sensorimotor::process::{cli, AgentError};

#[derive(Parser, Debug)]
#[command(name = "sm-export", version, about = "A recording or a run folder as NumPy .npy arrays.")]
struct Args {
    /// A recording (a file, or the first of a rotated set) or a run folder.
    #[arg(long)]
    from: PathBuf,
    /// The folder to write the arrays into.
    #[arg(long)]
    out: PathBuf,
}

fn main() -> ExitCode {
    match cli::parse::<Args>() {
        Ok(args) => cli::finish("sm-export", run(&args)),
        Err(code) => code,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let arrays = sensorimotor::recording::export(&args.from, &args.out).map_err(AgentError::from)?;
    for a in &arrays {
        let shape: Vec<String> = a.shape.iter().map(u64::to_string).collect();
        sensorimotor::say!("{}\n", format_args!("{}  ({})", a.file.display(), shape.join(", ")));
    }
    Ok(())
}
