//! The agent's processes as an observer saw them over a run ([`Lives`]): each role's
//! incarnations (a restarted process is a new one, counted), whether a process of the role is
//! alive (its node, looked at twice a second), and the last status of every incarnation, so a
//! counter can be summed over a role's lives. The collector ends a run when a role has had no
//! live process for a while; a launcher that restarts processes brings one back well within it.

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
    /// The last status of the current incarnation, and of each one before it.
    last: Option<Status>,
    earlier: Vec<Status>,
}

/// What an observer knows of the processes' lives.
#[derive(Debug, Clone, Default)]
pub struct Lives {
    lives: [Life; 3],
    last_check: Option<Instant>,
    /// The first babbling batch executed by any body (ns since the epoch).
    pub first_babble_unix_ns: u64,
}

const ROLES: [Role; 3] = [Role::Body, Role::Mapper, Role::Planner];

fn index(role: Role) -> Option<usize> {
    ROLES.iter().position(|r| *r == role)
}

impl Lives {
    /// Takes the roles' latest statuses (body, mapper, planner): a new incarnation is a restart.
    pub fn see(&mut self, statuses: [Option<&Status>; 3]) {
        for (k, s) in statuses.into_iter().enumerate() {
            let Some(s) = s else { continue };
            let life = &mut self.lives[k];
            if s.envelope.incarnation != life.incarnation {
                if life.incarnation != 0 {
                    life.restarts += 1;
                    if let Some(last) = life.last.take() {
                        life.earlier.push(last);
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
    pub fn gone(&mut self, agent: &Agent, roles: &[Role], gone_after: Duration) -> Option<(Role, Duration)> {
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

    pub fn restarts(&self, role: Role) -> u64 {
        index(role).map_or(0, |k| self.lives[k].restarts)
    }

    /// The current incarnation of `role` (0: none seen).
    pub fn incarnation(&self, role: Role) -> u64 {
        index(role).map_or(0, |k| self.lives[k].incarnation)
    }

    /// Counter `name` of `role` summed over the incarnations before the current one (their last
    /// statuses).
    pub fn earlier_total(&self, role: Role, name: &str) -> u64 {
        index(role).map_or(0, |k| self.lives[k].earlier.iter().map(|s| s.counter(name).unwrap_or(0)).sum())
    }

    /// Counter `name` of `role` summed over every incarnation, the current one included.
    pub fn total(&self, role: Role, name: &str) -> u64 {
        let current = index(role).and_then(|k| self.lives[k].last.as_ref()).and_then(|s| s.counter(name));
        self.earlier_total(role, name) + current.unwrap_or(0)
    }

    /// `metrics.json`'s `restarts`: each role's restarts seen.
    pub fn to_json(&self) -> Value {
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
        assert_eq!((lives.restarts(Role::Body), lives.earlier_total(Role::Body, "samples")), (0, 0));
        let b2 = status(2, &[("samples", 40), ("contacts", 3), ("babble_start_unix_ns", 900)]);
        lives.see([Some(&b2), Some(&m1), None]);
        assert_eq!(lives.restarts(Role::Body), 1);
        assert_eq!(lives.restarts(Role::Mapper), 0);
        assert_eq!(
            (lives.earlier_total(Role::Body, "samples"), lives.earlier_total(Role::Body, "contacts")),
            (300, 20)
        );
        assert_eq!(lives.total(Role::Body, "samples"), 340);
        assert_eq!(lives.incarnation(Role::Body), 2);
        // The run's babbling began with the first body.
        assert_eq!(lives.first_babble_unix_ns, 50);
        assert_eq!(lives.to_json()["body"], 1);
    }
}
