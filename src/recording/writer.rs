//! The recording's writer: MCAP files with zstd-compressed chunks, one raw channel per service and
//! the JSON channels, rotated by size. Memory stays bounded: the MCAP writer holds one chunk
//! (1 MiB) and the indexes of the current file, and rotation bounds the file.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use mcap::records::MessageHeader;
use serde::Serialize;

use super::*;

/// When to start a new file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RotatePolicy {
    /// Start a new file once this many bytes are on disk (None: one file).
    pub max_file_bytes: Option<u64>,
}

/// Messages recorded and missed per service, and bytes on disk.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct FileCounts {
    pub recorded: BTreeMap<String, u64>,
    pub missed: BTreeMap<String, u64>,
    /// Per feed, the snapshots the recorder asked for after its gaps (the map recovered: the
    /// snapshot's parts are in the recording; the missed batches stay counted as missed).
    pub recovered: BTreeMap<String, u64>,
    pub bytes: u64,
}

impl FileCounts {
    fn add(&mut self, other: &FileCounts) {
        for (k, v) in &other.recorded {
            *self.recorded.entry(k.clone()).or_default() += v;
        }
        for (k, v) in &other.missed {
            *self.missed.entry(k.clone()).or_default() += v;
        }
        for (k, v) in &other.recovered {
            *self.recovered.entry(k.clone()).or_default() += v;
        }
        self.bytes += other.bytes;
    }
}

