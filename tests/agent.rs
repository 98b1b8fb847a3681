//! Integration tests of the multi-process agent: the real binaries as separate processes, each
//! test under its own iceoryx2 prefix (agent name), with checks that no process and no shared
//! memory of that prefix is left afterwards.

mod util;

use std::process::Command;
use std::time::{Duration, Instant};

use sensorimotor::config::Config;
use sensorimotor::ipc::service::Role;
use util::*;

const RUN_FOLDER: &[&str] = &[
    "config.toml",
    "metrics.json",
    "kernel_sets.csv",
    "plan.csv",
    "growth.csv",
    "representation.png",
    "plan.png",
    "growth.png",
];

/// run.sh end to end: the run folder, lost = 0, the same map as `sm-batch --mapper online`, and
/// nothing left behind.
#[test]
fn run_script_writes_the_run_folder_and_leaves_nothing() {
    let agent = agent_name("run-script");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut cmd = Command::new(repo("scripts/run.sh"));
    cmd.arg(repo("config/sphere-one-finger.toml")).arg("--out").arg(&out).args([
        "--agent",
        &agent,
        "--no-build",
        "--quiet",
    ]);
    for s in SMALL {
        cmd.args(["--set", s]);
    }
    let bin_dir = bin("sm-body").parent().unwrap().to_path_buf();
    let o = cmd.env("SM_BIN_DIR", &bin_dir).output().expect("run.sh");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "run.sh failed: {stderr}\n{}", String::from_utf8_lossy(&o.stdout));
    for f in RUN_FOLDER {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let m = metrics(&out);
    assert_eq!(m["lost"], 0, "{m}");
    assert_eq!(m["samples"], 200_000);
    assert!(m["kernel_sets"].as_u64().unwrap() >= 100, "{m}");
    assert!(m["plan"]["steps"].as_u64().unwrap() > 0 && m["plan"]["reached"] == true, "{}", m["plan"]);
    for role in ["body", "mapper", "planner"] {
        assert!(m["processes"][role].is_object(), "no counters of the {role}: {m}");
    }
    assert_eq!(m["processes"]["mapper"]["stream_gaps"], 0);
    // The same map, and the same measures, as the in-process online mapper on the same seed.
    let batch = batch_reference(dir.path(), SMALL);
    assert_eq!(map_columns(&out), map_columns(&batch));
    let b = metrics(&batch);
    for key in ["trustworthiness", "continuity"] {
        let (x, y) = (m["embedding"][key].as_f64().unwrap(), b["embedding"][key].as_f64().unwrap());
        assert!((x - y).abs() < 0.01, "{key}: agent {x}, sm-batch {y}");
    }
    assert_eq!(
        std::fs::read_to_string(out.join("growth.csv")).unwrap(),
        std::fs::read_to_string(batch.join("growth.csv")).unwrap()
    );
    assert_nothing_left(&agent);
}

/// Body, mapper (a snapshot every 50 ms, a small queue so that the body feels the mapper's
/// absence at once) and planner (small batches, paced) of the small scenario, ready; gives the
/// common arguments and the mapper's.
fn start_with_snapshots(p: &mut Procs) -> (Vec<String>, Vec<String>) {
    let args = common_args(&p.agent, SMALL);
    let mut mapper_args = args.clone();
    mapper_args.extend(["--snapshot".into(), p.path("mapper.snapshot").display().to_string()]);
    mapper_args.extend(["--snapshot-every".into(), "0.05".into(), "--pending-batches".into(), "4".into()]);
    let mut planner_args = args.clone();
    planner_args.extend(["--batch-steps".into(), "2048".into(), "--babble-interval-ms".into(), "5".into()]);
    p.spawn("sm-body", &args, "body");
    p.spawn("sm-mapper", &mapper_args, "mapper");
    p.spawn("sm-planner", &planner_args, "planner");
    wait_ready(p, &[Role::Body, Role::Mapper, Role::Planner]);
    (args, mapper_args)
}

/// `sm-collect` of the agent into the test's `run` folder; it must succeed.
fn collect_run(p: &mut Procs, args: &[String]) -> std::path::PathBuf {
    let out = p.path("run");
    let mut collect_args = args.to_vec();
    collect_args.extend(["--out".into(), out.display().to_string(), "--quiet".into()]);
    p.spawn("sm-collect", &collect_args, "collect");
    let status = wait_for(p.child("collect"), Duration::from_secs(60));
    assert!(status.is_some_and(|s| s.success()), "{}", p.logs());
    p.children.retain(|(l, _)| l != "collect");
    out
}

