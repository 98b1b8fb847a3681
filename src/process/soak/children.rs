//! The soak's own launcher: each of the agent's processes (and the tools that join it) as a
//! child it started, watched by PID and restarted as `scripts/run.sh` does: at once after a
//! death, after a doubling pause (0.1 s up to 5 s) while it keeps failing within 5 s of its
//! start, given up after `max_fast_fails` such failures in a row or at once when it exits 2.

use std::fs::OpenOptions;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::process::AgentError;

/// A process that dies sooner than this after its start counts as failing to start.
const FAST: Duration = Duration::from_secs(5);

/// What a look at a child found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum Event {
    /// It exited (`code`, None: killed by a signal) after `up`.
    Exited { code: Option<i32>, up: Duration },
    /// Started again (the restart count).
    Restarted(u64),
    /// Not restarted any more, and why.
    GaveUp(String),
}

/// One child, restarted when it dies (unless `restart` is off).
pub(super) struct Supervised {
    pub(super) name: &'static str,
    program: PathBuf,
    args: Vec<String>,
    log: PathBuf,
    child: Option<Child>,
    started: Instant,
    fast_fails: u32,
    next_start: Option<Instant>,
    pub(super) restarts: u64,
    pub(super) restart: bool,
    max_fast_fails: u32,
}

impl Supervised {
    pub(super) fn new(
        name: &'static str,
        program: PathBuf,
        args: Vec<String>,
        log: PathBuf,
        max_fast_fails: u32,
    ) -> Supervised {
        Supervised {
            name,
            program,
            args,
            log,
            child: None,
            started: Instant::now(),
            fast_fails: 0,
            next_start: None,
            restarts: 0,
            restart: true,
            max_fast_fails,
        }
    }

    /// Starts it; its stderr (and stdout) appended to its log.
    pub(super) fn start(&mut self) -> Result<(), AgentError> {
        let spawn_error = |source| AgentError::Spawn { program: self.program.clone(), source };
        let log = OpenOptions::new().create(true).append(true).open(&self.log).map_err(spawn_error)?;
        let out = log.try_clone().map_err(spawn_error)?;
        let child = Command::new(&self.program)
            .args(&self.args)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(log)
            .spawn()
            .map_err(spawn_error)?;
        self.child = Some(child);
        self.started = Instant::now();
        self.next_start = None;
        Ok(())
    }

    pub(super) fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// How long the current process has been up (zero when none is).
    pub(super) fn uptime(&self) -> Duration {
        if self.child.is_some() {
            self.started.elapsed()
        } else {
            Duration::ZERO
        }
    }

    /// Sends `signal` to the current process.
    pub(super) fn signal(&self, signal: i32) {
        if let Some(pid) = self.pid() {
            // SAFETY: kill(2) on a PID this process started and has not reaped yet.
            unsafe {
                libc::kill(pid as i32, signal);
            }
        }
    }

    /// Looks at the child: reaps it if it died and decides on its restart.
    pub(super) fn poll(&mut self) -> Result<Option<Event>, AgentError> {
        if let Some(at) = self.next_start {
            if Instant::now() < at {
                return Ok(None);
            }
            self.start()?;
            self.restarts += 1;
            return Ok(Some(Event::Restarted(self.restarts)));
        }
        let Some(child) = self.child.as_mut() else { return Ok(None) };
        let Ok(Some(status)) = child.try_wait() else { return Ok(None) };
        self.child = None;
        let up = self.started.elapsed();
        let code = status.code();
        if !self.restart {
            return Ok(Some(Event::Exited { code, up }));
        }
        if code == Some(2) {
            self.restart = false;
            return Ok(Some(Event::GaveUp(format!("the {} exited 2 (bad usage or configuration)", self.name))));
        }
        self.fast_fails = if up < FAST { self.fast_fails + 1 } else { 0 };
        if self.fast_fails >= self.max_fast_fails {
            self.restart = false;
            return Ok(Some(Event::GaveUp(format!(
                "giving up on the {}: it failed {} times in a row within 5 s of its start",
                self.name, self.fast_fails
            ))));
        }
        let pause = match self.fast_fails {
            0 | 1 => Duration::ZERO,
            n => Duration::from_millis((100u64 << (n - 2)).min(5000)),
        };
        self.next_start = Some(Instant::now() + pause);
        Ok(Some(Event::Exited { code, up }))
    }

    /// Stops it: SIGTERM, SIGKILL after `grace`; no restart.
    pub(super) fn stop(&mut self, grace: Duration) {
        self.restart = false;
        self.next_start = None;
        let Some(mut child) = self.child.take() else { return };
        self.signal_child(&child, libc::SIGTERM);
        let until = Instant::now() + grace;
        while Instant::now() < until {
            if let Ok(Some(_)) = child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = child.kill();
        let _ = child.wait();
    }

    fn signal_child(&self, child: &Child, signal: i32) {
        // SAFETY: kill(2) on a PID this process started and has not reaped yet.
        unsafe {
            libc::kill(child.id() as i32, signal);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str, max_fast_fails: u32) -> Supervised {
        let dir = std::env::temp_dir().join(format!("sm-supervised-{}-{}", std::process::id(), script.len()));
        std::fs::create_dir_all(&dir).unwrap();
        Supervised::new("probe", "/bin/sh".into(), vec!["-c".into(), script.into()], dir.join("log"), max_fast_fails)
    }

    fn next_event(s: &mut Supervised) -> Event {
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            if let Some(e) = s.poll().unwrap() {
                return e;
            }
            assert!(Instant::now() < until, "no event");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn a_child_that_keeps_failing_at_once_is_restarted_with_pauses_then_given_up() {
        let mut s = sh("exit 1", 3);
        s.start().unwrap();
        let t = Instant::now();
        let mut events = Vec::new();
        loop {
            let e = next_event(&mut s);
            let over = matches!(e, Event::GaveUp(_));
            events.push(e);
            if over {
                break;
            }
        }
        let restarts = events.iter().filter(|e| matches!(e, Event::Restarted(_))).count();
        assert_eq!(restarts, 2, "{events:?}");
        assert!(matches!(events.last(), Some(Event::GaveUp(why)) if why.contains("3 times in a row")), "{events:?}");
        // The second restart waited 100 ms.
        assert!(t.elapsed() >= Duration::from_millis(100));
        assert!(s.pid().is_none());
    }

    #[test]
    fn a_usage_error_is_given_up_at_once_and_a_killed_child_comes_back() {
        let mut bad = sh("exit 2", 5);
        bad.start().unwrap();
        assert!(matches!(next_event(&mut bad), Event::GaveUp(why) if why.contains("exited 2")));
        let mut long = sh("sleep 30", 5);
        long.start().unwrap();
        let first = long.pid().unwrap();
        long.signal(libc::SIGKILL);
        assert!(matches!(next_event(&mut long), Event::Exited { code: None, .. }));
        assert_eq!(next_event(&mut long), Event::Restarted(1));
        assert_ne!(long.pid(), Some(first));
        long.stop(Duration::from_secs(2));
        assert!(long.pid().is_none());
    }
}
