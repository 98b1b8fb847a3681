//! Before a run's work starts: the run folder is made, a probe file written, synced and removed
//! (an unwritable `--out` is found at once), a `metrics.json` left by an earlier run removed (the
//! folder is complete only once this run writes its own), and the free space of the folder's file
//! system checked against [`estimate_bytes`], a conservative estimate of what the run will write.
//! On a failed write, [`abandon`] removes `metrics.json` again.

use std::io::Write;
use std::path::Path;

use crate::config::Config;

use super::ReportError;

/// The three PNG figures (representation, plan, growth): 1.5 MB at the one-tip reference, written
/// one at a time beside its temporary name; budgeted at five times that.
pub const FIGURES_BYTES: u64 = 8 << 20;
/// `config.toml`, `metrics.json`, `growth.csv` (under 4 kB at the reference).
pub const SMALL_FILES_BYTES: u64 = 64 << 10;
/// A CSV cell, budgeted (about 9 bytes measured).
pub const CELL_BYTES: u64 = 16;
/// The contacts assumed for an uncapped online map's snapshot, as a fraction of the samples (the
/// one-tip reference touches on 0.71% of its samples and keeps 0.30% as members).
pub const CONTACT_FRACTION: f64 = 0.02;

/// The name of the marker that a run folder is complete, written last.
pub const COMPLETE_MARKER: &str = "metrics.json";

/// What a run of `config` writes into its run folder, bytes, rounded up: the tables from the map
/// size N (`kernel_sets.csv`: N rows; `plan.csv`: at most N · (I + 1) commands), the figures and
/// small files, and with `snapshot` (`sm-batch --mapper online`) twice the map snapshot (the new
/// one is written beside the one it replaces).
pub fn estimate_bytes(config: &Config, snapshot: bool) -> u64 {
    let n = config.map.targets as u64;
    let s = config.fields() as u64;
    let tips = config.fingertips.count() as u64;
    let kernel_sets = n * (2 + s + 3 * tips + config.embed.dim as u64) * CELL_BYTES;
    let plan = n * (config.plan.interpolation as u64 + 1) * (2 + 6 + 1 + 3 * tips) * CELL_BYTES;
    let mut total = kernel_sets + plan + FIGURES_BYTES + SMALL_FILES_BYTES;
    if snapshot {
        total += 2 * snapshot_bytes(config);
    }
    total
}

/// A map snapshot of `config` (`map::online::snapshot`): the calibration buffer, the targets, rho
/// and the closest pairs (N² · 8 bytes) and 28 bytes a member (its motor configuration and net
/// radius); members at most N · `member_cap` or N · `net_members`, else [`CONTACT_FRACTION`] of the
/// samples.
pub fn snapshot_bytes(config: &Config) -> u64 {
    let n = config.map.targets as u64;
    let s = config.fields() as u64;
    let samples_bound = (config.explore.samples() as f64 * CONTACT_FRACTION).ceil() as u64;
    let members = match config.map.member_cap.or(config.map.net_members) {
        Some(cap) => (cap as u64).saturating_mul(n).min(samples_bound.max(cap as u64)),
        None => samples_bound,
    };
    let calibration = config.map.calibration_contacts as u64 * (24 + 4 * s + 8);
    4096 + calibration + n * (4 * s + 24 + 16) + n * n * 8 + members.saturating_mul(28)
}

/// Makes the run folder `dir`, writes and removes a probe file in it, removes a `metrics.json`
/// an earlier run left, and checks that `needed` bytes are free there.
pub fn prepare(dir: &Path, needed: u64) -> Result<(), ReportError> {
    let unwritable = |source| ReportError::Unwritable { path: dir.to_path_buf(), source };
    std::fs::create_dir_all(dir).map_err(unwritable)?;
    let probe = dir.join(format!(".sm-probe-{}", std::process::id()));
    let written = std::fs::File::create(&probe)
        .and_then(|mut f| f.write_all(b"sensorimotor: can this folder be written?\n").and_then(|()| f.sync_all()));
    let removed = std::fs::remove_file(&probe);
    match written.and(removed) {
        Ok(()) => {}
        Err(e) if is_space(&e) => return Err(ReportError::Io { path: probe, source: e }),
        Err(e) => return Err(unwritable(e)),
    }
    abandon(dir)?;
    let available = available_bytes(dir).map_err(|source| ReportError::Io { path: dir.to_path_buf(), source })?;
    enough_space(dir, available, needed)
}

