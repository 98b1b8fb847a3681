//! Recording and replay with real processes: `scripts/run.sh --record` writes a rotated MCAP
//! recording beside the run folder, `sm-replay` plays it into a fresh mapper and collector, and
//! the map comes out byte for byte the same; another mapper setting runs on the same experience;
//! `sm-export` and `sm-replay` answer bad input with exit 2 and name what is wrong.

mod util;

use std::path::Path;
use std::process::{Command, Output};

use sensorimotor::recording::Recording;
use util::*;

fn run_recorded(out: &Path, agent: &str) {
    let mut cmd = Command::new(repo("scripts/run.sh"));
    cmd.arg(repo("config/sphere-one-finger.toml")).arg("--out").arg(out);
    cmd.args(["--agent", agent, "--no-build", "--quiet", "--rotate-mb", "0.3"]);
    for s in SMALL {
        cmd.args(["--set", s]);
    }
    let o = cmd.output().expect("run.sh");
    assert!(o.status.success(), "run.sh: {}", String::from_utf8_lossy(&o.stderr));
}

fn replay(recording: &Path, out: &Path, agent: &str, extra: &[&str]) -> Output {
    Command::new(bin("sm-replay"))
        .arg("--recording")
        .arg(recording)
        .arg("--out")
        .arg(out)
        .args(["--agent", agent, "--quiet", "--iceoryx-config"])
        .arg(repo("config/iceoryx2.toml"))
        .args(extra)
        .output()
        .expect("sm-replay")
}

fn bytes(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn a_replayed_recording_builds_the_same_map_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let original = dir.path().join("original");
    let agent = agent_name("recorded-run");
    run_recorded(&original, &agent);
    assert_nothing_left(&agent);

    // Rotated files, each complete: the counts they end with add up to the body's batches.
    let recording = Recording::open(&original.join("recording.mcap")).expect("the recording");
    assert!(recording.files.len() >= 2, "{:?}", recording.files);
    let counts = recording.counts().expect("counts");
    let m = metrics(&original);
    let body_batches = m["processes"]["body"]["sample_batches"].as_u64().unwrap();
    assert_eq!(counts.recorded["sm/body/samples"], body_batches);
    assert_eq!(counts.recorded["sm/body/truth"], body_batches);
    assert_eq!(counts.missed.get("sm/body/samples").copied().unwrap_or(0), 0);
    let mut contacts = 0;
    recording
        .for_each(|r| {
            if r.service.short == "samples" {
                contacts += r.records.len() / std::mem::size_of::<sensorimotor::ipc::wire::SampleRecord>();
            }
            true
        })
        .expect("every file reads");
    assert_eq!(contacts as u64, m["processes"]["body"]["contacts"].as_u64().unwrap());

    let replayed = dir.path().join("replayed");
    let agent = agent_name("replay");
    let o = replay(&original, &replayed, &agent, &[]);
    assert!(o.status.success(), "sm-replay: {}", String::from_utf8_lossy(&o.stderr));
    assert_nothing_left(&agent);
    for file in ["kernel_sets.csv", "growth.csv", "agent/mapper.snapshot"] {
        assert!(bytes(&original.join(file)) == bytes(&replayed.join(file)), "{file} differs");
    }

    // Another mapper setting on exactly the same experience.
    let other = dir.path().join("other");
    let o = replay(&original, &other, &agent, &["--set", "map.targets=60"]);
    assert!(o.status.success(), "sm-replay --set: {}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains(&format!("{contacts} contacts")), "{text}");
    assert_eq!(metrics(&other)["kernel_sets"].as_u64(), Some(60));
    assert_ne!(bytes(&original.join("kernel_sets.csv")), bytes(&other.join("kernel_sets.csv")));
}

#[test]
fn replay_and_export_refuse_bad_input_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let agent = agent_name("replay-bad");
    let missing = replay(&dir.path().join("nothing.mcap"), &dir.path().join("a"), &agent, &[]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nothing.mcap"));

    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"not an mcap file at all").unwrap();
    let o = replay(&garbage, &dir.path().join("b"), &agent, &[]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("garbage.mcap") && err.contains("MCAP"), "{err}");

    let o = replay(&garbage, &dir.path().join("c"), &agent, &["--set", "explore.steps=10"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("explore.steps"));
    assert_nothing_left(&agent);

    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = Command::new(bin("sm-export"))
        .arg("--from")
        .arg(&empty)
        .arg("--out")
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("neither a recording nor a run folder"));
    let o = Command::new(bin("sm-export"))
        .arg("--from")
        .arg(&garbage)
        .arg("--out")
        .arg(dir.path().join("y"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
}
