//! Learning what hops show before a move that counts: practice moves between random kernel sets
//! executed closed loop ([`Index::practice`], `plan.practice_moves`: goal babbling), and the
//! answers of an open-loop execution recorded hop by hop ([`Index::remember_open_loop`]). Both
//! write the member graph's hop memory (`plan.remember_hops`), which an index of a newer map can
//! take over ([`Index::adopt_experience`]).

use std::collections::HashMap;
use std::sync::atomic::Ordering;

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::member_graph::HopExperience;
use super::{Index, Monitored, Plan, World};
use crate::motor::JOINTS;

/// Mixed into the scenario's seed for the practice moves' goals (`plan.practice_moves`): the
/// in-process pipeline and the planner process draw the same goals from the same seed.
pub const PRACTICE_SEED: u64 = 0x7072_6163_7469_6365;

/// What [`Index::practice`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Practice {
    pub moves: usize,
    /// Commands sent over all the practice moves.
    pub commands: usize,
    pub out_of_contact: usize,
    /// Practice moves that ended within δ/2 of their goal's sensation.
    pub reached: usize,
    /// Hops of the member graph known, after practice, to keep contact / to lose it.
    pub hops_felt: usize,
    pub hops_lost: usize,
}

impl Practice {
    /// Counts one practice move (`run`: None when it could not be planned).
    pub fn add(&mut self, run: Option<&Monitored>) {
        self.moves += 1;
        if let Some(run) = run {
            self.commands += run.execution.contact.len();
            self.out_of_contact += run.execution.contact.iter().filter(|&&c| !c).count();
            self.reached += run.execution.reached as usize;
        }
    }
}

/// The practice moves' goals: pairs of distinct non-empty kernel sets drawn from a xoshiro256++
/// stream, one move after the other ([`Index::practice_move`]); [`Index::practice`] draws from
/// one such stream, and so does whoever practises move by move with the same seed.
#[derive(Debug, Clone)]
pub struct PracticeDraw {
    rng: Xoshiro256PlusPlus,
}

impl PracticeDraw {
    pub fn new(seed: u64) -> PracticeDraw {
        PracticeDraw { rng: Xoshiro256PlusPlus::seed_from_u64(seed) }
    }
}

/// The members of a map by their motor configuration ([`Index::member_lookup`]).
#[derive(Debug, Clone, Default)]
pub struct MemberLookup(HashMap<[u32; JOINTS], usize>);

/// One practice move: its start and goal sets, and the move as executed (None: no plan).
pub type PracticeMove = (usize, usize, Option<Monitored>);