/// The mapper is SIGKILLed mid-run: the body and the planner neither hang nor crash (they wait,
/// still publishing their status), a restarted mapper resumes from its snapshot, the body replays
/// what the snapshot lacked, and the final map is the uninterrupted one.
#[test]
fn killed_mapper_resumes_from_its_snapshot() {
    let mut p = Procs::new("killed-mapper");
    let (args, mapper_args) = start_with_snapshots(&mut p);
    wait_until(&p, "a first snapshot on disk", Duration::from_secs(30), |s| {
        counter(s, "mapper", "snapshots_saved") >= 1 && counter(s, "mapper", "samples_ingested") >= 20_000
    });
    p.child("mapper").kill().unwrap();
    p.child("mapper").wait().unwrap();
    // The body and the planner are still there, alive and answering (their statuses move on).
    let before = wait_until(&p, "statuses after the kill", Duration::from_secs(5), |s| {
        s.contains_key("body") && s.contains_key("planner")
    });
    std::thread::sleep(Duration::from_millis(800));
    assert!(p.alive("body") && p.alive("planner"), "{}", p.logs());
    let after = wait_until(&p, "fresh statuses", Duration::from_secs(5), |s| {
        counter(s, "body", "sequence") > counter(&before, "body", "sequence")
            && counter(s, "planner", "sequence") > counter(&before, "planner", "sequence")
    });
    assert!(
        counter(&after, "body", "samples") < 200_000,
        "the exploration finished before the kill: the test proves nothing"
    );
    let stalled = counter(&after, "body", "samples");
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(counter(&statuses(&p.agent), "body", "samples"), stalled, "the body went on without a mapper");
    // A new mapper resumes.
    p.children.retain(|(l, _)| l != "mapper");
    p.spawn("sm-mapper", &mapper_args, "mapper2");
    let done = wait_until(&p, "the end of the exploration", Duration::from_secs(60), |s| {
        counter(s, "mapper", "exploration_complete") == 1 && counter(s, "mapper", "pending") == 0
    });
    assert_eq!(counter(&done, "mapper", "restored"), 1, "{}", p.logs());
    assert!(p.log("mapper2").contains("resumed from"), "{}", p.log("mapper2"));
    assert_eq!(counter(&done, "body", "given_up_batches"), 0);
    assert_eq!(counter(&done, "mapper", "stream_gaps"), 0);
    // The run folder of the resumed run has the uninterrupted map, and lost = 0.
    let out = collect_run(&mut p, &args);
    let m = metrics(&out);
    assert_eq!(m["lost"], 0, "{m}");
    // The ledger across the restart: the new mapper's counts resumed from the snapshot's sidecar.
    let l = &m["ledger"];
    assert_eq!(l["balanced"], true, "{l}");
    assert_eq!((l["lost"].as_u64(), l["refused_total"].as_u64()), (Some(0), Some(0)), "{l}");
    assert_eq!(l["produced"], l["ingested"], "{l}");
    assert_eq!(l["recovered"]["mapper_restarts"], 1, "{l}");
    let batch = batch_reference(p.dir.path(), SMALL);
    assert_eq!(map_columns(&out), map_columns(&batch));
    for (role, status) in p.stop_all() {
        assert!(status.is_some_and(|s| s.success()), "{role} did not stop cleanly on SIGTERM: {status:?}");
    }
    assert_nothing_left(&p.agent);
}

