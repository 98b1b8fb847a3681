//! The body's kinematics and skin executing command slices: one [`Executed`] per command batch
//! (contacts, their sensations, and truth). Babbling batches are consecutive small steps of a
//! walk, so each joint's sine and cosine is updated incrementally and resynced exactly every
//! [`RESYNC_COMMANDS`] commands and after every large step; every pose that might touch is
//! evaluated exactly, so the contacts equal those of `world::explore` for the same walk. The body
//! is the one in force ([`WorldState`]): a scheduled change takes effect at the command of its
//! sample position, inside a batch if need be, a change asked for at run time at the next batch.

use std::f64::consts::{PI, TAU};

use crate::config::Config;
use crate::ipc::wire::{MotorCommand, TruthRecord};
use crate::motor::{Motor, JOINTS};
use crate::world::explore::{small_sin_cos, LARGE_STEP_RAD, NEAR_SKIN_MARGIN_MM};
use crate::world::Trig;

use super::world::WorldState;

/// Exact sin/cos recomputation period of the incremental update.
pub const RESYNC_COMMANDS: usize = 64;

/// What one command batch produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Executed {
    pub index: Vec<u32>,
    pub motor: Vec<[f32; JOINTS]>,
    /// `fields` values per contact.
    pub sensation: Vec<f32>,
    pub truth: Vec<TruthRecord>,
}

impl Executed {
    pub fn clear(&mut self) {
        self.index.clear();
        self.motor.clear();
        self.sensation.clear();
        self.truth.clear();
    }
    pub fn contacts(&self) -> usize {
        self.index.len()
    }
}

/// The body's kinematics and skin, executing command slices.
pub struct Executor {
    world: WorldState,
    fields: usize,
    axis_tip: Option<f64>,
    sensation: Vec<f32>,
}

impl Executor {
    /// `file` names the scenario in the errors of a change.
    pub fn new(config: &Config, file: &std::path::Path) -> Executor {
        let world = WorldState::new(config, file);
        let fields = world.body().fields();
        Executor { axis_tip: world.body().single_axis_tip_mm(), fields, world, sensation: vec![0.0; fields] }
    }

    pub fn world(&self) -> &WorldState {
        &self.world
    }

    pub fn world_mut(&mut self) -> &mut WorldState {
        &mut self.world
    }

    pub fn fields(&self) -> usize {
        self.fields
    }

    fn truth_of(&self, index: u32, q: &Motor) -> TruthRecord {
        let tips = self.world.body().tips(q);
        let mut r = TruthRecord { index, tips: tips.count as u32, ..Default::default() };
        for (slot, tip) in r.tip_mm.iter_mut().zip(tips.tips()) {
            *slot = *tip;
        }
        r
    }

