//! The world over a run: the body in force at each sample position (walk × `explore.steps` +
//! step), from the scenario's scheduled changes (`[[changes]]`). The body alone applies them: the
//! agent is never told, it only feels the difference.

use crate::config::Config;

use super::body::Body;

/// The bodies of a run in order, each with the first sample position it is in force at.
#[derive(Debug, Clone)]
pub struct BodySchedule {
    /// (first position, body); the first from position 0, positions increasing.
    bodies: Vec<(u64, Body)>,
}

impl BodySchedule {
    /// The scenario's body and its scheduled changes.
    pub fn new(config: &Config) -> BodySchedule {
        let mut bodies = vec![(0, Body::new(config))];
        bodies.extend(config.changes.iter().map(|c| (c.at_samples, Body::of_world(&c.world))));
        BodySchedule { bodies }
    }

    /// One body for the whole run.
    pub fn single(body: Body) -> BodySchedule {
        BodySchedule { bodies: vec![(0, body)] }
    }

    /// How many bodies the run meets (1 + the changes).
    pub fn len(&self) -> usize {
        self.bodies.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }

    /// Which body (0 = the first, k = after the k-th change) is in force at sample `position`.
    pub fn index_at(&self, position: u64) -> usize {
        self.bodies.partition_point(|(from, _)| *from <= position).saturating_sub(1)
    }

    /// The body that executes the sample at `position`.
    pub fn body_at(&self, position: u64) -> &Body {
        &self.bodies[self.index_at(position)].1
    }

    /// The world as it is once `samples` samples are executed (the body of the last one; the first
    /// body before any).
    pub fn body_after(&self, samples: u64) -> &Body {
        self.body_at(samples.saturating_sub(1))
    }

    pub fn body(&self, index: usize) -> &Body {
        &self.bodies[index].1
    }

    /// The body at the end of the run (the truth of the run folder).
    pub fn last(&self) -> &Body {
        &self.bodies[self.bodies.len() - 1].1
    }

    /// The first change after `position` (`u64::MAX` when none is left).
    pub fn next_change_after(&self, position: u64) -> u64 {
        self.bodies.iter().map(|(from, _)| *from).find(|&from| from > position).unwrap_or(u64::MAX)
    }

    /// The positions of the changes.
    pub fn change_positions(&self) -> Vec<u64> {
        self.bodies[1..].iter().map(|(from, _)| *from).collect()
    }

    /// S, the same for every body of a run (validated).
    pub fn fields(&self) -> usize {
        self.bodies[0].1.fields()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn the_body_in_force_changes_exactly_at_the_position() {
        let text = "[explore]\nwalks = 4\nsteps = 100\n[[changes]]\nat_samples = 150\nset = { \"arm.tool\" = 50.0 }\n\
                    [[changes]]\nat_samples = 300\nset = { \"body.dead_fields\" = [2] }\n";
        let config = Config::from_toml_str(text, Path::new("t.toml"), &[]).unwrap();
        let s = BodySchedule::new(&config);
        assert_eq!(s.len(), 3);
        assert_eq!(
            (s.index_at(0), s.index_at(149), s.index_at(150), s.index_at(299), s.index_at(300)),
            (0, 0, 1, 1, 2)
        );
        assert_eq!((s.next_change_after(0), s.next_change_after(150), s.next_change_after(300)), (150, 300, u64::MAX));
        assert_eq!(s.body_after(150).single_axis_tip_mm(), Some(30.0));
        assert_eq!(s.body_after(151).single_axis_tip_mm(), Some(50.0));
        // The second change keeps the first's tool.
        assert_eq!(s.last().single_axis_tip_mm(), Some(50.0));
        assert_eq!(s.change_positions(), vec![150, 300]);
    }
}
