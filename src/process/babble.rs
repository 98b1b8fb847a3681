//! Motor babbling (Eq. 9) issued by the agent side: the walks of `babble::Walk`, walk after walk,
//! cut into command batches of absolute configurations. The planner process runs it in explore
//! mode; the body only executes what it receives.
//!
//! A batch never spans two walks, and carries (walk, first step) so that the mapper knows when the
//! last step of the last walk has been ingested (the end of the exploration). Batches also end at
//! the growth milestones (`ExploreSpec::growth_milestones`), so that the mapper can record its map
//! exactly after the first m samples, as `sm-batch` does.

use crate::babble::Walk;
use crate::config::{Config, ExploreSpec};
use crate::motor::Motor;

/// Where a batch lies in the exploration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchInfo {
    pub walk: u64,
    pub first_step: u64,
    pub count: usize,
}

/// The exploration as a sequence of command batches.
pub struct Babbler {
    seed: u64,
    spec: ExploreSpec,
    batch_steps: usize,
    walk: u64,
    step: u64,
    walker: Option<Walk>,
    /// Global sample counts at which a batch must end (ascending).
    breaks: Vec<u64>,
    /// Samples issued so far.
    pub issued: u64,
}

impl Babbler {
    /// Batches of at most `batch_steps`, also cut at every global sample count in `breaks`.
    pub fn new(config: &Config, batch_steps: usize, breaks: &[u64]) -> Babbler {
        let mut breaks = breaks.to_vec();
        breaks.sort_unstable();
        Babbler {
            seed: config.seed,
            spec: config.explore,
            batch_steps: batch_steps.max(1),
            walk: 0,
            step: 0,
            walker: None,
            breaks,
            issued: 0,
        }
    }

    /// Moves to sample `position` of the exploration (walk × steps + step), as if every batch
    /// before it had been issued: a planner that restarts goes on where the body is.
    pub fn start_at(&mut self, position: u64) {
        let position = position.min(self.spec.samples());
        self.walk = position / self.spec.steps.max(1);
        self.step = position % self.spec.steps.max(1);
        self.issued = position;
        self.walker = None;
        if self.step > 0 && !self.done() {
            let mut w = Walk::new(self.seed, self.walk, &self.spec);
            for _ in 0..self.step {
                w.next();
            }
            self.walker = Some(w);
        }
    }

    pub fn done(&self) -> bool {
        self.walk >= self.spec.walks
    }

    pub fn walks_done(&self) -> u64 {
        self.walk
    }

    /// The next batch's place (None once every walk is issued); the caller then takes
    /// `count` configurations with [`Babbler::next_q`] and calls [`Babbler::end`].
    pub fn begin(&mut self) -> Option<BatchInfo> {
        if self.done() {
            return None;
        }
        if self.walker.is_none() {
            self.walker = Some(Walk::new(self.seed, self.walk, &self.spec));
        }
        let global = self.walk * self.spec.steps + self.step;
        let to_break = self.breaks.iter().find(|&&b| b > global).map_or(u64::MAX, |b| b - global);
        let count = (self.spec.steps - self.step).min(self.batch_steps as u64).min(to_break) as usize;
        Some(BatchInfo { walk: self.walk, first_step: self.step, count })
    }

    /// The next configuration of the current walk.
    #[inline]
    pub fn next_q(&mut self) -> Motor {
        self.walker.as_mut().and_then(Iterator::next).unwrap_or([0.0; 6])
    }

    pub fn end(&mut self, info: &BatchInfo) {
        self.step += info.count as u64;
        self.issued += info.count as u64;
        if self.step >= self.spec.steps {
            self.walk += 1;
            self.step = 0;
            self.walker = None;
        }
    }
}

/// Babbling on a thread of its own: the walk is generated ahead into a bounded queue of batches
/// (at most `ahead` batches, recycled), so the process's main loop only copies a ready batch into
/// shared memory; generating (6 normal draws per step) and executing then run on different cores.
pub struct BabbleThread {
    ready: crossbeam_channel::Receiver<(BatchInfo, Vec<crate::ipc::wire::MotorCommand>)>,
    recycle: crossbeam_channel::Sender<Vec<crate::ipc::wire::MotorCommand>>,
    handle: Option<std::thread::JoinHandle<()>>,
    finished: bool,
    /// Samples handed out so far.
    pub issued: u64,
    pub walks: u64,
    total: u64,
}

impl BabbleThread {
    /// The exploration from sample `from` on (0: from the start).
    pub fn spawn(
        config: &Config,
        batch_steps: usize,
        breaks: &[u64],
        ahead: usize,
        from: u64,
    ) -> std::io::Result<BabbleThread> {
        let (tx, ready) = crossbeam_channel::bounded(ahead.max(1));
        let (recycle, reuse) = crossbeam_channel::bounded::<Vec<crate::ipc::wire::MotorCommand>>(ahead.max(1) + 2);
        let mut b = Babbler::new(config, batch_steps, breaks);
        b.start_at(from);
        let issued = b.issued;
        let handle = std::thread::Builder::new().name("babble".into()).spawn(move || {
            while let Some(info) = b.begin() {
                let mut v = reuse.try_recv().unwrap_or_else(|_| Vec::with_capacity(info.count));
                v.clear();
                v.extend((0..info.count).map(|_| crate::ipc::wire::MotorCommand { q: b.next_q() }));
                b.end(&info);
                if tx.send((info, v)).is_err() {
                    return;
                }
            }
        })?;
        Ok(BabbleThread {
            ready,
            recycle,
            handle: Some(handle),
            finished: false,
            issued,
            walks: config.explore.walks,
            total: config.explore.samples(),
        })
    }

