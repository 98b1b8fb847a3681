//! Attaching analysis to a live agent: the Rust subscriber example and `sm-tap` against real
//! processes, each test under its own iceoryx2 prefix.

mod util;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use sensorimotor::ipc::service::Role;
use util::*;

/// An example program, built by `cargo test` next to this test's own binary.
fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test binary");
    let path = exe.parent().and_then(|deps| deps.parent()).expect("target dir").join("examples").join(name);
    assert!(
        path.exists(),
        "{} is missing: `cargo test` builds the examples, `--test NAME` alone does not",
        path.display()
    );
    path
}

/// The example subscriber sees every batch of the exploration, the totals the body counts, and
/// the whole map feed.
#[test]
fn the_subscriber_example_reads_the_whole_exploration_and_the_map() {
    let mut procs = Procs::new("subscriber-example");
    let args = common_args(&procs.agent, SMALL);
    procs.spawn("sm-body", &args, "body");
    procs.spawn("sm-mapper", &args, "mapper");
    wait_ready(&procs, &[Role::Body, Role::Mapper]);

    let mut reader = Command::new(example("subscribe"))
        .args([&procs.agent, "60", "200000"])
        .env("SM_ICEORYX_CONFIG", repo("config/iceoryx2.toml"))
        .stdout(Stdio::piped())
        .spawn()
        .expect("the example runs");
    let mut lines = BufReader::new(reader.stdout.take().expect("stdout")).lines();
    let first = lines.next().expect("a first line").expect("text");
    assert_eq!(first, format!("subscribed to agent {}", procs.agent));
    // Only now the babbling starts, so the reader sees it from its first batch.
    procs.spawn("sm-planner", &args, "planner");
    let out: Vec<String> = lines.map_while(Result::ok).collect();
    assert!(wait_for(&mut reader, Duration::from_secs(30)).is_some_and(|s| s.success()), "{out:?}");
    let st = wait_until(&procs, "the map", Duration::from_secs(30), |st| counter(st, "mapper", "kernel_sets") > 0);

    let total = out.last().expect("a totals line");
    let contacts = counter(&st, "body", "contacts");
    let batches = counter(&st, "body", "sample_batches");
    let expected = format!(
        "total: {batches} batches, 200000 motor samples, {contacts} contacts, 0 missed batches; map: {} kernel sets, {} members",
        counter(&st, "mapper", "kernel_sets"),
        counter(&st, "mapper", "members"),
    );
    assert_eq!(total, &expected, "{}", procs.logs());
    assert!(contacts > 1000 && batches >= 4, "{total}");
    procs.stop_all();
    assert_nothing_left(&procs.agent);
}

