//! Integration tests of the binaries as processes: the run folder `sm-batch` writes, and every
//! binary's answer to bad configuration and bad usage (exit status 2, a message that names the key
//! and the file, never a panic), and the run folder under operating-system limits (`writes`).

mod layers;
mod util;
mod writes;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn sm_batch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sm-batch")).args(args).output().expect("sm-batch runs")
}

fn repo(path: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path).to_string_lossy().into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A scenario small enough for a test: ~1400 contacts, 150 kernel sets.
const SMALL: &[&str] =
    &["--set", "explore.walks=4", "--set", "explore.steps=50000", "--set", "map.targets=150", "--quiet"];

fn run_small(extra: &[&str]) -> (tempfile::TempDir, PathBuf, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let config = repo("config/sphere-one-finger.toml");
    let mut args = vec!["--config", &config, "--out", out.to_str().unwrap()];
    args.extend_from_slice(SMALL);
    args.extend_from_slice(extra);
    let o = sm_batch(&args);
    assert!(o.status.success(), "sm-batch failed: {}", stderr(&o));
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    (dir, out, metrics)
}

fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    (header, lines.map(|l| l.split(',').map(String::from).collect()).collect())
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.len() > 10_000 && bytes.starts_with(b"\x89PNG"), "{} is not a real PNG", path.display());
}

#[test]
fn batch_run_writes_the_whole_folder() {
    let (_dir, out, m) = run_small(&[]);
    for key in [
        "samples",
        "contacts",
        "kernel_sets",
        "delta",
        "kernel_size",
        "embedding",
        "intrinsic_dimension",
        "timings_s",
        "plan",
    ] {
        assert!(m.get(key).is_some(), "metrics.json lacks {key}");
    }
    assert_eq!(m["samples"], 200_000);
    let sets = m["kernel_sets"].as_u64().unwrap() as usize;
    assert_eq!(sets, 150);
    assert!(m["delta"].as_f64().unwrap() > 0.0);
    for key in ["dim", "trustworthiness", "continuity", "residual_rms_over_size"] {
        assert!(m["embedding"].get(key).is_some(), "embedding lacks {key}");
    }
    // A coarse map of a sphere is still a sphere: at this size T is 0.80–0.87 over seeds 1–6
    // (an embedding unrelated to the body scores ~0.5).
    assert!(m["embedding"]["trustworthiness"].as_f64().unwrap() > 0.75, "{}", m["embedding"]);
    for key in ["steps", "kernel_path_length", "contact_fraction", "max_step_mm", "final_sensation_distance", "reached"]
    {
        assert!(m["plan"].get(key).is_some(), "plan lacks {key}");
    }
    let (header, rows) = csv(&out.join("kernel_sets.csv"));
    let expected: Vec<String> = ["id", "size"]
        .into_iter()
        .map(String::from)
        .chain((1..=20).map(|i| format!("s{i}")))
        .chain(["x", "y", "z", "e1", "e2", "e3"].map(String::from))
        .collect();
    assert_eq!(header, expected);
    assert_eq!(rows.len(), sets);
    // The true positions lie on the skin of the sphere (centre (30, 50, 100), radius 50, skin 3).
    for r in &rows {
        let p: Vec<f64> = r[22..25].iter().map(|v| v.parse().unwrap()).collect();
        let d = ((p[0] - 30.0).powi(2) + (p[1] - 50.0).powi(2) + (p[2] - 100.0).powi(2)).sqrt();
        assert!((47.0..=50.0).contains(&d), "target at {d} mm from the centre");
    }
    let (header, rows) = csv(&out.join("plan.csv"));
    assert_eq!(&header[..9], &["step", "kernel", "q1", "q2", "q3", "q4", "q5", "q6", "contact"]);
    assert_eq!(rows.len() as u64, m["plan"]["steps"].as_u64().unwrap());
    let (header, rows) = csv(&out.join("growth.csv"));
    assert_eq!(header[0], "samples");
    assert_eq!(rows.last().unwrap()[0], "200000");
    for png in ["representation.png", "plan.png", "growth.png"] {
        assert_png(&out.join(png));
    }
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(config.contains("steps = 50000") && config.contains("targets = 150") && config.contains("rho_members"));
}

#[test]
fn online_mapper_runs_and_reports_its_counters() {
    let (_dir, _out, m) = run_small(&["--mapper", "online", "--set", "map.calibration_contacts=500"]);
    assert_eq!(m["mapper"], "online");
    assert_eq!(m["online"]["calibration_contacts"], 500);
    // Every contact of the exploration reached the online mapper (a batch lost on the way would
    // show here; the counting of missing batches itself is tested in map::online).
    assert!(m["contacts"].as_u64().unwrap() > 1000, "{m}");
    assert_eq!(m["online"]["contacts"], m["contacts"], "{}", m["online"]);
    // 1400 contacts make a coarse map; it is still far from random (0.5).
    assert!(m["embedding"]["trustworthiness"].as_f64().unwrap() > 0.7, "{}", m["embedding"]);
}