    /// The next ready batch, if any.
    pub fn try_next(&mut self) -> Option<(BatchInfo, Vec<crate::ipc::wire::MotorCommand>)> {
        match self.ready.try_recv() {
            Ok(batch) => Some(batch),
            Err(crossbeam_channel::TryRecvError::Disconnected) => {
                self.finished = true;
                None
            }
            Err(crossbeam_channel::TryRecvError::Empty) => None,
        }
    }

    /// The next batch, waiting at most `timeout` for the generator.
    pub fn next_timeout(
        &mut self,
        timeout: std::time::Duration,
    ) -> Option<(BatchInfo, Vec<crate::ipc::wire::MotorCommand>)> {
        match self.ready.recv_timeout(timeout) {
            Ok(batch) => Some(batch),
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => {
                self.finished = true;
                None
            }
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => None,
        }
    }

    /// Hands a sent batch's buffer back for reuse.
    pub fn recycle(&self, v: Vec<crate::ipc::wire::MotorCommand>) {
        let _ = self.recycle.try_send(v);
    }

    /// Counts a batch as issued (sent).
    pub fn issued(&mut self, count: usize) {
        self.issued += count as u64;
    }

    /// Every batch of every walk has been handed out and issued.
    pub fn done(&self) -> bool {
        self.issued >= self.total
    }

    pub fn walks_done(&self) -> u64 {
        if self.done() {
            self.walks
        } else {
            self.issued / (self.total / self.walks.max(1)).max(1)
        }
    }

    pub fn exhausted(&self) -> bool {
        self.finished
    }
}

impl Drop for BabbleThread {
    fn drop(&mut self) {
        // Unblock the generator (its queue is drained by dropping the receiver) and join it.
        let (_, empty) = crossbeam_channel::bounded(0);
        self.ready = empty;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_cover_every_walk_in_order() {
        let mut config = Config::default();
        config.explore.walks = 3;
        config.explore.steps = 1000;
        let mut b = Babbler::new(&config, 300, &[1500]);
        let mut got: Vec<(BatchInfo, Vec<Motor>)> = Vec::new();
        while let Some(info) = b.begin() {
            let qs: Vec<Motor> = (0..info.count).map(|_| b.next_q()).collect();
            b.end(&info);
            got.push((info, qs));
        }
        assert_eq!(got.len(), 12);
        assert_eq!(got[3].0, BatchInfo { walk: 0, first_step: 900, count: 100 });
        assert_eq!(got[5].0, BatchInfo { walk: 1, first_step: 300, count: 200 });
        assert_eq!(got[6].0, BatchInfo { walk: 1, first_step: 500, count: 300 });
        for w in 0..3 {
            let expected: Vec<Motor> = Walk::new(config.seed, w, &config.explore).collect();
            let mine: Vec<Motor> = got.iter().filter(|(i, _)| i.walk == w).flat_map(|(_, q)| q.clone()).collect();
            assert_eq!(mine, expected);
        }
        assert_eq!(b.issued, 3000);
    }

    #[test]
    fn the_thread_hands_out_the_same_batches_in_order() {
        let mut config = Config::default();
        config.explore.walks = 3;
        config.explore.steps = 5000;
        let mut plain = Babbler::new(&config, 700, &[2000]);
        let mut t = BabbleThread::spawn(&config, 700, &[2000], 2, 0).unwrap();
        while let Some(info) = plain.begin() {
            let expected: Vec<Motor> = (0..info.count).map(|_| plain.next_q()).collect();
            plain.end(&info);
            let (got_info, got) = t.next_timeout(std::time::Duration::from_secs(5)).expect("a batch");
            assert_eq!(got_info, info);
            assert_eq!(got.iter().map(|c| c.q).collect::<Vec<_>>(), expected);
            t.issued(info.count);
            t.recycle(got);
        }
        assert!(t.done());
        assert!(t.next_timeout(std::time::Duration::from_millis(200)).is_none());
    }

    /// Started at a batch boundary, the babbling issues exactly the batches that followed it.
    #[test]
    fn a_babbler_started_part_way_goes_on_with_the_same_batches() {
        let mut config = Config::default();
        config.explore.walks = 3;
        config.explore.steps = 1000;
        let mut whole = Babbler::new(&config, 300, &[1500]);
        let mut all = Vec::new();
        while let Some(info) = whole.begin() {
            let qs: Vec<Motor> = (0..info.count).map(|_| whole.next_q()).collect();
            whole.end(&info);
            all.push((info, qs));
        }
        for cut in [0, 3, 5, 6, 11, 12] {
            let position: u64 = all[..cut].iter().map(|(i, _)| i.count as u64).sum();
            let mut rest = Babbler::new(&config, 300, &[1500]);
            rest.start_at(position);
            assert_eq!(rest.issued, position);
            let mut got = Vec::new();
            while let Some(info) = rest.begin() {
                let qs: Vec<Motor> = (0..info.count).map(|_| rest.next_q()).collect();
                rest.end(&info);
                got.push((info, qs));
            }
            assert_eq!(got, all[cut..].to_vec(), "started at sample {position}");
            assert!(rest.done());
        }
    }
}
