//! The arrival of contacts: batches with sequence numbers (gaps and duplicates counted), δ =
//! "auto" fixed once on the first `map.calibration_contacts` contacts, and for each contact the
//! choice of its target (a new one while fewer than N are chosen) or of none.

use crate::config::Delta;
use crate::contacts::Contacts;
use crate::map::{farthest_point_selection, smallest_pairwise_distance};
use crate::metric::SquareMatrix;
use crate::motor::JOINTS;

use super::{MapError, MapEvent, OnlineMapper, OnlineSet, ProjectedTargets};

impl OnlineMapper {
    /// Ingests one batch of contacts with its sequence number. A batch older than expected is a
    /// duplicate (counted, ignored); a newer one means batches were lost (counted, accepted).
    /// Returns whether the batch was accepted.
    pub fn ingest_batch(
        &mut self,
        sequence: u64,
        motor: &[[f32; JOINTS]],
        sensation: &[f32],
    ) -> Result<bool, MapError> {
        let accepted = self.ingest_batch_deferred(sequence, motor, sensation)?;
        self.flush();
        Ok(accepted)
    }

    /// As [`OnlineMapper::ingest_batch`], but rho is brought up to date only by the next
    /// [`OnlineMapper::flush_pending`] (or `ingest_batch`): several batches then cost one pass.
    /// Until then `rho`, the change feed's rho events and [`OnlineMapper::save`] lag behind.
    pub fn ingest_batch_deferred(
        &mut self,
        sequence: u64,
        motor: &[[f32; JOINTS]],
        sensation: &[f32],
    ) -> Result<bool, MapError> {
        if sequence < self.next_sequence {
            self.stats.duplicate_batches += 1;
            return Ok(false);
        }
        if motor.len() * self.fields != sensation.len() {
            return Err(MapError::WrongWidth { got: sensation.len() / motor.len().max(1), expected: self.fields });
        }
        self.stats.missing_batches += sequence - self.next_sequence;
        self.next_sequence = sequence + 1;
        self.stats.batches += 1;
        for (i, q) in motor.iter().enumerate() {
            self.ingest_one(*q, &sensation[i * self.fields..(i + 1) * self.fields]);
        }
        Ok(true)
    }

    /// Brings rho up to date with every member written since the last flush.
    pub fn flush_pending(&mut self) {
        self.flush();
    }

    /// Feeds a whole exploration in arrival order, `batch` contacts at a time.
    pub fn ingest_contacts(&mut self, contacts: &Contacts, batch: usize) -> Result<(), MapError> {
        let batch = batch.max(1);
        let mut start = 0;
        while start < contacts.len() {
            let end = (start + batch).min(contacts.len());
            let seq = self.next_sequence;
            self.ingest_batch(
                seq,
                &contacts.motor[start..end],
                &contacts.sensation[start * contacts.fields..end * contacts.fields],
            )?;
            if !self.record_events {
                self.events.clear();
            }
            start = end;
        }
        Ok(())
    }

    /// Fixes δ = "auto" with what has been gathered so far (the end of a short run).
    pub fn finish_calibration(&mut self) {
        if self.delta.is_none() && self.calibration.len() >= 2 {
            self.calibrate();
            self.flush();
        }
    }

    fn ingest_one(&mut self, q: [f32; JOINTS], s: &[f32]) {
        self.stats.contacts += 1;
        let Some(delta) = self.delta else {
            self.calibration.push(q, s, self.stats.contacts);
            if self.calibration.len() >= self.calibration_size {
                self.calibrate();
            }
            return;
        };
        if let Some(projected) = &self.projected {
            match projected.within(s, &self.targets, delta / 2.0) {
                Some((set, _)) => self.add_member(set, q),
                None => self.stats.outside_sets += 1,
            }
            return;
        }
        let nearest = self.index.nearest(s);
        match nearest {
            Some((_, d2)) if (d2 as f64).sqrt() <= delta / 2.0 => {
                let (set, _) = nearest.unwrap_or((0, 0.0));
                self.add_member(set, q);
            }
            Some((_, d2)) if (d2 as f64).sqrt() <= delta || self.len() >= self.cap_targets => {
                self.stats.outside_sets += 1;
            }
            _ => {
                let set = self.add_target(q, s);
                self.add_member(set, q);
            }
        }
    }

