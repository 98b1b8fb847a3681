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
