//! Hostile input on the sample stream, against the real processes: a mapper following a broken
//! sender refuses each bad batch for its reason and keeps the ledger; a stranger there before
//! the body is never followed; a stranger's commands move no arm; a stranger flooding a
//! running agent is refused as foreign, the map is the clean run's and the ledger balances.

mod util;

use std::process::{Command, Stdio};
use std::time::Duration;

use sensorimotor::config::Config;
use sensorimotor::ipc::service::Role;
use sensorimotor::process::hostile::{send_script, Defect};
use util::*;

/// The mapper alone, fed by a sender whose stream is the one it follows: every kind of bad batch
/// refused and counted by reason, gaps counted as lost, duplicates and reordered batches as
/// duplicates, foreign envelopes apart; the ledger's positions add up; the mapper keeps running.
#[test]
fn a_broken_sender_is_refused_batch_by_batch_and_counted_by_reason() {
    let mut p = Procs::new("hostile-stream");
    let args = common_args(&p.agent, SMALL);
    p.spawn("sm-mapper", &args, "mapper");
    wait_ready(&p, &[Role::Mapper]);
    let config =
        Config::load(&repo("config/sphere-one-finger.toml"), &SMALL.iter().map(|s| s.to_string()).collect::<Vec<_>>())
            .unwrap();
    let script = [
        (Defect::None, 0),
        (Defect::None, 1),
        (Defect::NanAngle, 2),
        (Defect::InfiniteSensation, 3),
        (Defect::AngleOffTorus, 4),
        (Defect::SensationAboveOne, 5),
        (Defect::WrongFields, 6),
        (Defect::WrongContacts, 7),
        (Defect::None, 1),  // a duplicate
        (Defect::None, 10), // 8 and 9 never arrive
        (Defect::None, 9),  // too late: reordered, taken as a duplicate
        (Defect::WrongFingerprint, 11),
        (Defect::WrongProtocol, 11),
        (Defect::None, 11),
    ];
    let sent = send_script(&iceoryx(&p.agent), &config, &script).unwrap();
    assert_eq!(sent, script.len() as u64);
    let st =
        wait_until(&p, "the script judged", Duration::from_secs(20), |s| counter(s, "mapper", "ingested_next") == 12);
    let c = |name| counter(&st, "mapper", name);
    assert_eq!(
        [
            c("ledger_ingested"),
            c("refused_non_finite"),
            c("refused_out_of_range"),
            c("refused_malformed"),
            c("ledger_lost"),
        ],
        [4, 2, 2, 2, 2],
        "{st:?}\n{}",
        p.logs()
    );
    assert_eq!(c("duplicate_batches"), 2, "{st:?}");
    assert_eq!(c("foreign_envelope"), 2, "{st:?}");
    // Refused batches bring no samples: 4 batches of 16.
    assert_eq!(c("samples_ingested"), 64, "{st:?}");
    assert!(p.alive("mapper"), "{}", p.logs());
    for (role, status) in p.stop_all() {
        assert!(status.is_some_and(|s| s.success()), "{role}: {status:?}");
    }
    assert_nothing_left(&p.agent);
}

/// A stranger publishing before the body's first batch, and on through the exploration: the
/// mapper takes none of its batches (its node is not the body's), then follows the body when it
/// comes; the ledger balances with every body batch ingested.
#[test]
fn a_stranger_there_before_the_body_is_never_followed() {
    let mut p = Procs::new("hostile-first");
    let args = common_args(&p.agent, SMALL);
    p.spawn("sm-mapper", &args, "mapper");
    wait_ready(&p, &[Role::Mapper]);
    let mut flood_args: Vec<String> = vec!["--agent".into(), p.agent.clone(), "--config".into()];
    flood_args.push(repo("config/sphere-one-finger.toml").display().to_string());
    flood_args.extend(SMALL.iter().flat_map(|s| ["--set".to_string(), s.to_string()]));
    flood_args.extend(["--rate-hz", "500", "--seed", "3"].map(String::from));
    flood_args.extend(["--iceoryx-config".to_string(), repo("config/iceoryx2.toml").display().to_string()]);
    p.spawn("sm-hostile", &flood_args, "hostile");
    let before = wait_until(&p, "the stranger refused", Duration::from_secs(20), |s| {
        counter(s, "mapper", "foreign_publisher") + counter(s, "mapper", "foreign_envelope") >= 50
    });
    assert_eq!(counter(&before, "mapper", "batches_received"), 0, "a stranger's batch was taken: {before:?}");
    assert_eq!(counter(&before, "mapper", "next_expected"), 0, "{before:?}");
    p.spawn("sm-body", &args, "body");
    p.spawn("sm-planner", &args, "planner");
    let done = wait_until(&p, "the exploration ingested", Duration::from_secs(60), |s| {
        counter(s, "mapper", "exploration_complete") == 1 && counter(s, "body", "batches_unacked") == 0
    });
    let c = |role, name| counter(&done, role, name);
    assert_eq!(c("mapper", "ledger_ingested"), c("body", "batches_created"), "{done:?}");
    assert_eq!(c("mapper", "samples_ingested"), 200_000, "{done:?}");
    assert_eq!(c("mapper", "ledger_lost") + c("mapper", "refused_malformed") + c("mapper", "refused_non_finite"), 0);
    assert!(p.alive("hostile"), "{}", p.logs());
    for (role, status) in p.stop_all() {
        assert!(status.is_some_and(|s| s.success()), "{role}: {status:?}");
    }
    assert_nothing_left(&p.agent);
}

