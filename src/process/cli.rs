//! The command line every agent binary shares (scenario, overrides, agent name, iceoryx2
//! configuration, launcher watch) and the mapping of errors to exit statuses: 0 success, 2 bad
//! usage or configuration (including another scenario running under the agent name), 1 anything
//! else.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::config::Config;
use crate::ipc::service::IpcError;
use crate::map::online::MapError;
use crate::process::{AgentError, CommonOptions};

/// Arguments of every agent process.
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Scenario file (TOML, DESIGN §4).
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
    /// Loads the scenario; on failure prints the message (naming the file and the key) and gives
    /// exit status 2.
    pub fn load(&self, program: &str) -> Result<(Config, CommonOptions), ExitCode> {
        let config = Config::load(&self.config, &self.sets).map_err(|e| {
            eprintln!("{program}: {e}");
            ExitCode::from(2)
        })?;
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

/// The exit status of an error.
pub fn exit_code(e: &AgentError) -> ExitCode {
    match e {
        AgentError::ScenarioMismatch { .. } | AgentError::Ipc(IpcError::BadAgentName(_) | IpcError::Config { .. }) => {
            ExitCode::from(2)
        }
        AgentError::Map(
            MapError::ScenarioMismatch { .. } | MapError::SnapshotVersion { .. } | MapError::NotASnapshot { .. },
        ) => ExitCode::from(2),
        _ => ExitCode::from(1),
    }
}

/// Reports an error (once) and gives its exit status.
pub fn fail(program: &str, e: &AgentError) -> ExitCode {
    eprintln!("{program}: {e}");
    exit_code(e)
}