/// Removes `dir/metrics.json`, so that a folder whose writing failed never looks complete.
pub fn abandon(dir: &Path) -> Result<(), ReportError> {
    let marker = dir.join(COMPLETE_MARKER);
    match std::fs::remove_file(&marker) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(ReportError::Io { path: marker, source: e }),
        _ => Ok(()),
    }
}

/// Refuses a run whose estimate does not fit the space available.
pub fn enough_space(dir: &Path, available: u64, needed: u64) -> Result<(), ReportError> {
    if available < needed {
        return Err(ReportError::NoSpace { path: dir.to_path_buf(), available, needed });
    }
    Ok(())
}

/// The bytes an unprivileged process may still write on `dir`'s file system (`statvfs`).
pub fn available_bytes(dir: &Path) -> std::io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let path = std::ffi::CString::new(dir.as_os_str().as_bytes())
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidInput, "a NUL byte in the path"))?;
    // SAFETY: `path` is a NUL-terminated string that outlives the call and `stat` is a plain
    // struct statvfs fills; zeroed is a valid value of it.
    let mut stat: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(path.as_ptr(), &mut stat) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok((stat.f_bavail as u64).saturating_mul(stat.f_frsize as u64))
}

fn is_space(e: &std::io::Error) -> bool {
    use std::io::ErrorKind::*;
    matches!(e.kind(), StorageFull | QuotaExceeded | FileTooLarge)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(sets: &[&str]) -> Config {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Config::from_toml_str(include_str!("../../config/sphere-one-finger.toml"), Path::new("s.toml"), &sets)
            .expect("a valid scenario")
    }

    #[test]
    fn the_estimate_covers_the_measured_reference_run_folders() {
        // `du -b` of `sm-batch` run folders of the one-tip reference at 10^8 samples: 1.86 MB
        // (batch), 17.2 MB (online with every member kept, of which map.snapshot 15.4 MB).
        let c = config(&["map.net_members=0"]);
        assert!(estimate_bytes(&c, false) >= 1_865_000);
        assert!(estimate_bytes(&c, false) < 16 << 20, "{}", estimate_bytes(&c, false));
        assert!(estimate_bytes(&c, true) >= 17_200_000 + 15_434_000);
        assert!(estimate_bytes(&c, true) < 256 << 20, "{}", estimate_bytes(&c, true));
        assert!(snapshot_bytes(&c) >= 15_434_000);
    }

    #[test]
    fn the_estimate_grows_with_the_map_and_a_cap_bounds_the_snapshot() {
        let small = estimate_bytes(&config(&["map.targets=100"]), false);
        let large = estimate_bytes(&config(&["map.targets=10000"]), false);
        assert!(large > small + 9_900 * 28 * CELL_BYTES, "{small} {large}");
        // rho at N = 10^4 is 8 · 10^8 bytes: the snapshot is at least that.
        assert!(snapshot_bytes(&config(&["map.targets=10000"])) > 800_000_000);
        let capped = snapshot_bytes(&config(&["map.member_cap=64", "map.net_members=0"]));
        assert!(capped < snapshot_bytes(&config(&["map.net_members=0"])), "{capped}");
        assert!(capped >= 64 * 1000 * 28);
    }

    #[test]
    fn too_little_space_is_refused_naming_the_folder_and_both_figures() {
        let dir = Path::new("/runs/r");
        assert!(enough_space(dir, 10 << 20, 10 << 20).is_ok());
        let e = enough_space(dir, (10 << 20) - 1, 10 << 20).expect_err("refused").to_string();
        assert!(e.contains("/runs/r") && e.contains("10485759") && e.contains("10485760"), "{e}");
    }

    #[test]
    fn prepare_probes_the_folder_and_removes_an_old_marker() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let out = dir.path().join("a/b");
        prepare(&out, 1).expect("a writable folder");
        std::fs::write(out.join(COMPLETE_MARKER), "{}").expect("written");
        prepare(&out, 1).expect("a writable folder");
        assert_eq!(std::fs::read_dir(&out).expect("listed").count(), 0, "neither probe nor old marker left");
        let e = prepare(&out, u64::MAX).expect_err("no file system has that much").to_string();
        assert!(e.contains(&out.display().to_string()), "{e}");
        // A file where the folder should be.
        let file = dir.path().join("f");
        std::fs::write(&file, "x").expect("written");
        let e = prepare(&file.join("run"), 1).expect_err("not a folder");
        assert!(e.is_usage() && e.to_string().contains(&file.display().to_string()), "{e}");
    }
}