/// Well-formed command batches from a publisher that is not the agent's planner: the body
/// executes none (no arm moves, no babbling position moves, nothing reaches the mapper) and
/// counts them; the planner's own babbling then runs the whole exploration.
#[test]
fn a_strangers_commands_move_no_arm() {
    use sensorimotor::ipc::service::{self, names, qos};
    use sensorimotor::ipc::wire::{CommandHeader, Envelope, Kind, MotorCommand, Origin};
    let mut p = Procs::new("hostile-commands");
    let args = common_args(&p.agent, SMALL);
    p.spawn("sm-body", &args, "body");
    p.spawn("sm-mapper", &args, "mapper");
    wait_ready(&p, &[Role::Body, Role::Mapper]);
    let config =
        Config::load(&repo("config/sphere-one-finger.toml"), &SMALL.iter().map(|s| s.to_string()).collect::<Vec<_>>())
            .unwrap();
    let agent = iceoryx(&p.agent);
    let node = agent.node("sm-hostile").unwrap();
    let factory = service::open_slices::<MotorCommand, CommandHeader>(&node, names::COMMANDS, qos::COMMANDS).unwrap();
    let publisher = service::slice_publisher(&node, &factory, names::COMMANDS, 1024, 2).unwrap();
    let commands: Vec<MotorCommand> = (0..100).map(|i| MotorCommand { q: [0.01 * i as f64; 6] }).collect();
    for seq in 0..20u64 {
        let header = CommandHeader {
            envelope: Envelope::new(Kind::Commands, config.fingerprint(), 77, seq),
            origin: Origin::Babble as u32,
            _reserved: 0,
            request_id: 0,
            walk: 3,
            first_step: seq * 100,
            count: 100,
        };
        assert!(service::send_slice(&publisher, header, &commands));
        std::thread::sleep(Duration::from_millis(5));
    }
    let st = wait_until(&p, "the stranger's commands refused", Duration::from_secs(10), |s| {
        counter(s, "body", "foreign_commands") == 20
    });
    assert_eq!(
        (
            counter(&st, "body", "samples"),
            counter(&st, "body", "babble_position"),
            counter(&st, "mapper", "batches_received")
        ),
        (0, 0, 0),
        "{st:?}"
    );
    drop(publisher);
    drop(factory);
    drop(node);
    p.spawn("sm-planner", &args, "planner");
    let done = wait_until(&p, "the exploration ingested", Duration::from_secs(60), |s| {
        counter(s, "mapper", "exploration_complete") == 1 && counter(s, "body", "batches_unacked") == 0
    });
    assert_eq!(counter(&done, "mapper", "samples_ingested"), 200_000, "{done:?}");
    assert_eq!(counter(&done, "body", "duplicate_commands"), 0, "{done:?}");
    for (role, status) in p.stop_all() {
        assert!(status.is_some_and(|s| s.success()), "{role}: {status:?}");
    }
    assert_nothing_left(&p.agent);
}

/// 4·10^6 samples: about a second of babbling for the flood to meet.
const LONGER: &[&str] = &["explore.walks=40", "explore.steps=100000", "map.targets=200"];

/// run.sh with a stranger flooding the sample stream all along: its batches are refused as
/// foreign (another publisher, a wrong envelope), the map is byte for byte the clean run's, and
/// the ledger balances with nothing refused or lost of the body's own batches.
#[test]
fn a_stranger_flooding_the_stream_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let launch = |agent: &str, out: &str| {
        run_script(agent, &dir.path().join(out), LONGER).stderr(Stdio::piped()).spawn().expect("run.sh")
    };
    let clean_agent = agent_name("hostile-clean");
    let clean = launch(&clean_agent, "clean").wait_with_output().unwrap();
    assert!(clean.status.success(), "{}", String::from_utf8_lossy(&clean.stderr));

    let agent = agent_name("hostile-flood");
    let run = launch(&agent, "flooded");
    // The stranger joins once the mapper follows the body's stream (a publisher there before
    // the body's first batch would be taken for the body: see docs/choices.md). The statuses are
    // read only once run.sh has started the body: a reader there before its check of the agent
    // name would be taken for another launch's process.
    let until = std::time::Instant::now() + Duration::from_secs(20);
    while std::time::Instant::now() < until && !dir.path().join("flooded/agent/body.log").exists() {
        std::thread::sleep(Duration::from_millis(5));
    }
    while std::time::Instant::now() < until && counter(&statuses(&agent), "mapper", "batches_received") == 0 {
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut flood = Command::new(bin("sm-hostile"))
        .args(["--agent", &agent, "--config"])
        .arg(repo("config/sphere-one-finger.toml"))
        .args(LONGER.iter().flat_map(|s| ["--set", s]))
        .args(["--rate-hz", "2000", "--seed", "7"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let out = run.wait_with_output().unwrap();
    signal(flood.id(), "TERM");
    let flood_status = wait_for(&mut flood, Duration::from_secs(10));
    assert!(flood_status.is_some_and(|s| s.success()), "{flood_status:?}");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let m = metrics(&dir.path().join("flooded"));
    let l = &m["ledger"];
    assert_eq!(l["balanced"], true, "{l}");
    assert_eq!((l["refused_total"].as_u64(), l["lost"].as_u64()), (Some(0), Some(0)), "{l}");
    assert_eq!(l["produced"], l["ingested"], "{l}");
    let foreign = l["foreign"]["other_publisher"].as_u64().unwrap() + l["foreign"]["envelope"].as_u64().unwrap();
    assert!(foreign > 50, "the flood was not seen: {l}");
    assert_eq!(map_columns(&dir.path().join("flooded")), map_columns(&dir.path().join("clean")));
    assert_nothing_left(&agent);
    assert_nothing_left(&clean_agent);
}
