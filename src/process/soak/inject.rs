//! The faults as the soak injects them ([`Monitor::inject`]): a kill, a stopped tap, a damaged
//! snapshot; and the wait for a killed process to be back ([`Monitor::check_back`]: a new
//! incarnation of its role reporting, ready or working), written into `faults.csv`.

use std::io::{Seek, SeekFrom, Write};
use std::time::{Duration, Instant};

use super::faults::{Fault, Target};
use super::monitor::{FaultRecord, Monitor, Waiting, BACK_TIMEOUT, BODY, MAPPER, PLANNER, TAP};
use crate::agent_log;
use crate::ipc::service::Role;
use crate::ipc::wire::state;
use crate::process::WARN;

impl Monitor<'_> {
    /// A fault, now.
    pub(super) fn inject(&mut self, fault: Fault) {
        let t_s = self.t_s();
        let mut detail = String::new();
        let role = match fault {
            Fault::Kill(Target::Body) => Some((Role::Body, BODY)),
            Fault::Kill(Target::Mapper) | Fault::CorruptSnapshot => Some((Role::Mapper, MAPPER)),
            Fault::Kill(Target::Planner) => Some((Role::Planner, PLANNER)),
            Fault::Kill(Target::Tap) | Fault::Stop(_) => None,
        };
        if fault == Fault::CorruptSnapshot {
            detail = match damage(&self.snapshot) {
                Ok(at) => format!("64 bytes overwritten at offset {at} of mapper.snapshot"),
                Err(e) => format!("no snapshot to damage ({e}): the mapper killed only"),
            };
        }
        match (fault, role) {
            (_, Some((role, k))) => {
                let old_incarnation = self.lives.incarnation(role);
                self.children[k].signal(libc::SIGKILL);
                let damaged_snapshot = fault == Fault::CorruptSnapshot && detail.starts_with("64 bytes");
                self.waiting.push(Waiting {
                    role,
                    old_incarnation,
                    at: Instant::now(),
                    record: self.faults.len(),
                    damaged_snapshot,
                });
            }
            (Fault::Kill(Target::Tap), None) => {
                self.children[TAP].signal(libc::SIGKILL);
                detail = "restarted by the soak".into();
            }
            (Fault::Stop(_), None) => {
                self.children[TAP].signal(libc::SIGSTOP);
                let span =
                    self.options.duration.map_or(Duration::from_secs(10), |d| (d / 10).min(Duration::from_secs(60)));
                self.resume_tap_at = Some(Instant::now() + span);
                detail = format!("SIGSTOP, SIGCONT after {:.0} s", span.as_secs_f64());
            }
            _ => {}
        }
        agent_log!(WARN, "soak", "fault at {t_s:.1} s: {} {detail}", fault.name());
        self.launcher_log.push(format!("{t_s:.3} fault {} {detail}", fault.name()));
        let waited_for = role.is_some();
        self.faults.push(FaultRecord { t_s, fault: fault.name(), back_s: None, detail, waited_for });
    }

    /// A killed process is back when a new incarnation of its role reports (ready or working).
    pub(super) fn check_back(&mut self) {
        let mut k = 0;
        while k < self.waiting.len() {
            let w = &self.waiting[k];
            let back = self.peers.get_any(w.role).is_some_and(|s| {
                s.envelope.incarnation != w.old_incarnation && s.state != state::STARTING && s.state != state::STOPPING
            });
            if back || w.at.elapsed() > BACK_TIMEOUT {
                let w = self.waiting.swap_remove(k);
                let record = &mut self.faults[w.record];
                if back {
                    record.back_s = Some(w.at.elapsed().as_secs_f64());
                    if w.damaged_snapshot {
                        let s = self.peers.get_any(Role::Mapper).copied();
                        let previous = s.and_then(|s| s.counter("restored_previous")).unwrap_or(0) == 1;
                        record.detail += if previous {
                            "; the damage was found and the snapshot before it used"
                        } else {
                            "; the mapper did NOT resume from the snapshot before"
                        };
                    }
                } else {
                    record.detail += "; not back within 30 s";
                }
                continue;
            }
            k += 1;
        }
    }
}

/// Damages the middle of a snapshot file (64 bytes overwritten); gives the offset.
fn damage(path: &std::path::Path) -> std::io::Result<u64> {
    let mut f = std::fs::OpenOptions::new().read(true).write(true).open(path)?;
    let len = f.metadata()?.len();
    let at = len / 2;
    f.seek(SeekFrom::Start(at))?;
    f.write_all(&[0xA5; 64])?;
    f.sync_all()?;
    Ok(at)
}
