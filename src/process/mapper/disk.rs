//! The mapper's state on disk: the snapshot (`OnlineMapper::save`, atomic) and the sidecar with
//! the stream position next to it, and the resumption from them on start.

use std::path::{Path, PathBuf};

use super::MapperCounters;
use crate::agent_log;
use crate::config::Config;
use crate::map::online::OnlineMapper;
use crate::process::ledger::StreamLedger;
use crate::process::{AgentError, INFO};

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

/// The mapper to start from: the snapshot's if there is one (`load` refuses another scenario's),
/// with the sidecar's stream position if it matches the snapshot; else a new mapper. Also tells
/// whether it was resumed.
pub(super) fn resume(config: &Config, snapshot: Option<&Path>) -> Result<(OnlineMapper, Sidecar, bool), AgentError> {
    let mut sidecar = Sidecar::default();
    let mut restored = false;
    let mapper = match snapshot {
        Some(path) if path.exists() => {
            let m = OnlineMapper::load(path, config)?;
            if let Some(s) =
                std::fs::read_to_string(sidecar_path(path)).ok().and_then(|t| serde_json::from_str::<Sidecar>(&t).ok())
            {
                if s.next_sequence == m.next_sequence() {
                    sidecar = s;
                }
            }
            sidecar.next_sequence = m.next_sequence();
            restored = true;
            agent_log!(
                INFO,
                "mapper",
                "resumed from {}: {} kernel sets, {} members, next sample batch {}",
                path.display(),
                m.len(),
                m.members(),
                m.next_sequence()
            );
            m
        }
        _ => OnlineMapper::new(config)?,
    };
    Ok((mapper, sidecar, restored))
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
    crate::report::write_atomic(&sidecar_path(path), text.as_bytes())?;
    c.snapshots_saved += 1;
    Ok(())
}
