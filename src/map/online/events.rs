//! The change feed: every change of the map as a [`MapEvent`], kept (when asked for) until it is
//! drained, so that another process can follow the map without a snapshot. A rho entry that
//! changed is noted once and drained with its last value (the calibration's replay alone lowers
//! ~10^6 entries, most of them several times).

use crate::motor::JOINTS;

use super::OnlineMapper;

/// One change of the map, for whoever keeps a copy of it.
#[derive(Debug, Clone, PartialEq)]
pub enum MapEvent {
    /// A new kernel set, its target sensation, and δ (fixed by then).
    NewTarget { set: u32, sensation: Vec<f32>, delta: f64 },
    /// A member joined `set` (and, with a cap, replaced member `replaced`).
    NewMember { set: u32, motor: [f32; JOINTS], replaced: Option<u32> },
    /// The member in `slot` of `set` left it, the set's last member taking its slot (the net
    /// let it go).
    RemovedMember { set: u32, slot: u32 },
    /// rho(i, j) changed.
    Rho { i: u32, j: u32, value: f32 },
}

impl OnlineMapper {
    /// Whether to keep a change feed (off for in-process runs that do not read it).
    pub fn set_record_events(&mut self, on: bool) {
        self.record_events = on;
        if !on {
            self.events.clear();
            for &(i, j) in &self.rho_changed {
                self.rho_change_noted[i as usize * self.rho.n + j as usize] = false;
            }
            self.rho_changed.clear();
        }
    }

    /// Notes that rho(i, j) changed, for the next drain.
    pub(super) fn note_rho_change(&mut self, i: usize, j: usize) {
        let (a, b) = (i.min(j), i.max(j));
        let n = self.rho.n;
        if self.rho_change_noted.len() != n * n {
            self.rho_change_noted = vec![false; n * n];
        }
        if !std::mem::replace(&mut self.rho_change_noted[a * n + b], true) {
            self.rho_changed.push((a as u32, b as u32));
        }
    }

    /// Takes the changes since the last call: targets and members in order, then each rho entry
    /// that changed, with its value now.
    pub fn drain_events(&mut self) -> Vec<MapEvent> {
        let mut events = std::mem::take(&mut self.events);
        let n = self.rho.n;
        for (i, j) in std::mem::take(&mut self.rho_changed) {
            self.rho_change_noted[i as usize * n + j as usize] = false;
            events.push(MapEvent::Rho { i, j, value: self.rho.get(i as usize, j as usize) });
        }
        events
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::online::testing::{contacts, scenario};

    #[test]
    fn change_feed_rebuilds_the_map() {
        for net in ["map.net_members=0", "map.net_members=3"] {
            rebuilt_from_the_feed(net);
        }
    }

    fn rebuilt_from_the_feed(net: &str) {
        let config = scenario(&[
            "explore.walks=2",
            "explore.steps=40000",
            "map.targets=60",
            "map.calibration_contacts=200",
            net,
        ]);
        let c = contacts(&config);
        let mut m = OnlineMapper::new(&config).unwrap();
        let mut targets: Vec<Vec<f32>> = Vec::new();
        let mut members: Vec<Vec<[f32; JOINTS]>> = Vec::new();
        let mut rho = std::collections::HashMap::new();
        let mut removed = 0;
        for (seq, chunk) in (0..c.len()).collect::<Vec<_>>().chunks(40).enumerate() {
            let (a, b) = (chunk[0], chunk[chunk.len() - 1] + 1);
            m.ingest_batch(seq as u64, &c.motor[a..b], &c.sensation[a * c.fields..b * c.fields]).unwrap();
            for e in m.drain_events() {
                match e {
                    MapEvent::NewTarget { sensation, .. } => {
                        targets.push(sensation);
                        members.push(Vec::new());
                    }
                    MapEvent::NewMember { set, motor, replaced } => match replaced {
                        Some(slot) => members[set as usize][slot as usize] = motor,
                        None => members[set as usize].push(motor),
                    },
                    MapEvent::RemovedMember { set, slot } => {
                        members[set as usize].swap_remove(slot as usize);
                        removed += 1;
                    }
                    MapEvent::Rho { i, j, value } => {
                        rho.insert((i.min(j), i.max(j)), value);
                    }
                }
            }
        }
        let map = m.to_kernel_map();
        assert_eq!(targets.concat(), map.targets);
        for i in 0..map.len() {
            assert_eq!(members[i], map.set(i));
        }
        let r = m.rho();
        for ((i, j), v) in rho {
            assert_eq!(r.get(i as usize, j as usize), v);
        }
        assert_eq!(removed > 0, net != "map.net_members=0", "{net}: {removed} removed");
    }
}