/// A process started with another scenario is refused, with both fingerprints in the message.
#[test]
fn another_scenario_is_refused() {
    let mut p = Procs::new("mismatch");
    let args = common_args(&p.agent, SMALL);
    p.spawn("sm-body", &args, "body");
    wait_ready(&p, &[Role::Body]);
    let mut other: Vec<&str> = SMALL.to_vec();
    other.push("seed=2");
    let other_args = common_args(&p.agent, &other);
    let o = Command::new(bin("sm-mapper")).args(&other_args).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    let mine =
        Config::load(&repo("config/sphere-one-finger.toml"), &SMALL.iter().map(|s| s.to_string()).collect::<Vec<_>>())
            .unwrap()
            .fingerprint();
    let theirs =
        Config::load(&repo("config/sphere-one-finger.toml"), &other.iter().map(|s| s.to_string()).collect::<Vec<_>>())
            .unwrap()
            .fingerprint();
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(&format!("{mine:016x}")) && stderr.contains(&format!("{theirs:016x}")), "{stderr}");
    // The body is unharmed: with a mapper and a planner of its own scenario, samples flow from
    // planner to body to mapper, and none of the stream is refused on either side.
    assert!(p.alive("body"), "{}", p.logs());
    p.spawn("sm-mapper", &args, "mapper");
    p.spawn("sm-planner", &args, "planner");
    wait_ready(&p, &[Role::Body, Role::Mapper, Role::Planner]);
    let st = wait_until(&p, "samples through body and mapper", Duration::from_secs(30), |s| {
        counter(s, "body", "samples") > 0 && counter(s, "mapper", "samples_ingested") > 0
    });
    for (role, name) in [
        ("body", "refused_commands"),
        ("body", "malformed_commands"),
        ("body", "refused_acks"),
        ("mapper", "refused_batches"),
        ("mapper", "foreign_envelope"),
        ("mapper", "foreign_publisher"),
        ("mapper", "stream_gaps"),
        ("planner", "refused_samples"),
    ] {
        assert_eq!(counter(&st, role, name), 0, "{role} {name}: {st:?}\n{}", p.logs());
    }
    for (role, status) in p.stop_all() {
        assert!(status.is_some_and(|s| s.success()), "{role}: {status:?}");
    }
    assert_nothing_left(&p.agent);
}

/// SIGTERM to run.sh stops every child cleanly; SIGKILL to run.sh makes the children exit by
/// themselves; a second run right after starts cleanly.
#[test]
fn launcher_signals_stop_the_agent() {
    let agent = agent_name("launcher");
    let dir = tempfile::tempdir().unwrap();
    let long = ["explore.walks=50", "explore.steps=1000000", "map.targets=200"];
    let launch = |out: &str, sets: &[&str]| {
        run_script(&agent, &dir.path().join(out), sets).stderr(std::process::Stdio::null()).spawn().expect("run.sh")
    };
    let babbling = |agent: &str| {
        let until = Instant::now() + Duration::from_secs(30);
        while counter(&statuses(agent), "body", "samples") == 0 {
            assert!(Instant::now() < until, "the agent never started babbling");
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    // SIGTERM: a clean stop, exit status 143 (128 + 15).
    let mut run = launch("term", &long);
    babbling(&agent);
    signal(run.id(), "TERM");
    let status = wait_for(&mut run, Duration::from_secs(20));
    assert_eq!(status.and_then(|s| s.code()), Some(143), "{status:?}");
    assert_nothing_left(&agent);
    // SIGKILL: the children notice and exit by themselves.
    let mut run = launch("kill", &long);
    babbling(&agent);
    run.kill().unwrap();
    run.wait().unwrap();
    let a = iceoryx(&agent);
    let until = Instant::now() + Duration::from_secs(10);
    while sensorimotor::ipc::service::list_nodes(&a).unwrap_or_default().iter().any(|n| n.alive) {
        assert!(Instant::now() < until, "children of a killed run.sh are still running");
        std::thread::sleep(Duration::from_millis(50));
    }
    // A second run right after starts cleanly and completes.
    let mut run = launch("again", SMALL);
    let status = wait_for(&mut run, Duration::from_secs(60));
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    assert_eq!(metrics(&dir.path().join("again"))["lost"], 0);
    assert_nothing_left(&agent);
}

/// Goal after goal, the planner process records what the body's answers showed of each hop of
/// its plans (`plan.remember_hops`), and says so in its status.
#[test]
fn the_planner_remembers_what_the_body_answered() {
    let mut p = Procs::new("planner-memory");
    let args = common_args(&p.agent, SMALL);
    p.spawn("sm-body", &args, "body");
    p.spawn("sm-mapper", &args, "mapper");
    p.spawn("sm-planner", &args, "planner");
    wait_ready(&p, &[Role::Body, Role::Mapper, Role::Planner]);
    // The exploration is over and the planner's copy of the map holds all of it (sm-goal draws
    // its goals from the planner's map).
    wait_until(&p, "the end of the exploration, in the planner's map", Duration::from_secs(60), |s| {
        counter(s, "mapper", "exploration_complete") == 1
            && counter(s, "mapper", "pending") == 0
            && counter(s, "planner", "map_synced") == 1
            && counter(s, "planner", "map_kernel_sets") == counter(s, "mapper", "kernel_sets")
            && counter(s, "planner", "map_members") == counter(s, "mapper", "members")
    });
    let mut goal_args = args.clone();
    goal_args.extend(["--random".into(), "12".into(), "--seed".into(), "3".into()]);
    let o = Command::new(bin("sm-goal")).args(&goal_args).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}\n{}", String::from_utf8_lossy(&o.stderr), p.logs());
    assert!(stdout.contains("12 goals") && stdout.contains("first 3 goals"), "{stdout}");
    let st =
        wait_until(&p, "the last result counted", Duration::from_secs(10), |s| counter(s, "planner", "plans") >= 12);
    // Every plan has at least one hop, and each was recorded once its answers came back.
    assert!(counter(&st, "planner", "hops_remembered") >= 12, "{st:?}");
    for (role, status) in p.stop_all() {
        assert!(status.is_some_and(|s| s.success()), "{role}: {status:?}");
    }
    assert_nothing_left(&p.agent);
}

/// run.sh takes relative paths from the directory it is run in, not from the repository.
#[test]
fn run_script_resolves_relative_paths_from_the_callers_directory() {
    let agent = agent_name("relative");
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(repo("config/sphere-one-finger.toml"), dir.path().join("scenario.toml")).unwrap();
    let mut cmd = Command::new(repo("scripts/run.sh"));
    cmd.current_dir(dir.path()).args([
        "scenario.toml",
        "--out",
        "runs/here",
        "--agent",
        &agent,
        "--no-build",
        "--quiet",
    ]);
    for s in SMALL {
        cmd.args(["--set", s]);
    }
    let o = cmd.env("SM_BIN_DIR", bin("sm-body").parent().unwrap()).output().expect("run.sh");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.path().join("runs/here/metrics.json").exists());
    assert!(!repo("runs/here").exists(), "written under the repository");
    assert_nothing_left(&agent);
}

