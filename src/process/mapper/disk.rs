//! The mapper's state on disk: the snapshot (`OnlineMapper::save`, atomic) and the sidecar with
//! the stream position next to it, and the resumption from them on start.

use std::path::{Path, PathBuf};

use super::MapperCounters;
use crate::agent_log;
use crate::config::Config;
use crate::map::online::{previous_path, MapError, OnlineMapper};
use crate::process::ledger::StreamLedger;
use crate::process::{AgentError, INFO, WARN};

/// The stream position saved next to the snapshot (the snapshot itself holds the map).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub(super) struct Sidecar {
    pub(super) next_sequence: u64,
    pub(super) samples_ingested: u64,
    pub(super) exploration_complete: bool,
    /// The stream's positions settled up to `next_sequence`, by outcome.
    #[serde(default)]
    pub(super) ledger: StreamLedger,
}

/// Where a mapper starts: its map, the stream record, how it was resumed, and the stream
/// position it may tell the body is durable (every batch before it is in a snapshot on disk that
/// a later restart could fall back to).
pub(super) struct Start {
    pub(super) mapper: OnlineMapper,
    pub(super) sidecar: Sidecar,
    pub(super) resumed: Resumed,
    pub(super) durable: u64,
}

/// The mapper to start from: the snapshot's if there is one (`load` refuses another scenario's),
/// or the one before it if that one is corrupt, truncated or missing (a crash between the two
/// renames of a save), with the sidecar (current or previous) whose stream position matches it;
/// else a new mapper.
///
/// Durable at start is the position of the older snapshot a restart could still use: the one
/// before the latest (0 when there is none: a damaged latest would leave nothing). A damaged
/// latest is removed once the one before it is loaded, so that the next save does not keep it as
/// the one to fall back to; the snapshot resumed from is then the older one, and its position
/// is durable.
pub(super) fn resume(config: &Config, snapshot: Option<&Path>) -> Result<Start, AgentError> {
    let (m, sidecar, resumed) = resume_map(config, snapshot)?;
    let durable = match (resumed, snapshot) {
        (Resumed::Previous, Some(path)) => {
            // The one before is now the only one: the latest removed, the stream record of the
            // one resumed from put beside it, so the next save keeps the pair.
            let _ = std::fs::remove_file(path);
            let _ = std::fs::remove_file(sidecar_path(path));
            if let Ok(text) = serde_json::to_string(&sidecar) {
                let _ = crate::report::write_atomic(&previous_path(&sidecar_path(path)), text.as_bytes());
            }
            m.next_sequence()
        }
        (Resumed::Latest, Some(path)) => std::fs::read_to_string(previous_path(&sidecar_path(path)))
            .ok()
            .and_then(|t| serde_json::from_str::<Sidecar>(&t).ok())
            .filter(|_| previous_path(path).exists())
            .map_or(0, |s| s.next_sequence.min(m.next_sequence())),
        _ => m.next_sequence(),
    };
    Ok(Start { mapper: m, sidecar, resumed, durable })
}

fn resume_map(config: &Config, snapshot: Option<&Path>) -> Result<(OnlineMapper, Sidecar, Resumed), AgentError> {
    let Some(path) = snapshot else { return Ok((OnlineMapper::new(config)?, Sidecar::default(), Resumed::New)) };
    let previous = previous_path(path);
    let (m, resumed) = match (path.exists(), OnlineMapper::load(path, config)) {
        (true, Ok(m)) => (m, Resumed::Latest),
        (exists, loaded) => {
            // Another scenario or version is the user's to sort out, not a damaged file.
            if let Err(e @ (MapError::ScenarioMismatch { .. } | MapError::SnapshotVersion { .. })) = loaded {
                return Err(e.into());
            }
            if !previous.exists() {
                if exists {
                    return Err(loaded.err().map_or(AgentError::NoMap, AgentError::from));
                }
                return Ok((OnlineMapper::new(config)?, Sidecar::default(), Resumed::New));
            }
            let m = OnlineMapper::load(&previous, config)?;
            agent_log!(
                WARN,
                "mapper",
                "{}: {}; resuming from the snapshot before it",
                path.display(),
                loaded.err().map_or_else(|| "missing".to_string(), |e| e.to_string())
            );
            (m, Resumed::Previous)
        }
    };
    let records: Vec<Sidecar> = [sidecar_path(path), previous_path(&sidecar_path(path))]
        .iter()
        .filter_map(|p| std::fs::read_to_string(p).ok().and_then(|t| serde_json::from_str::<Sidecar>(&t).ok()))
        .collect();
    let record_of = |m: &OnlineMapper| records.iter().find(|s| s.next_sequence == m.next_sequence()).cloned();
    let (m, resumed, record) = match record_of(&m) {
        Some(r) => (m, resumed, Some(r)),
        // A save cut short (killed between the snapshot and its record): the one before, whose
        // record is there, is a consistent pair.
        None if resumed == Resumed::Latest && previous.exists() => match OnlineMapper::load(&previous, config) {
            Ok(p) if record_of(&p).is_some() => {
                agent_log!(
                    WARN,
                    "mapper",
                    "the latest snapshot has no stream record (a save cut short): resuming from the one before"
                );
                let r = record_of(&p);
                (p, Resumed::Previous, r)
            }
            _ => (m, resumed, None),
        },
        None => (m, resumed, None),
    };
    let mut sidecar = record.unwrap_or_else(|| {
        agent_log!(WARN, "mapper", "no stream record matches the snapshot: its ledger starts again");
        Sidecar::default()
    });
    sidecar.next_sequence = m.next_sequence();
    agent_log!(
        INFO,
        "mapper",
        "resumed from {}: {} kernel sets, {} members, next sample batch {}",
        if resumed == Resumed::Previous { previous.display() } else { path.display() },
        m.len(),
        m.members(),
        m.next_sequence()
    );
    Ok((m, sidecar, resumed))
}

/// Where a mapper started from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Resumed {
    New,
    Latest,
    /// The latest snapshot was damaged or missing: the one before it.
    Previous,
}

pub(super) fn sidecar_path(snapshot: &Path) -> PathBuf {
    let mut name = snapshot.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".stream.json");
    snapshot.with_file_name(name)
}

pub(super) fn save(
    mapper: &OnlineMapper,
    path: &Path,
    samples_ingested: u64,
    exploration_complete: bool,
    ledger: StreamLedger,
    c: &mut MapperCounters,
) -> Result<(), AgentError> {
    mapper.save(path)?;
    let sidecar = Sidecar { next_sequence: mapper.next_sequence(), samples_ingested, exploration_complete, ledger };
    let text = serde_json::to_string(&sidecar).unwrap_or_default();
    let side = sidecar_path(path);
    if side.exists() {
        let _ = std::fs::rename(&side, previous_path(&side));
    }
    crate::report::write_atomic(&side, text.as_bytes())?;
    c.snapshots_saved += 1;
    Ok(())
}
