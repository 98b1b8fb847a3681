//! The world the body process is: its body as it is now, the scenario's scheduled changes
//! (applied by sample position, exactly where `sm-batch` applies them) and the changes asked for
//! while it runs (`sm-body change KEY=VALUE`, applied at the next command batch). Every change is
//! a set of world keys applied on the keys in force and checked as the scenario's are
//! (`config::apply_world_change`); the agent is never told.

use std::path::{Path, PathBuf};

use crate::agent_log;
use crate::config::{apply_world_change, Config, ConfigError, RawConfig, WorldSpec};
use crate::process::{INFO, WARN};
use crate::world::Body;

/// The body in force and what may change it.
pub struct WorldState {
    body: Body,
    /// The world keys in force, in the raw form a change is applied on.
    raw: RawConfig,
    /// The world at the start (the counts of tips and fields that may not change).
    initial: WorldSpec,
    file: PathBuf,
    /// The scenario's scheduled changes: position and keys; `next` the first not yet applied.
    scheduled: Vec<(u64, toml::Table)>,
    next: usize,
    /// Changes asked for at run time, applied at the start of the next batch, and the world keys
    /// once they are (what the next change asked for is checked against).
    pending: Vec<toml::Table>,
    asked_raw: RawConfig,
    pub scheduled_applied: u64,
    /// Runtime changes received and found to apply (queued for the next batch), and applied.
    pub runtime_asked: u64,
    pub runtime_applied: u64,
    /// Changes that did not apply to the world in force (a runtime change refused by the body,
    /// or a scheduled change that a runtime change made impossible).
    pub refused: u64,
}

impl WorldState {
    pub fn new(config: &Config, file: &Path) -> WorldState {
        WorldState {
            body: Body::new(config),
            raw: config.raw.clone(),
            initial: config.world(),
            file: file.to_path_buf(),
            scheduled: config
                .raw
                .changes
                .iter()
                .zip(&config.changes)
                .map(|(r, c)| (c.at_samples, r.set.clone()))
                .collect(),
            next: 0,
            pending: Vec::new(),
            asked_raw: config.raw.clone(),
            scheduled_applied: 0,
            runtime_asked: 0,
            runtime_applied: 0,
            refused: 0,
        }
    }

    pub fn body(&self) -> &Body {
        &self.body
    }

    /// How many changes made the body what it is.
    pub fn version(&self) -> u64 {
        self.scheduled_applied + self.runtime_applied
    }

    /// The position of the next scheduled change (`u64::MAX` when none is left).
    pub fn next_change_at(&self) -> u64 {
        self.scheduled.get(self.next).map_or(u64::MAX, |(at, _)| *at)
    }

    /// Checks a change asked for at run time against the world in force (with the changes still
    /// waiting for the next batch) and queues it; refused (and counted) when it does not apply.
    pub fn ask(&mut self, set: toml::Table) -> Result<(), ConfigError> {
        match apply_world_change(&self.asked_raw, &set, &self.initial, &self.file, "change") {
            Ok((raw, _)) => {
                self.asked_raw = raw;
                self.pending.push(set);
                self.runtime_asked += 1;
                Ok(())
            }
            Err(e) => {
                self.refused += 1;
                Err(e)
            }
        }
    }

    /// A change asked for at run time, as the message carries it (TOML of the keys it sets).
    pub fn ask_text(&mut self, text: &str) -> Result<(), ConfigError> {
        let set = text.parse::<toml::Table>().map_err(|e| {
            self.refused += 1;
            ConfigError::Change { arg: text.to_string(), message: format!("not TOML: {}", e.message()) }
        })?;
        self.ask(set)
    }

    /// Applies the runtime changes asked for since the last batch.
    pub fn apply_pending(&mut self) -> bool {
        let pending = std::mem::take(&mut self.pending);
        let any = !pending.is_empty();
        for set in pending {
            if self.apply(&set, "change") {
                self.runtime_applied += 1;
                agent_log!(INFO, "body", "the world changed at run time: {}", keys(&set));
            }
        }
        any
    }

    /// Applies every scheduled change at or before `position` (the sample about to be executed).
    pub fn advance_to(&mut self, position: u64) {
        while self.next < self.scheduled.len() && self.scheduled[self.next].0 <= position {
            let (at, set) = self.scheduled[self.next].clone();
            let label = format!("changes[{}].set", self.next);
            if self.apply(&set, &label) {
                self.scheduled_applied += 1;
                agent_log!(INFO, "body", "the world changed at sample {at} (scheduled): {}", keys(&set));
            }
            self.next += 1;
        }
    }

    fn apply(&mut self, set: &toml::Table, label: &str) -> bool {
        match apply_world_change(&self.raw, set, &self.initial, &self.file, label) {
            Ok((raw, world)) => {
                self.raw = raw;
                self.body = Body::of_world(&world);
                // What waits is checked from here on, on top of this.
                self.asked_raw = self.raw.clone();
                for p in &self.pending {
                    if let Ok((raw, _)) = apply_world_change(&self.asked_raw, p, &self.initial, &self.file, "change") {
                        self.asked_raw = raw;
                    }
                }
                true
            }
            Err(e) => {
                self.refused += 1;
                agent_log!(WARN, "body", "a change of the world did not apply to the world in force: {e}");
                false
            }
        }
    }
}

fn keys(set: &toml::Table) -> String {
    set.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
}
