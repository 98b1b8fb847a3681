//! `sm-tap sweep`: removes what dead agents left in /dev/shm and under the iceoryx2 root,
//! whatever their name. An agent on disk is removed when none of its nodes is alive and its
//! launch lock (`$TMPDIR/sensorimotor-agents/NAME.lock`, an `flock` that `scripts/run.sh` and
//! its children hold for the launch's lifetime) is not held; it is left alone otherwise. The lock
//! is tested by taking it without waiting on the file opened read-only and letting it go at once;
//! a launch that tries to take it in that instant waits for it (`flock -w 1` in `scripts/run.sh`).
//!
//! What it cannot see: a launch that takes its lock between the test and the removal starts its
//! processes only after its own sweep and cleanup, so it finds the agent clean; a process started
//! by hand in the instant between the listing of nodes and the removal of files could lose files
//! it has just created (as with `cleanup`).

use std::os::fd::AsRawFd;
use std::path::PathBuf;

use crate::ipc::service::{self, Agent};
use crate::process::AgentError;

/// What the sweep did with one agent.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Swept {
    /// Nothing of it was alive: its files were removed (how many).
    Removed(usize),
    /// Nothing of it was alive, and these files could not be removed.
    Left(Vec<PathBuf>),
    /// Its launch lock is held: a launcher is alive.
    Launched,
    /// A node of it is alive (its name and pid).
    Alive { node: String, pid: Option<i32> },
    /// Its nodes could not be listed.
    Unreadable(String),
}

/// The directory of the launch locks: `$TMPDIR/sensorimotor-agents` (`/tmp` when unset or empty,
/// as `scripts/run.sh` takes it).
pub fn lock_dir() -> PathBuf {
    let tmp = std::env::var_os("TMPDIR").filter(|t| !t.is_empty()).unwrap_or_else(|| "/tmp".into());
    PathBuf::from(tmp).join("sensorimotor-agents")
}

/// Is agent `name`'s launch lock held by a live launcher (or its children)? A missing or
/// unreadable lock file is not held.
pub fn launch_lock_held(name: &str) -> bool {
    let Ok(file) = std::fs::File::open(lock_dir().join(format!("{name}.lock"))) else { return false };
    // SAFETY: flock on a descriptor this function owns; no memory is involved.
    let taken = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0;
    if taken {
        // SAFETY: as above; closing the file would release it too.
        unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_UN) };
        return false;
    }
    std::io::Error::last_os_error().raw_os_error() == Some(libc::EWOULDBLOCK)
}

/// Sweeps one agent.
pub fn sweep_one(agent: &Agent) -> Swept {
    if launch_lock_held(&agent.name) {
        return Swept::Launched;
    }
    match service::list_nodes(agent) {
        Err(e) => return Swept::Unreadable(e.to_string()),
        Ok(nodes) => {
            if let Some(n) = nodes.into_iter().find(|n| n.alive) {
                return Swept::Alive { node: n.name, pid: n.pid };
            }
        }
    }
    let before = service::files_of(agent).len();
    match service::remove_agent_leftovers(agent) {
        Ok(left) if left.is_empty() => Swept::Removed(before),
        Ok(left) => Swept::Left(left),
        // A node came alive since the listing.
        Err(e) => Swept::Unreadable(e.to_string()),
    }
}

/// Sweeps every agent on disk (the iceoryx2 configuration of `iceoryx_config` or the default);
/// prints one line per agent; fails when one was left with files it should have lost.
pub fn sweep(iceoryx_config: Option<&std::path::Path>, probe: &Agent) -> Result<(), AgentError> {
    let mut failed = Vec::new();
    for name in service::agents_on_disk(&probe.iceoryx) {
        let Ok(agent) = Agent::new(&name, iceoryx_config) else { continue };
        let line = match sweep_one(&agent) {
            Swept::Removed(n) => format!("{name}: removed {n} files (no live process, no launch)"),
            Swept::Launched => format!("{name}: left alone (its launch lock is held)"),
            Swept::Alive { node, pid } => format!(
                "{name}: left alone (node {node}, pid {}, is alive)",
                pid.map_or_else(|| "unknown".to_string(), |p| p.to_string())
            ),
            Swept::Unreadable(e) => {
                failed.push(name.clone());
                format!("{name}: not removed ({e})")
            }
            Swept::Left(left) => {
                failed.push(name.clone());
                let list: Vec<String> = left.iter().map(|f| f.display().to_string()).collect();
                format!("{name}: {} files left: {}", left.len(), list.join(" "))
            }
        };
        crate::say!("{line}\n");
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(AgentError::SweepLeft { agents: failed.join(", ") })
    }
}
