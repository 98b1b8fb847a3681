//! The soak as it runs: its children, the agent's statuses and map, the faults due, the rows of
//! `soak.csv` and `quality.csv`, and how long each killed process took to be back ([`Monitor`]).
//! The soak joins the agent as its analysis role (`sm-collect`'s place), so it may measure the
//! map against the body's truth.

use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::children::{Event, Supervised};
use super::faults::Scheduled;
use super::probe::{Cost, Probe};
use super::SoakOptions;
use crate::agent_log;
use crate::config::Config;
use crate::ipc::service::{self, Agent, Role};
use crate::ipc::wire::Status;
use crate::map::KernelMap;
use crate::pipeline::{self, GrowthPoint};
use crate::process::ledger::Ledger;
use crate::process::lives::Lives;
use crate::process::replica::MapFollower;
use crate::process::{startup, tap, AgentError, CommonOptions, Peers, Runtime, INFO};
use crate::world::Body;

/// The processes whose cost is sampled, in `soak.csv`'s order.
pub(super) const PROCESSES: [&str; 5] = ["body", "mapper", "planner", "tap", "soak"];
pub(super) const BODY: usize = 0;
pub(super) const MAPPER: usize = 1;
pub(super) const PLANNER: usize = 2;
pub(super) const TAP: usize = 3;
const HOSTILE: usize = 4;

/// How long a killed process may take to be back before it is reported as not back.
pub(super) const BACK_TIMEOUT: Duration = Duration::from_secs(30);

/// One row of `soak.csv`.
#[derive(Debug, Clone)]
pub(super) struct Row {
    pub(super) t_s: f64,
    /// The babbling the map holds (a sample position) and the samples the mapper ingested.
    pub(super) samples: u64,
    pub(super) ingested: u64,
    pub(super) kernel_sets: u64,
    pub(super) members: u64,
    pub(super) costs: [Option<Cost>; 5],
    /// Seconds each process had been up (body, mapper, planner, tap, soak).
    pub(super) uptime_s: [f64; 5],
}

/// One row of `quality.csv`.
#[derive(Debug, Clone)]
pub(super) struct QualityRow {
    pub(super) t_s: f64,
    pub(super) point: GrowthPoint,
}

/// One row of `faults.csv`.
#[derive(Debug, Clone)]
pub(super) struct FaultRecord {
    pub(super) t_s: f64,
    pub(super) fault: String,
    /// Seconds until the process killed was back (a new incarnation reporting), if it was.
    pub(super) back_s: Option<f64>,
    pub(super) detail: String,
    /// A process of the agent was killed and its return waited for.
    pub(super) waited_for: bool,
}

/// A killed process being waited for.
pub(super) struct Waiting {
    pub(super) role: Role,
    pub(super) old_incarnation: u64,
    pub(super) at: Instant,
    pub(super) record: usize,
    pub(super) damaged_snapshot: bool,
}

/// Everything the soak keeps while it runs.
pub(super) struct Monitor<'a> {
    pub(super) options: &'a SoakOptions,
    pub(super) config: &'a Config,
    pub(super) body_model: Body,
    pub(super) children: Vec<Supervised>,
    pub(super) rt: Runtime,
    pub(super) peers: Peers,
    pub(super) follower: MapFollower,
    pub(super) lives: Lives,
    pub(super) probe: Probe,
    pub(super) started: Instant,
    pub(super) rows: Vec<Row>,
    pub(super) quality: Vec<QualityRow>,
    pub(super) faults: Vec<FaultRecord>,
    pub(super) schedule: Vec<Scheduled>,
    pub(super) next_fault: usize,
    pub(super) waiting: Vec<Waiting>,
    pub(super) resume_tap_at: Option<Instant>,
    pub(super) last_row: Option<Instant>,
    pub(super) last_quality: Option<Instant>,
    pub(super) quality_requested: Option<f64>,
    pub(super) quality_job: Option<(f64, JoinHandle<GrowthPoint>)>,
    pub(super) snapshot: PathBuf,
    pub(super) launcher_log: Vec<String>,
    pub(super) interrupted: bool,
    pub(super) ledger: Option<Ledger>,
    pub(super) final_map: Option<KernelMap>,
    pub(super) final_statuses: [Option<Status>; 3],
    pub(super) hostile_sent: Option<u64>,
}

