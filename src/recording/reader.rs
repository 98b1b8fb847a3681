//! Reading a recording back: its files in order, its raw messages in the order they were
//! recorded (split into header and records by the layout table), the scenario it carries, and the
//! counts each file ends with. Files are memory-mapped, so a recording larger than memory reads.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::*;
use crate::ipc::raw;
use crate::ipc::wire::{envelope_of, Envelope};

/// One recorded raw message.
#[derive(Debug, Clone)]
pub struct Recorded<'a> {
    pub service: &'a ServiceSpec,
    /// When the recorder took it, ns since the Unix epoch.
    pub log_time: u64,
    /// The header's (or single payload's) bytes.
    pub header: &'a [u8],
    /// The records' bytes, back to back.
    pub records: &'a [u8],
}

impl Recorded<'_> {
    pub fn envelope(&self) -> Envelope {
        envelope_of(self.header)
    }
}

/// The files of the recording at `path`: that file, or the numbered files of a rotated one
/// (`recording.mcap` given, `recording-0000.mcap`, ... found), or those in a run folder.
pub fn recording_files(path: &Path) -> Result<Vec<PathBuf>, RecordingError> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let (dir, stem) = if path.is_dir() {
        if path.join("recording.mcap").is_file() {
            return Ok(vec![path.join("recording.mcap")]);
        }
        (path.to_path_buf(), "recording".to_string())
    } else {
        let dir = path.parent().map_or(PathBuf::from("."), Path::to_path_buf);
        (dir, path.file_stem().map_or("recording".into(), |s| s.to_string_lossy().into_owned()))
    };
    let not_here = || RecordingError::Malformed { path: path.to_path_buf(), detail: "no recording here".into() };
    let entries = std::fs::read_dir(&dir).map_err(|_| not_here())?;
    let mut files: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let name = p.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
            name.strip_prefix(&format!("{stem}-"))
                .and_then(|rest| rest.strip_suffix(".mcap"))
                .is_some_and(|n| n.len() == 4 && n.bytes().all(|b| b.is_ascii_digit()))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(not_here());
    }
    Ok(files)
}

/// A recording on disk.
#[derive(Debug, Clone)]
pub struct Recording {
    pub files: Vec<PathBuf>,
}

fn mapped(path: &Path) -> Result<memmap2::Mmap, RecordingError> {
    let file = std::fs::File::open(path).map_err(|source| RecordingError::Io { path: path.to_path_buf(), source })?;
    // SAFETY: the file is only read; a recording is not written while it is replayed (a writer
    // that truncated it under us would make reads fail, which the MCAP reader reports).
    unsafe { memmap2::Mmap::map(&file) }.map_err(|source| RecordingError::Io { path: path.to_path_buf(), source })
}

fn summary_of(path: &Path, bytes: &[u8]) -> Result<mcap::Summary, RecordingError> {
    mcap::Summary::read(bytes)
        .map_err(|e| mcap_error(path, e))?
        .ok_or_else(|| RecordingError::Malformed { path: path.to_path_buf(), detail: "no summary section".into() })
}

fn mcap_error(path: &Path, e: impl std::fmt::Display) -> RecordingError {
    // What cannot be read is the input's fault: reported as malformed (a usage error).
    RecordingError::Malformed { path: path.to_path_buf(), detail: format!("not a readable MCAP recording: {e}") }
}

impl Recording {
    pub fn open(path: &Path) -> Result<Recording, RecordingError> {
        Ok(Recording { files: recording_files(path)? })
    }

    /// Hands every raw message to `f`, file by file in recorded order; `f` returns false to stop.
    /// Messages of services this build does not know, or of the wrong size, are refused with an
    /// error naming the file.
    pub fn for_each(&self, mut f: impl FnMut(Recorded<'_>) -> bool) -> Result<u64, RecordingError> {
        let catalogue = raw::catalogue();
        let mut count = 0;
        for path in &self.files {
            let bytes = mapped(path)?;
            for message in mcap::MessageStream::new(&bytes).map_err(|e| mcap_error(path, e))? {
                let message = message.map_err(|e| mcap_error(path, e))?;
                if message.channel.message_encoding != RAW_ENCODING {
                    continue;
                }
                let Some(service) = catalogue.iter().find(|s| s.name == message.channel.topic) else {
                    let detail = format!("a raw channel of an unknown service {:?}", message.channel.topic);
                    return Err(RecordingError::Malformed { path: path.clone(), detail });
                };
                let (header_size, record_size) = raw_sizes(service);
                let data: &[u8] = &message.data;
                let whole = data.len() >= header_size
                    && (record_size == 0 && data.len() == header_size
                        || record_size > 0 && (data.len() - header_size).is_multiple_of(record_size));
                if !whole {
                    let detail = format!("a message of {} bytes on {}", data.len(), service.name);
                    return Err(RecordingError::Malformed { path: path.clone(), detail });
                }
                count += 1;
                let recorded = Recorded {
                    service,
                    log_time: message.log_time,
                    header: &data[..header_size],
                    records: &data[header_size..],
                };
                if !f(recorded) {
                    return Ok(count);
                }
            }
        }
        Ok(count)
    }

    /// The scenario the recording carries (`config.toml`), if its recorder was given one.
    pub fn config_toml(&self) -> Result<Option<String>, RecordingError> {
        let Some(path) = self.files.first() else { return Ok(None) };
        let bytes = mapped(path)?;
        let summary = summary_of(path, &bytes)?;
        let Some(index) = summary.attachment_indexes.iter().find(|a| a.name == CONFIG_ATTACHMENT) else {
            return Ok(None);
        };
        let a = mcap::read::attachment(&bytes, index).map_err(|e| mcap_error(path, e))?;
        Ok(Some(String::from_utf8_lossy(&a.data).into_owned()))
    }

    /// The counts the files end with, added up, and the raw messages per channel in the files'
    /// statistics.
    pub fn counts(&self) -> Result<FileCounts, RecordingError> {
        let mut total = FileCounts::default();
        for path in &self.files {
            let bytes = mapped(path)?;
            let summary = summary_of(path, &bytes)?;
            for index in summary.metadata_indexes.iter().filter(|m| m.name == COUNTS_METADATA) {
                let m = mcap::read::metadata(&bytes, index).map_err(|e| mcap_error(path, e))?;
                for (key, into) in [
                    ("recorded", &mut total.recorded),
                    ("missed", &mut total.missed),
                    ("recovered", &mut total.recovered),
                ] {
                    let map: BTreeMap<String, u64> =
                        m.metadata.get(key).and_then(|v| serde_json::from_str(v).ok()).unwrap_or_default();
                    for (k, v) in map {
                        *into.entry(k).or_default() += v;
                    }
                }
            }
            total.bytes += bytes.len() as u64;
        }
        Ok(total)
    }
}
