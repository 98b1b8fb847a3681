//! Helpers of the agent's integration tests: an agent of real processes under a per-test iceoryx2
//! prefix, its statuses, signals, and the check that nothing of it is left.

#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use sensorimotor::ipc::service::{self, Agent, Role};
use sensorimotor::process::tap;

pub fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

pub fn bin(name: &str) -> PathBuf {
    PathBuf::from(match name {
        "sm-body" => env!("CARGO_BIN_EXE_sm-body"),
        "sm-mapper" => env!("CARGO_BIN_EXE_sm-mapper"),
        "sm-planner" => env!("CARGO_BIN_EXE_sm-planner"),
        "sm-collect" => env!("CARGO_BIN_EXE_sm-collect"),
        "sm-tap" => env!("CARGO_BIN_EXE_sm-tap"),
        "sm-goal" => env!("CARGO_BIN_EXE_sm-goal"),
        "sm-record" => env!("CARGO_BIN_EXE_sm-record"),
        "sm-replay" => env!("CARGO_BIN_EXE_sm-replay"),
        "sm-export" => env!("CARGO_BIN_EXE_sm-export"),
        "sm-hostile" => env!("CARGO_BIN_EXE_sm-hostile"),
        "sm-batch" => env!("CARGO_BIN_EXE_sm-batch"),
        "sm-bench" => env!("CARGO_BIN_EXE_sm-bench"),
        other => panic!("no binary {other}"),
    })
}

/// A scenario small enough for a test: ~1500 contacts, 200 kernel sets.
pub const SMALL: &[&str] = &["explore.walks=4", "explore.steps=50000", "map.targets=200"];

/// A unique agent name for this test (no `_`).
pub fn agent_name(test: &str) -> String {
    format!("t-{}-{}", test.replace('_', "-"), std::process::id())
}

/// `scripts/run.sh` on the one-tip sphere with `sets`, into `out`, under `agent`, on this test
/// build's binaries, quietly (stdout to /dev/null; stderr left to the caller).
pub fn run_script(agent: &str, out: &Path, sets: &[&str]) -> Command {
    let mut cmd = Command::new(repo("scripts/run.sh"));
    cmd.arg(repo("config/sphere-one-finger.toml")).arg("--out").arg(out).args([
        "--agent",
        agent,
        "--no-build",
        "--quiet",
    ]);
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd.env("SM_BIN_DIR", bin("sm-body").parent().unwrap()).stdout(Stdio::null());
    cmd
}

/// `--config ... --set ... --agent ... --iceoryx-config ... --exit-with-parent`.
pub fn common_args(agent: &str, sets: &[&str]) -> Vec<String> {
    let mut a = vec!["--config".to_string(), repo("config/sphere-one-finger.toml").display().to_string()];
    for s in sets {
        a.push("--set".into());
        a.push(s.to_string());
    }
    a.extend([
        "--agent".to_string(),
        agent.to_string(),
        "--iceoryx-config".to_string(),
        repo("config/iceoryx2.toml").display().to_string(),
        "--exit-with-parent".to_string(),
    ]);
    a
}

pub fn iceoryx(agent: &str) -> Agent {
    Agent::new(agent, Some(&repo("config/iceoryx2.toml"))).expect("agent")
}

/// The processes of one test, killed at the end whatever happens.
pub struct Procs {
    pub agent: String,
    pub dir: tempfile::TempDir,
    pub children: Vec<(String, Child)>,
}

impl Procs {
    pub fn new(test: &str) -> Procs {
        Procs { agent: agent_name(test), dir: tempfile::tempdir().expect("temp dir"), children: Vec::new() }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// Starts `binary` with `args`, stderr to `<dir>/<log>.log`.
    pub fn spawn(&mut self, binary: &str, args: &[String], log: &str) -> u32 {
        let err = std::fs::File::create(self.path(&format!("{log}.log"))).expect("log file");
        let child = Command::new(bin(binary)).args(args).stdout(Stdio::null()).stderr(err).spawn().expect("spawn");
        let pid = child.id();
        self.children.push((log.to_string(), child));
        pid
    }

    pub fn child(&mut self, log: &str) -> &mut Child {
        &mut self.children.iter_mut().find(|(l, _)| l == log).expect("child").1
    }

    pub fn alive(&mut self, log: &str) -> bool {
        matches!(self.child(log).try_wait(), Ok(None))
    }

    pub fn log(&self, log: &str) -> String {
        std::fs::read_to_string(self.path(&format!("{log}.log"))).unwrap_or_default()
    }

    pub fn logs(&self) -> String {
        let mut out = String::new();
        for (l, _) in &self.children {
            out.push_str(&format!("--- {l}\n{}\n", self.log(l)));
        }
        out
    }

    /// Sends SIGTERM to every child and reaps them; returns their exit statuses.
    pub fn stop_all(&mut self) -> Vec<(String, Option<ExitStatus>)> {
        for (_, c) in &self.children {
            signal(c.id(), "TERM");
        }
        let mut out = Vec::new();
        for (l, c) in self.children.iter_mut() {
            out.push((l.clone(), wait_for(c, Duration::from_secs(10))));
        }
        self.children.clear();
        out
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, c) in self.children.iter_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = service::remove_agent_leftovers(&iceoryx(&self.agent));
    }
}

