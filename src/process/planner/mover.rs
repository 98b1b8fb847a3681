//! The closed loop's thread ([`Mover`], "plan-move"): runs `plan::Index::execute` — the very
//! function `sm-batch` executes its move with — and `plan::Index::practice_move` in a
//! [`World`] whose `execute` hands one command to the planner's loop and waits for the body's
//! sensation of it. The loop owns the ports (they do not cross threads): it sends each command
//! to the body as a batch of one, and hands the answer back ([`Mover::answer`]). So the commands
//! sent are those `Index::execute` gives for the same map and the same answers, moves back
//! included, and the loop keeps following the map, taking goals and publishing its status
//! while a move runs.

use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, Sender};

use crate::motor::Motor;
use crate::plan::{Monitored, Plan, PracticeDraw, PracticeMove, World};
use crate::process::plan_index::PlanIndex;

/// What the thread is asked to execute.
pub(super) enum Job {
    /// A planned move towards kernel set `goal` (a plan of `index`).
    Goal { index: Arc<PlanIndex>, plan: Plan, goal: usize },
    /// The next practice move of the thread's draw, on `index`.
    Practice { index: Arc<PlanIndex> },
}

/// What the thread says to the loop.
pub(super) enum Said {
    /// Execute this command and answer with its sensation.
    Command(Motor),
    /// The job is over.
    Done(Finished),
}

/// A job's outcome. `answered`: every command of it had the body's answer (false: the loop gave
/// up waiting, and the commands after that were not sent).
pub(super) enum Finished {
    Goal {
        run: Monitored,
        answered: bool,
    },
    /// None: nothing to practise on that index.
    Practice {
        practised: Option<PracticeMove>,
        answered: bool,
    },
}

/// The world of the thread: each command goes to the loop, which answers with the body's
/// sensation, or with None once it gave up (then every command answers no contact at once).
struct Relay {
    said: Sender<Said>,
    answers: Receiver<Option<Vec<f32>>>,
    fields: usize,
    answered: bool,
}

impl World for Relay {
    fn execute(&mut self, q: &Motor) -> Vec<f32> {
        if self.answered && self.said.send(Said::Command(*q)).is_ok() {
            if let Ok(Some(s)) = self.answers.recv() {
                return s;
            }
        }
        self.answered = false;
        vec![0.0; self.fields]
    }

    fn answers(&self) -> bool {
        self.answered
    }
}

/// The closed loop's thread and its channels.
pub(super) struct Mover {
    jobs: Sender<Job>,
    said: Receiver<Said>,
    answers: Sender<Option<Vec<f32>>>,
    thread: Option<JoinHandle<()>>,
}

impl Mover {
    /// Starts the thread; practice goals are drawn from `practice_seed` (one stream for the run).
    pub(super) fn spawn(fields: usize, practice_seed: u64) -> std::io::Result<Mover> {
        let (jobs, job_rx) = bounded::<Job>(1);
        let (said_tx, said) = bounded::<Said>(1);
        let (answers, answer_rx) = bounded::<Option<Vec<f32>>>(1);
        let thread = std::thread::Builder::new().name("plan-move".into()).spawn(move || {
            let mut draw = PracticeDraw::new(practice_seed);
            while let Ok(job) = job_rx.recv() {
                let mut world = Relay { said: said_tx.clone(), answers: answer_rx.clone(), fields, answered: true };
                let finished = match job {
                    Job::Goal { index, plan, goal } => {
                        let run = index.index().execute(&plan, goal, &mut world);
                        Finished::Goal { run, answered: world.answered }
                    }
                    Job::Practice { index } => {
                        let practised = index.index().practice_move(&mut draw, &mut world);
                        Finished::Practice { practised, answered: world.answered }
                    }
                };
                if said_tx.send(Said::Done(finished)).is_err() {
                    return;
                }
            }
        })?;
        Ok(Mover { jobs, said, answers, thread: Some(thread) })
    }

    /// Hands a job to the thread (the loop gives one at a time: the previous one is over).
    pub(super) fn start(&self, job: Job) -> bool {
        self.jobs.try_send(job).is_ok()
    }

    /// What the thread says next, waiting at most `timeout` (it answers within microseconds,
    /// a replanned route within milliseconds).
    pub(super) fn next(&self, timeout: Duration) -> Option<Said> {
        self.said.recv_timeout(timeout).ok()
    }

    /// The body's sensation of the last command (None: no answer is coming; the job then ends
    /// without sending more).
    pub(super) fn answer(&self, sensation: Option<Vec<f32>>) {
        // One answer per command: the channel has room (never blocks the loop).
        let _ = self.answers.try_send(sensation);
    }
}

impl Drop for Mover {
    fn drop(&mut self) {
        // Closing the channels ends the thread: a job in flight gets no answer, sends nothing
        // more and cannot say it is done; then it finds no next job.
        drop(std::mem::replace(&mut self.jobs, bounded(1).0));
        drop(std::mem::replace(&mut self.answers, bounded(1).0));
        drop(std::mem::replace(&mut self.said, bounded(1).1));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, PlanSpec, PlanVariant};
    use crate::map::KernelMap;
    use crate::motor::JOINTS;
    use std::path::Path;

