//! A recording or a run folder as NumPy arrays (`.npy`, one file per array) for offline analysis:
//!
//! | file | dtype, shape | what |
//! |---|---|---|
//! | `motor.npy` | float32 (contacts, 6) | each contact's motor configuration, rad |
//! | `sensation.npy` | float32 (contacts, S) | its sensation (S receptive fields) |
//! | `walk.npy`, `step.npy` | uint64 (contacts,) | which walk, which step of it (a planned move: walk and step of its batch) |
//! | `origin.npy` | uint32 (contacts,) | 1 babbling, 2 a planned move |
//! | `truth_tip_mm.npy` | float64 (contacts, tips, 3) | the fingertips' true positions, mm (NaN where the recording has none) |
//! | `map_size.npy` | uint64 (N,) | from `kernel_sets.csv`: each kernel set's members |
//! | `map_target_sensation.npy` | float64 (N, S) | its target sensation |
//! | `map_target_mm.npy` | float64 (N, 3) | its target's true fingertip position |
//! | `map_embedding.npy` | float64 (N, dim) | the reported embedding |
//!
//! Contacts come in the order the body sent them. A run folder gives the map arrays, and the
//! contact arrays too when it holds a recording.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use npyz::WriterBuilder;

use super::*;
use crate::ipc::wire::{values_from, SampleHeader, SampleRecord, TruthHeader, TruthRecord};

/// One array written: its file and shape.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exported {
    pub file: PathBuf,
    pub shape: Vec<u64>,
}

fn write<T: npyz::AutoSerialize + Clone>(
    out: &Path,
    name: &str,
    shape: &[u64],
    values: &[T],
    done: &mut Vec<Exported>,
) -> Result<(), RecordingError> {
    let file = out.join(name);
    let io = |source| RecordingError::Io { path: file.clone(), source };
    let sink = std::io::BufWriter::new(std::fs::File::create(&file).map_err(io)?);
    let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(sink).begin_nd().map_err(io)?;
    w.extend(values.iter().cloned()).map_err(io)?;
    w.finish().map_err(io)?;
    done.push(Exported { file, shape: shape.to_vec() });
    Ok(())
}

#[derive(Default)]
struct Contacts {
    motor: Vec<f32>,
    sensation: Vec<f32>,
    walk: Vec<u64>,
    step: Vec<u64>,
    origin: Vec<u32>,
    /// (command sequence, command index) of each contact, to find its truth.
    key: Vec<(u64, u32)>,
    fields: usize,
}

fn contact_arrays(recording: &Recording, out: &Path, done: &mut Vec<Exported>) -> Result<(), RecordingError> {
    let mut c = Contacts::default();
    let mut truth: HashMap<(u64, u32), [[f64; 3]; 2]> = HashMap::new();
    let mut tips = 1usize;
    let mut bad = None;
    recording.for_each(|m| {
        match m.service.short.as_str() {
            "samples" => {
                let (Some(h), Some(records)) =
                    (values_from::<SampleHeader>(m.header), values_from::<SampleRecord>(m.records))
                else {
                    return true;
                };
                let h = h[0];
                let fields = (h.fields as usize).min(crate::config::MAX_FIELDS);
                if c.fields == 0 {
                    c.fields = fields;
                } else if c.fields != fields {
                    bad = Some(format!("sample batches of {} and of {fields} fields", c.fields));
                    return false;
                }
                for r in &records {
                    c.motor.extend_from_slice(&r.motor);
                    c.sensation.extend_from_slice(&r.sensation[..fields]);
                    c.walk.push(h.walk);
                    c.step.push(h.first_step + r.index as u64);
                    c.origin.push(h.origin);
                    c.key.push((h.command_sequence, r.index));
                }
            }
            "truth" => {
                if let (Some(h), Some(records)) =
                    (values_from::<TruthHeader>(m.header), values_from::<TruthRecord>(m.records))
                {
                    tips = tips.max((h[0].tips as usize).clamp(1, 2));
                    for r in records {
                        truth.insert((h[0].command_sequence, r.index), r.tip_mm);
                    }
                }
            }
            _ => {}
        }
        true
    })?;
    if let Some(detail) = bad {
        return Err(RecordingError::Malformed { path: recording.files[0].clone(), detail });
    }
    let n = c.walk.len() as u64;
    write(out, "motor.npy", &[n, crate::motor::JOINTS as u64], &c.motor, done)?;
    write(out, "sensation.npy", &[n, c.fields as u64], &c.sensation, done)?;
    write(out, "walk.npy", &[n], &c.walk, done)?;
    write(out, "step.npy", &[n], &c.step, done)?;
    write(out, "origin.npy", &[n], &c.origin, done)?;
    let mut tip_mm = Vec::with_capacity(c.key.len() * tips * 3);
    for key in &c.key {
        let t = truth.get(key).copied().unwrap_or([[f64::NAN; 3]; 2]);
        for tip in t.iter().take(tips) {
            tip_mm.extend_from_slice(tip);
        }
    }
    write(out, "truth_tip_mm.npy", &[n, tips as u64, 3], &tip_mm, done)
}