    /// Executes `commands` in order, appending the contacts to `out`, with their truth; with
    /// `truth_of_every_command`, the truth of every command instead (planned moves). A command with
    /// a non-finite angle is not executed (no contact, no truth); returns how many there were.
    /// `position`: the sample position of the first command (babbling), where the scheduled
    /// changes of the world take effect; None for a planned move (the world as it is).
    pub fn execute(
        &mut self,
        commands: &[MotorCommand],
        truth_of_every_command: bool,
        position: Option<u64>,
        out: &mut Executed,
    ) -> usize {
        if self.world.apply_pending() {
            self.axis_tip = self.world.body().single_axis_tip_mm();
        }
        let mut next_change = position.map_or(u64::MAX, |_| self.world.next_change_at());
        let mut trig = Trig::default();
        let mut prev: Motor = [0.0; JOINTS];
        let mut refused = 0;
        let mut synced = false;
        for (k, c) in commands.iter().enumerate() {
            let q = c.q;
            if let Some(first) = position {
                if first + k as u64 >= next_change {
                    self.world.advance_to(first + k as u64);
                    self.axis_tip = self.world.body().single_axis_tip_mm();
                    next_change = self.world.next_change_at();
                }
            }
            if !q.iter().all(|v| v.is_finite()) {
                refused += 1;
                synced = false;
                continue;
            }
            let mut exact = !synced || k % RESYNC_COMMANDS == 0;
            if !exact {
                // The step of each joint, the short way round; a large one (or a wrap-around
                // whose difference is not within ±π of zero) is evaluated exactly.
                let mut d = [0.0; JOINTS];
                for p in 0..JOINTS {
                    let mut x = q[p] - prev[p];
                    if x > PI {
                        x -= TAU;
                    } else if x < -PI {
                        x += TAU;
                    }
                    d[p] = x;
                    exact |= x.abs() > LARGE_STEP_RAD;
                }
                if !exact {
                    for p in 0..JOINTS {
                        let (s, c) = small_sin_cos(d[p]);
                        let (c0, s0) = (trig.cos[p], trig.sin[p]);
                        trig.cos[p] = c0 * c - s0 * s;
                        trig.sin[p] = s0 * c + c0 * s;
                    }
                }
            }
            if exact {
                trig = Trig::of(&q);
                synced = true;
            }
            prev = q;
            let body = self.world.body();
            let maybe = match self.axis_tip {
                Some(z_mm) => body.near_skin(&body.axis_point_in_base(&trig, z_mm), NEAR_SKIN_MARGIN_MM),
                None => {
                    let tips = body.tips_trig(&trig);
                    tips.tips().iter().all(|tip| body.near_skin(tip, NEAR_SKIN_MARGIN_MM))
                }
            };
            if maybe && body.sense(&q, &mut self.sensation) {
                out.index.push(k as u32);
                out.motor.push(q.map(|v| v as f32));
                out.sensation.extend_from_slice(&self.sensation);
                if !truth_of_every_command {
                    out.truth.push(self.truth_of(k as u32, &q));
                }
            }
            if truth_of_every_command {
                out.truth.push(self.truth_of(k as u32, &q));
            }
        }
        refused
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::babble::Walk;
    use crate::world::{explore, explore_world, Body, BodySchedule};
    use std::path::Path;
    use std::sync::atomic::AtomicU64;

    /// Executes the walks of `config` as command batches of `batch` commands; the contacts.
    fn execute_walks(config: &Config, seed: u64, batch: usize) -> crate::contacts::Contacts {
        let mut ex = Executor::new(config, Path::new("t.toml"));
        let mut got = crate::contacts::Contacts::new(config.fields());
        for w in 0..config.explore.walks {
            let commands: Vec<MotorCommand> = Walk::new(seed, w, &config.explore).map(|q| MotorCommand { q }).collect();
            for (b, chunk) in commands.chunks(batch).enumerate() {
                let mut out = Executed::default();
                let first = w * config.explore.steps + (b * batch) as u64;
                ex.execute(chunk, false, Some(first), &mut out);
                assert_eq!(out.truth.len(), out.contacts());
                for k in 0..out.contacts() {
                    let fields = config.fields();
                    got.push(out.motor[k], &out.sensation[k * fields..(k + 1) * fields], first + out.index[k] as u64);
                }
            }
        }
        got
    }

    /// Scheduled changes, one inside a batch: the same contacts as the in-process exploration
    /// of the changing world.
    #[test]
    fn scheduled_changes_apply_at_their_sample_inside_a_batch() {
        let text = "[explore]\nwalks = 3\nsteps = 100_000\n[[changes]]\nat_samples = 123_457\n\
                    set = { \"arm.tool\" = 45.0 }\n[[changes]]\nat_samples = 200_000\n\
                    set = { \"body.dead_fields\" = [0, 5] }\n";
        let config = Config::from_toml_str(text, Path::new("t.toml"), &[]).unwrap();
        let reference = explore_world(&BodySchedule::new(&config), 5, &config.explore, 2, &AtomicU64::new(0));
        assert!(reference.len() > 1000);
        assert_eq!(execute_walks(&config, 5, 7_000), reference);
    }

    /// A change asked for at run time takes effect at the next batch, checked first.
    #[test]
    fn a_runtime_change_applies_at_the_next_batch() {
        let config = Config::default();
        let mut ex = Executor::new(&config, Path::new("t.toml"));
        let q = [0.3, -1.1, 0.7, 2.0, -0.4, 1.3];
        let commands = [MotorCommand { q }];
        let mut out = Executed::default();
        ex.execute(&commands, true, None, &mut out);
        let before = out.truth[0].tip_mm[0];
        let set = crate::config::parse_assignments(&["arm.tool=50".into()]).unwrap();
        ex.world_mut().ask(set).unwrap();
        assert!(ex.world_mut().ask(crate::config::parse_assignments(&["arm.tool=-1".into()]).unwrap()).is_err());
        out.clear();
        ex.execute(&commands, true, None, &mut out);
        let mut longer = config.clone();
        longer.arm.tool_mm = 50.0;
        assert_ne!(out.truth[0].tip_mm[0], before);
        assert_eq!(out.truth[0].tip_mm[0], Body::new(&longer).tips(&q).tip_in_base[0]);
        assert_eq!((ex.world().runtime_applied, ex.world().refused, ex.world().version()), (1, 1, 1));
    }

    #[test]
    fn series_match_sin_cos() {
        for i in -100..=100 {
            let mu = i as f64 * 0.005;
            let (s, c) = small_sin_cos(mu);
            assert!((s - mu.sin()).abs() < 1e-10 && (c - mu.cos()).abs() < 1e-10, "{mu}");
        }
    }

    /// Executing the walks as command batches gives exactly the in-process exploration's contacts.
    #[test]
    fn batches_of_a_walk_give_the_exploration_contacts() {
        let mut config = Config::default();
        config.explore.walks = 3;
        config.explore.steps = 100_000;
        let reference = explore(&Body::new(&config), 5, &config.explore, 2, &AtomicU64::new(0));
        assert!(reference.len() > 1000);
        assert_eq!(execute_walks(&config, 5, 7_000), reference);
    }

    #[test]
    fn non_finite_commands_are_not_executed() {
        let config = Config::default();
        let mut ex = Executor::new(&config, Path::new("t.toml"));
        let mut commands: Vec<MotorCommand> = (0..5).map(|i| MotorCommand { q: [i as f64 * 0.01; 6] }).collect();
        commands[2].q[3] = f64::NAN;
        commands[4].q[0] = f64::INFINITY;
        let mut out = Executed::default();
        assert_eq!(ex.execute(&commands, true, None, &mut out), 2);
        assert_eq!(out.truth.iter().map(|t| t.index).collect::<Vec<_>>(), vec![0, 1, 3]);
    }

    #[test]
    fn planned_batches_carry_the_truth_of_every_command() {
        let config = Config::default();
        let mut ex = Executor::new(&config, Path::new("t.toml"));
        let commands: Vec<MotorCommand> =
            (0..10).map(|i| MotorCommand { q: [i as f64 * 0.3 - 1.5, 0.5, -0.3, 3.0, -2.0, 1.0] }).collect();
        let mut out = Executed::default();
        ex.execute(&commands, true, None, &mut out);
        assert_eq!(out.truth.len(), 10);
        let body = Body::new(&config);
        for (k, t) in out.truth.iter().enumerate() {
            assert_eq!(t.tip_mm[0], body.tips(&commands[k].q).tip_in_base[0]);
        }
    }
}
