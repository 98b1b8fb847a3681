//! The agent's processes as the collector saw them over the run ([`Lives`]): each role's
//! incarnations (a restarted process is a new one, counted), whether a process of the role is
//! alive (its node, looked at twice a second), and what the bodies before the current one did.
//! A role with no live process for `CollectOptions::gone_after` ends the run at once, whatever
//! its last status said; a launcher that restarts processes brings one back well within it.

use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::ipc::service::{self, Agent, Role};
use crate::ipc::wire::{state, Status};

/// How often the nodes are looked at.
const NODE_CHECK: Duration = Duration::from_millis(500);

#[derive(Debug, Clone, Default)]
struct Life {
    incarnation: u64,
    restarts: u64,
    /// Since when no process of the role is alive (None: one is).
    down_since: Option<Instant>,
    /// The last status of the current incarnation.
    last: Option<Status>,
}

/// What the collector knows of the processes' lives.
#[derive(Debug, Clone, Default)]
pub(super) struct Lives {
    lives: [Life; 3],
    last_check: Option<Instant>,
    /// Samples and contacts of the bodies before the current one (their last statuses).
    pub(super) earlier_body_samples: u64,
    pub(super) earlier_body_contacts: u64,
    /// The first babbling batch executed by any body (ns since the epoch).
    pub(super) first_babble_unix_ns: u64,
}

const ROLES: [Role; 3] = [Role::Body, Role::Mapper, Role::Planner];

impl Lives {
    /// Takes the roles' latest statuses: a new incarnation is a restart.
    pub(super) fn see(&mut self, statuses: [Option<&Status>; 3]) {
        for (k, s) in statuses.into_iter().enumerate() {
            let Some(s) = s else { continue };
            let life = &mut self.lives[k];
            if s.envelope.incarnation != life.incarnation {
                if life.incarnation != 0 {
                    life.restarts += 1;
                    if ROLES[k] == Role::Body {
                        let get = |name| life.last.as_ref().and_then(|l| l.counter(name)).unwrap_or(0);
                        self.earlier_body_samples += get("samples");
                        self.earlier_body_contacts += get("contacts");
                    }
                }
                life.incarnation = s.envelope.incarnation;
            }
            life.last = Some(*s);
            if ROLES[k] == Role::Body && s.state != state::STOPPING {
                let start = s.counter("babble_start_unix_ns").unwrap_or(0);
                if start != 0 && (self.first_babble_unix_ns == 0 || start < self.first_babble_unix_ns) {
                    self.first_babble_unix_ns = start;
                }
            }
        }
    }

    /// The first of `roles` with no live process for longer than `gone_after`, and for how long.
    pub(super) fn gone(&mut self, agent: &Agent, roles: &[Role], gone_after: Duration) -> Option<(Role, Duration)> {
        if self.last_check.is_some_and(|t| t.elapsed() < NODE_CHECK) {
            return None;
        }
        self.last_check = Some(Instant::now());
        let nodes = service::list_nodes(agent).ok()?;
        for (k, role) in ROLES.iter().enumerate() {
            let name = format!("sm-{}", role.name());
            let alive = nodes.iter().any(|n| n.alive && n.name == name);
            let life = &mut self.lives[k];
            life.down_since = if alive { None } else { Some(life.down_since.unwrap_or_else(Instant::now)) };
            if let Some(t) = life.down_since.filter(|_| roles.contains(role)) {
                if t.elapsed() > gone_after {
                    return Some((*role, t.elapsed()));
                }
            }
        }
        None
    }

    pub(super) fn restarts(&self, role: Role) -> u64 {
        ROLES.iter().position(|r| *r == role).map_or(0, |k| self.lives[k].restarts)
    }

    /// `metrics.json`'s `restarts`: each role's restarts seen.
    pub(super) fn to_json(&self) -> Value {
        json!({
            "body": self.restarts(Role::Body),
            "mapper": self.restarts(Role::Mapper),
            "planner": self.restarts(Role::Planner),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(incarnation: u64, counters: &[(&str, u64)]) -> Status {
        let mut s = Status::default();
        s.envelope.incarnation = incarnation;
        s.state = state::RUNNING;
        s.set_counters(counters);
        s
    }

    #[test]
    fn a_new_incarnation_is_a_restart_and_the_bodies_before_are_kept() {
        let mut lives = Lives::default();
        let b1 = status(1, &[("samples", 100), ("contacts", 7), ("babble_start_unix_ns", 50)]);
        let m1 = status(9, &[]);
        lives.see([Some(&b1), Some(&m1), None]);
        let b1_later = status(1, &[("samples", 300), ("contacts", 20), ("babble_start_unix_ns", 50)]);
        lives.see([Some(&b1_later), Some(&m1), None]);
        assert_eq!((lives.restarts(Role::Body), lives.earlier_body_samples), (0, 0));
        let b2 = status(2, &[("samples", 40), ("contacts", 3), ("babble_start_unix_ns", 900)]);
        lives.see([Some(&b2), Some(&m1), None]);
        assert_eq!(lives.restarts(Role::Body), 1);
        assert_eq!(lives.restarts(Role::Mapper), 0);
        assert_eq!((lives.earlier_body_samples, lives.earlier_body_contacts), (300, 20));
        // The run's babbling began with the first body.
        assert_eq!(lives.first_babble_unix_ns, 50);
        assert_eq!(lives.to_json()["body"], 1);
    }
}