#[test]
fn same_seed_same_map_whatever_the_threads() {
    let (_a, out_a, _) = run_small(&["--threads", "1"]);
    let (_b, out_b, _) = run_small(&["--threads", "2"]);
    let read = |p: &Path| std::fs::read_to_string(p.join("kernel_sets.csv")).unwrap();
    assert_eq!(read(&out_a), read(&out_b));
    // The online mapper's snapshot is bit-identical too.
    let (_c, out_c, _) = run_small(&["--threads", "1", "--mapper", "online", "--set", "map.calibration_contacts=500"]);
    let (_d, out_d, _) = run_small(&["--threads", "3", "--mapper", "online", "--set", "map.calibration_contacts=500"]);
    let (x, y) =
        (std::fs::read(out_c.join("map.snapshot")).unwrap(), std::fs::read(out_d.join("map.snapshot")).unwrap());
    assert!(x.len() > 1000);
    assert!(x == y, "snapshots differ");
    let (_e, out_e, _) = run_small(&[
        "--threads",
        "2",
        "--mapper",
        "online",
        "--set",
        "map.calibration_contacts=500",
        "--set",
        "seed=2",
    ]);
    assert!(std::fs::read(out_e.join("map.snapshot")).unwrap() != x, "another seed gives another map");
}

/// (file contents, --set arguments, what the message must name)
fn check_refused(toml: &str, sets: &[&str], expected: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("broken.toml");
    std::fs::write(&file, toml).unwrap();
    let out = dir.path().join("run");
    let mut args = vec!["--config", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"];
    for s in sets {
        args.push("--set");
        args.push(s);
    }
    let o = sm_batch(&args);
    assert_eq!(o.status.code(), Some(2), "{toml:?} {sets:?}: {}", stderr(&o));
    let message = stderr(&o);
    for e in expected {
        assert!(message.contains(e), "message {message:?} should name {e:?}");
    }
    assert!(!message.contains("panicked"), "{message}");
    assert!(!out.exists(), "nothing is written for a bad configuration");
}

#[test]
fn bad_configurations_are_refused_with_the_key_and_the_file() {
    check_refused("[body]\nradius = 3.0\n", &[], &["broken.toml", "radius"]);
    check_refused("[bodyy]\n", &[], &["broken.toml", "bodyy"]);
    check_refused("[body]\ngain = \"strong\"\n", &[], &["broken.toml", "body.gain"]);
    check_refused("[body]\nskin = -1.0\n", &[], &["broken.toml", "body.skin"]);
    check_refused("[end_effector]\nfingertips = 3\n", &[], &["broken.toml", "end_effector.fingertips"]);
    check_refused("[map]\ndelta = \"whatever\"\n", &[], &["broken.toml", "map.delta"]);
    check_refused("[map]\ntargets = -5\n", &[], &["broken.toml", "map.targets"]);
    check_refused("[body]\nfields = [[1.0, 2.0]]\n", &[], &["broken.toml", "body.fields[0]"]);
    check_refused("[explore]\nsteps = 10\nsteps = 20\n", &[], &["broken.toml", "line 3"]);
    check_refused("[explore\n", &[], &["broken.toml", "line 1"]);
    check_refused("", &["explore.stepz=5"], &["broken.toml", "stepz"]);
    check_refused("", &["plan.variant=\"magic\""], &["broken.toml", "plan.variant"]);
    check_refused("", &["explore.steps"], &["explore.steps", "KEY=VALUE"]);
}

#[test]
fn bad_usage_exits_2() {
    let o = sm_batch(&["--config", "x.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--out"));
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.toml");
    let o = sm_batch(&["--config", missing.to_str().unwrap(), "--out", dir.path().join("r").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nope.toml"));
}

/// The reference scenarios at 10^7 samples (a few seconds each in release).
fn reference(config: &str, extra: &[&str]) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let config = repo(config);
    let mut args =
        vec!["--config", &config, "--out", out.to_str().unwrap(), "--set", "explore.steps=100000", "--quiet"];
    args.extend_from_slice(extra);
    let o = sm_batch(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap()
}

#[test]
fn reference_sphere_map_is_a_faithful_image_of_the_body() {
    let batch = reference("config/sphere-one-finger.toml", &[]);
    let e = &batch["embedding"];
    assert!(e["trustworthiness"].as_f64().unwrap() >= 0.99, "{e}");
    assert!(e["continuity"].as_f64().unwrap() >= 0.99, "{e}");
    assert!(e["residual_rms_over_size"].as_f64().unwrap() <= 0.10, "{e}");
    assert_eq!(batch["plan"]["reached"], true, "{}", batch["plan"]);
    // The online mapper, fed the same exploration in arrival order, is as good.
    let online = reference("config/sphere-one-finger.toml", &["--mapper", "online"]);
    for key in ["trustworthiness", "continuity"] {
        let (a, b) = (batch["embedding"][key].as_f64().unwrap(), online["embedding"][key].as_f64().unwrap());
        assert!((a - b).abs() <= 0.01, "{key}: batch {a} online {b}");
    }
}

#[test]
fn reference_cube_map_is_a_faithful_image_of_the_body() {
    let m = reference("config/cube-one-finger.toml", &[]);
    let e = &m["embedding"];
    assert!(e["trustworthiness"].as_f64().unwrap() >= 0.99, "{e}");
    assert!(e["continuity"].as_f64().unwrap() >= 0.99, "{e}");
}

#[test]
fn practice_moves_are_reported_and_the_move_after_them_loses_contact_less() {
    let naive = reference("config/cube-one-finger.toml", &["--set", "plan.practice_moves=0"]);
    let practised = reference("config/cube-one-finger.toml", &["--set", "plan.practice_moves=100"]);
    let (n, p) = (&naive["plan"], &practised["plan"]);
    assert_eq!(n["practice_moves"], 0, "{n}");
    assert_eq!(n["practice_commands"], 0, "{n}");
    assert_eq!(p["practice_moves"], 100, "{p}");
    let commands = p["practice_commands"].as_u64().unwrap();
    assert!(commands >= 100 && p["practice_out_of_contact"].as_u64().unwrap() < commands, "{p}");
    assert!(p["practice_hops_felt"].as_u64().unwrap() > 0 && p["practice_hops_lost"].as_u64().unwrap() > 0, "{p}");
    assert_eq!(p["reached"], true, "{p}");
    // Same map, same start and goal: what practice taught shows in the reported move.
    assert_eq!(
        (n["start_kernel"].clone(), n["goal_kernel"].clone()),
        (p["start_kernel"].clone(), p["goal_kernel"].clone())
    );
    let out = |m: &serde_json::Value| m["commands_out_of_contact"].as_u64().unwrap();
    assert!(out(p) < out(n), "out of contact after practice {} against {} before", out(p), out(n));
}

// ---------------------------------------------------------------------------------------------
// Every binary: a bad configuration or a bad value exits 2 with a message naming the key and the
// file. Each test joins (or would join) an agent of its own.
// ---------------------------------------------------------------------------------------------

/// A scenario file with an unknown key, in its own folder.
fn broken_scenario() -> (tempfile::TempDir, String) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("broken.toml");
    std::fs::write(&file, "[body]\nradius = 3.0\n").unwrap();
    (dir, file.display().to_string())
}

/// Runs `binary` with `args`; asserts exit status 2, no panic, and that stderr names each of
/// `expected`.
fn assert_refused(binary: &str, args: &[String], expected: &[&str]) {
    let o = Command::new(util::bin(binary)).args(args).output().expect("the binary runs");
    let message = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{binary} {args:?}: {message}");
    for e in expected {
        assert!(message.contains(e), "{binary}: message {message:?} should name {e:?}");
    }
    assert!(!message.contains("panicked"), "{binary}: {message}");
}

/// An agent process refuses an unknown key in the file, a bad `--set` value and a bad option
/// value, and leaves nothing of the agent behind.
fn agent_process_refuses_bad_configuration(binary: &str, extra: &[&str], bad_option: (&str, &str)) {
    let agent = util::agent_name(&format!("bad-config-{binary}"));
    let (_dir, broken) = broken_scenario();
    let with = |config: &str, sets: &[&str], more: &[&str]| -> Vec<String> {
        let mut a = vec!["--config".to_string(), config.to_string()];
        for s in sets {
            a.extend(["--set".to_string(), s.to_string()]);
        }
        a.extend(["--agent".to_string(), agent.clone(), "--iceoryx-config".to_string(), repo("config/iceoryx2.toml")]);
        a.extend(["--exit-with-parent".to_string()]);
        a.extend(extra.iter().chain(more).map(|s| s.to_string()));
        a
    };
    assert_refused(binary, &with(&broken, &[], &[]), &["broken.toml", "radius"]);
    let good = repo("config/sphere-one-finger.toml");
    assert_refused(binary, &with(&good, &["body.gain=\"strong\""], &[]), &["sphere-one-finger.toml", "body.gain"]);
    assert_refused(binary, &with(&good, &["explore.stepz=5"], &[]), &["sphere-one-finger.toml", "stepz"]);
    assert_refused(binary, &with(&good, &[], &[bad_option.0, bad_option.1]), &[bad_option.0]);
    util::assert_nothing_left(&agent);
}

#[test]
fn sm_body_refuses_bad_configuration_with_status_2() {
    agent_process_refuses_bad_configuration("sm-body", &[], ("--retain-contacts", "many"));
}

#[test]
fn sm_mapper_refuses_bad_configuration_with_status_2() {
    agent_process_refuses_bad_configuration("sm-mapper", &[], ("--pending-batches", "0"));
}

#[test]
fn sm_planner_refuses_bad_configuration_with_status_2() {
    agent_process_refuses_bad_configuration("sm-planner", &[], ("--feedback-timeout", "0"));
}

#[test]
fn sm_collect_refuses_bad_configuration_with_status_2() {
    let out = tempfile::tempdir().unwrap();
    let run = out.path().join("run").display().to_string();
    agent_process_refuses_bad_configuration("sm-collect", &["--out", &run], ("--peer-timeout", "0"));
    assert!(!out.path().join("run").exists(), "nothing is written for a bad configuration");
}

#[test]
fn sm_goal_refuses_bad_configuration_and_a_sensation_of_the_wrong_length_with_status_2() {
    agent_process_refuses_bad_configuration("sm-goal", &["--set-id", "1"], ("--timeout", "0"));
    // Three values for a body of 20 fields: refused before any planner is looked for.
    let agent = util::agent_name("bad-sensation");
    let mut args = util::common_args(&agent, util::SMALL);
    args.extend(["--sensation".to_string(), "0.1,0.2,0.3".to_string()]);
    let started = std::time::Instant::now();
    assert_refused("sm-goal", &args, &["--sensation", "3 values", "20 fields", "sphere-one-finger.toml"]);
    assert!(started.elapsed() < std::time::Duration::from_secs(2), "sm-goal looked for a planner first");
    util::assert_nothing_left(&agent);
}

#[test]
fn sm_bench_refuses_bad_configuration_with_status_2() {
    // Refused before any process is started: a good configuration would run the benchmark.
    let (_dir, broken) = broken_scenario();
    assert_refused("sm-bench", &["--config".into(), broken], &["broken.toml", "radius"]);
    let good = repo("config/sphere-one-finger.toml");
    let sets = ["--config".to_string(), good, "--set".into(), "explore.stepz=5".into()];
    assert_refused("sm-bench", &sets, &["sphere-one-finger.toml", "stepz"]);
}

#[test]
fn sm_tap_refuses_bad_configuration_with_status_2() {
    let agent = util::agent_name("bad-config-tap");
    let (_dir, broken) = broken_scenario();
    let tap = |more: &[&str]| -> Vec<String> {
        let mut a = vec!["--agent".to_string(), agent.clone(), "--iceoryx-config".into(), repo("config/iceoryx2.toml")];
        a.extend(more.iter().map(|s| s.to_string()));
        a
    };
    assert_refused("sm-tap", &tap(&["check", "--config", &broken]), &["broken.toml", "radius"]);
    let good = repo("config/sphere-one-finger.toml");
    assert_refused(
        "sm-tap",
        &tap(&["check", "--config", &good, "--set", "map.delta=\"x\""]),
        &["sphere-one-finger.toml", "map.delta"],
    );
    assert_refused("sm-tap", &tap(&["wait-ready", "--roles", "body,brain", "--timeout", "1"]), &["brain"]);
    assert_refused("sm-tap", &tap(&["watch", "nonsense"]), &["nonsense"]);
    // A good scenario passes and prints its fingerprint.
    let o = Command::new(util::bin("sm-tap")).args(tap(&["check", "--config", &good])).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("sphere-one-finger "), "{:?}", o.stdout);
    util::assert_nothing_left(&agent);
}

#[test]
fn sm_batch_refuses_bad_configuration_with_status_2() {
    let (_dir, broken) = broken_scenario();
    let out = tempfile::tempdir().unwrap();
    let run = out.path().join("run").display().to_string();
    assert_refused("sm-batch", &["--config".into(), broken, "--out".into(), run.clone()], &["broken.toml", "radius"]);
    let good = repo("config/sphere-one-finger.toml");
    let args = ["--config".to_string(), good, "--out".into(), run, "--threads".into(), "many".into()];
    assert_refused("sm-batch", &args, &["--threads"]);
    assert!(!out.path().join("run").exists());
}
