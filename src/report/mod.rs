//! The run folder (docs/design.md#the-run-folder): `config.toml`, `metrics.json`, `kernel_sets.csv`, `plan.csv`,
//! `growth.csv` and the PNG figures. Files are written to a temporary name and renamed, so a
//! reader never sees half a file; `metrics.json` is written last and marks a complete folder
//! ([`preflight`]: the checks before a run, and the marker removed after a failed write).

pub mod figures;
pub mod preflight;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Figure(#[from] figures::FigureError),
    #[error("{path}: cannot encode: {message}")]
    Encode { path: PathBuf, message: String },
    /// The run folder cannot be made or written (`--out`: the user's to fix).
    #[error("{path}: cannot write the run folder there: {source}")]
    Unwritable { path: PathBuf, source: std::io::Error },
    /// The run folder's file system has less free space than the run is estimated to write.
    #[error("{path}: too little free space for the run folder: {available} bytes ({:.1} MiB) available, about {needed} bytes ({:.1} MiB) needed", *.available as f64 / 1048576.0, *.needed as f64 / 1048576.0)]
    NoSpace { path: PathBuf, available: u64, needed: u64 },
}

impl ReportError {
    /// A run folder that cannot be written where `--out` says is bad usage (exit status 2); a
    /// full disk or a failed write is not.
    pub fn is_usage(&self) -> bool {
        matches!(self, ReportError::Unwritable { .. })
    }
}

/// `kernel_size` of metrics.json.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct SizeSummary {
    pub min: usize,
    pub median: usize,
    pub max: usize,
}

impl SizeSummary {
    pub fn of(sizes: &[usize]) -> SizeSummary {
        if sizes.is_empty() {
            return SizeSummary::default();
        }
        let mut s = sizes.to_vec();
        s.sort_unstable();
        SizeSummary { min: s[0], median: s[s.len() / 2], max: s[s.len() - 1] }
    }
}

/// The quality of one embedding against the truth.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct EmbeddingQuality {
    pub trustworthiness: f64,
    pub continuity: f64,
    /// Horn/Umeyama residual RMS divided by d_body (NaN when the dimensions differ).
    pub residual_rms_over_size: f64,
    pub mirrored: bool,
}

/// `embedding` of metrics.json: the better of MDS and CCA, and both.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct EmbeddingMetrics {
    pub dim: usize,
    /// "mds", "cca" (of rho~'s MDS coordinates) or "cca-rho~" (of rho~ itself): which one is
    /// reported at the top level (the best by trustworthiness + continuity).
    pub method: String,
    pub trustworthiness: f64,
    pub continuity: f64,
    pub residual_rms_over_size: f64,
    pub mds: EmbeddingQuality,
    pub cca: EmbeddingQuality,
    pub cca_rho_tilde: EmbeddingQuality,
}

/// `plan` of metrics.json.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct PlanMetrics {
    pub variant: String,
    pub start_kernel: usize,
    pub goal_kernel: usize,
    pub neighbors: usize,
    /// Executed commands (closed loop: the moves back after a lost contact included).
    pub steps: usize,
    /// Commands of the plan as first made (before any replanning).
    pub planned_steps: usize,
    /// Kernel sets on the route, start and goal included.
    pub kernel_path_length: usize,
    /// Sum of rho along the route.
    pub kernel_path_rho: f64,
    pub contact_fraction: f64,
    /// Executed commands whose sensation showed no contact (`steps` × (1 − `contact_fraction`)):
    /// unlike the fraction, moves back after a loss (felt in contact) do not dilute it.
    pub commands_out_of_contact: usize,
    pub max_step_mm: f64,
    pub max_motor_jump: f64,
    pub final_sensation_distance: f64,
    pub reached: bool,
    /// Contact losses recovered from during execution (a move back and a replanned route each;
    /// 0 when executed open loop).
    pub recoveries: usize,
    /// Commands of those moves back (counted in `steps`).
    pub retreat_commands: usize,
    /// Practice moves before this one (`plan.practice_moves`), the commands they sent, how many
    /// of those found no contact, and the member graph's hops they left known to keep contact /
    /// to lose it.
    pub practice_moves: usize,
    pub practice_commands: usize,
    pub practice_out_of_contact: usize,
    pub practice_hops_felt: usize,
    pub practice_hops_lost: usize,
}

/// metrics.json.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Metrics {
    pub name: String,
    pub mapper: String,
    pub samples: u64,
    pub contacts: usize,
    pub kernel_sets: usize,
    pub delta: f64,
    /// How δ was fixed: "config" or "auto: ...".
    pub delta_rule: String,
    pub members: usize,
    /// Members that entered rho (see map.rho_members).
    pub rho_members: usize,
    pub kernel_size: SizeSummary,
    pub embedding: EmbeddingMetrics,
    /// Correlation dimension of rho~ (the agent's own metric) between the 1% and 10% quantiles
    /// of its pair distances.
    pub intrinsic_dimension: f64,
    /// The same on the true contact positions of the targets, for comparison.
    pub intrinsic_dimension_truth: f64,
    pub timings_s: BTreeMap<String, f64>,
    pub samples_per_second: f64,
    pub threads: usize,
    pub peak_memory_mib: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan: Option<PlanMetrics>,
    /// Extra sections (online mapper statistics, per-process counters, ...).
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// Writes `bytes` to `path` atomically (temporary file `NAME.EXT.tmp` in the same folder, synced,
/// then renamed); on failure the temporary file is removed and the error names `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    let io = |source| ReportError::Io { path: path.to_path_buf(), source };
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("")));
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|()| f.sync_all()))
        .and_then(|()| std::fs::rename(&tmp, path));
    written.map_err(|e| {
        // Nothing half-written is left behind.
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })
}

pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ReportError> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| ReportError::Encode { path: path.to_path_buf(), message: e.to_string() })?;
    write_atomic(path, (text + "\n").as_bytes())
}

/// A CSV table built row by row (numbers only, so no quoting is needed).
#[derive(Debug, Clone, Default)]
pub struct Csv {
    text: String,
}

impl Csv {
    pub fn new(header: &[String]) -> Csv {
        Csv { text: header.join(",") + "\n" }
    }

    pub fn row(&mut self, cells: &[String]) {
        self.text.push_str(&cells.join(","));
        self.text.push('\n');
    }

    pub fn write(&self, path: &Path) -> Result<(), ReportError> {
        write_atomic(path, self.text.as_bytes())
    }
}

/// Formats a number for CSV: integers plainly, others with enough digits to round-trip to f32.
pub fn num(v: f64) -> String {
    if v.is_finite() && v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{}", v as i64)
    } else if v.is_finite() {
        format!("{v:.6}")
    } else {
        "nan".into()
    }
}

/// Header names `prefix1..prefixN`.
pub fn numbered(prefix: &str, n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("{prefix}{i}")).collect()
}

/// The peak resident memory of this process so far, MiB (Linux; 0 elsewhere).
pub fn peak_memory_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse::<f64>().ok()))
        })
        .map_or(0.0, |kib| kib / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_numbers() {
        assert_eq!(SizeSummary::of(&[5, 1, 9, 3]), SizeSummary { min: 1, median: 5, max: 9 });
        assert_eq!(SizeSummary::of(&[]), SizeSummary::default());
        assert_eq!(num(3.0), "3");
        assert_eq!(num(0.25), "0.250000");
        assert_eq!(num(f64::NAN), "nan");
    }

    #[test]
    fn atomic_write_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.json");
        write_json(&path, &Metrics::default()).unwrap();
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1);
        let back: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert!(back.get("kernel_size").is_some() && back.get("timings_s").is_some());
    }
}