/// `sm-tap cleanup` removes every file of an agent none of whose processes is alive, and exits
/// non-zero (naming the live process) while one is.
#[test]
fn cleanup_removes_everything_or_says_why_not() {
    let agent = agent_name("leftover");
    let a = iceoryx(&agent);
    // A live node of the agent: nothing may be removed while it runs.
    let node = a.node("sm-test-holder").unwrap();
    let held = Command::new(bin("sm-tap")).args(["--agent", &agent, "cleanup"]).output().unwrap();
    assert_eq!(held.status.code(), Some(1), "{}", String::from_utf8_lossy(&held.stdout));
    assert!(
        String::from_utf8_lossy(&held.stderr).contains("sm-test-holder"),
        "{}",
        String::from_utf8_lossy(&held.stderr)
    );
    drop(node);
    // A file of the agent's prefix that no node owns (as a process killed mid-creation leaves).
    let stray = std::path::Path::new("/dev/shm").join(format!("{}stray", a.prefix()));
    std::fs::write(&stray, b"x").unwrap();
    let o = Command::new(bin("sm-tap")).args(["--agent", &agent, "cleanup"]).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!stray.exists(), "a stray file of the agent is left");
    assert_nothing_left(&agent);
}

/// One launch per agent name: a second run.sh with the same `--agent` is refused at once (exit 2,
/// naming the first launch), and so is a launch into an agent whose process was started by hand;
/// the first launch is unharmed.
#[test]
fn one_agent_name_one_launch() {
    let dir = tempfile::tempdir().unwrap();
    let launch = |agent: &str, out: &str, sets: &[&str]| {
        let mut cmd = run_script(agent, &dir.path().join(out), sets);
        cmd.stderr(std::process::Stdio::piped());
        cmd
    };
    let agent = agent_name("one-launch");
    // Long enough (4·10^7 samples, several seconds) to be running still when the second comes.
    let first = launch(&agent, "first", &["explore.walks=400", "explore.steps=100000", "map.targets=200"])
        .spawn()
        .expect("run.sh");
    let until = Instant::now() + Duration::from_secs(30);
    while counter(&statuses(&agent), "body", "samples") == 0 {
        assert!(Instant::now() < until, "the first launch never started babbling");
        std::thread::sleep(Duration::from_millis(20));
    }
    let t = Instant::now();
    let second = launch(&agent, "second", SMALL).output().unwrap();
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("already launched") && stderr.contains(&first.id().to_string()), "{stderr}");
    assert!(t.elapsed() < Duration::from_secs(10), "refused only after {:?}", t.elapsed());
    assert!(!dir.path().join("second/metrics.json").exists());
    let first = first.wait_with_output().unwrap();
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    assert_eq!(metrics(&dir.path().join("first"))["ledger"]["balanced"], true);
    assert_nothing_left(&agent);

    // A body started by hand under the name: the launch is refused, naming it.
    let mut p = Procs::new("by-hand");
    p.spawn("sm-body", &common_args(&p.agent, SMALL), "body");
    wait_ready(&p, &[Role::Body]);
    let o = launch(&p.agent, "by-hand", SMALL).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("live process") && stderr.contains("body"), "{stderr}");
    assert!(p.alive("body"), "{}", p.logs());
    for (role, status) in p.stop_all() {
        assert!(status.is_some_and(|s| s.success()), "{role}: {status:?}");
    }
    assert_nothing_left(&p.agent);
}