    /// A chain of 6 sets along q1 with 3 members each; contact while q2 stays small, except in a
    /// stretch between sets 2 and 3 where it holds only for q2 ≥ 0.08.
    fn chain() -> KernelMap {
        let sets: Vec<Vec<[f32; JOINTS]>> =
            (0..6).map(|i| (0..3).map(|m| [i as f32 * 0.2, m as f32 * 0.05, 0.0, 0.0, 0.0, 0.0]).collect()).collect();
        let targets: Vec<f32> = (0..6).flat_map(|i| [i as f32 + 1.0, 1.0]).collect();
        KernelMap::from_sets(2, 1.0, targets, sets.iter().map(|s| s[0]).collect(), &sets)
    }
    fn ridge(q: &Motor) -> Vec<f32> {
        if (q[0] > 0.45 && q[0] < 0.55 && q[1] < 0.08) || q[1].abs() >= 0.2 {
            return vec![0.0, 0.0];
        }
        vec![(q[0] / 0.2) as f32 + 1.0, 1.0]
    }
    struct Ridge;
    impl World for Ridge {
        fn execute(&mut self, q: &Motor) -> Vec<f32> {
            ridge(q)
        }
    }

    fn index(map: &KernelMap) -> Arc<PlanIndex> {
        let config = Config::from_toml_str("", Path::new("test.toml"), &[]).unwrap();
        let spec = PlanSpec { variant: PlanVariant::MemberPath, interpolation: 3, remember_hops: true, ..config.plan };
        let rho = crate::metric::compute(map, None, 1).rho;
        Arc::new(PlanIndex::build(map.clone(), rho, &spec, 0))
    }

    /// The loop's side: answers every command with `ridge` until the job is over.
    fn drive(mover: &Mover, sent: &mut Vec<Motor>) -> Finished {
        loop {
            match mover.next(Duration::from_secs(10)).expect("the thread answers") {
                Said::Command(q) => {
                    sent.push(q);
                    mover.answer(Some(ridge(&q)));
                }
                Said::Done(f) => return f,
            }
        }
    }

    #[test]
    fn the_thread_sends_what_index_execute_sends_moves_back_included() {
        let map = chain();
        let (relayed, direct) = (index(&map), index(&map));
        let mover = Mover::spawn(2, 9).unwrap();
        for k in 0..2 {
            let plan = relayed.plan(0, 5, 1).unwrap();
            assert!(mover.start(Job::Goal { index: relayed.clone(), plan: plan.clone(), goal: 5 }));
            let mut sent = Vec::new();
            let Finished::Goal { run, answered } = drive(&mover, &mut sent) else { panic!("a goal job") };
            let expected = direct.index().execute(&direct.plan(0, 5, 1).unwrap(), 5, &mut Ridge);
            assert!(answered);
            assert_eq!(run, expected);
            assert_eq!(sent, run.executed.commands.iter().map(|c| c.q).collect::<Vec<_>>());
            // The first move meets the ridge and moves back; the second plans around it.
            if k == 0 {
                assert!(run.recoveries >= 1 && run.retreat_commands >= 1);
            } else {
                assert_eq!(run.recoveries, 0);
            }
        }
    }

    #[test]
    fn practice_moves_draw_what_index_practice_draws() {
        let map = chain();
        let (relayed, direct) = (index(&map), index(&map));
        let mover = Mover::spawn(2, 4).unwrap();
        let mut practice = crate::plan::Practice::default();
        for _ in 0..6 {
            assert!(mover.start(Job::Practice { index: relayed.clone() }));
            let Finished::Practice { practised: Some((_, _, run)), answered: true } = drive(&mover, &mut Vec::new())
            else {
                panic!("a practice move")
            };
            practice.add(run.as_ref());
        }
        (practice.hops_felt, practice.hops_lost) = relayed.index().hops_known();
        assert_eq!(practice, direct.index().practice(6, 4, &mut Ridge));
    }

    #[test]
    fn a_move_given_up_sends_nothing_more_and_says_so() {
        let map = chain();
        let ix = index(&map);
        let mover = Mover::spawn(2, 1).unwrap();
        assert!(mover.start(Job::Goal { index: ix.clone(), plan: ix.plan(0, 5, 1).unwrap(), goal: 5 }));
        let Some(Said::Command(_)) = mover.next(Duration::from_secs(10)) else { panic!("a first command") };
        mover.answer(None);
        let Some(Said::Done(Finished::Goal { answered, run })) = mover.next(Duration::from_secs(10)) else {
            panic!("the move ends at once")
        };
        assert!(!answered && !run.execution.reached);
        // One command sent, none felt: the move ended there and learned nothing.
        assert_eq!(run.executed.commands.len(), 1);
        assert_eq!(ix.index().hops_known(), (0, 0));
    }

    #[test]
    fn adopted_experience_plans_around_what_an_older_index_lost() {
        let map = chain();
        let (older, newer) = (index(&map), index(&map));
        let first = older.index().execute(&older.plan(0, 5, 1).unwrap(), 5, &mut Ridge);
        assert!(first.recoveries >= 1);
        assert!(newer.adopt_experience(&older) > 0);
        assert_eq!(newer.index().hops_known(), older.index().hops_known());
        let after = newer.index().execute(&newer.plan(0, 5, 1).unwrap(), 5, &mut Ridge);
        assert_eq!(after.recoveries, 0);
    }
}
