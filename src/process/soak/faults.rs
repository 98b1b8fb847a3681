//! The faults a soak injects: what (`kill:mapper`, `stop:tap`, `corrupt:snapshot`, `hostile`,
//! ...), how many, and when. `--faults` takes `none`, `default`, or a comma-separated list of
//! `KIND:TARGET[*COUNT]` (and `hostile` alone: a stranger flooding the sample stream for the
//! whole soak). The times are drawn from the seed, one fault per slot of the middle of the run
//! (from 10% to 85% of it), so two faults are never closer than 30% of a slot.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

/// One kind of fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Fault {
    /// SIGKILL of a process (restarted by the soak's launcher).
    Kill(Target),
    /// SIGSTOP of a tap, SIGCONT after a while.
    Stop(Target),
    /// The mapper's latest snapshot damaged on disk, then the mapper killed: the restarted one
    /// must find the damage and resume from the snapshot before.
    CorruptSnapshot,
}

/// What a fault hits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Target {
    Body,
    Mapper,
    Planner,
    Tap,
}

impl Target {
    pub fn name(self) -> &'static str {
        match self {
            Target::Body => "body",
            Target::Mapper => "mapper",
            Target::Planner => "planner",
            Target::Tap => "tap",
        }
    }
}

impl Fault {
    pub fn name(self) -> String {
        match self {
            Fault::Kill(t) => format!("kill:{}", t.name()),
            Fault::Stop(t) => format!("stop:{}", t.name()),
            Fault::CorruptSnapshot => "corrupt:snapshot".into(),
        }
    }
}

/// The faults of a soak: counts of each, and whether a stranger floods throughout.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FaultPlan {
    pub faults: Vec<(Fault, u32)>,
    pub hostile: bool,
}

/// A fault at its place in the run (a fraction of the run: of its duration, or of its samples).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scheduled {
    pub at_fraction: f64,
    pub fault: Fault,
}

impl FaultPlan {
    /// `none`, `default` (for a soak of `minutes`), or `KIND:TARGET[*COUNT],...`.
    pub fn parse(spec: &str, minutes: f64) -> Result<FaultPlan, String> {
        match spec.trim() {
            "" | "none" => return Ok(FaultPlan::default()),
            "default" => return Ok(FaultPlan::default_for(minutes)),
            _ => {}
        }
        let mut plan = FaultPlan::default();
        for item in spec.split(',').map(str::trim) {
            if item == "hostile" {
                plan.hostile = true;
                continue;
            }
            let (what, count) = match item.split_once('*') {
                Some((w, n)) => (w, n.parse::<u32>().map_err(|_| format!("{item}: the count must be a whole number"))?),
                None => (item, 1),
            };
            let target = |t: &str| match t {
                "body" => Ok(Target::Body),
                "mapper" => Ok(Target::Mapper),
                "planner" => Ok(Target::Planner),
                "tap" => Ok(Target::Tap),
                other => Err(format!("{item}: unknown target {other:?} (body, mapper, planner, tap)")),
            };
            let fault = match what.split_once(':') {
                Some(("kill", t)) => Fault::Kill(target(t)?),
                Some(("stop", "tap")) => Fault::Stop(Target::Tap),
                Some(("stop", t)) => return Err(format!("{item}: only a tap is stopped (stop:tap), not the {t}")),
                Some(("corrupt", "snapshot")) => Fault::CorruptSnapshot,
                _ => {
                    return Err(format!(
                        "{item}: unknown fault (kill:body|mapper|planner|tap, stop:tap, corrupt:snapshot, hostile)"
                    ))
                }
            };
            plan.faults.push((fault, count));
        }
        Ok(plan)
    }

    /// A mix of every fault at a rate fit for a soak of `minutes`: the mapper killed about every
    /// 6 minutes, the planner every 12, the body every 30 (each at least once), a tap stopped and
    /// one killed, a snapshot damaged, and a stranger throughout.
    pub fn default_for(minutes: f64) -> FaultPlan {
        let every = |m: f64| ((minutes / m).round() as u32).max(1);
        FaultPlan {
            faults: vec![
                (Fault::Kill(Target::Mapper), every(6.0)),
                (Fault::Kill(Target::Planner), every(12.0)),
                (Fault::Kill(Target::Body), every(30.0)),
                (Fault::Stop(Target::Tap), 1),
                (Fault::Kill(Target::Tap), 1),
                (Fault::CorruptSnapshot, 1),
            ],
            hostile: true,
        }
    }

    pub fn count(&self) -> u32 {
        self.faults.iter().map(|(_, n)| n).sum()
    }

    /// The faults in a seeded order, each in its own slot between 10% and 85% of the run.
    pub fn schedule(&self, seed: u64) -> Vec<Scheduled> {
        let mut all: Vec<Fault> = self.faults.iter().flat_map(|&(f, n)| std::iter::repeat_n(f, n as usize)).collect();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        all.shuffle(&mut rng);
        let slot = 0.75 / all.len().max(1) as f64;
        all.into_iter()
            .enumerate()
            .map(|(i, fault)| Scheduled { at_fraction: 0.10 + slot * (i as f64 + rng.random_range(0.15..0.85)), fault })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spec_is_read_and_a_wrong_one_says_which_item() {
        let p = FaultPlan::parse("kill:mapper*10, kill:planner*5,kill:body*2,stop:tap,hostile", 60.0).unwrap();
        assert_eq!(p.count(), 18);
        assert!(p.hostile);
        assert_eq!(p.faults[0], (Fault::Kill(Target::Mapper), 10));
        assert_eq!(FaultPlan::parse("none", 5.0).unwrap(), FaultPlan::default());
        for (bad, says) in [
            ("kill:brain", "unknown target"),
            ("stop:mapper", "only a tap"),
            ("kill:body*x", "whole number"),
            ("melt:body", "unknown fault"),
        ] {
            let e = FaultPlan::parse(bad, 5.0).unwrap_err();
            assert!(e.starts_with(bad) && e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn the_default_scales_with_the_length_and_keeps_every_kind() {
        let short = FaultPlan::default_for(2.0);
        assert_eq!(short.count(), 6);
        let long = FaultPlan::default_for(60.0);
        assert_eq!(long.faults[0], (Fault::Kill(Target::Mapper), 10));
        assert_eq!(long.faults[1], (Fault::Kill(Target::Planner), 5));
        assert_eq!(long.faults[2], (Fault::Kill(Target::Body), 2));
        assert!(long.hostile);
    }

    #[test]
    fn the_schedule_is_seeded_spaced_and_inside_the_run() {
        let plan = FaultPlan::parse("kill:mapper*10,kill:planner*5,kill:body*2", 60.0).unwrap();
        let a = plan.schedule(7);
        assert_eq!(a, plan.schedule(7));
        assert_ne!(a, plan.schedule(8));
        assert_eq!(a.len(), 17);
        let slot = 0.75 / 17.0;
        for w in a.windows(2) {
            assert!(w[1].at_fraction - w[0].at_fraction >= 0.3 * slot - 1e-12, "{w:?}");
        }
        assert!(a.iter().all(|s| (0.1..0.85).contains(&s.at_fraction)));
        assert_eq!(a.iter().filter(|s| s.fault == Fault::Kill(Target::Body)).count(), 2);
    }
}
