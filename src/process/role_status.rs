//! A tool's look at one role of a running agent (`sm-goal`, `sm-body change`): the latest status
//! the role published, waited for a little, and the refusal to talk to a process of another
//! scenario.

use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;

use crate::ipc::service::Srv;
use crate::ipc::wire::Status;
use crate::process::{AgentError, CommonOptions};

/// The latest status waiting on `status`, waiting up to `wait` for one if none is.
pub fn latest(status: &Subscriber<Srv, Status, ()>, wait: Duration) -> Option<Status> {
    let until = Instant::now() + wait;
    let mut last: Option<Status> = None;
    loop {
        while let Ok(Some(s)) = status.receive() {
            last = Some(*s.payload());
        }
        if last.is_some() || Instant::now() >= until {
            return last;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The role's status, if it is there (within 2 s) and runs the scenario of `fingerprint`.
pub fn of_this_scenario(
    status: &Subscriber<Srv, Status, ()>,
    role: &'static str,
    agent: &str,
    fingerprint: u64,
    common: &CommonOptions,
) -> Result<Status, AgentError> {
    let Some(s) = latest(status, Duration::from_secs(2)) else {
        return Err(AgentError::NotRunning { role, agent: agent.to_string() });
    };
    if s.envelope.fingerprint != fingerprint {
        return Err(AgentError::ScenarioMismatch {
            agent: agent.to_string(),
            role,
            found: s.envelope.fingerprint,
            expected: fingerprint,
            config: common.config_source.clone(),
        });
    }
    Ok(s)
}