/// A snapshot damaged on disk is detected (its checksum), reported, and the one before it used:
/// the body still holds every batch after that one, so the map and the ledger come out whole.
#[test]
fn a_damaged_snapshot_falls_back_to_the_one_before() {
    let mut p = Procs::new("damaged-snapshot");
    let (args, mapper_args) = start_with_snapshots(&mut p);
    let snapshot = p.path("mapper.snapshot");
    wait_until(&p, "two snapshots on disk", Duration::from_secs(30), |s| {
        counter(s, "mapper", "snapshots_saved") >= 3 && counter(s, "mapper", "samples_ingested") >= 20_000
    });
    p.child("mapper").kill().unwrap();
    p.child("mapper").wait().unwrap();
    assert!(counter(&statuses(&p.agent), "body", "samples") < 200_000, "the exploration finished before the kill");
    let mut bytes = std::fs::read(&snapshot).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x40;
    std::fs::write(&snapshot, &bytes).unwrap();
    resumes_from_the_snapshot_before(p, &args, &mapper_args, "resuming from the snapshot before it");
}

/// A mapper killed between writing a snapshot and its stream record: the latest snapshot has no
/// record, so the restarted mapper resumes from the snapshot before it, whose record is there;
/// the ledger balances and the map is the uninterrupted one.
#[test]
fn a_save_cut_short_resumes_from_the_pair_before() {
    let mut p = Procs::new("cut-short");
    let (args, mapper_args) = start_with_snapshots(&mut p);
    wait_until(&p, "two snapshots on disk", Duration::from_secs(30), |s| {
        counter(s, "mapper", "snapshots_saved") >= 3 && counter(s, "mapper", "samples_ingested") >= 20_000
    });
    // Stopped (its last save whole), then its files made as a save cut short leaves them.
    let pid = p.child("mapper").id();
    signal(pid, "TERM");
    p.child("mapper").wait().unwrap();
    assert!(counter(&statuses(&p.agent), "body", "samples") < 200_000, "the exploration finished before the stop");
    // As if the last save stopped after its snapshot: the records are those of the two before.
    let record = p.path("mapper.snapshot.stream.json");
    let before = p.path("mapper.snapshot.stream.json.prev");
    std::fs::copy(&before, &record).unwrap();
    std::fs::remove_file(&before).unwrap();
    resumes_from_the_snapshot_before(p, &args, &mapper_args, "a save cut short");
}

/// A new mapper on the snapshot files left: it says `why` it resumed from the snapshot before the
/// latest, the exploration ends with the ledger balanced and nothing lost, the map is the
/// uninterrupted one, and the agent stops cleanly leaving nothing.
fn resumes_from_the_snapshot_before(mut p: Procs, args: &[String], mapper_args: &[String], why: &str) {
    p.children.retain(|(l, _)| l != "mapper");
    p.spawn("sm-mapper", mapper_args, "mapper2");
    let done = wait_until(&p, "the end of the exploration", Duration::from_secs(60), |s| {
        counter(s, "mapper", "exploration_complete") == 1 && counter(s, "mapper", "pending") == 0
    });
    assert!(p.log("mapper2").contains(why), "{}", p.log("mapper2"));
    assert_eq!(counter(&done, "mapper", "restored_previous"), 1, "{}", p.logs());
    let out = collect_run(&mut p, args);
    let l = metrics(&out)["ledger"].clone();
    assert_eq!((l["balanced"].as_bool(), l["lost"].as_u64()), (Some(true), Some(0)), "{l}");
    assert_eq!(map_columns(&out), map_columns(&batch_reference(p.dir.path(), SMALL)));
    for (role, status) in p.stop_all() {
        assert!(status.is_some_and(|s| s.success()), "{role}: {status:?}");
    }
    assert_nothing_left(&p.agent);
}

