//! The soak under faults, as a user runs it (`scripts/soak.sh`): a short exploration with the
//! mapper killed twice, the planner and the body once, a snapshot damaged, a tap stopped and a
//! stranger flooding the stream; every check passes, and the final map is the one `sm-batch`'s
//! online mapper builds from the same exploration without a fault.

mod util;

use std::process::{Command, Stdio};

use util::*;

/// 5·10^7 samples: long enough for six faults, a few seconds of babbling.
const SOAKED: &[&str] = &["explore.walks=50", "explore.steps=1000000", "map.targets=200"];

#[test]
fn a_soak_under_faults_passes_its_checks_and_ends_with_the_uninterrupted_map() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("soak");
    let agent = agent_name("soak");
    let mut cmd = Command::new(repo("scripts/soak.sh"));
    cmd.arg("--config").arg(repo("config/sphere-one-finger.toml"));
    for s in SOAKED {
        cmd.args(["--set", s]);
    }
    cmd.arg("--out").arg(&out).args([
        "--faults",
        "kill:mapper*2,kill:planner,kill:body,corrupt:snapshot,stop:tap,hostile",
        "--seed",
        "3",
        "--quality-s",
        "3",
        "--snapshot-every",
        "0.25",
        "--agent",
        &agent,
        "--no-build",
    ]);
    let o = cmd.env("SM_BIN_DIR", bin("sm-body").parent().unwrap()).stdin(Stdio::null()).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("soak.json")).unwrap()).unwrap();
    assert_eq!(s["passed"], true, "{stdout}");
    assert_eq!(s["faults"].as_array().map(Vec::len), Some(6), "{stdout}");
    assert_eq!(s["ledger"]["balanced"], true, "{}", s["ledger"]);
    assert_eq!(s["ledger"]["lost"], 0, "{}", s["ledger"]);
    // Restarts seen: the mapper twice plus the damaged snapshot's kill, the body, the planner.
    assert_eq!(
        (s["restarts"]["mapper"].as_u64(), s["restarts"]["body"].as_u64()),
        (Some(3), Some(1)),
        "{}",
        s["restarts"]
    );
    let damaged = s["checks"].as_array().unwrap().iter().find(|c| c["name"] == "damaged snapshot");
    assert!(damaged.is_some_and(|c| c["passed"] == true), "{stdout}");
    // The stranger's batches were all refused as foreign (none entered the map: the map below).
    assert!(s["foreign_refused"].as_u64().is_some_and(|n| n > 100), "{s}");
    for f in ["soak.csv", "quality.csv", "faults.csv", "summary.txt", "memory.png", "quality.png", "agent/launcher.txt"]
    {
        assert!(out.join(f).metadata().is_ok_and(|m| m.len() > 0), "{f} missing");
    }
    let rows = std::fs::read_to_string(out.join("soak.csv")).unwrap();
    assert!(rows.lines().next().unwrap().contains("mapper_rss_mib") && rows.lines().count() >= 3, "{rows}");
    let sets: Vec<&str> = SOAKED.to_vec();
    let batch = batch_reference(dir.path(), &sets);
    assert_eq!(map_columns(&out), map_columns(&batch));
    assert_nothing_left(&agent);
}
