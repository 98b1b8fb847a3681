//! The map as a reader keeps it ([`Replica`]): one change record at a time, each bounds-checked
//! (a malformed one is refused and leaves the copy unchanged), read back in the batch layout.

use crate::config::Config;
use crate::ipc::wire::{change, MapChange, WireError};
use crate::map::KernelMap;
use crate::metric::SquareMatrix;
use crate::motor::JOINTS;

/// The map as a reader keeps it.
#[derive(Debug, Clone)]
pub struct Replica {
    fields: usize,
    cap: usize,
    pub delta: f64,
    targets: Vec<f32>,
    target_motor: Vec<[f32; JOINTS]>,
    sets: Vec<Vec<[f32; JOINTS]>>,
    /// cap × cap once the first target arrives.
    rho: SquareMatrix,
    /// A target whose sensation is still arriving: (set, values received).
    pending_target: Option<(usize, usize)>,
    /// Changes applied (a version number for caches).
    pub version: u64,
}

fn malformed(detail: String) -> WireError {
    WireError::Malformed { what: "map change", detail }
}

impl Replica {
    pub fn new(config: &Config) -> Replica {
        Replica {
            fields: config.fields(),
            cap: config.map.targets,
            delta: f64::NAN,
            targets: Vec::new(),
            target_motor: Vec::new(),
            sets: Vec::new(),
            rho: SquareMatrix { n: 0, values: Vec::new() },
            pending_target: None,
            version: 0,
        }
    }

