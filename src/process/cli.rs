//! The command line every agent binary shares (scenario, overrides, agent name, iceoryx2
//! configuration, launcher watch) and the mapping of errors to exit statuses: 0 success, 2 bad
//! usage or configuration (including another scenario running under the agent name), 1 anything
//! else.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::config::{Config, ConfigError};
use crate::process::{AgentError, CommonOptions};

/// Arguments of every agent process.
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Scenario file (TOML, docs/design.md#configuration).
    #[arg(long)]
    pub config: PathBuf,
    /// Override one key: --set explore.steps=100000 (dotted path, TOML value).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// The agent to join: its processes share the iceoryx2 prefix sm_NAME_.
    #[arg(long, default_value = "default")]
    pub agent: String,
    /// iceoryx2 configuration file (default: config/iceoryx2.toml, or SM_ICEORYX_CONFIG).
    #[arg(long)]
    pub iceoryx_config: Option<PathBuf>,
    /// Exit when the launching process dies.
    #[arg(long)]
    pub exit_with_parent: bool,
}

impl CommonArgs {
    /// Loads the scenario (a bad file or `--set` is an [`AgentError::Config`] naming the file and
    /// the key) and the options every process shares.
    pub fn load(&self) -> Result<(Config, CommonOptions), AgentError> {
        let config = Config::load(&self.config, &self.sets)?;
        let mut source = self.config.display().to_string();
        for s in &self.sets {
            source.push_str(&format!(" --set {s}"));
        }
        Ok((
            config,
            CommonOptions {
                agent: self.agent.clone(),
                iceoryx_config: self.iceoryx_config.clone(),
                exit_with_parent: self.exit_with_parent,
                config_source: source,
            },
        ))
    }
}

/// Parses a binary's arguments: `--help`/`--version` exit 0, a usage error exits 2.
pub fn parse<A: clap::Parser>() -> Result<A, ExitCode> {
    A::try_parse().map_err(|e| {
        let _ = e.print();
        if e.use_stderr() {
            ExitCode::from(2)
        } else {
            ExitCode::SUCCESS
        }
    })
}

/// The exit status of an error: 2 for bad usage or configuration, 1 for anything else.
pub fn exit_code(e: &AgentError) -> ExitCode {
    ExitCode::from(if e.is_usage() { 2 } else { 1 })
}

/// The exit status of a binary's error: what [`exit_code`] says of an [`AgentError`], 2 for a
/// [`ConfigError`], 1 for anything else.
pub fn exit_status(e: &anyhow::Error) -> ExitCode {
    if let Some(a) = e.downcast_ref::<AgentError>() {
        exit_code(a)
    } else if e.downcast_ref::<ConfigError>().is_some() {
        ExitCode::from(2)
    } else if let Some(p) = e.downcast_ref::<crate::pipeline::PipelineError>() {
        ExitCode::from(if p.is_usage() { 2 } else { 1 })
    } else {
        ExitCode::from(1)
    }
}

/// Reports an error (once) and gives its exit status.
pub fn fail(program: &str, e: &AgentError) -> ExitCode {
    eprintln!("{program}: {e}");
    exit_code(e)
}

/// The end of every binary's `main`: success, or the error reported once on stderr (prefixed with
/// the program's name) and its exit status.
pub fn finish(program: &str, result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // Our own errors already name their causes; a bare anyhow chain is printed whole.
            if e.downcast_ref::<AgentError>().is_some()
                || e.downcast_ref::<ConfigError>().is_some()
                || e.downcast_ref::<crate::pipeline::PipelineError>().is_some()
            {
                eprintln!("{program}: {e}");
            } else {
                eprintln!("{program}: {e:#}");
            }
            exit_status(&e)
        }
    }
}

/// A command-line value the program cannot use (exit status 2).
pub fn bad_argument(argument: &'static str, reason: impl Into<String>) -> AgentError {
    AgentError::BadArgument { argument, reason: reason.into() }
}
