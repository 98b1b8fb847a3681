//! The mapper's state on disk: the snapshot (`OnlineMapper::save`, atomic) and the sidecar with
//! the stream position next to it.

#[allow(unused_imports)]
use super::*;

/// The stream position saved next to the snapshot (the snapshot itself holds the map).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub(super) struct Sidecar {
    pub(super) next_sequence: u64,
    pub(super) samples_ingested: u64,
    pub(super) exploration_complete: bool,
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
    c: &mut MapperCounters,
) -> Result<(), AgentError> {
    mapper.save(path)?;
    let sidecar = Sidecar { next_sequence: mapper.next_sequence(), samples_ingested, exploration_complete };
    let text = serde_json::to_string(&sidecar).unwrap_or_default();
    crate::report::write_atomic(&sidecar_path(path), text.as_bytes())?;
    c.snapshots_saved += 1;
    Ok(())
}