impl Index<'_> {
    /// Practice ("goal babbling"): `moves` moves between kernel sets drawn at random (a
    /// [`PracticeDraw`] from `seed`), each planned and executed closed loop in `world` as
    /// [`Index::plan`] and [`Index::execute`] do, so that what their hops showed is remembered
    /// for the moves that follow (`plan.remember_hops`). Member-path only (nothing is done for
    /// the published variant or without `remember_hops`). The agent picks the goals from its own
    /// map; nothing but its commands and sensations is involved.
    pub fn practice(&self, moves: usize, seed: u64, world: &mut dyn World) -> Practice {
        let mut out = Practice::default();
        let mut draw = PracticeDraw::new(seed);
        while out.moves < moves {
            let Some((_, _, run)) = self.practice_move(&mut draw, world) else { return out };
            out.add(run.as_ref());
        }
        (out.hops_felt, out.hops_lost) = self.hops_known();
        out
    }

    /// The next practice move of `draw`, planned and executed closed loop in `world`. None when
    /// there is nothing to practise: no hop memory (published variant, or `plan.remember_hops`
    /// off) or fewer than two non-empty kernel sets.
    pub fn practice_move(&self, draw: &mut PracticeDraw, world: &mut dyn World) -> Option<PracticeMove> {
        self.memory()?;
        let map = &*self.map;
        let usable: Vec<usize> = (0..map.len()).filter(|&i| map.set_size(i) > 0).collect();
        if usable.len() < 2 {
            return None;
        }
        let (start, goal) = loop {
            let n = usable.len();
            let (start, goal) = (usable[draw.rng.random_range(0..n)], usable[draw.rng.random_range(0..n)]);
            if start != goal {
                break (start, goal);
            }
        };
        let run = self.plan(start, goal, 1).ok().map(|planned| self.execute(&planned, goal, world));
        Some((start, goal, run))
    }

    /// Hops of the member graph known to keep contact and to lose it (0, 0 without hop memory).
    pub fn hops_known(&self) -> (usize, usize) {
        let Some(graph) = self.memory() else { return (0, 0) };
        let (mut felt, mut lost) = (0, 0);
        for seen in &graph.experience {
            match seen.load(Ordering::Relaxed) {
                x if x == HopExperience::Felt as u8 => felt += 1,
                x if x == HopExperience::Lost as u8 => lost += 1,
                _ => {}
            }
        }
        // Each hop is stored in both directions.
        (felt / 2, lost / 2)
    }

    /// The members of this index's map by their motor configuration (bit for bit), for
    /// [`Index::adopt_experience`]; built once per index (beside it, on the thread that builds it).
    pub fn member_lookup(&self) -> MemberLookup {
        MemberLookup(self.map.members.iter().enumerate().map(|(i, m)| (m.map(f32::to_bits), i)).collect())
    }

    /// Takes over what `older` (an index of an earlier version of the map) learned of its hops:
    /// each hop it tried whose two members are members of this map too (`here`: this index's
    /// [`Index::member_lookup`]), and linked here, is remembered here as it was there. Returns the
    /// hops whose members both remain. Nothing for indexes without hop memory.
    pub fn adopt_experience(&self, older: &Index, here: &MemberLookup) -> usize {
        let (Some(graph), Some(old)) = (self.memory(), older.memory()) else { return 0 };
        let find = |m: &[f32; JOINTS]| here.0.get(&m.map(f32::to_bits)).copied();
        let mut adopted = 0;
        for (u, v, what) in old.tried().filter(|&(u, v, _)| u < v) {
            if let (Some(a), Some(b)) = (find(&older.map.members[u]), find(&older.map.members[v])) {
                graph.remember(a, b, what);
                adopted += 1;
            }
        }
        adopted
    }

    /// Records what an open-loop execution of `plan` (a member-path plan of this index) showed:
    /// each hop whose commands all came back in contact as felt, each with one that did not as
    /// lost (`contact`: one flag per command of `plan`). Returns the hops recorded (0 for a plan
    /// this index did not make, the published variant, or without `plan.remember_hops`). The
    /// planner process, which executes open loop, learns this way from the body's answers.
    pub fn remember_open_loop(&self, plan: &Plan, contact: &[bool]) -> usize {
        let Some(graph) = self.memory() else {
            return 0;
        };
        let Some(chain) = self.chain_of(plan) else { return 0 };
        if contact.len() != plan.commands.len() {
            return 0;
        }
        let stride = self.spec.interpolation + 1;
        let mut recorded = 0;
        for (h, w) in chain.windows(2).enumerate() {
            let felt = contact[1 + h * stride..1 + (h + 1) * stride].iter().all(|&c| c);
            graph.remember(w[0], w[1], if felt { HopExperience::Felt } else { HopExperience::Lost });
            recorded += 1;
        }
        recorded
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PlanVariant;
    use crate::plan::execute;
    use crate::plan::fixtures::{chain_map, out_of_contact, remembering, spec, Ridge};

    #[test]
    fn open_loop_answers_are_remembered_too() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        let index = Index::new(&map, &rho, &remembering(PlanVariant::MemberPath));
        let first = index.plan(0, 5, 1).unwrap();
        let ex = execute(&first, &map, 5, &mut Ridge);
        assert!(ex.contact.iter().any(|&c| !c), "the first plan should meet the ridge");
        // Answers that do not match the plan are not recorded, nor by an index that forgets.
        assert_eq!(index.remember_open_loop(&first, &ex.contact[1..]), 0);
        assert_eq!(
            Index::new(&map, &rho, &spec(PlanVariant::MemberPath, 3)).remember_open_loop(&first, &ex.contact),
            0
        );
        // Goal after goal, open loop: no plan goes over a hop already lost, and the planner ends
        // up on the one way over the ridge that keeps contact.
        let hops = |p: &Plan| index.chain_of(p).unwrap().windows(2).map(|w| (w[0], w[1])).collect::<Vec<_>>();
        let mut lost: Vec<(usize, usize)> = Vec::new();
        let (mut p, mut ex) = (first, ex);
        for _ in 0..12 {
            assert_eq!(index.remember_open_loop(&p, &ex.contact), hops(&p).len());
            for (h, &(u, v)) in hops(&p).iter().enumerate() {
                if ex.contact[1 + h * 4..1 + (h + 1) * 4].iter().any(|&c| !c) {
                    lost.extend([(u, v), (v, u)]);
                }
            }
            p = index.plan(0, 5, 1).unwrap();
            assert!(hops(&p).iter().all(|h| !lost.contains(h)), "a lost hop planned again");
            ex = execute(&p, &map, 5, &mut Ridge);
            if ex.contact.iter().all(|&c| c) {
                break;
            }
        }
        assert!(ex.contact.iter().all(|&c| c) && ex.reached);
    }

    #[test]
    fn practice_is_seeded_and_remembers_what_it_felt() {
        let map = chain_map();
        let rho = crate::metric::compute(&map, None, 1).rho;
        let practised = |seed: u64| {
            let index = Index::new(&map, &rho, &remembering(PlanVariant::MemberPath));
            let practice = index.practice(12, seed, &mut Ridge);
            let after = index.execute(&index.plan(0, 5, 1).unwrap(), 5, &mut Ridge);
            (practice, after)
        };
        let (practice, after) = practised(3);
        assert_eq!(practice.moves, 12);
        assert!(practice.commands > 0 && practice.hops_felt > 0);
        assert!(practice.reached <= practice.moves);
        assert_eq!(practised(3), (practice, after.clone()));
        // Nothing is practised without memory, nor for the published variant.
        for spec in [spec(PlanVariant::MemberPath, 3), remembering(PlanVariant::Published)] {
            assert_eq!(Index::new(&map, &rho, &spec).practice(12, 3, &mut Ridge), Practice::default());
        }
        if practice.hops_lost > 0 {
            assert_eq!(out_of_contact(&after), 0);
        }
    }
}
