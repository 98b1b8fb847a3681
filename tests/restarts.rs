//! Restarts of the agent's processes: the launcher (`scripts/run.sh`) restarts a body or a planner
//! killed mid-run, the babbling goes on from where the agent was, and the map is the
//! uninterrupted one; a process that keeps failing is given up and the run folder says why; with
//! no launcher to restart it, the collector notices a dead process from its node at once.

mod util;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use util::*;

/// Long enough to kill twice mid-run (2·10^7 samples), small in kernel sets.
const RESTARTED: &[&str] = &["explore.walks=80", "explore.steps=250000", "map.targets=200"];

/// The PID of the agent's process of `role` (`sm-<role>` with `--agent agent`), once there is one.
fn pid_of(agent: &str, role: &str, timeout: Duration) -> u32 {
    let until = Instant::now() + timeout;
    loop {
        let o = Command::new("pgrep").args(["-f", &format!("sm-{role} .*--agent {agent} ")]).output().unwrap();
        if let Some(pid) = String::from_utf8_lossy(&o.stdout).lines().next().and_then(|l| l.trim().parse().ok()) {
            return pid;
        }
        assert!(Instant::now() < until, "no sm-{role} of agent {agent}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Polls the agent's statuses (not a `Procs`: the launcher owns the processes).
fn wait_status(
    agent: &str,
    what: &str,
    ok: impl Fn(&std::collections::HashMap<String, std::collections::HashMap<String, u64>>) -> bool,
) {
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        let st = statuses(agent);
        if ok(&st) {
            return;
        }
        assert!(Instant::now() < until, "timed out waiting for {what}: {st:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The planner and then the body SIGKILLed mid-exploration: both back at once, the planner
/// babbling on from the body's position and, after the body's death, from the map's; no command
/// executed twice gets into the map; the map equals the uninterrupted one, the ledger balances.
#[test]
fn killed_body_and_planner_come_back_and_the_map_is_the_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let agent = agent_name("restarts");
    let out = dir.path().join("run");
    let mut run = run_script(&agent, &out, RESTARTED).stderr(Stdio::piped()).spawn().unwrap();
    wait_status(&agent, "babbling under way", |s| counter(s, "body", "samples") >= 3_000_000);
    let planner = pid_of(&agent, "planner", Duration::from_secs(5));
    signal(planner, "KILL");
    wait_status(&agent, "a new planner babbling", |s| {
        counter(s, "planner", "resumed_at") >= 3_000_000 && counter(s, "body", "samples") >= 8_000_000
    });
    let body = pid_of(&agent, "body", Duration::from_secs(5));
    signal(body, "KILL");
    let status = wait_for(&mut run, Duration::from_secs(180));
    let stderr = std::io::read_to_string(run.stderr.take().unwrap()).unwrap();
    assert!(status.is_some_and(|s| s.success()), "{status:?}\n{stderr}");
    let m = metrics(&out);
    assert_eq!(m["outcome"], "complete", "{m}");
    assert_eq!((m["restarts"]["planner"].as_u64(), m["restarts"]["body"].as_u64()), (Some(1), Some(1)), "{m}");
    let l = &m["ledger"];
    assert_eq!(l["balanced"], true, "{l}");
    assert_eq!(l["lost"], 0, "{l}");
    assert_eq!(
        (l["recovered"]["body_restarts"].as_u64(), l["recovered"]["planner_restarts"].as_u64()),
        (Some(1), Some(1))
    );
    // The whole exploration is in the map, once: every sample position ingested, and what the
    // mapper took besides is the planned move's commands.
    let mapper = &m["processes"]["mapper"];
    assert_eq!(mapper["babble_position"], 20_000_000, "{m}");
    let planned = m["plan"]["steps"].as_u64().unwrap_or(0);
    assert_eq!(mapper["samples_ingested"].as_u64(), Some(20_000_000 + planned), "{m}");
    let launcher = std::fs::read_to_string(out.join("agent/launcher.txt")).unwrap();
    assert!(launcher.contains("restart planner 1") && launcher.contains("restart body 1"), "{launcher}");
    assert!(std::fs::read_to_string(out.join("agent/planner.log")).unwrap().contains("babbling goes on at sample"));
    let batch = batch_reference(dir.path(), RESTARTED);
    assert_eq!(map_columns(&out), map_columns(&batch));
    assert_nothing_left(&agent);
}

/// A planner killed within 5 s of each start, more times in a row than the launcher allows: the
/// launcher gives up, the run fails (exit 1), and metrics.json says so, why, and the ledger.
#[test]
fn a_process_that_keeps_failing_is_given_up_and_the_run_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let agent = agent_name("give-up");
    let out = dir.path().join("run");
    let mut run =
        run_script(&agent, &out, RESTARTED).env("SM_MAX_FAST_FAILS", "2").stderr(Stdio::piped()).spawn().unwrap();
    wait_status(&agent, "babbling under way", |s| counter(s, "body", "samples") >= 1_000_000);
    let mut killed = Vec::new();
    for _ in 0..2 {
        let until = Instant::now() + Duration::from_secs(10);
        let pid = loop {
            let pid = pid_of(&agent, "planner", Duration::from_secs(10));
            if !killed.contains(&pid) {
                break pid;
            }
            assert!(Instant::now() < until, "no new planner");
            std::thread::sleep(Duration::from_millis(20));
        };
        signal(pid, "KILL");
        killed.push(pid);
    }
    let status = wait_for(&mut run, Duration::from_secs(60));
    let stderr = std::io::read_to_string(run.stderr.take().unwrap()).unwrap();
    assert_eq!(status.and_then(|s| s.code()), Some(1), "{stderr}");
    assert!(stderr.contains("giving up on the planner"), "{stderr}");
    let m = metrics(&out);
    assert_eq!(m["outcome"], "failed", "{m}");
    let failure = m["failure"].as_str().unwrap_or("");
    assert!(failure.contains("giving up on the planner"), "{failure}");
    assert!(m["ledger"]["produced"].as_u64().is_some_and(|p| p > 0), "{m}");
    assert!(!out.join("kernel_sets.csv").exists());
    assert_nothing_left(&agent);
}

/// No launcher to restart it: a body SIGKILLed mid-run is noticed by the collector from its node
/// within `--gone-after`, not after the 30 s of a silent status; the failed run's metrics.json
/// names the body.
#[test]
fn with_no_launcher_a_dead_body_ends_the_run_at_once() {
    let mut p = Procs::new("gone");
    let args = common_args(&p.agent, RESTARTED);
    p.spawn("sm-body", &args, "body");
    p.spawn("sm-mapper", &args, "mapper");
    p.spawn("sm-planner", &args, "planner");
    wait_ready(&p, &[sensorimotor::ipc::service::Role::Body, sensorimotor::ipc::service::Role::Mapper]);
    let out = p.path("run");
    let mut collect_args = args.clone();
    collect_args.extend([
        "--out".into(),
        out.display().to_string(),
        "--quiet".into(),
        "--gone-after".into(),
        "1".into(),
    ]);
    p.spawn("sm-collect", &collect_args, "collect");
    wait_until(&p, "babbling under way", Duration::from_secs(30), |s| counter(s, "body", "samples") >= 1_000_000);
    p.child("body").kill().unwrap();
    let killed = Instant::now();
    let status = wait_for(p.child("collect"), Duration::from_secs(20));
    let took = killed.elapsed();
    assert_eq!(status.and_then(|s| s.code()), Some(1), "{}", p.logs());
    assert!(took < Duration::from_secs(10), "the collector took {took:?} to notice");
    let m = metrics(&out);
    assert_eq!(m["outcome"], "failed", "{m}");
    assert!(m["failure"].as_str().unwrap_or("").contains("the body is gone"), "{m}");
    p.stop_all();
    assert_nothing_left(&p.agent);
}