/// `sm-tap sweep` removes every file of an agent of any name whose processes were all SIGKILLed
/// and that no launcher holds; it leaves alone an agent with a live process and one whose launch
/// lock is held (until the lock is let go).
#[test]
fn sweep_removes_dead_agents_of_any_name_and_leaves_live_ones() {
    use std::os::fd::AsRawFd;
    let mut dead = Procs::new("swept");
    let args = common_args(&dead.agent, SMALL);
    dead.spawn("sm-body", &args, "body");
    dead.spawn("sm-mapper", &args, "mapper");
    dead.spawn("sm-planner", &args, "planner");
    wait_ready(&dead, &[Role::Body, Role::Mapper, Role::Planner]);
    for (_, c) in dead.children.iter_mut() {
        c.kill().unwrap();
        c.wait().unwrap();
    }
    let files = sensorimotor::ipc::service::files_of(&iceoryx(&dead.agent));
    assert!(files.len() > 20, "{files:?}");

    let mut live = Procs::new("sweep-live");
    live.spawn("sm-body", &common_args(&live.agent, SMALL), "body");
    wait_ready(&live, &[Role::Body]);

    // An agent whose processes are gone but whose launcher still holds its lock.
    let launched = agent_name("sweep-launched");
    let stray = std::path::Path::new("/dev/shm").join(format!("{}stray", iceoryx(&launched).prefix()));
    std::fs::write(&stray, b"x").unwrap();
    std::fs::create_dir_all(sensorimotor::process::tap::lock_dir()).unwrap();
    let lock_path = sensorimotor::process::tap::lock_dir().join(format!("{launched}.lock"));
    let lock = std::fs::OpenOptions::new().create(true).append(true).open(&lock_path).unwrap();
    // SAFETY: flock on a descriptor this test owns.
    assert_eq!(unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) }, 0);

    let (dead_name, live_name) = (dead.agent.clone(), live.agent.clone());
    let sweep = || {
        let o = Command::new(bin("sm-tap"))
            .args(["--iceoryx-config"])
            .arg(repo("config/iceoryx2.toml"))
            .arg("sweep")
            .output()
            .unwrap();
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        // Other agents on disk (other tests') may be caught mid-start: only ours must be clean.
        let ours = [&dead_name, &live_name, &launched];
        let bad: Vec<&str> = out
            .lines()
            .filter(|l| l.contains(" files left") || l.contains("not removed"))
            .filter(|l| ours.iter().any(|a| l.starts_with(&format!("{a}:"))))
            .collect();
        assert!(bad.is_empty() && (o.status.success() || out.contains("not removed")), "{out}");
        out
    };
    let out = sweep();
    let line = |agent: &str| out.lines().find(|l| l.starts_with(&format!("{agent}:"))).unwrap_or("").to_string();
    assert!(line(&dead.agent).contains(&format!("removed {} files", files.len())), "{out}");
    assert!(line(&live.agent).contains("left alone (node sm-body"), "{out}");
    assert!(line(&launched).contains("left alone (its launch lock is held)"), "{out}");
    assert!(stray.exists());
    assert!(live.alive("body"), "{}", live.logs());
    assert!(!sensorimotor::ipc::service::files_of(&iceoryx(&live.agent)).is_empty());
    assert!(sensorimotor::ipc::service::files_of(&iceoryx(&dead.agent)).is_empty());
    assert_nothing_left(&dead.agent);

    drop(lock);
    let out = sweep();
    assert!(out.lines().any(|l| l.starts_with(&format!("{launched}: removed 1 files"))), "{out}");
    assert!(!stray.exists());
    let _ = std::fs::remove_file(&lock_path);
    for (role, status) in live.stop_all() {
        assert!(status.is_some_and(|s| s.success()), "{role}: {status:?}");
    }
    assert_nothing_left(&live.agent);
}