pub fn signal(pid: u32, name: &str) {
    let _ = Command::new("kill").arg(format!("-{name}")).arg(pid.to_string()).status();
}

/// Waits for a child to exit (SIGKILL after `timeout`); None if it had to be killed.
pub fn wait_for(c: &mut Child, timeout: Duration) -> Option<ExitStatus> {
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        if let Ok(Some(s)) = c.try_wait() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = c.kill();
    let _ = c.wait();
    None
}

/// Every role's latest counters (and "state", "pid", "sequence" as extra keys).
pub fn statuses(agent: &str) -> HashMap<String, HashMap<String, u64>> {
    let mut out = HashMap::new();
    if let Ok(list) = tap::statuses(&iceoryx(agent), Duration::from_millis(300)) {
        for (role, s) in list {
            let mut m: HashMap<String, u64> = s.counters().into_iter().collect();
            m.insert("state".into(), s.state as u64);
            m.insert("pid".into(), s.pid as u64);
            m.insert("sequence".into(), s.envelope.sequence);
            out.insert(role.name().to_string(), m);
        }
    }
    out
}

pub fn counter(st: &HashMap<String, HashMap<String, u64>>, role: &str, name: &str) -> u64 {
    st.get(role).and_then(|m| m.get(name)).copied().unwrap_or(0)
}

/// Polls the statuses until `ok` holds (panics with the logs after `timeout`).
pub fn wait_until(
    procs: &Procs,
    what: &str,
    timeout: Duration,
    ok: impl Fn(&HashMap<String, HashMap<String, u64>>) -> bool,
) -> HashMap<String, HashMap<String, u64>> {
    let until = Instant::now() + timeout;
    loop {
        let st = statuses(&procs.agent);
        if ok(&st) {
            return st;
        }
        if Instant::now() > until {
            panic!("timed out waiting for {what}; statuses {st:?}\n{}", procs.logs());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Waits until every role in `roles` reports ready.
pub fn wait_ready(procs: &Procs, roles: &[Role]) {
    if let Err(e) = tap::wait_ready(&iceoryx(&procs.agent), roles, Duration::from_secs(30)) {
        panic!("{e}\n{}", procs.logs());
    }
}

/// No live node of the agent, and — after removing what iceoryx2 keeps on purpose — no file of
/// its prefix in /dev/shm or under /tmp/iceoryx2.
pub fn assert_nothing_left(agent: &str) {
    let a = iceoryx(agent);
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        let alive: Vec<_> = service::list_nodes(&a).unwrap_or_default().into_iter().filter(|n| n.alive).collect();
        if alive.is_empty() {
            break;
        }
        assert!(Instant::now() < until, "nodes still alive: {alive:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
    let left = service::remove_agent_leftovers(&a).expect("cleanup");
    assert!(left.is_empty(), "files of {} left: {left:?}", a.prefix());
}

/// `sm-batch --mapper online` on the same scenario, for comparison.
pub fn batch_reference(dir: &Path, sets: &[&str]) -> PathBuf {
    let out = dir.join("batch");
    let mut args = vec![
        "--config".to_string(),
        repo("config/sphere-one-finger.toml").display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "--mapper".into(),
        "online".into(),
        "--quiet".into(),
    ];
    for s in sets {
        args.push("--set".into());
        args.push(s.to_string());
    }
    let o = Command::new(bin("sm-batch")).args(&args).output().expect("sm-batch");
    assert!(o.status.success(), "sm-batch: {}", String::from_utf8_lossy(&o.stderr));
    out
}

/// The columns of kernel_sets.csv that describe the map itself (id, size, target sensation).
pub fn map_columns(run: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("kernel_sets.csv")).expect("kernel_sets.csv");
    let header: Vec<&str> = text.lines().next().unwrap_or("").split(',').collect();
    let keep: Vec<usize> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| **h == "id" || **h == "size" || (h.starts_with('s') && h[1..].parse::<u32>().is_ok()))
        .map(|(i, _)| i)
        .collect();
    text.lines()
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells.get(i).copied().unwrap_or("")).collect::<Vec<_>>().join(",")
        })
        .collect()
}

pub fn metrics(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("metrics.json")).expect("metrics.json")).expect("json")
}
