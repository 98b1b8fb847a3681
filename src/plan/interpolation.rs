//! Commands between configurations: members as commands, the chordal motor distance between
//! two commands, and the configurations interpolated on the shortest angular way (each joint
//! turns by the wrapped difference, so a move from 3 rad to −3 rad goes through π, not 0).

use super::Command;
use crate::motor::{motor_distance, wrap_angle, Motor, JOINTS};

/// A member's configuration as a command.
pub(super) fn to_f64(q: &[f32; JOINTS]) -> Motor {
    q.map(|v| v as f64)
}

/// The motor distance (chordal, unweighted) between two commands.
pub(super) fn distance(a: &Motor, b: &Motor) -> f64 {
    motor_distance(&a.map(|v| v as f32), &b.map(|v| v as f32)) as f64
}

/// The largest motor distance between two successive commands.
pub(super) fn largest_jump(commands: &[Command]) -> f64 {
    commands.windows(2).map(|w| distance(&w[0].q, &w[1].q)).fold(0.0, f64::max)
}

/// `count` configurations strictly after `from` up to and including `to`, on the shortest angular way.
pub(super) fn interpolate(from: &Motor, to: &Motor, count: usize, kernel: usize, out: &mut Vec<Command>) {
    let steps = count + 1;
    out.extend((1..=steps).map(|s| Command { q: interpolated(from, to, s, steps), kernel }));
}

/// Configuration `s` of `steps` on the shortest angular way from `from` to `to` (`to` itself at
/// `s = steps`).
pub(super) fn interpolated(from: &Motor, to: &Motor, s: usize, steps: usize) -> Motor {
    if s >= steps {
        return *to;
    }
    let t = s as f64 / steps as f64;
    std::array::from_fn(|p| wrap_angle(from[p] + t * wrap_angle(to[p] - from[p])))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_takes_the_short_way_round() {
        let mut out = Vec::new();
        interpolate(&[3.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[-3.0, 0.0, 0.0, 0.0, 0.0, 0.0], 3, 0, &mut out);
        assert_eq!(out.len(), 4);
        for c in &out[..3] {
            assert!(c.q[0].abs() > 2.9, "went through 0: {}", c.q[0]);
        }
        assert_eq!(out[3].q[0], -3.0);
    }
}