/// `sm-tap echo` prints whole, decoded batches in order; `sm-tap hz` measures the stream; and a
/// tap stopped with SIGSTOP for the whole exploration costs the agent nothing: every motor
/// sample reaches the mapper.
#[test]
fn tap_echo_decodes_hz_measures_and_a_stopped_tap_holds_nothing_back() {
    let mut procs = Procs::new("tap-echo-hz");
    let args = common_args(&procs.agent, SMALL);
    procs.spawn("sm-body", &args, "body");
    procs.spawn("sm-mapper", &args, "mapper");
    wait_ready(&procs, &[Role::Body, Role::Mapper]);
    let tap = |extra: &[&str]| {
        let mut c = Command::new(bin("sm-tap"));
        c.args(["--agent", &procs.agent, "--iceoryx-config"]).arg(repo("config/iceoryx2.toml")).args(extra);
        c.stdout(Stdio::piped()).stderr(Stdio::piped());
        c
    };
    let echo = tap(&["echo", "samples", "--count", "5", "--records", "2", "--seconds", "60"]).spawn().expect("echo");
    let hz = tap(&["hz", "samples", "changes", "--seconds", "3"]).spawn().expect("hz");
    let stopped = tap(&["hz", "--seconds", "120"]).spawn().expect("a second hz");
    std::thread::sleep(Duration::from_millis(300));
    signal(stopped.id(), "STOP");
    procs.spawn("sm-planner", &args, "planner");

    let echo = echo.wait_with_output().expect("echo ends");
    assert!(echo.status.success(), "{}", String::from_utf8_lossy(&echo.stderr));
    let lines: Vec<serde_json::Value> =
        String::from_utf8_lossy(&echo.stdout).lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect();
    assert_eq!(lines.len(), 5);
    for (i, l) in lines.iter().enumerate() {
        assert_eq!(l["service"], "sm/body/samples");
        assert_eq!(
            l["header"]["envelope"]["sequence"],
            lines[0]["header"]["envelope"]["sequence"].as_u64().unwrap() + i as u64
        );
        assert_eq!(l["header"]["fields"], 20);
        assert_eq!(l["count"], l["header"]["contacts"]);
        assert_eq!(l["records"].as_array().unwrap().len(), l["count"].as_u64().unwrap().min(2) as usize);
        assert_eq!(l["records"][0]["motor"].as_array().map(Vec::len), Some(6));
    }
    assert!(String::from_utf8_lossy(&echo.stderr).contains("5 messages printed, 0 missed"));

    let hz = hz.wait_with_output().expect("hz ends");
    let text = String::from_utf8_lossy(&hz.stdout);
    let rows: Vec<Vec<&str>> =
        text.lines().filter(|l| l.starts_with("sm/body/samples")).map(|l| l.split_whitespace().collect()).collect();
    assert!(rows.len() >= 2, "{text}");
    let samples: f64 = rows.iter().map(|r| r[3].parse::<f64>().unwrap_or(0.0)).sum();
    assert!(samples > 0.0 && rows.iter().all(|r| r[6] == "0"), "{text}");

    let st = wait_until(&procs, "the map", Duration::from_secs(60), |st| counter(st, "mapper", "kernel_sets") > 0);
    assert_eq!(counter(&st, "mapper", "samples_ingested"), 200_000);
    assert_eq!(counter(&st, "body", "samples"), 200_000);
    let mut stopped = stopped;
    signal(stopped.id(), "CONT");
    signal(stopped.id(), "TERM");
    assert!(wait_for(&mut stopped, Duration::from_secs(10)).is_some());
    procs.stop_all();
    assert_nothing_left(&procs.agent);
}

