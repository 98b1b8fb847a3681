//! The run folder under real operating-system limits: a file the run cannot write (the file
//! size limit `RLIMIT_FSIZE` lowered in the child), an `--out` that cannot be made or written,
//! and a file system with less free space than the run needs. A failed run exits 1 (2 for an
//! unusable `--out`), names what it could not write, and leaves no `metrics.json` and no
//! temporary file.

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use super::{repo, stderr, SMALL};

/// `sm-batch` on the one-tip sphere into `out` with `extra` arguments, its files limited to
/// `fsize` bytes when given.
fn batch(out: &Path, extra: &[&str], fsize: Option<u64>) -> (Output, Duration) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_sm-batch"));
    cmd.args(["--config", &repo("config/sphere-one-finger.toml"), "--out", out.to_str().expect("a UTF-8 path")]);
    cmd.args(extra);
    if let Some(limit) = fsize {
        // SAFETY: between fork and exec only async-signal-safe calls (signal, setrlimit).
        unsafe {
            cmd.pre_exec(move || {
                // Past the limit a write fails with EFBIG instead of the signal killing the child.
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                let rlimit = libc::rlimit { rlim_cur: limit as libc::rlim_t, rlim_max: limit as libc::rlim_t };
                if libc::setrlimit(libc::RLIMIT_FSIZE, &rlimit) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    let started = Instant::now();
    let output = cmd.output().expect("sm-batch runs");
    (output, started.elapsed())
}

/// The names in `dir` that are temporary files of a write or of the probe.
fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .expect("the run folder is listed")
        .map(|e| e.expect("an entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp") || n.contains(".partial") || n.starts_with(".sm-probe"))
        .collect()
}

#[test]
fn a_file_the_run_cannot_write_fails_it_and_the_folder_never_looks_complete() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let out = dir.path().join("run");
    // A folder an earlier, complete run left: its metrics.json must not survive a failed run.
    std::fs::create_dir_all(&out).expect("made");
    std::fs::write(out.join("metrics.json"), "{}\n").expect("written");
    let limit = 48 << 10;
    let (o, _) = batch(&out, SMALL, Some(limit));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!out.join("metrics.json").exists(), "a failed run left metrics.json: {err}");
    assert_eq!(leftovers(&out), Vec::<String>::new(), "{err}");
    // The message names the file that could not be written, in the run folder.
    let named = ["kernel_sets.csv", "plan.csv", "growth.csv", "growth.png", "representation.png", "plan.png"]
        .iter()
        .find(|f| err.contains(&out.join(f).display().to_string()));
    assert!(named.is_some(), "no file of the run folder named: {err}");
    assert!(err.contains("too large") || err.contains("File too large"), "not the file size limit: {err}");
    // What was written is whole: no file is larger than the limit allowed.
    for e in std::fs::read_dir(&out).expect("listed") {
        let e = e.expect("an entry");
        assert!(e.metadata().expect("metadata").len() < limit, "{:?}", e.file_name());
    }
    // The same run without the limit completes the folder.
    let (o, _) = batch(&out, SMALL, None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("metrics.json").exists() && leftovers(&out).is_empty());
}

#[test]
fn an_out_that_cannot_be_written_fails_before_the_work() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    // A file where a folder of the path should be: refused for any user, root included.
    let file = dir.path().join("a-file");
    std::fs::write(&file, "x").expect("written");
    let out = file.join("run");
    // The full reference scenario (10^8 samples, seconds of work): refused before any of it.
    let (o, took) = batch(&out, &["--quiet"], None);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(&out.display().to_string()) && err.contains("cannot write the run folder"), "{err}");
    assert!(took < Duration::from_secs(3), "refused after {took:?}: after the work");
    // sm-collect refuses it the same way, before joining any agent.
    let o = Command::new(env!("CARGO_BIN_EXE_sm-collect"))
        .args(["--config", &repo("config/sphere-one-finger.toml"), "--out", out.to_str().expect("UTF-8")])
        .args(["--agent", "t-unwritable-out", "--quiet"])
        .output()
        .expect("sm-collect runs");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains(&out.display().to_string()), "{}", stderr(&o));

    // A read-only folder (mode 0555). Root ignores permission bits, so as root the folder is
    // writable and only the case above is asserted.
    let read_only = dir.path().join("read-only");
    std::fs::create_dir(&read_only).expect("made");
    std::fs::set_permissions(&read_only, std::os::unix::fs::PermissionsExt::from_mode(0o555)).expect("chmod");
    let out = read_only.join("run");
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        let (o, took) = batch(&out, &["--quiet"], None);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(&out.display().to_string()) && err.contains("ermission denied"), "{err}");
        assert!(took < Duration::from_secs(3), "refused after {took:?}: after the work");
    }
    std::fs::set_permissions(&read_only, std::os::unix::fs::PermissionsExt::from_mode(0o755)).expect("chmod");
}

#[test]
fn too_little_free_space_fails_before_the_work_naming_the_space_available_and_needed() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let out = dir.path().join("run");
    // An online map of 10^6 kernel sets: its snapshot alone (rho, 8 bytes a pair) is 8 TB.
    let (o, took) = batch(&out, &["--mapper", "online", "--set", "map.targets=1000000", "--quiet"], None);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains(&out.display().to_string()) && err.contains("too little free space"), "{err}");
    assert!(err.contains("available") && err.contains("needed"), "{err}");
    assert!(took < Duration::from_secs(3), "refused after {took:?}: after the work");
    assert!(std::fs::read_dir(&out).expect("the folder was made").next().is_none(), "nothing is written");
}
