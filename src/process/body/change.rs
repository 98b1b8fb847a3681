//! `sm-body change KEY=VALUE...`: changes the world of a running agent. The change is checked
//! here first as the scenario's keys are (a bad key or value exits 2 naming it), sent on
//! `sm/body/world-changes` (a tool's port, `qos::attach`), and the body's answer read from its
//! status: received and queued for its next command batch (`world_changes_asked`), or refused
//! against the world in force (`world_changes_refused`, exit 2).

use std::path::Path;
use std::time::{Duration, Instant};

use crate::config::{apply_world_change, parse_assignments, Config};
use crate::ipc::service::{self, names, qos, Agent, Role, Wakers};
use crate::ipc::wire::{self, Kind, Status, WorldChange};
use crate::process::{quiet_iceoryx, role_status, AgentError, CommonOptions};

/// What the body made of a change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChangeAnswer {
    /// Runtime changes the body has taken so far, this one included.
    pub asked: u64,
}

/// Sends the change `assignments` (`KEY=VALUE`, TOML values) to the body of the running agent
/// and waits (at most `timeout`) for the body to take or refuse it.
pub fn ask(
    config: &Config,
    common: &CommonOptions,
    assignments: &[String],
    timeout: Duration,
) -> Result<ChangeAnswer, AgentError> {
    if assignments.is_empty() {
        return Err(AgentError::BadArgument { argument: "change", reason: "give at least one KEY=VALUE".into() });
    }
    let set = parse_assignments(assignments)?;
    // Checked against the scenario's world: a bad key or value is refused before joining.
    apply_world_change(&config.raw, &set, &config.world(), Path::new(&common.config_source), "change")?;
    let text =
        toml::to_string(&set).map_err(|e| AgentError::BadArgument { argument: "change", reason: e.to_string() })?;
    let mut message = WorldChange::default();
    if !message.set_text(&text) {
        return Err(AgentError::BadArgument {
            argument: "change",
            reason: format!("{} bytes of TOML, a change holds {}", text.len(), wire::WORLD_CHANGE_TEXT),
        });
    }
    quiet_iceoryx();
    let agent = Agent::new(&common.agent, common.iceoryx_config.as_deref())?;
    let node = agent.node("sm-change")?;
    let fingerprint = config.fingerprint();
    let status_name = names::status(Role::Body);
    let status_factory = service::open_single::<Status>(&node, &status_name, qos::STATUS)?;
    let status = service::subscriber(&node, &status_factory, &status_name, qos::STATUS)?;
    let body = role_status::of_this_scenario(&status, "body", &agent.name, fingerprint, common)?;
    let count = |s: &Status, name: &str| s.counter(name).unwrap_or(0);
    let (asked, refused) = (count(&body, "world_changes_asked"), count(&body, "world_changes_refused"));
    let factory = service::open_single::<WorldChange>(&node, names::WORLD_CHANGES, qos::WORLD_CHANGES)?;
    let publisher = service::single_publisher(&node, &factory, names::WORLD_CHANGES)?;
    let wake = Wakers::new(&node, &[Role::Body, Role::Collect])?;
    let incarnation = wire::new_incarnation();
    message.envelope = wire::Envelope::new(Kind::WorldChange, fingerprint, incarnation, 0);
    message.request_id = incarnation;
    if !service::send_single(&publisher, message) {
        return Err(AgentError::TimedOut { what: "a place to send the change on".into() });
    }
    wake.notify();
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        if let Some(s) = role_status::latest(&status, Duration::from_millis(100)) {
            if count(&s, "world_changes_asked") > asked {
                return Ok(ChangeAnswer { asked: count(&s, "world_changes_asked") });
            }
            if count(&s, "world_changes_refused") > refused {
                return Err(AgentError::BadArgument {
                    argument: "change",
                    reason: "the body refused it against the world in force (its log says why)".into(),
                });
            }
        }
    }
    Err(AgentError::TimedOut { what: "the body to take the change".into() })
}
