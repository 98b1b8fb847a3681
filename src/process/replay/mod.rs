//! `sm-replay`: a recording back into a fresh agent, which writes a run folder. This process
//! plays the body (the recorded sample and truth batches, within the mapper's credit: `stream`);
//! it starts a fresh `sm-mapper` (snapshot and growth in `OUT/agent/`) and an `sm-collect
//! --no-plan` (the run folder) under an agent of its own, and stops them at the end.
//!
//! The mapper then ingests the same experience in the same order as the original one, so it
//! builds the same map, byte for byte; with `--set map.…` another mapper setting is tried on
//! exactly the same experience. What fixed the experience (the arm, the body, the exploration)
//! cannot be changed in a replay. The batches after the exploration's end (the original run's
//! planned move) are held until the collector has taken the map, as in the original run, and then
//! played too, so that the mapper's final snapshot matches the original's.

mod stream;

pub use stream::{Pace, ReplayCounters};

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::agent_log;
use crate::config::Config;
use crate::ipc::service::{self, Agent, Role};
use crate::ipc::wire::{state, values_from, Origin, SampleHeader};
use crate::process::{startup, AgentError, CommonOptions, Peers, Runtime, INFO};
use crate::recording::Recording;

/// Sections of the scenario a replay may change: the agent's, not the experience's.
pub const REPLAY_SETTABLE: &[&str] = &["map.", "embed.", "plan.", "seed"];

/// What to replay and where.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub recording: PathBuf,
    pub out: PathBuf,
    pub pace: Pace,
    /// Overrides of the recorded scenario (only [`REPLAY_SETTABLE`] keys).
    pub sets: Vec<String>,
    /// The scenario, for a recording that carries none.
    pub config: Option<PathBuf>,
    pub agent: String,
    pub iceoryx_config: Option<PathBuf>,
    /// Where `sm-mapper` and `sm-collect` are.
    pub bin_dir: PathBuf,
    pub quiet: bool,
}

/// What a replay did.
#[derive(Debug, Clone)]
pub struct ReplayReport {
    pub counters: ReplayCounters,
    pub collect: Option<ExitStatus>,
    pub seconds: f64,
}

/// The scenario of the replay: the recording's (or `--config`), written to `OUT/agent/`, with
/// the overrides.
fn scenario(options: &ReplayOptions, recording: &Recording, dir: &Path) -> Result<(PathBuf, Config), AgentError> {
    for s in &options.sets {
        let key = s.split('=').next().unwrap_or("").trim();
        if !REPLAY_SETTABLE.iter().any(|p| key.starts_with(p)) {
            let reason = format!(
                "{key} fixed the recorded experience; a replay may set only {} keys",
                REPLAY_SETTABLE.join(", ")
            );
            return Err(AgentError::BadArgument { argument: "--set", reason });
        }
    }
    let path = match (&options.config, recording.config_toml()?) {
        (Some(path), _) => path.clone(),
        (None, Some(toml)) => {
            let path = dir.join("recorded-config.toml");
            std::fs::write(&path, toml)
                .map_err(|e| AgentError::BadArgument { argument: "--out", reason: e.to_string() })?;
            path
        }
        (None, None) => {
            let reason = "the recording carries no scenario (recorded without --config): give --config".to_string();
            return Err(AgentError::BadArgument { argument: "--recording", reason });
        }
    };
    let config = Config::load(&path, &options.sets)?;
    Ok((path, config))
}

fn spawn(options: &ReplayOptions, binary: &str, args: &[String], log: Option<&Path>) -> Result<Child, AgentError> {
    let path = options.bin_dir.join(binary);
    let stderr = match log {
        Some(log) => Stdio::from(
            std::fs::File::create(log)
                .map_err(|e| AgentError::BadArgument { argument: "--out", reason: e.to_string() })?,
        ),
        None => Stdio::inherit(),
    };
    Command::new(&path)
        .args(args)
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .map_err(|e| AgentError::BadArgument { argument: "sm-replay", reason: format!("{}: {e}", path.display()) })
}