/// A file writer that knows the file's length (its furthest write), without flushing to ask.
struct Counted {
    file: BufWriter<File>,
    position: u64,
    written: Arc<AtomicU64>,
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.position += n as u64;
        self.written.fetch_max(self.position, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for Counted {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.position = self.file.seek(pos)?;
        Ok(self.position)
    }
}

struct OpenFile {
    path: PathBuf,
    mcap: mcap::Writer<Counted>,
    written: Arc<AtomicU64>,
    channels: HashMap<String, u16>,
    counts: FileCounts,
    messages: u64,
}

/// Writes a recording: one file, or numbered files when it rotates.
pub struct RecordingWriter {
    base: PathBuf,
    rotate: RotatePolicy,
    config_toml: Option<String>,
    file: Option<OpenFile>,
    next_index: u32,
    files: Vec<PathBuf>,
    totals: FileCounts,
}

fn mcap_error(path: &Path, e: impl std::fmt::Display) -> RecordingError {
    RecordingError::Mcap { path: path.to_path_buf(), detail: e.to_string() }
}

impl RecordingWriter {
    /// A recording at `out` (`recording.mcap`; with rotation `recording-0000.mcap`, ...). The
    /// scenario, if given, goes into every file.
    pub fn create(out: &Path, rotate: RotatePolicy, config_toml: Option<String>) -> Result<Self, RecordingError> {
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| RecordingError::Io { path: dir.to_path_buf(), source })?;
        }
        let mut w = RecordingWriter {
            base: out.to_path_buf(),
            rotate,
            config_toml,
            file: None,
            next_index: 0,
            files: Vec::new(),
            totals: FileCounts::default(),
        };
        w.open_next()?;
        Ok(w)
    }

    fn path_of(&self, index: u32) -> PathBuf {
        if self.rotate.max_file_bytes.is_none() {
            return self.base.clone();
        }
        let stem = self.base.file_stem().map_or("recording".into(), |s| s.to_string_lossy().into_owned());
        self.base.with_file_name(format!("{stem}-{index:04}.mcap"))
    }

    fn open_next(&mut self) -> Result<(), RecordingError> {
        let path = self.path_of(self.next_index);
        self.next_index += 1;
        let file = File::create(&path).map_err(|source| RecordingError::Io { path: path.clone(), source })?;
        let written = Arc::new(AtomicU64::new(0));
        let sink = Counted { file: BufWriter::with_capacity(1 << 20, file), position: 0, written: written.clone() };
        let options = mcap::WriteOptions::new()
            .profile("sensorimotor")
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .compression_threads(0);
        let mut mcap = options.create(sink).map_err(|e| mcap_error(&path, e))?;
        if let Some(config) = &self.config_toml {
            let attachment = mcap::Attachment {
                log_time: crate::ipc::wire::now_unix_ns(),
                create_time: crate::ipc::wire::now_unix_ns(),
                name: CONFIG_ATTACHMENT.into(),
                media_type: "application/toml".into(),
                data: std::borrow::Cow::Borrowed(config.as_bytes()),
            };
            mcap.attach(&attachment).map_err(|e| mcap_error(&path, e))?;
        }
        self.files.push(path.clone());
        self.file = Some(OpenFile {
            path,
            mcap,
            written,
            channels: HashMap::new(),
            counts: FileCounts::default(),
            messages: 0,
        });
        Ok(())
    }

    fn close_current(&mut self) -> Result<(), RecordingError> {
        let Some(mut f) = self.file.take() else { return Ok(()) };
        let mut metadata = BTreeMap::new();
        metadata.insert("recorded".to_string(), serde_json::to_string(&f.counts.recorded).unwrap_or_default());
        metadata.insert("missed".to_string(), serde_json::to_string(&f.counts.missed).unwrap_or_default());
        metadata.insert("recovered".to_string(), serde_json::to_string(&f.counts.recovered).unwrap_or_default());
        let record = mcap::records::Metadata { name: COUNTS_METADATA.into(), metadata };
        f.mcap.write_metadata(&record).map_err(|e| mcap_error(&f.path, e))?;
        f.mcap.finish().map_err(|e| mcap_error(&f.path, e))?;
        drop(f.mcap);
        f.counts.bytes = f.written.load(Ordering::Relaxed);
        self.totals.add(&f.counts);
        Ok(())
    }

    fn rotate_if_full(&mut self) -> Result<(), RecordingError> {
        let full = match (&self.file, self.rotate.max_file_bytes) {
            (Some(f), Some(max)) => f.messages > 0 && f.written.load(Ordering::Relaxed) >= max,
            _ => false,
        };
        if full {
            self.close_current()?;
            self.open_next()?;
        }
        Ok(())
    }

    /// Writes one message of `spec`'s raw channel: `data` is the header's bytes then the records'.
    pub fn write_raw(
        &mut self,
        spec: &ServiceSpec,
        log_time: u64,
        envelope: &crate::ipc::wire::Envelope,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        self.rotate_if_full()?;
        let Some(f) = self.file.as_mut() else { return Ok(()) };
        let channel = match f.channels.get(&spec.name) {
            Some(&id) => id,
            None => {
                let (name, schema) = raw_schema(spec);
                let schema_id =
                    f.mcap.add_schema(&name, SCHEMA_ENCODING, &schema).map_err(|e| mcap_error(&f.path, e))?;
                let id = f
                    .mcap
                    .add_channel(schema_id, &spec.name, RAW_ENCODING, &BTreeMap::new())
                    .map_err(|e| mcap_error(&f.path, e))?;
                f.channels.insert(spec.name.clone(), id);
                id
            }
        };
        let header = MessageHeader {
            channel_id: channel,
            sequence: envelope.sequence as u32,
            log_time,
            publish_time: envelope.sent_unix_ns,
        };
        f.mcap.write_to_known_channel(&header, data).map_err(|e| mcap_error(&f.path, e))?;
        *f.counts.recorded.entry(spec.name.clone()).or_default() += 1;
        f.messages += 1;
        Ok(())
    }

    /// Writes one decoded message on the JSON channel `json/<service>`.
    pub fn write_json(
        &mut self,
        service: &str,
        log_time: u64,
        envelope: &crate::ipc::wire::Envelope,
        value: &serde_json::Value,
    ) -> Result<(), RecordingError> {
        let Some(f) = self.file.as_mut() else { return Ok(()) };
        let topic = format!("{JSON_TOPIC_PREFIX}{service}");
        let channel = match f.channels.get(&topic) {
            Some(&id) => id,
            None => {
                let schema = br#"{"type":"object"}"#;
                let schema_id = f.mcap.add_schema(&topic, "jsonschema", schema).map_err(|e| mcap_error(&f.path, e))?;
                let id = f
                    .mcap
                    .add_channel(schema_id, &topic, "json", &BTreeMap::new())
                    .map_err(|e| mcap_error(&f.path, e))?;
                f.channels.insert(topic.clone(), id);
                id
            }
        };
        let header = MessageHeader {
            channel_id: channel,
            sequence: envelope.sequence as u32,
            log_time,
            publish_time: envelope.sent_unix_ns,
        };
        let data = serde_json::to_vec(value).unwrap_or_default();
        f.mcap.write_to_known_channel(&header, &data).map_err(|e| mcap_error(&f.path, e))
    }

    /// Counts `n` messages of `service` that the recorder never saw.
    pub fn count_missed(&mut self, service: &str, n: u64) {
        if let Some(f) = self.file.as_mut() {
            *f.counts.missed.entry(service.to_string()).or_default() += n;
        }
    }

    /// Counts `n` snapshots taken to recover from gaps in `service`.
    pub fn count_recovered(&mut self, service: &str, n: u64) {
        if let Some(f) = self.file.as_mut() {
            *f.counts.recovered.entry(service.to_string()).or_default() += n;
        }
    }

    /// The files so far.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Closes the last file; returns every file and the totals.
    pub fn finish(mut self) -> Result<(Vec<PathBuf>, FileCounts), RecordingError> {
        self.close_current()?;
        Ok((std::mem::take(&mut self.files), std::mem::take(&mut self.totals)))
    }
}