/// `run.sh --live`: while the agent explores, growth.csv gains rows between the milestones (the
/// map as it stood) and representation.png shows that map, always a whole PNG; at the end
/// growth.csv holds the milestones only and no partial figure is left.
#[test]
fn live_growth_files_follow_the_map_while_it_grows() {
    let agent = agent_name("live");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut run = Command::new(repo("scripts/run.sh"))
        .arg(repo("config/sphere-one-finger.toml"))
        .arg("--out")
        .arg(&out)
        .args(["--agent", &agent, "--no-build", "--quiet", "--live", "0.1"])
        .args(["--set", "explore.walks=4", "--set", "explore.steps=2500000", "--set", "map.targets=200"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("run.sh");
    let milestones = [100_000u64, 1_000_000, 10_000_000];
    let mut between = Vec::new();
    let mut live_pictures = 0;
    while run.try_wait().expect("run.sh").is_none() {
        // Before the final tables (kernel_sets.csv is written before the final figures).
        if !out.join("kernel_sets.csv").exists() {
            if let Ok(png) = std::fs::read(out.join("representation.png")) {
                assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "a figure read half written");
                assert_eq!(&png[png.len() - 8..], b"IEND\xaeB`\x82", "a figure read half written");
                live_pictures += 1;
            }
        }
        if let Ok(text) = std::fs::read_to_string(out.join("growth.csv")) {
            for row in text.lines().skip(1) {
                let samples: u64 = row.split(',').next().and_then(|v| v.parse().ok()).unwrap_or(0);
                if samples > 0 && !milestones.contains(&samples) && !between.contains(&samples) {
                    between.push(samples);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(run.wait().unwrap().success());
    assert!(!between.is_empty(), "no live row seen");
    assert!(live_pictures > 0, "no live representation.png seen");
    let partial: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(partial.is_empty(), "{partial:?}");
    assert!(between.iter().all(|&s| s < 10_000_000), "{between:?}");
    let m = metrics(&out);
    assert!(m["processes"]["collect"]["live_refreshes"].as_u64().unwrap() >= 1);
    let rows: Vec<u64> = std::fs::read_to_string(out.join("growth.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|r| r.split(',').next().unwrap().parse().unwrap())
        .collect();
    // The milestones that had a map: δ is fixed after 20 000 contacts (about 2.8 M samples), so
    // 10^5 and 10^6 have none.
    assert_eq!(rows, [10_000_000]);
    assert_nothing_left(&agent);
}

/// `sm-tap watch SERVICE` started and held until it says it watches (true) or exits (false:
/// refused, its stderr kept).
fn watch_tap(agent: &str, service: &str) -> (std::process::Child, bool) {
    let mut c = Command::new(bin("sm-tap"))
        .args(["--agent", agent, "--iceoryx-config"])
        .arg(repo("config/iceoryx2.toml"))
        .args(["watch", service, "--seconds", "120"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("sm-tap");
    let mut first = String::new();
    let _ = BufReader::new(c.stdout.as_mut().expect("stdout")).read_line(&mut first);
    (c, first.starts_with("watching"))
}

/// Taps fill the places the snapshot-request service leaves to tools (two subscribers); the next
/// one is refused with a message naming the service and the limit, before and after the mapper
/// is SIGKILLed; and the restarted mapper still finds its own place and comes up. `hz` says that
/// it could not measure the service and measures the rest; `echo` exits with the same error.
#[test]
fn taps_never_take_the_place_of_a_restarted_mapper() {
    let mut procs = Procs::new("tap-places");
    let args = common_args(&procs.agent, SMALL);
    procs.spawn("sm-body", &args, "body");
    procs.spawn("sm-mapper", &args, "mapper");
    procs.spawn("sm-planner", &args, "planner");
    wait_ready(&procs, &[Role::Body, Role::Mapper, Role::Planner]);
    let places = sensorimotor::ipc::service::qos::SNAPSHOT_REQUESTS.subscribers.outside;
    let mut taps = Vec::new();
    let mut refusals = Vec::new();
    let agent = procs.agent.clone();
    let fill = |taps: &mut Vec<std::process::Child>, refusals: &mut Vec<String>| loop {
        let (tap, watching) = watch_tap(&agent, "requests");
        if watching {
            taps.push(tap);
            assert!(taps.len() <= places, "more taps than places for tools on sm/map/requests");
            continue;
        }
        let out = tap.wait_with_output().expect("the refused tap ends");
        assert_eq!(out.status.code(), Some(1));
        refusals.push(String::from_utf8_lossy(&out.stderr).into_owned());
        break;
    };
    fill(&mut taps, &mut refusals);
    assert_eq!(taps.len(), places);

    // With the mapper dead, its place is free: a tap still may not take it.
    procs.child("mapper").kill().unwrap();
    procs.child("mapper").wait().unwrap();
    procs.children.retain(|(l, _)| l != "mapper");
    fill(&mut taps, &mut refusals);
    assert_eq!(taps.len(), places);
    for r in &refusals {
        assert!(
            r.contains("service sm/map/requests: no subscriber place left for a tool")
                && r.contains(&format!("its {places} places for processes other than the agent's own are taken")),
            "{r}"
        );
    }
    let tap = |extra: &[&str]| {
        Command::new(bin("sm-tap"))
            .args(["--agent", &procs.agent, "--iceoryx-config"])
            .arg(repo("config/iceoryx2.toml"))
            .args(extra)
            .output()
            .expect("sm-tap")
    };
    let echo = tap(&["echo", "requests", "--seconds", "1"]);
    assert_eq!(echo.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&echo.stderr).contains("no subscriber place left"), "{echo:?}");
    let hz = tap(&["hz", "requests", "status/body", "--seconds", "1.2", "--interval", "0.5"]);
    assert!(hz.status.success(), "{hz:?}");
    let (out, err) = (String::from_utf8_lossy(&hz.stdout), String::from_utf8_lossy(&hz.stderr));
    assert!(err.contains("sm/map/requests not measured") && err.contains("no subscriber place left"), "{err}");
    assert!(out.contains("sm/status/body") && !out.contains("sm/map/requests"), "{out}");

    let mapper = procs.spawn("sm-mapper", &args, "mapper2");
    wait_until(&procs, "the restarted mapper ready", Duration::from_secs(30), |st| {
        let state = counter(st, "mapper", "state") as u32;
        counter(st, "mapper", "pid") == mapper as u64 && state != 1 && state != 6
    });
    std::thread::sleep(Duration::from_millis(300));
    assert!(procs.alive("mapper2"), "{}", procs.logs());
    for mut t in taps {
        signal(t.id(), "TERM");
        assert!(wait_for(&mut t, Duration::from_secs(10)).is_some());
    }
    procs.stop_all();
    assert_nothing_left(&procs.agent);
}