fn map_arrays(csv: &Path, out: &Path, done: &mut Vec<Exported>) -> Result<(), RecordingError> {
    let text = std::fs::read_to_string(csv).map_err(|source| RecordingError::Io { path: csv.to_path_buf(), source })?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let column = |pred: &dyn Fn(&str) -> bool| {
        header.iter().enumerate().filter(|(_, h)| pred(h)).map(|(i, _)| i).collect::<Vec<_>>()
    };
    let numbered = |prefix: char| {
        move |h: &str| h.strip_prefix(prefix).is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    };
    let groups = [
        ("map_target_sensation.npy", column(&numbered('s'))),
        ("map_target_mm.npy", column(&|h: &str| h == "x" || h == "y" || h == "z")),
        ("map_embedding.npy", column(&numbered('e'))),
    ];
    let size = column(&|h: &str| h == "size");
    let rows: Vec<Vec<&str>> = lines.filter(|l| !l.is_empty()).map(|l| l.split(',').collect()).collect();
    let malformed = |detail: String| RecordingError::Malformed { path: csv.to_path_buf(), detail };
    let number = |row: &[&str], i: usize| -> Result<f64, RecordingError> {
        row.get(i)
            .and_then(|v| v.trim().parse::<f64>().ok())
            .ok_or_else(|| malformed(format!("column {} of a row is not a number", header[i])))
    };
    let n = rows.len() as u64;
    if let Some(&i) = size.first() {
        let sizes = rows.iter().map(|r| number(r, i).map(|v| v as u64)).collect::<Result<Vec<_>, _>>()?;
        write(out, "map_size.npy", &[n], &sizes, done)?;
    }
    for (name, cols) in groups {
        if cols.is_empty() {
            continue;
        }
        let mut values = Vec::with_capacity(rows.len() * cols.len());
        for r in &rows {
            for &i in &cols {
                values.push(number(r, i)?);
            }
        }
        write(out, name, &[n, cols.len() as u64], &values, done)?;
    }
    Ok(())
}

/// Exports `from` (a recording, or a run folder) into `out`; returns the arrays written.
pub fn export(from: &Path, out: &Path) -> Result<Vec<Exported>, RecordingError> {
    std::fs::create_dir_all(out).map_err(|source| RecordingError::Io { path: out.to_path_buf(), source })?;
    let mut done = Vec::new();
    let recording = if from.is_dir() { Recording::open(from).ok() } else { Some(Recording::open(from)?) };
    if let Some(r) = &recording {
        contact_arrays(r, out, &mut done)?;
    }
    let csv = from.join("kernel_sets.csv");
    if from.is_dir() && csv.is_file() {
        map_arrays(&csv, out, &mut done)?;
    }
    if done.is_empty() {
        let detail = "neither a recording nor a run folder (no recording, no kernel_sets.csv)".to_string();
        return Err(RecordingError::Malformed { path: from.to_path_buf(), detail });
    }
    Ok(done)
}