    pub(super) fn new_like(other: &Replica) -> Replica {
        Replica {
            fields: other.fields,
            cap: other.cap,
            delta: f64::NAN,
            targets: Vec::new(),
            target_motor: Vec::new(),
            sets: Vec::new(),
            rho: SquareMatrix { n: 0, values: Vec::new() },
            pending_target: None,
            version: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.sets.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sets.is_empty()
    }

    pub fn members(&self) -> usize {
        self.sets.iter().map(Vec::len).sum()
    }

    /// Applies one record; refuses (and leaves the replica unchanged by) a malformed one.
    pub fn apply(&mut self, c: &MapChange) -> Result<(), WireError> {
        let n = self.sets.len();
        let set = c.set as usize;
        match c.kind {
            change::TARGET => {
                if set != n || n >= self.cap || c.count as usize != self.fields || self.pending_target.is_some() {
                    return Err(malformed(format!(
                        "target {set} (have {n} of at most {}, {} values for {} fields)",
                        self.cap, c.count, self.fields
                    )));
                }
                if self.rho.n == 0 {
                    self.rho = SquareMatrix::filled(self.cap, f32::INFINITY);
                }
                if c.value.is_finite() {
                    self.delta = c.value;
                }
                self.targets.extend(std::iter::repeat_n(0.0, self.fields));
                self.target_motor.push(c.data);
                self.sets.push(Vec::new());
                self.pending_target = Some((set, 0));
            }
            change::TARGET_SENSATION => {
                let Some((pending, filled)) = self.pending_target else {
                    return Err(malformed(format!("sensation of target {set} without its target")));
                };
                let count = c.count as usize;
                if set != pending
                    || c.other as usize != filled
                    || count > 6
                    || filled + count > self.fields
                    || c.data[..count].iter().any(|v| !v.is_finite())
                {
                    return Err(malformed(format!("sensation part of target {set} at {} ({count} values)", c.other)));
                }
                let at = set * self.fields + filled;
                self.targets[at..at + count].copy_from_slice(&c.data[..count]);
                self.pending_target = (filled + count < self.fields).then_some((set, filled + count));
            }
            change::MEMBER => {
                if set >= n || c.data.iter().any(|v| !v.is_finite()) {
                    return Err(malformed(format!("member of set {set} (have {n})")));
                }
                if c.other == u32::MAX {
                    self.sets[set].push(c.data);
                } else if let Some(slot) = self.sets[set].get_mut(c.other as usize) {
                    *slot = c.data;
                } else {
                    return Err(malformed(format!(
                        "member {} of set {set} replaced, the set has {}",
                        c.other,
                        self.sets[set].len()
                    )));
                }
            }
            change::REMOVE_MEMBER => {
                if set >= n || c.other as usize >= self.sets[set].len() {
                    return Err(malformed(format!(
                        "member {} of set {set} removed, the set has {}",
                        c.other,
                        self.sets.get(set).map_or(0, |s| s.len())
                    )));
                }
                self.sets[set].swap_remove(c.other as usize);
            }
            change::RHO => {
                let j = c.other as usize;
                if set >= n || j >= n || c.value.is_nan() || c.value < 0.0 {
                    return Err(malformed(format!("rho({set}, {j}) = {} with {n} sets", c.value)));
                }
                self.rho.set_sym(set, j, c.value as f32);
            }
            change::RHO_ROW => {
                let (j0, count) = (c.other as usize, c.count as usize);
                if set >= n || count > 6 || j0 + count > n || c.data[..count].iter().any(|v| v.is_nan() || *v < 0.0) {
                    return Err(malformed(format!("rho row {set} at {j0} ({count} values) with {n} sets")));
                }
                for k in 0..count {
                    self.rho.set_sym(set, j0 + k, c.data[k]);
                }
            }
            other => return Err(malformed(format!("unknown kind {other}"))),
        }
        self.version += 1;
        Ok(())
    }

    /// Whether no target is half received.
    pub fn complete(&self) -> bool {
        self.pending_target.is_none()
    }

    /// The map in the batch layout (target motor configurations are NaN where the feed did not
    /// carry them: the agent side never needs them).
    pub fn to_kernel_map(&self) -> KernelMap {
        KernelMap::from_sets(self.fields, self.delta, self.targets.clone(), self.target_motor.clone(), &self.sets)
    }

    /// rho over the current sets, n × n.
    pub fn rho(&self) -> SquareMatrix {
        let n = self.len();
        let mut out = SquareMatrix::filled(n, f32::INFINITY);
        for i in 0..n {
            out.values[i * n..(i + 1) * n].copy_from_slice(&self.rho.values[i * self.rho.n..i * self.rho.n + n]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::online::{MapEvent, OnlineMapper};
    use crate::process::replica::encode_target;
    use std::path::Path;

    fn scenario() -> Config {
        let sets: Vec<String> =
            // A net of 3 members a set: the feed also carries members let go.
            ["explore.walks=2", "explore.steps=40000", "map.targets=60", "map.calibration_contacts=200", "map.net_members=3"]
                .iter()
                .map(|s| s.to_string())
                .collect();
        Config::from_toml_str("", Path::new("test.toml"), &sets).unwrap()
    }

    #[test]
    fn snapshot_encoding_round_trips() {
        let config = scenario();
        let c = crate::world::explore(
            &crate::world::Body::new(&config),
            1,
            &config.explore,
            2,
            &std::sync::atomic::AtomicU64::new(0),
        );
        let mut m = OnlineMapper::new(&config).unwrap();
        m.ingest_contacts(&c, 50).unwrap();
        m.finish_calibration();
        let (map, rho) = (m.to_kernel_map(), m.rho());
        let mut r = Replica::new(&config);
        for rec in Replica::encode(&map, &rho) {
            r.apply(&rec).unwrap();
        }
        assert!(r.complete());
        assert_eq!(r.to_kernel_map(), map);
        assert_eq!(r.rho(), rho);
    }

    #[test]
    fn malformed_records_are_refused() {
        let config = scenario();
        let mut r = Replica::new(&config);
        let bad = [
            MapChange { kind: change::MEMBER, set: 0, other: u32::MAX, ..Default::default() },
            MapChange { kind: change::TARGET, set: 3, count: 20, ..Default::default() },
            MapChange { kind: change::TARGET, set: 0, count: 7, ..Default::default() },
            MapChange { kind: change::RHO, set: 0, other: 1, value: 1.0, ..Default::default() },
            MapChange { kind: 99, ..Default::default() },
        ];
        for b in bad {
            assert!(r.apply(&b).is_err(), "{b:?}");
        }
        assert_eq!(r.version, 0);
        let mut out = Vec::new();
        encode_target(0, &[0.5; 20], 0.1, [0.0; 6], &mut out);
        for c in &out {
            r.apply(c).unwrap();
        }
        let mut nan = MapChange { kind: change::MEMBER, set: 0, other: u32::MAX, ..Default::default() };
        nan.data[2] = f32::NAN;
        assert!(r.apply(&nan).is_err());
        let replace_missing = MapChange { kind: change::MEMBER, set: 0, other: 4, ..Default::default() };
        assert!(r.apply(&replace_missing).is_err());
        let remove_missing = MapChange { kind: change::REMOVE_MEMBER, set: 0, other: 0, ..Default::default() };
        assert!(r.apply(&remove_missing).is_err());
        assert!(r.apply(&MapChange { kind: change::REMOVE_MEMBER, set: 5, ..Default::default() }).is_err());
    }

    /// The feed encoding used by the mapper (`mapper::encode_events`) rebuilds the mapper's map.
    #[test]
    fn feed_rebuilds_the_map() {
        let config = scenario();
        let c = crate::world::explore(
            &crate::world::Body::new(&config),
            1,
            &config.explore,
            2,
            &std::sync::atomic::AtomicU64::new(0),
        );
        let mut m = OnlineMapper::new(&config).unwrap();
        let mut r = Replica::new(&config);
        let mut records = Vec::new();
        for (seq, start) in (0..c.len()).step_by(37).enumerate() {
            let end = (start + 37).min(c.len());
            m.ingest_batch(seq as u64, &c.motor[start..end], &c.sensation[start * c.fields..end * c.fields]).unwrap();
            let events: Vec<MapEvent> = m.drain_events();
            records.clear();
            crate::process::mapper::encode_events(&events, &mut records);
            for rec in &records {
                r.apply(rec).unwrap();
            }
        }
        let map = m.to_kernel_map();
        assert_eq!(r.to_kernel_map().targets, map.targets);
        assert_eq!(r.to_kernel_map().members, map.members);
        assert_eq!(r.rho(), m.rho());
    }
}
