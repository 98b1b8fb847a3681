//! What can go wrong in an agent process or tool, one variant per kind of failure, and which of
//! them are the user's to fix (bad usage or configuration: exit status 2, see [`AgentError::is_usage`]).

use std::path::PathBuf;
use std::time::Duration;

use crate::ipc::service::IpcError;
use crate::map::online::MapError;

/// Errors of an agent process.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The scenario file or a `--set` is wrong (the message names the file and the key).
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// Another scenario is running under this agent name.
    #[error("refusing to join agent {agent:?}: its {role} runs scenario fingerprint {found:016x}, this process was started with scenario fingerprint {expected:016x} ({config}); use the same configuration and --set overrides, or another --agent")]
    ScenarioMismatch { agent: String, role: &'static str, found: u64, expected: u64, config: String },
    #[error("another {role} (pid {pid}) is already running in agent {agent:?}")]
    AlreadyRunning { agent: String, role: &'static str, pid: u32 },
    #[error(transparent)]
    Map(#[from] MapError),
    #[error(transparent)]
    Pipeline(#[from] crate::pipeline::PipelineError),
    #[error(transparent)]
    Report(#[from] crate::report::ReportError),
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
    /// A command-line value the program cannot use.
    #[error("{argument}: {reason}")]
    BadArgument { argument: &'static str, reason: String },
    /// A goal sensation whose length is not the body's number of receptive fields.
    #[error("--sensation: {given} values given, the body of {config} has {fields} fields (body.fields)")]
    SensationLength { given: usize, fields: usize, config: String },
    #[error("unknown role {0:?}; one of: body, mapper, planner, collect")]
    UnknownRole(String),
    #[error("unknown service {name:?}; one of: {known}")]
    UnknownService { name: String, known: String },
    /// SIGINT or SIGTERM arrived while a tool was waiting.
    #[error("interrupted")]
    Interrupted,
    /// A role stopped (signal or launcher gone) before its work was done.
    #[error("stopped before the run was complete ({reason})")]
    StoppedEarly { reason: &'static str },
    #[error("not ready after {timeout:?}: {missing}")]
    NotReady { timeout: Duration, missing: String },
    #[error("timed out waiting for {what}")]
    TimedOut { what: String },
    /// A peer process stopped publishing its status.
    #[error("the {role} has not reported for {silent_for:?}: it is not running (see its log)")]
    PeerSilent { role: &'static str, silent_for: Duration },
    /// A launcher stopped restarting a process (why).
    #[error("{0}")]
    GaveUp(String),
    /// A soak's checks did not all pass (their names).
    #[error("soak checks failed: {0} (see summary.txt)")]
    SoakFailed(String),
    /// A figure could not be drawn.
    #[error("{0}")]
    Figure(String),
    /// No process of a role has been alive for a while (its node is gone, none restarted).
    #[error("the {role} is gone: no process of it has been alive for {gone_for:.1?} (see its log)")]
    PeerGone { role: &'static str, gone_for: Duration },
    #[error("no {role} is running in agent {agent:?}")]
    NotRunning { role: &'static str, agent: String },
    #[error("{service}: cannot subscribe: {detail}")]
    Subscribe { service: String, detail: String },
    #[error("cannot start the {thread} thread: {source}")]
    Thread { thread: &'static str, source: std::io::Error },
    #[error("the {thread} thread ended at start")]
    ThreadEnded { thread: &'static str },
    #[error("{program}: {source}")]
    Spawn { program: PathBuf, source: std::io::Error },
    #[error("the planner's map has {kernel_sets} kernel sets")]
    TooFewKernelSets { kernel_sets: u32 },
    #[error("the goal could not be sent")]
    GoalNotSent,
    #[error("no result for goal {request_id} after {timeout:?}")]
    NoResult { request_id: u64, timeout: Duration },
    #[error("no map was collected")]
    NoMap,
    /// `sm-tap cleanup` could not remove everything of an agent.
    #[error("{files} files of agent {agent:?} are left (listed above)")]
    LeftBehind { agent: String, files: usize },
    /// `sm-tap sweep` left an agent it should have removed.
    #[error("the sweep left agent(s) {agents} (see above)")]
    SweepLeft { agents: String },
    /// The sample stream's ledger does not balance (metrics.json, written, says how).
    #[error("the {0}: a batch was counted on one side and not the other (see metrics.json's ledger)")]
    LedgerUnbalanced(String),
}

impl AgentError {
    /// Bad usage or bad configuration: the user's to fix (exit status 2); anything else is a
    /// failure of the run (exit status 1).
    pub fn is_usage(&self) -> bool {
        match self {
            AgentError::Config(_)
            | AgentError::ScenarioMismatch { .. }
            | AgentError::BadArgument { .. }
            | AgentError::SensationLength { .. }
            | AgentError::UnknownRole(_)
            | AgentError::UnknownService { .. } => true,
            AgentError::Ipc(e) => matches!(e, IpcError::BadAgentName(_) | IpcError::Config { .. }),
            // A recording that is not one (or not there) is the user's to fix.
            AgentError::Recording(e) => matches!(e, crate::recording::RecordingError::Malformed { .. }),
            AgentError::Pipeline(e) => e.is_usage(),
            AgentError::Report(e) => e.is_usage(),
            AgentError::Map(e) => matches!(
                e,
                MapError::ScenarioMismatch { .. } | MapError::SnapshotVersion { .. } | MapError::NotASnapshot { .. }
            ),
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn usage_errors_are_told_apart_from_failures() {
        let config = crate::config::Config::load(std::path::Path::new("no-such-file.toml"), &[]).unwrap_err();
        assert!(AgentError::Config(config).is_usage());
        assert!(AgentError::UnknownRole("x".into()).is_usage());
        assert!(AgentError::SensationLength { given: 3, fields: 20, config: "f.toml".into() }.is_usage());
        assert!(AgentError::Ipc(IpcError::BadAgentName("a_b".into())).is_usage());
        assert!(!AgentError::Interrupted.is_usage());
        assert!(!AgentError::NoMap.is_usage());
        assert!(!AgentError::Ipc(IpcError::Io { name: "x".into(), detail: "y".into() }).is_usage());
    }
}
