//! Motor babbling (Eq. 9) issued by the agent side: the walks of `explore::Walk`, walk after walk,
//! cut into command batches of absolute configurations. The planner process runs it in explore
//! mode; the body only executes what it receives.
//!
//! A batch never spans two walks, and carries (walk, first step) so that the mapper knows when the
//! last step of the last walk has been ingested (the end of the exploration).

use crate::body::Motor;
use crate::config::{Config, ExploreSpec};
use crate::explore::Walk;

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
    /// Samples issued so far.
    pub issued: u64,
}

impl Babbler {
    pub fn new(config: &Config, batch_steps: usize) -> Babbler {
        Babbler { seed: config.seed, spec: config.explore, batch_steps: batch_steps.max(1), walk: 0, step: 0, walker: None, issued: 0 }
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
        let count = (self.spec.steps - self.step).min(self.batch_steps as u64) as usize;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_cover_every_walk_in_order() {
        let mut config = Config::default();
        config.explore.walks = 3;
        config.explore.steps = 1000;
        let mut b = Babbler::new(&config, 300);
        let mut got: Vec<(BatchInfo, Vec<Motor>)> = Vec::new();
        while let Some(info) = b.begin() {
            let qs: Vec<Motor> = (0..info.count).map(|_| b.next_q()).collect();
            b.end(&info);
            got.push((info, qs));
        }
        assert_eq!(got.len(), 12);
        assert_eq!(got[3].0, BatchInfo { walk: 0, first_step: 900, count: 100 });
        for w in 0..3 {
            let expected: Vec<Motor> = Walk::new(config.seed, w, &config.explore).collect();
            let mine: Vec<Motor> = got.iter().filter(|(i, _)| i.walk == w).flat_map(|(_, q)| q.clone()).collect();
            assert_eq!(mine, expected);
        }
        assert_eq!(b.issued, 3000);
    }
}