    fn calibrate(&mut self) {
        let contacts = std::mem::take(&mut self.calibration);
        let sel = farthest_point_selection(&contacts, self.cap_targets, Delta::Auto);
        let delta = smallest_pairwise_distance(&contacts, &sel.chosen);
        self.delta = Some(delta);
        self.stats.calibration_contacts = contacts.len() as u64;
        for &c in &sel.chosen {
            self.add_target(contacts.motor[c], contacts.sensation_of(c));
        }
        // Replay the calibration contacts as members, in arrival order.
        let half = (delta / 2.0) as f32;
        for i in 0..contacts.len() {
            if sel.nearest_distance[i] <= half {
                self.add_member(sel.nearest[i] as usize, contacts.motor[i]);
            } else {
                self.stats.outside_sets += 1;
            }
        }
    }

    pub(super) fn add_target(&mut self, q: [f32; JOINTS], s: &[f32]) -> usize {
        let id = self.target_motor.len();
        self.targets.extend_from_slice(s);
        self.target_motor.push(q);
        self.index.add(s, id as u64);
        self.sets.push(OnlineSet::default());
        self.tilde_stale = true;
        if self.target_motor.len() == self.cap_targets {
            self.projected = Some(ProjectedTargets::new(&self.targets, self.fields));
        }
        // Grow rho's storage to the cap at once (N_max², about 4 MB for N = 1000).
        if self.rho.n == 0 {
            let n = self.cap_targets;
            self.rho = SquareMatrix::filled(n, f32::INFINITY);
            self.closest = vec![u32::MAX; n * n];
        }
        if self.record_events {
            self.events.push(MapEvent::NewTarget {
                set: id as u32,
                sensation: s.to_vec(),
                delta: self.delta.unwrap_or(f64::NAN),
            });
        }
        id
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::online::testing::{contacts, scenario};

    /// Deferring the flush over several batches gives the same map as flushing every batch.
    #[test]
    fn deferred_batches_give_the_map_of_flushed_ones() {
        for cap in ["map.member_cap=0", "map.member_cap=4"] {
            let config = scenario(&[
                "explore.walks=4",
                "explore.steps=50000",
                "map.targets=100",
                "map.calibration_contacts=300",
                cap,
            ]);
            let c = contacts(&config);
            let (mut each, mut grouped) = (OnlineMapper::new(&config).unwrap(), OnlineMapper::new(&config).unwrap());
            for (k, start) in (0..c.len()).step_by(50).enumerate() {
                let end = (start + 50).min(c.len());
                let (motor, sensation) = (&c.motor[start..end], &c.sensation[start * c.fields..end * c.fields]);
                each.ingest_batch(k as u64, motor, sensation).unwrap();
                grouped.ingest_batch_deferred(k as u64, motor, sensation).unwrap();
                if k % 7 == 6 {
                    grouped.flush_pending();
                }
            }
            grouped.flush_pending();
            assert_eq!(each.to_kernel_map(), grouped.to_kernel_map(), "{cap}");
            assert_eq!(each.rho().values, grouped.rho().values, "{cap}");
        }
    }

    #[test]
    fn auto_delta_matches_the_batch_rule_on_the_calibration_contacts() {
        let config =
            scenario(&["explore.walks=4", "explore.steps=50000", "map.targets=100", "map.calibration_contacts=500"]);
        let c = contacts(&config);
        let mut m = OnlineMapper::new(&config).unwrap();
        m.ingest_contacts(&c, 64).unwrap();
        let batch = crate::map::build_kernel_sets(&c.prefix(500), 100, Delta::Auto);
        assert_eq!(m.delta(), Some(batch.delta));
        assert_eq!(m.to_kernel_map().targets, batch.targets);
        assert_eq!(m.stats().calibration_contacts, 500);
    }

    #[test]
    fn sequence_gaps_and_duplicates_are_counted() {
        let config = scenario(&["map.delta=0.2", "map.targets=10"]);
        let mut m = OnlineMapper::new(&config).unwrap();
        let q = [[0.1f32; JOINTS]];
        let s = vec![0.5f32; 20];
        assert!(m.ingest_batch(0, &q, &s).unwrap());
        assert!(m.ingest_batch(3, &q, &s).unwrap());
        assert!(!m.ingest_batch(2, &q, &s).unwrap());
        assert!(!m.ingest_batch(3, &q, &s).unwrap());
        let st = m.stats();
        assert_eq!((st.batches, st.missing_batches, st.duplicate_batches), (2, 2, 2));
        assert!(matches!(m.ingest_batch(4, &q, &s[..5]), Err(MapError::WrongWidth { .. })));
    }
}
