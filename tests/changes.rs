//! A world that changes while the agent learns: the scenario's scheduled changes in the process
//! set (the same map and the same truth as `sm-batch`), and `sm-body change` on a running body
//! (taken, refused by the tool, refused by the body). Each test under its own iceoryx2 prefix.

mod util;

use std::process::Command;
use std::time::Duration;

use sensorimotor::ipc::service::Role;
use util::*;

/// The small scenario with the tool lengthened inside walk 2 (a change inside a command batch).
const CHANGED: &[&str] = &[
    "explore.walks=4",
    "explore.steps=50000",
    "map.targets=200",
    "changes=[{at_samples = 120_001, set = { \"arm.tool\" = 50.0 }}]",
];

/// kernel_sets.csv's truth columns (x, y, z of each set's target).
fn truth_columns(run: &std::path::Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("kernel_sets.csv")).expect("kernel_sets.csv");
    let header: Vec<&str> = text.lines().next().unwrap_or("").split(',').collect();
    let keep: Vec<usize> = ["x", "y", "z"].iter().filter_map(|c| header.iter().position(|h| h == c)).collect();
    assert_eq!(keep.len(), 3, "{header:?}");
    text.lines()
        .skip(1)
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

/// The process set meets the scheduled change where sm-batch does: the same map, and the truth of
/// the end is the lengthened tool's in both.
#[test]
fn a_scheduled_change_gives_the_process_set_the_map_and_truth_of_sm_batch() {
    let agent = agent_name("scheduled-change");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = run_script(&agent, &out, CHANGED).output().expect("run.sh");
    assert!(o.status.success(), "run.sh failed: {}", String::from_utf8_lossy(&o.stderr));
    let m = metrics(&out);
    assert_eq!(m["lost"], 0, "{m}");
    assert_eq!(m["processes"]["body"]["world_changes_scheduled"], 1, "{}", m["processes"]["body"]);
    let batch = batch_reference(dir.path(), CHANGED);
    assert_eq!(map_columns(&out), map_columns(&batch));
    assert_eq!(truth_columns(&out), truth_columns(&batch));
    // The truth is not the first body's: the same map without the change has other positions.
    let unchanged = batch_reference(&dir.path().join("unchanged"), &CHANGED[..3]);
    assert_ne!(truth_columns(&batch), truth_columns(&unchanged));
    assert!(m["world"]["targets_touching"].as_f64().is_some(), "{m}");
    let growth = std::fs::read_to_string(out.join("growth.csv")).unwrap();
    assert!(growth.lines().next().unwrap().ends_with(",body"), "{growth}");
    assert!(growth.lines().last().unwrap().ends_with(",1"), "{growth}");
    assert_nothing_left(&agent);
}

fn change(p: &Procs, assignments: &[&str]) -> std::process::Output {
    let mut args = common_args(&p.agent, SMALL);
    args.retain(|a| a != "--exit-with-parent");
    args.push("change".into());
    args.extend(assignments.iter().map(|a| a.to_string()));
    args.extend(["--timeout-secs".into(), "20".into()]);
    Command::new(bin("sm-body")).args(&args).output().expect("sm-body change")
}

/// `sm-body change`: a good change is taken and counted, a bad key or value exits 2 naming it
/// before anything is sent, one the body's world in force refuses exits 2 and is counted.
#[test]
fn sm_body_change_changes_a_running_body_and_refuses_bad_changes() {
    let mut p = Procs::new("body-change");
    let args = common_args(&p.agent, SMALL);
    p.spawn("sm-body", &args, "body");
    wait_ready(&p, &[Role::Body]);

    let o = change(&p, &["arm.tool=50"]);
    assert!(o.status.success(), "{}\n{}", String::from_utf8_lossy(&o.stderr), p.logs());
    wait_until(&p, "the change taken", Duration::from_secs(20), |st| counter(st, "body", "world_changes_asked") == 1);

    for (bad, named) in [(&["arm.tol=50"][..], "change.\"arm.tol\""), (&["body.skin=-1"][..], "change.\"body.skin\"")] {
        let o = change(&p, bad);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(named) && stderr.contains("sphere-one-finger.toml"), "{stderr}");
    }
    // A thick skin, then a body too small for it: each fine on the scenario's world, the second
    // not on the body's.
    assert!(change(&p, &["body.skin=40"]).status.success(), "{}", p.logs());
    let o = change(&p, &["body.size=60"]);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    let st = statuses(&p.agent);
    assert_eq!(counter(&st, "body", "world_changes_asked"), 2, "{st:?}");
    assert_eq!(counter(&st, "body", "world_changes_refused"), 1, "{st:?}");
    assert!(p.log("body").contains("refused a change of the world"), "{}", p.logs());
    p.stop_all();
    assert_nothing_left(&p.agent);
}
