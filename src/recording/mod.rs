//! Recordings of an agent's traffic as MCAP files: what `sm-record` writes, `sm-replay` plays back
//! and `sm-export` turns into NumPy arrays (`export.rs`).
//!
//! A recording holds, per service of the agent (`ipc::raw::catalogue`):
//!
//! - a **raw channel** whose topic is the service name (`sm/body/samples`), message encoding
//!   [`RAW_ENCODING`]: each message is the wire bytes as they lay in shared memory, the user
//!   header (or single payload) then the records back to back. Its schema (encoding
//!   [`SCHEMA_ENCODING`]) is JSON: the header's and the record's layouts and the whole layout
//!   table, so another program decodes it without this code. The message's `log_time` is when
//!   the recorder took it, `publish_time` the sender's timestamp, `sequence` the envelope's.
//! - for what a person looks at (status, goals, plan results, the map's new kernel sets), a
//!   **JSON channel** `json/<service>`: the decoded message (encoding `json`, schema
//!   `jsonschema`), which Foxglove shows as is.
//!
//! Each file also carries the scenario (`config.toml` attachment) when the recorder was given it,
//! and at its end a metadata record [`COUNTS_METADATA`]: per service, messages recorded and missed
//! (gaps in the senders' sequence numbers) in that file, and per feed the snapshots taken to
//! recover from its gaps. Long recordings rotate by size into
//! numbered files (`recording-0000.mcap`, `recording-0001.mcap`, ...), each complete and
//! readable on its own.

mod export;
mod reader;
mod writer;

pub use export::{export, Exported};
pub use reader::{recording_files, Recorded, Recording};
pub use writer::{FileCounts, RecordingWriter, RotatePolicy};

use std::path::PathBuf;

use crate::ipc::raw::ServiceSpec;
use crate::ipc::wire::layouts;

/// Message encoding of the raw channels.
pub const RAW_ENCODING: &str = "sm-wire";
/// Schema encoding of the raw channels: a JSON layout description.
pub const SCHEMA_ENCODING: &str = "sm-layout+json";
/// Prefix of the JSON channels' topics.
pub const JSON_TOPIC_PREFIX: &str = "json/";
/// Name of the metadata record with a file's counts.
pub const COUNTS_METADATA: &str = "sm-record-counts";
/// Name of the attachment holding the scenario.
pub const CONFIG_ATTACHMENT: &str = "config.toml";

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: MCAP: {detail}")]
    Mcap { path: PathBuf, detail: String },
    #[error("{path}: {detail}")]
    Malformed { path: PathBuf, detail: String },
}

/// The schema of a service's raw channel: its name and its JSON description.
pub fn raw_schema(spec: &ServiceSpec) -> (String, Vec<u8>) {
    let table = layouts();
    let find = |name: &str| table.iter().find(|t| t.type_name == name).cloned();
    let name = match spec.record {
        Some(record) => format!("{}+[{}]", spec.header, record),
        None => spec.header.to_string(),
    };
    let json = serde_json::json!({
        "message": "the header's bytes, then `count` records back to back (count = remaining bytes / record size)",
        "header": find(spec.header),
        "record": spec.record.and_then(find),
        "types": table,
    });
    (name, serde_json::to_vec(&json).unwrap_or_default())
}

/// The header's size of a service's raw messages, and its records' size (0 without records).
pub fn raw_sizes(spec: &ServiceSpec) -> (usize, usize) {
    let table = layouts();
    let size = |name: &str| table.iter().find(|t| t.type_name == name).map_or(0, |t| t.size);
    (size(spec.header), spec.record.map_or(0, size))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::raw::find;
    use crate::ipc::wire::{bytes_of, values_from, Envelope, Kind, SampleHeader, SampleRecord, Status};

    fn sample_message(sequence: u64, contacts: usize) -> (Envelope, Vec<u8>) {
        let envelope = Envelope::new(Kind::Samples, 0xabc, 9, sequence);
        let header = SampleHeader { envelope, fields: 20, contacts: contacts as u64, ..Default::default() };
        let records: Vec<SampleRecord> =
            (0..contacts).map(|i| SampleRecord { index: i as u32, ..SampleRecord::default() }).collect();
        let mut data = bytes_of(std::slice::from_ref(&header)).to_vec();
        data.extend_from_slice(bytes_of(&records));
        (envelope, data)
    }

    #[test]
    fn a_rotated_recording_reads_back_message_for_message_with_its_counts_and_scenario() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("recording.mcap");
        let rotate = RotatePolicy { max_file_bytes: Some(1) };
        let mut w = RecordingWriter::create(&out, rotate, Some("[explore]\nsteps = 5\n".into())).unwrap();
        let samples = find("samples").unwrap();
        let status = find("status/body").unwrap();
        let mut written = Vec::new();
        for (i, contacts) in [3usize, 0, 7].into_iter().enumerate() {
            let (envelope, data) = sample_message(i as u64, contacts);
            w.write_raw(&samples, 100 + i as u64, &envelope, &data).unwrap();
            written.push(data);
        }
        let st = Status::default();
        w.write_raw(&status, 200, &st.envelope, bytes_of(std::slice::from_ref(&st))).unwrap();
        w.count_missed(&samples.name, 2);
        w.count_recovered("sm/map/changes", 1);
        let (files, totals) = w.finish().unwrap();
        // A limit of one byte starts a new file after every message.
        assert_eq!(files.len(), 4);
        assert!(files[0].ends_with("recording-0000.mcap") && files[3].ends_with("recording-0003.mcap"));
        assert_eq!(totals.recorded.get("sm/body/samples"), Some(&3));
        assert_eq!(totals.missed.get("sm/body/samples"), Some(&2));

        let recording = Recording::open(&out).unwrap();
        assert_eq!(recording.files, files);
        let mut read = Vec::new();
        let n = recording
            .for_each(|m| {
                if m.service.short == "samples" {
                    let header: Vec<SampleHeader> = values_from(m.header).unwrap();
                    let records: Vec<SampleRecord> = values_from(m.records).unwrap();
                    assert_eq!(records.len() as u64, header[0].contacts);
                    assert_eq!(m.envelope().sequence, read.len() as u64);
                    let mut data = m.header.to_vec();
                    data.extend_from_slice(m.records);
                    read.push(data);
                }
                true
            })
            .unwrap();
        assert_eq!(n, 4);
        assert_eq!(read, written);
        assert_eq!(recording.counts().unwrap().recorded, totals.recorded);
        assert_eq!(recording.counts().unwrap().missed, totals.missed);
        assert_eq!(recording.counts().unwrap().recovered.get("sm/map/changes"), Some(&1));
        assert_eq!(recording.config_toml().unwrap().as_deref(), Some("[explore]\nsteps = 5\n"));
        assert!(Recording::open(&dir.path().join("other.mcap")).is_err());
    }
}