/// Replays `options.recording` into a fresh mapper and collector.
pub fn replay(options: &ReplayOptions) -> Result<ReplayReport, AgentError> {
    let started = Instant::now();
    let recording = Recording::open(&options.recording)?;
    let state_dir = options.out.join("agent");
    std::fs::create_dir_all(&state_dir)
        .map_err(|e| AgentError::BadArgument { argument: "--out", reason: e.to_string() })?;
    let (config_path, config) = scenario(options, &recording, &state_dir)?;
    let mut common = vec!["--config".to_string(), config_path.display().to_string()];
    for s in &options.sets {
        common.extend(["--set".to_string(), s.clone()]);
    }
    common.extend(["--agent".to_string(), options.agent.clone(), "--exit-with-parent".to_string()]);
    if let Some(c) = &options.iceoryx_config {
        common.extend(["--iceoryx-config".to_string(), c.display().to_string()]);
    }
    let _ = std::fs::remove_file(state_dir.join("mapper.snapshot"));
    let _ = std::fs::remove_file(state_dir.join("mapper.snapshot.stream.json"));
    let snapshot = state_dir.join("mapper.snapshot").display().to_string();
    let mapper_args = [common.clone(), vec!["--growth".into(), "--snapshot".into(), snapshot]].concat();
    let mut children = Children {
        mapper: Some(spawn(options, "sm-mapper", &mapper_args, Some(&state_dir.join("mapper.log")))?),
        collect: None,
    };

    let common_options = CommonOptions {
        agent: options.agent.clone(),
        iceoryx_config: options.iceoryx_config.clone(),
        exit_with_parent: false,
        config_source: format!("{} (replay of {})", config_path.display(), options.recording.display()),
    };
    let (mut rt, mut peers) = startup::join(Role::Body, &config, &common_options)?;
    let ports = stream::Ports::open(&rt.node)?;
    let mut player = stream::Player::new(options.pace);
    startup::announce_ready(&rt, &format!("replaying {}", options.recording.display()));
    wait_until(&mut rt, &mut peers, &ports, &mut player, &mut children, "the mapper's first credit", |p, _, _| {
        p.has_mapper()
    })?;

    let mut collect_args =
        [common, vec!["--out".into(), options.out.display().to_string(), "--no-plan".into()]].concat();
    if options.quiet {
        collect_args.push("--quiet".into());
    }
    let log = state_dir.join("collect.log");
    children.collect = Some(spawn(options, "sm-collect", &collect_args, options.quiet.then_some(log.as_path()))?);
    wait_until(&mut rt, &mut peers, &ports, &mut player, &mut children, "the collector", |_, peers, _| {
        peers.get_any(Role::Collect).is_some_and(|s| s.state != state::STARTING)
    })?;

    let explore = config.explore;
    let mut explored = false;
    let mut failure = None;
    recording.for_each(|m| {
        if m.service.short == "samples" && explored && children.collect_running() {
            // The original collector took the map before the planned move: so does this one.
            if let Err(e) =
                wait_until(&mut rt, &mut peers, &ports, &mut player, &mut children, "the collector's map", |_, _, c| {
                    !c.collect_running()
                })
            {
                failure = Some(e);
                return false;
            }
        }
        if !player.play(&mut rt, &mut peers, &ports, &m) {
            failure = Some(AgentError::StoppedEarly { reason: "signal" });
            return false;
        }
        if m.service.short == "samples" {
            let ends = values_from::<SampleHeader>(m.header).is_some_and(|h| {
                h[0].origin == Origin::Babble as u32
                    && h[0].walk + 1 == explore.walks
                    && h[0].first_step + h[0].executed == explore.steps
            });
            explored |= ends;
        }
        true
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    agent_log!(
        INFO,
        "body",
        "replayed {} sample batches ({} samples)",
        player.counters.sample_batches,
        player.counters.samples
    );
    wait_until(
        &mut rt,
        &mut peers,
        &ports,
        &mut player,
        &mut children,
        "the mapper's last acknowledgement",
        |p, _, _| p.unacked_samples() == 0,
    )?;
    wait_until(&mut rt, &mut peers, &ports, &mut player, &mut children, "the collector's end", |_, _, c| {
        !c.collect_running()
    })?;
    let collect = children.collect.as_mut().and_then(|c| c.wait().ok());
    children.stop_mapper();
    player.publish_status(&mut rt, &peers, true, true);
    drop((ports, peers, rt));
    let _ = service::remove_agent_leftovers(&Agent::new(&options.agent, options.iceoryx_config.as_deref())?);
    Ok(ReplayReport { counters: player.counters.clone(), collect, seconds: started.elapsed().as_secs_f64() })
}

struct Children {
    mapper: Option<Child>,
    collect: Option<Child>,
}

impl Children {
    fn collect_running(&mut self) -> bool {
        self.collect.as_mut().is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    }

    fn mapper_running(&mut self) -> bool {
        self.mapper.as_mut().is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    }

    /// SIGTERM (the mapper saves its last snapshot), then a wait of up to 30 s.
    fn stop_mapper(&mut self) {
        let Some(mut m) = self.mapper.take() else { return };
        let _ = Command::new("kill").arg("-TERM").arg(m.id().to_string()).status();
        let until = Instant::now() + Duration::from_secs(30);
        while Instant::now() < until && matches!(m.try_wait(), Ok(None)) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = m.kill();
        let _ = m.wait();
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for c in [self.collect.as_mut(), self.mapper.as_mut()].into_iter().flatten() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Keeps the body's side going (credits, status) until `done` holds; an error if a child died
/// first, on a signal, or after ten minutes.
fn wait_until(
    rt: &mut Runtime,
    peers: &mut Peers,
    ports: &stream::Ports,
    player: &mut stream::Player,
    children: &mut Children,
    what: &str,
    done: impl Fn(&stream::Player, &Peers, &mut Children) -> bool,
) -> Result<(), AgentError> {
    let until = Instant::now() + Duration::from_secs(600);
    loop {
        player.take_acks(rt, ports);
        peers.poll_mismatch(rt.fingerprint);
        player.publish_status(rt, peers, false, false);
        if done(player, peers, children) {
            return Ok(());
        }
        if !children.mapper_running() {
            return Err(AgentError::StoppedEarly { reason: "the mapper exited (see OUT/agent/mapper.log)" });
        }
        if rt.should_stop().is_some() {
            return Err(AgentError::StoppedEarly { reason: "signal" });
        }
        if Instant::now() > until {
            return Err(AgentError::TimedOut { what: what.to_string() });
        }
        rt.sleep(Duration::from_millis(5));
    }
}