impl<'a> Monitor<'a> {
    /// Prepares the folder, starts the agent (body and mapper, then the planner once they are
    /// ready), joins it, then starts the tap and the stranger.
    pub(super) fn start(
        options: &'a SoakOptions,
        config: &'a Config,
        sets: &[String],
    ) -> Result<Monitor<'a>, AgentError> {
        // The folder probed and its space checked first: two snapshots of the map, the tables.
        let needed = crate::report::preflight::estimate_bytes(config, true);
        crate::report::preflight::prepare(&options.out, needed)?;
        let dir = options.out.join("agent");
        crate::report::preflight::prepare(&dir, 0)?;
        for name in [
            "mapper.snapshot",
            "mapper.snapshot.stream.json",
            "mapper.snapshot.prev",
            "mapper.snapshot.stream.json.prev",
        ] {
            let _ = std::fs::remove_file(dir.join(name));
        }
        let agent = Agent::new(&options.agent, options.iceoryx_config.as_deref())?;
        let left = service::remove_agent_leftovers(&agent)?;
        if !left.is_empty() {
            return Err(AgentError::LeftBehind { agent: options.agent.clone(), files: left.len() });
        }
        let mut iox: Vec<String> = Vec::new();
        if let Some(f) = &options.iceoryx_config {
            iox = vec!["--iceoryx-config".into(), f.display().to_string()];
        }
        let mut scenario = vec!["--config".to_string(), options.config_file.display().to_string()];
        scenario.extend(sets.iter().flat_map(|s| ["--set".to_string(), s.clone()]));
        let mut common = scenario.clone();
        common.extend(["--agent".to_string(), options.agent.clone()]);
        common.extend(iox.iter().cloned());
        common.push("--exit-with-parent".into());
        let snapshot = dir.join("mapper.snapshot");
        let bin = |name: &str| options.bin_dir.join(name);
        let child = |name: &'static str, program: &str, args: Vec<String>| {
            Supervised::new(name, bin(program), args, dir.join(format!("{name}.log")), options.max_fast_fails)
        };
        let mut mapper_args = common.clone();
        mapper_args.extend(["--snapshot".to_string(), snapshot.display().to_string()]);
        mapper_args.extend(["--snapshot-every".to_string(), options.snapshot_every.as_secs_f64().to_string()]);
        let mut tap_args = vec!["--agent".to_string(), options.agent.clone()];
        tap_args.extend(iox.iter().cloned());
        tap_args.extend(["hz", "samples", "changes", "--seconds", "0", "--interval", "30"].map(String::from));
        let mut hostile_args = vec!["--agent".to_string(), options.agent.clone()];
        hostile_args.extend(iox.iter().cloned());
        hostile_args.extend(scenario);
        hostile_args.extend(["--rate-hz".to_string(), "200".into(), "--seed".into(), options.seed.to_string()]);
        let mut children = vec![
            child("body", "sm-body", common.clone()),
            child("mapper", "sm-mapper", mapper_args),
            child("planner", "sm-planner", common.clone()),
            child("tap", "sm-tap", tap_args),
            child("hostile", "sm-hostile", hostile_args),
        ];
        children[HOSTILE].restart = false;
        children[BODY].start()?;
        children[MAPPER].start()?;
        tap::wait_ready(&agent, &[Role::Body, Role::Mapper], Duration::from_secs(60))?;
        children[PLANNER].start()?;
        tap::wait_ready(&agent, &[Role::Planner], Duration::from_secs(60))?;
        let common_options = CommonOptions {
            agent: options.agent.clone(),
            iceoryx_config: options.iceoryx_config.clone(),
            exit_with_parent: false,
            config_source: options.config_file.display().to_string(),
        };
        let (rt, peers) = startup::join(Role::Collect, config, &common_options)?;
        let follower = MapFollower::new(&rt.node, config, "soak", rt.incarnation, false)?;
        children[TAP].start()?;
        if options.faults.hostile {
            children[HOSTILE].start()?;
        }
        agent_log!(INFO, "soak", "agent {} up; {} faults planned", options.agent, options.faults.count());
        Ok(Monitor {
            options,
            config,
            body_model: Body::new(config),
            children,
            rt,
            peers,
            follower,
            lives: Lives::default(),
            probe: Probe::default(),
            started: Instant::now(),
            rows: Vec::new(),
            quality: Vec::new(),
            faults: Vec::new(),
            schedule: options.faults.schedule(options.seed),
            next_fault: 0,
            waiting: Vec::new(),
            resume_tap_at: None,
            last_row: None,
            last_quality: None,
            quality_requested: None,
            quality_job: None,
            snapshot,
            launcher_log: Vec::new(),
            interrupted: false,
            ledger: None,
            final_map: None,
            final_statuses: [None, None, None],
            hostile_sent: None,
        })
    }

    pub(super) fn t_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    fn status(&self, role: Role) -> Option<Status> {
        self.peers.get_any(role).copied()
    }

    fn counter(&self, role: Role, name: &str) -> u64 {
        self.status(role).and_then(|s| s.counter(name)).unwrap_or(0)
    }

    /// The run so far, as a fraction: of its duration, or of the exploration's samples.
    fn progress(&self) -> f64 {
        match self.options.duration {
            Some(d) => self.started.elapsed().as_secs_f64() / d.as_secs_f64(),
            None => self.counter(Role::Mapper, "babble_position") as f64 / self.config.explore.samples().max(1) as f64,
        }
    }

    /// One turn: statuses, children, faults, rows. Called until the run is over.
    fn turn(&mut self) -> Result<(), AgentError> {
        self.peers.poll_mismatch(self.rt.fingerprint);
        self.follower.poll();
        let [b, m, p] = [Role::Body, Role::Mapper, Role::Planner].map(|r| self.status(r));
        self.lives.see([b.as_ref(), m.as_ref(), p.as_ref()]);
        self.supervise()?;
        self.check_back();
        let due = self.schedule.get(self.next_fault).is_some_and(|s| self.progress() >= s.at_fraction);
        if due {
            let fault = self.schedule[self.next_fault].fault;
            self.next_fault += 1;
            self.inject(fault);
        }
        if self.resume_tap_at.is_some_and(|t| Instant::now() >= t) {
            self.resume_tap_at = None;
            self.children[TAP].signal(libc::SIGCONT);
            self.note(format!("resume tap (SIGCONT) after {:.1} s stopped", self.t_s()));
        }
        if self.last_row.is_none_or(|t| t.elapsed() >= self.options.sample_every) {
            self.last_row = Some(Instant::now());
            self.sample();
        }
        self.measure_quality(false);
        Ok(())
    }

    /// Runs until the time is up (endless babbling) or the exploration is in the map.
    pub(super) fn watch(&mut self) -> Result<(), AgentError> {
        loop {
            if self.rt.should_stop().is_some() {
                self.interrupted = true;
                return Ok(());
            }
            self.turn()?;
            let over = match self.options.duration {
                Some(d) => self.started.elapsed() >= d,
                None => {
                    self.counter(Role::Mapper, "exploration_complete") == 1
                        && self.counter(Role::Mapper, "pending") == 0
                }
            };
            if over {
                return Ok(());
            }
            self.rt.sleep(Duration::from_millis(20));
        }
    }

    pub(super) fn note(&mut self, line: String) {
        agent_log!(INFO, "soak", "{line}");
        self.launcher_log.push(format!("{:.3} {line}", self.t_s()));
    }

    /// Looks at every child; a role of the agent given up ends the soak.
    fn supervise(&mut self) -> Result<(), AgentError> {
        for k in 0..self.children.len() {
            let Some(event) = self.children[k].poll()? else { continue };
            let name = self.children[k].name;
            match event {
                Event::Exited { code, up } => self.note(format!(
                    "exit {name} {} after {:.1} s",
                    code.map_or("signal".into(), |c| c.to_string()),
                    up.as_secs_f64()
                )),
                Event::Restarted(n) => self.note(format!("restart {name} {n}")),
                Event::GaveUp(why) if k <= PLANNER => {
                    self.note(format!("gave-up {why}"));
                    return Err(AgentError::GaveUp(why));
                }
                Event::GaveUp(why) => self.note(format!("gave-up {why} (not needed: the soak goes on)")),
            }
        }
        Ok(())
    }

    /// One row of `soak.csv`.
    fn sample(&mut self) {
        let mut costs = [None; 5];
        let mut uptime_s = [0.0; 5];
        for k in 0..TAP + 1 {
            if let Some(pid) = self.children[k].pid() {
                costs[k] = self.probe.look(pid);
                uptime_s[k] = self.children[k].uptime().as_secs_f64();
            }
        }
        costs[4] = self.probe.look(std::process::id());
        uptime_s[4] = self.t_s();
        let row = Row {
            t_s: self.t_s(),
            samples: self.counter(Role::Mapper, "babble_position"),
            ingested: self.counter(Role::Mapper, "samples_ingested"),
            kernel_sets: self.counter(Role::Mapper, "kernel_sets"),
            members: self.counter(Role::Mapper, "members"),
            costs,
            uptime_s,
        };
        self.rows.push(row);
    }

    /// Every `quality_every`: the map asked for, then measured on a thread of its own (the soak's
    /// loop goes on meanwhile). With `wait`, the measure of a map asked for now, waited for.
    fn measure_quality(&mut self, wait: bool) {
        if let Some((t_s, job)) = self.quality_job.take() {
            if !job.is_finished() && !wait {
                self.quality_job = Some((t_s, job));
                return;
            }
            if let Ok(point) = job.join() {
                self.quality.push(QualityRow { t_s, point });
            }
            return;
        }
        if let Some(t_s) = self.quality_requested {
            if self.follower.loading() {
                return;
            }
            self.quality_requested = None;
            let map = self.follower.replica().to_kernel_map();
            if map.len() < 2 {
                return;
            }
            let rho = self.follower.replica().rho();
            let samples = self.follower.last_snapshot().map_or(0, |h| h.samples);
            let contacts = map.members.len();
            let (config, body) = (self.config.clone(), self.body_model.clone());
            let spawned = std::thread::Builder::new()
                .name("soak-quality".into())
                .spawn(move || pipeline::growth_point(&config, &body, &map, &rho, samples, contacts, 1));
            if let Ok(job) = spawned {
                self.quality_job = Some((t_s, job));
            }
            return;
        }
        if wait || self.last_quality.is_none_or(|t| t.elapsed() >= self.options.quality_every) {
            self.last_quality = Some(Instant::now());
            self.follower.request();
            self.quality_requested = Some(self.t_s());
        }
    }

    /// The end: the stranger and the tap stopped, the babbling stopped (endless soaks), the
    /// stream drained into the map; the final map measured and kept, the final statuses and the
    /// ledger taken.
    pub(super) fn wind_down(&mut self) -> Result<(), AgentError> {
        if self.resume_tap_at.take().is_some() {
            self.children[TAP].signal(libc::SIGCONT);
        }
        self.children[HOSTILE].stop(Duration::from_secs(5));
        self.hostile_sent = std::fs::read_to_string(self.options.out.join("agent/hostile.log")).ok().and_then(|log| {
            log.lines()
                .rev()
                .find_map(|l| l.strip_prefix("sm-hostile: ").and_then(|r| r.split(' ').next()?.parse().ok()))
        });
        self.children[TAP].stop(Duration::from_secs(5));
        if self.options.duration.is_some() || self.interrupted {
            self.children[PLANNER].stop(Duration::from_secs(10));
        }
        // Drained: the body's batches all confirmed, nothing waiting at the mapper.
        let until = Instant::now() + Duration::from_secs(60);
        loop {
            self.peers.poll_mismatch(self.rt.fingerprint);
            self.follower.poll();
            self.supervise()?;
            let drained =
                self.counter(Role::Body, "batches_unacked") == 0 && self.counter(Role::Mapper, "pending") == 0;
            if drained || Instant::now() > until {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        std::thread::sleep(Duration::from_millis(300));
        self.peers.poll_mismatch(self.rt.fingerprint);
        // The final map, measured.
        self.measure_quality(true);
        let until = Instant::now() + Duration::from_secs(60);
        while self.quality_requested.is_some() || self.quality_job.is_some() {
            self.follower.poll();
            let map_in = self.quality_requested.is_some() && !self.follower.loading();
            if map_in {
                self.final_map = Some(self.follower.replica().to_kernel_map());
            }
            self.measure_quality(map_in || self.quality_job.is_some());
            if Instant::now() > until {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let statuses = [Role::Body, Role::Mapper, Role::Planner].map(|r| self.status(r));
        self.lives.see([statuses[0].as_ref(), statuses[1].as_ref(), statuses[2].as_ref()]);
        let mut ledger = Ledger::from_statuses(statuses[0].as_ref(), statuses[1].as_ref());
        ledger.samples_produced += self.lives.earlier_total(Role::Body, "samples");
        ledger.recovered.body_restarts = self.lives.restarts(Role::Body);
        ledger.recovered.planner_restarts = self.lives.restarts(Role::Planner);
        ledger.foreign.envelope = self.lives.total(Role::Mapper, "foreign_envelope");
        ledger.foreign.other_publisher = self.lives.total(Role::Mapper, "foreign_publisher");
        self.ledger = Some(ledger);
        self.final_statuses = statuses;
        Ok(())
    }

    /// Stops every child and removes what the agent left.
    pub(super) fn stop_all(&mut self) {
        for k in [HOSTILE, TAP, PLANNER, MAPPER, BODY] {
            self.children[k].stop(Duration::from_secs(10));
        }
        if let Ok(agent) = Agent::new(&self.options.agent, self.options.iceoryx_config.as_deref()) {
            let until = Instant::now() + Duration::from_secs(10);
            while Instant::now() < until
                && service::list_nodes(&agent).is_ok_and(|n| n.iter().any(|n| n.alive && n.name != "sm-collect"))
            {
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }

    pub(super) fn restarts(&self) -> [u64; 4] {
        [BODY, MAPPER, PLANNER, TAP].map(|k| self.children[k].restarts)
    }
}
