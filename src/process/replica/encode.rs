//! A whole map as change records (a snapshot: [`Replica::encode`]), and one target as its records
//! ([`encode_target`], which the mapper's feed uses too).

use super::Replica;
use crate::ipc::wire::{change, MapChange};
use crate::map::KernelMap;
use crate::metric::SquareMatrix;
use crate::motor::JOINTS;

impl Replica {
    /// Encodes a whole map as records (a snapshot): targets with their motor configuration and
    /// sensation, members, rho rows (upper triangle).
    pub fn encode(map: &KernelMap, rho: &SquareMatrix) -> Vec<MapChange> {
        let n = map.len();
        let mut out = Vec::with_capacity(n * 8 + map.members.len() + n * n / 12);
        for i in 0..n {
            encode_target(i as u32, map.target(i), map.delta, map.target_motor[i], &mut out);
        }
        for i in 0..n {
            for q in map.set(i) {
                out.push(MapChange {
                    kind: change::MEMBER,
                    set: i as u32,
                    other: u32::MAX,
                    count: 0,
                    value: 0.0,
                    data: *q,
                });
            }
        }
        for i in 0..n {
            let mut j = i + 1;
            while j < n {
                let count = (n - j).min(6);
                let mut data = [0f32; 6];
                for k in 0..count {
                    data[k] = rho.get(i, j + k);
                }
                out.push(MapChange {
                    kind: change::RHO_ROW,
                    set: i as u32,
                    other: j as u32,
                    count: count as u32,
                    value: 0.0,
                    data,
                });
                j += count;
            }
        }
        out
    }
}

/// A TARGET record and its sensation parts.
pub fn encode_target(set: u32, sensation: &[f32], delta: f64, motor: [f32; JOINTS], out: &mut Vec<MapChange>) {
    out.push(MapChange {
        kind: change::TARGET,
        set,
        other: 0,
        count: sensation.len() as u32,
        value: delta,
        data: motor,
    });
    for (part, chunk) in sensation.chunks(6).enumerate() {
        let mut data = [0f32; 6];
        data[..chunk.len()].copy_from_slice(chunk);
        out.push(MapChange {
            kind: change::TARGET_SENSATION,
            set,
            other: (part * 6) as u32,
            count: chunk.len() as u32,
            value: 0.0,
            data,
        });
    }
}
