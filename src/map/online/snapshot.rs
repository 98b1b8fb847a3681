//! The versioned snapshot of an [`OnlineMapper`]: its whole state in one file, written
//! atomically (temporary file, fsync, rename) with the one before kept beside it
//! ([`previous_path`]), so that a restarted mapper resumes where it stopped; refused when it is
//! of another version or scenario, truncated or corrupt (a CRC-32 of the whole file ends it).
//!
//! The layout (little endian, `crate::codec`): the magic `SMMAPSNP`, [`SNAPSHOT_VERSION`] (u32),
//! the scenario's fingerprint, the fields, δ (NaN while "auto" is not fixed), the next sequence
//! number, the reservoir's draw counter, the eleven saved counters of [`OnlineStats`] in their order;
//! the calibration buffer (a count, then each contact's motor configuration, sensation and
//! sample index); the sets (a count, then each target's sensation and motor configuration, its
//! contacts seen, its net's spacing, and its members, each with its net radius); then for each set its row of rho and of the closest pairs'
//! slots over the current sets; last, the CRC-32 (u32) of every byte before it.

use std::io::{Read, Write};
use std::path::Path;

use crate::codec::{Reader, Writer};
use crate::config::Config;
use crate::motor::{chordal, JOINTS};

use super::{MapError, OnlineMapper, OnlineStats};

/// Snapshot file format version; bump on any layout change. Version 2: the count of rho updates
/// is no longer saved (it depends on how the batches were grouped into flushes, which follows
/// their arrival times; the map does not), so the same experience saves the same bytes.
/// Version 3: the file ends with its CRC-32. Version 4: the member net (its two counters, each
/// set's spacing, each member's radius).
pub const SNAPSHOT_VERSION: u32 = 4;
const SNAPSHOT_MAGIC: &[u8; 8] = b"SMMAPSNP";

/// Where [`OnlineMapper::save`] keeps the snapshot it replaces: `NAME.prev` beside `NAME`.
pub fn previous_path(path: &Path) -> std::path::PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".prev");
    path.with_file_name(name)
}

