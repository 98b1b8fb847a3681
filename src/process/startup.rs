//! The start every role shares: join the agent's services as `sm-<role>`, refuse a second process
//! of the role, follow the other roles' statuses, announce "starting", refuse to run next to a
//! process of another scenario; then, once the role's own ports are connected, say it is ready.

use std::time::Duration;

use crate::agent_log;
use crate::config::Config;
use crate::ipc::service::Role;
use crate::ipc::wire::state;
use crate::process::{AgentError, CommonOptions, Peers, Runtime, INFO};

/// How long a starting process listens for the statuses of processes of another scenario.
pub const PEER_CHECK: Duration = Duration::from_millis(250);

/// Joins the agent as `role`: its runtime, and the statuses of every other role.
pub fn join(role: Role, config: &Config, common: &CommonOptions) -> Result<(Runtime, Peers), AgentError> {
    let mut rt = Runtime::start(role, config, common)?;
    rt.check_single()?;
    let others: Vec<Role> = Role::ALL.into_iter().filter(|r| *r != role).collect();
    let mut peers = rt.peers(&others)?;
    rt.publish_status(state::STARTING, &[], Duration::ZERO, true);
    rt.check_peers(&mut peers, common, PEER_CHECK)?;
    Ok((rt, peers))
}

/// The log line of a role whose ports are connected (its next status says ready).
pub fn announce_ready(rt: &Runtime, detail: &str) {
    agent_log!(INFO, rt.role.name(), "ready (agent {}, scenario {:016x}, {detail})", rt.agent.name, rt.fingerprint);
}