impl OnlineMapper {
    /// Writes the whole state to `path` atomically (temporary file, fsync, rename), the snapshot
    /// it replaces kept as [`previous_path`].
    pub fn save(&self, path: &Path) -> Result<(), MapError> {
        debug_assert!(self.touched.is_empty(), "save after flush_pending: pending members are not in rho");
        let io = |source| MapError::Io { path: path.to_path_buf(), source };
        let mut w = Writer::new();
        w.bytes(SNAPSHOT_MAGIC);
        w.u32(SNAPSHOT_VERSION);
        w.u64(self.fingerprint);
        w.u64(self.fields as u64);
        w.f64(self.delta.unwrap_or(f64::NAN));
        w.u64(self.next_sequence);
        w.u64(self.draws);
        let s = &self.stats;
        for v in [
            s.batches,
            s.contacts,
            s.missing_batches,
            s.duplicate_batches,
            s.members,
            s.outside_sets,
            s.dropped_by_net,
            s.thinned_by_net,
            s.dropped_by_cap,
            s.replaced_by_cap,
            s.calibration_contacts,
        ] {
            w.u64(v);
        }
        // Calibration buffer (δ = "auto" not yet fixed).
        w.u64(self.calibration.len() as u64);
        for i in 0..self.calibration.len() {
            w.f32s(&self.calibration.motor[i]);
            w.f32s(self.calibration.sensation_of(i));
            w.u64(self.calibration.sample_index[i]);
        }
        w.u64(self.len() as u64);
        for i in 0..self.len() {
            w.f32s(&self.targets[i * self.fields..(i + 1) * self.fields]);
            w.f32s(&self.target_motor[i]);
            let set = &self.sets[i];
            w.u64(set.seen);
            w.f32s(&[set.spacing]);
            w.u64(set.members.len() as u64);
            for (m, r) in set.members.iter().zip(&set.radii) {
                w.f32s(m);
                w.f32s(&[*r]);
            }
        }
        // rho and the closest pairs over the current sets.
        let n = self.len();
        for i in 0..n {
            w.f32s(&self.rho.values[i * self.rho.n..i * self.rho.n + n]);
            for j in 0..n {
                // Under the net the closest pairs serve nothing (no member is replaced) and which of
                // two pairs holds an entry may follow the flushes: not saved, so that the same
                // experience saves the same bytes.
                w.u32(if self.net_members.is_some() { u32::MAX } else { self.closest[i * self.rho.n + j] });
            }
        }
        let mut bytes = w.into_bytes();
        let crc = crc32fast::hash(&bytes);
        bytes.extend_from_slice(&crc.to_le_bytes());
        let tmp = path.with_extension("snapshot.tmp");
        {
            let mut f = std::fs::File::create(&tmp).map_err(io)?;
            f.write_all(&bytes).map_err(io)?;
            f.sync_all().map_err(io)?;
        }
        if path.exists() {
            std::fs::rename(path, previous_path(path)).map_err(io)?;
        }
        std::fs::rename(&tmp, path).map_err(io)?;
        if let Some(dir) = path.parent() {
            if let Ok(d) = std::fs::File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    }

    /// Restores a mapper saved by [`OnlineMapper::save`] for the same scenario.
    pub fn load(path: &Path, config: &Config) -> Result<OnlineMapper, MapError> {
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .map_err(|source| MapError::Io { path: path.to_path_buf(), source })?;
        let corrupt = || MapError::Corrupt { path: path.to_path_buf() };
        let mut r = Reader::new(&bytes);
        if r.take(8) != Some(SNAPSHOT_MAGIC.as_slice()) {
            return Err(MapError::NotASnapshot { path: path.to_path_buf() });
        }
        let version = r.u32().ok_or_else(corrupt)?;
        if version != SNAPSHOT_VERSION {
            return Err(MapError::SnapshotVersion {
                path: path.to_path_buf(),
                found: version,
                expected: SNAPSHOT_VERSION,
            });
        }
        // The checksum over everything before it, then the rest read without it.
        let Some(body_len) = bytes.len().checked_sub(4).filter(|&n| n >= 12) else { return Err(corrupt()) };
        let stored =
            u32::from_le_bytes([bytes[body_len], bytes[body_len + 1], bytes[body_len + 2], bytes[body_len + 3]]);
        if crc32fast::hash(&bytes[..body_len]) != stored {
            return Err(corrupt());
        }
        let mut r = Reader::new(&bytes[..body_len]);
        r.take(12);
        let fingerprint = r.u64().ok_or_else(corrupt)?;
        if fingerprint != config.fingerprint() {
            return Err(MapError::ScenarioMismatch {
                path: path.to_path_buf(),
                found: fingerprint,
                expected: config.fingerprint(),
            });
        }
        let mut m = OnlineMapper::new(config)?;
        let fields = m.fields;
        if r.u64().ok_or_else(corrupt)? != fields as u64 {
            return Err(corrupt());
        }
        let delta = r.f64().ok_or_else(corrupt)?;
        m.delta = (!delta.is_nan()).then_some(delta);
        m.next_sequence = r.u64().ok_or_else(corrupt)?;
        m.draws = r.u64().ok_or_else(corrupt)?;
        let mut counters = [0u64; 11];
        for c in counters.iter_mut() {
            *c = r.u64().ok_or_else(corrupt)?;
        }
        let [batches, contacts, missing_batches, duplicate_batches, members, outside_sets, dropped_by_net, thinned_by_net, dropped_by_cap, replaced_by_cap, calibration_contacts] =
            counters;
        m.stats = OnlineStats {
            batches,
            contacts,
            missing_batches,
            duplicate_batches,
            members,
            outside_sets,
            dropped_by_net,
            thinned_by_net,
            dropped_by_cap,
            replaced_by_cap,
            // Work done since this start (not part of the map).
            rho_updates: 0,
            calibration_contacts,
        };
        // (Every count is bounded by the bytes left: each item it counts takes at least one.)
        let calibration = r.len_at_most(r.remaining()).ok_or_else(corrupt)?;
        for _ in 0..calibration {
            let q = r.f32_array::<JOINTS>().ok_or_else(corrupt)?;
            let s = r.f32s(fields).ok_or_else(corrupt)?;
            let index = r.u64().ok_or_else(corrupt)?;
            m.calibration.push(q, &s, index);
        }
        let n = r.len_at_most(m.cap_targets).ok_or_else(corrupt)?;
        let record = m.record_events;
        m.record_events = false;
        for _ in 0..n {
            let s = r.f32s(fields).ok_or_else(corrupt)?;
            let q = r.f32_array::<JOINTS>().ok_or_else(corrupt)?;
            let id = m.add_target(q, &s);
            let seen = r.u64().ok_or_else(corrupt)?;
            let non_negative = |v: [f32; 1]| (v[0].is_finite() && v[0] >= 0.0).then_some(v[0]);
            let spacing = r.f32_array::<1>().and_then(non_negative).ok_or_else(corrupt)?;
            let len = r.len_at_most(r.remaining()).ok_or_else(corrupt)?;
            let set = &mut m.sets[id];
            set.seen = seen;
            set.spacing = spacing;
            for _ in 0..len {
                let q = r.f32_array::<JOINTS>().ok_or_else(corrupt)?;
                set.radii.push(r.f32_array::<1>().and_then(non_negative).ok_or_else(corrupt)?);
                set.members.push(q);
                set.columns.push(chordal(&q));
            }
        }
        m.record_events = record;
        let stride = m.rho.n;
        for i in 0..n {
            let row = r.f32s(n).ok_or_else(corrupt)?;
            m.rho.values[i * stride..i * stride + n].copy_from_slice(&row);
            for j in 0..n {
                m.closest[i * stride + j] = r.u32().ok_or_else(corrupt)?;
            }
        }
        if !r.is_done() {
            return Err(corrupt());
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contacts::Contacts;
    use crate::map::online::testing::{contacts, scenario};

    #[test]
    fn snapshot_restart_gives_the_uninterrupted_map() {
        for sets in [
            vec![
                "explore.walks=4",
                "explore.steps=40000",
                "map.targets=80",
                "map.calibration_contacts=300",
                "map.member_cap=6",
            ],
            vec!["explore.walks=4", "explore.steps=40000", "map.targets=80", "map.calibration_contacts=100000"],
        ] {
            // The plain flush, and the cell index from a few hundred members on.
            for index_from in [usize::MAX, 200] {
                let config = scenario(&sets);
                let c = contacts(&config);
                let half = c.len() / 2;
                let mut whole = OnlineMapper::new(&config).unwrap();
                whole.set_cell_index_min_members(index_from);
                whole.ingest_contacts(&c, 50).unwrap();

                let dir = tempfile::tempdir().unwrap();
                let path = dir.path().join("map.snapshot");
                let mut first = OnlineMapper::new(&config).unwrap();
                first.set_cell_index_min_members(index_from);
                first.ingest_contacts(&c.prefix(half), 50).unwrap();
                first.save(&path).unwrap();
                drop(first);
                let mut resumed = OnlineMapper::load(&path, &config).unwrap();
                resumed.set_cell_index_min_members(index_from);
                let rest = Contacts {
                    fields: c.fields,
                    motor: c.motor[half..].to_vec(),
                    sensation: c.sensation[half * c.fields..].to_vec(),
                    sample_index: c.sample_index[half..].to_vec(),
                };
                resumed.ingest_contacts(&rest, 50).unwrap();
                resumed.finish_calibration();
                whole.finish_calibration();
                assert_eq!(whole.cells.is_built(), index_from < whole.members(), "{sets:?}");
                assert!(resumed.len() > 10);
                // Batch boundaries differ, so compare the maps and rho, not the batch counters.
                assert_eq!(resumed.to_kernel_map(), whole.to_kernel_map(), "{sets:?}");
                assert_eq!(resumed.rho(), whole.rho());
                let (a, b) = (dir.path().join("a"), dir.path().join("b"));
                resumed.save(&a).unwrap();
                whole.save(&b).unwrap();
                assert_eq!(resumed.stats().members, whole.stats().members);
                // The snapshots agree past the counters and before the checksum (the batch counts
                // differ by the restart).
                let (sa, sb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
                let counters = 8 + 4 + 8 + 8 + 8 + 8 + 8 + 10 * 8;
                assert_eq!(sa.len(), sb.len());
                assert!(
                    sa[counters..sa.len() - 4] == sb[counters..sb.len() - 4],
                    "{sets:?}: snapshots differ past the counters (index from {index_from})"
                );
            }
        }
    }

    #[test]
    fn snapshots_of_another_scenario_or_version_are_refused() {
        let config = scenario(&["map.delta=0.2", "map.targets=10"]);
        let m = OnlineMapper::new(&config).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("map.snapshot");
        m.save(&path).unwrap();
        let other = scenario(&["map.delta=0.2", "map.targets=10", "seed=9"]);
        let err = OnlineMapper::load(&path, &other).err().unwrap();
        assert!(matches!(err, MapError::ScenarioMismatch { .. }), "{err}");
        assert!(err.to_string().contains(&format!("{:016x}", other.fingerprint())));
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[8] = 99;
        std::fs::write(&path, &bytes).unwrap();
        assert!(matches!(OnlineMapper::load(&path, &config), Err(MapError::SnapshotVersion { found: 99, .. })));
        std::fs::write(&path, b"hello").unwrap();
        assert!(matches!(OnlineMapper::load(&path, &config), Err(MapError::NotASnapshot { .. })));
        m.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        assert!(OnlineMapper::load(&path, &config).is_err());
    }

    #[test]
    fn a_flipped_bit_anywhere_is_found_and_the_previous_snapshot_is_kept() {
        let config = scenario(&["explore.walks=2", "explore.steps=20000", "map.targets=40", "map.delta=0.2"]);
        let mut m = OnlineMapper::new(&config).unwrap();
        let c: Contacts = contacts(&config);
        let half = c.len() / 2;
        m.ingest_batch(0, &c.motor[..half], &c.sensation[..half * m.fields]).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("map.snapshot");
        m.save(&path).unwrap();
        let first = std::fs::read(&path).unwrap();
        assert!(!previous_path(&path).exists());
        m.ingest_batch(1, &c.motor[half..], &c.sensation[half * m.fields..]).unwrap();
        m.save(&path).unwrap();
        assert_eq!(std::fs::read(previous_path(&path)).unwrap(), first, "the snapshot replaced is kept");
        let good = std::fs::read(&path).unwrap();
        // Past the magic and the version (which have their own errors), every byte matters.
        for at in (12..good.len()).step_by(good.len() / 97 + 1) {
            let mut bad = good.clone();
            bad[at] ^= 0x10;
            std::fs::write(&path, &bad).unwrap();
            let err = OnlineMapper::load(&path, &config).err();
            assert!(
                matches!(err, Some(MapError::Corrupt { .. }) | Some(MapError::ScenarioMismatch { .. })),
                "byte {at}: {err:?}"
            );
        }
        std::fs::write(&path, &good).unwrap();
        assert_eq!(OnlineMapper::load(&path, &config).unwrap().next_sequence(), 2);
    }
}
