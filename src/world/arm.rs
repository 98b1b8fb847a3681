//! The reference arm's forward kinematics (docs/design.md#the-reference-agent): the chain of six revolute joints from the
//! base to the last link, on the joints' cosines and sines ([`Trig`] for one configuration,
//! [`TrigLanes`] for [`LANES`] side by side, both through the [`Scalar`] code). The tactile body
//! that the fingertips touch is [`super::body`].

use std::ops::{Add, Mul, Neg, Sub};

use crate::config::ArmGeometry;
use crate::lanes::{F64s, LANES};
use crate::motor::{Motor, JOINTS};

/// Cosines and sines of a motor configuration, the only thing the kinematics needs.
#[derive(Debug, Clone, Copy, Default)]
pub struct Trig {
    pub cos: [f64; JOINTS],
    pub sin: [f64; JOINTS],
}

impl Trig {
    pub fn of(q: &Motor) -> Trig {
        let mut t = Trig::default();
        for p in 0..JOINTS {
            let (s, c) = q[p].sin_cos();
            t.sin[p] = s;
            t.cos[p] = c;
        }
        t
    }
}

/// Cosines and sines of [`LANES`] motor configurations side by side (lane l of `cos[p]`: joint p
/// of configuration l): the layout on which the exploration runs walks in lock step.
#[derive(Debug, Clone, Copy, Default)]
pub struct TrigLanes {
    pub cos: [F64s; JOINTS],
    pub sin: [F64s; JOINTS],
}

impl TrigLanes {
    pub fn of(q: &[F64s; JOINTS]) -> TrigLanes {
        let mut t = TrigLanes::default();
        for p in 0..JOINTS {
            for l in 0..LANES {
                let (s, c) = q[p].0[l].sin_cos();
                t.sin[p].0[l] = s;
                t.cos[p].0[l] = c;
            }
        }
        t
    }

    /// Lane `l` as one configuration's [`Trig`].
    pub fn lane(&self, l: usize) -> Trig {
        Trig { cos: std::array::from_fn(|p| self.cos[p].0[l]), sin: std::array::from_fn(|p| self.sin[p].0[l]) }
    }
}

/// What the kinematics below computes on: `f64` (one configuration) or [`F64s`] (one per lane).
pub trait Scalar:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Neg<Output = Self>
    + Mul<f64, Output = Self>
    + Add<f64, Output = Self>
{
}
impl Scalar for f64 {}
impl Scalar for F64s {}

/// The tool-axis point (0, 0, z) in the base frame, from the joints' cosines and sines.
#[inline(always)]
pub(crate) fn axis_point<T: Scalar>(arm: &ArmGeometry, c: &[T; JOINTS], s: &[T; JOINTS], z_mm: f64) -> [T; 3] {
    let r = s[4] * z_mm;
    let (x, y, z) = (c[3] * r, s[3] * r, c[4] * z_mm + arm.forearm_mm);
    let (x, z) = (c[2] * x + s[2] * z, -s[2] * x + c[2] * z + arm.upper_arm_mm);
    let (x, z) = (c[1] * x + s[1] * z, -s[1] * x + c[1] * z + arm.shoulder_height_mm);
    [c[0] * x - s[0] * y, s[0] * x + c[0] * y, z]
}

/// R·(1, 0, 0), the last link's x axis in the base frame.
#[inline(always)]
pub(crate) fn tool_x_axis<T: Scalar>(c: &[T; JOINTS], s: &[T; JOINTS]) -> [T; 3] {
    let (x, y, z) = (c[4] * c[5], s[5], -s[4] * c[5]);
    let (x, y) = (c[3] * x - s[3] * y, s[3] * x + c[3] * y);
    let (x, z) = (c[2] * x + s[2] * z, -s[2] * x + c[2] * z);
    let (x, z) = (c[1] * x + s[1] * z, -s[1] * x + c[1] * z);
    [c[0] * x - s[0] * y, s[0] * x + c[0] * y, z]
}

/// The point `p` of the last link's frame in the base frame:
/// X = Rz(q1)·T(0,0,h)·Ry(q2)·T(0,0,a)·Ry(q3)·T(0,0,b)·Rz(q4)·Ry(q5)·Rz(q6)·p_tool.
#[inline(always)]
pub fn point_in_base(arm: &ArmGeometry, t: &Trig, p: &[f64; 3]) -> [f64; 3] {
    let (c, s) = (&t.cos, &t.sin);
    // Rz(q6)
    let (x, y, z) = (c[5] * p[0] - s[5] * p[1], s[5] * p[0] + c[5] * p[1], p[2]);
    // Ry(q5)
    let (x, z) = (c[4] * x + s[4] * z, -s[4] * x + c[4] * z);
    // Rz(q4)
    let (x, y) = (c[3] * x - s[3] * y, s[3] * x + c[3] * y);
    let z = z + arm.forearm_mm;
    // Ry(q3)
    let (x, z) = (c[2] * x + s[2] * z, -s[2] * x + c[2] * z);
    let z = z + arm.upper_arm_mm;
    // Ry(q2)
    let (x, z) = (c[1] * x + s[1] * z, -s[1] * x + c[1] * z);
    let z = z + arm.shoulder_height_mm;
    // Rz(q1)
    [c[0] * x - s[0] * y, s[0] * x + c[0] * y, z]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use std::f64::consts::FRAC_PI_2;

    fn close(a: [f64; 3], b: [f64; 3]) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-9, "{a:?} != {b:?}");
        }
    }

    /// The fingertip of the default arm (the tool point (0, 0, tool) of the last link).
    fn tip(q: &Motor) -> [f64; 3] {
        let arm = Config::default().arm;
        point_in_base(&arm, &Trig::of(q), &[0.0, 0.0, arm.tool_mm])
    }

    #[test]
    fn forward_kinematics_by_hand() {
        // Straight up: 60 + 100 + 90 + 30.
        close(tip(&[0.0; 6]), [0.0, 0.0, 280.0]);
        // Shoulder pitched 90°: the arm lies along +x at the shoulder's height.
        close(tip(&[0.0, FRAC_PI_2, 0.0, 0.0, 0.0, 0.0]), [220.0, 0.0, 60.0]);
        // ... then turned 90° about z: along +y.
        close(tip(&[FRAC_PI_2, FRAC_PI_2, 0.0, 0.0, 0.0, 0.0]), [0.0, 220.0, 60.0]);
        // Elbow 90°: upper arm up, forearm+tool along +x at 160.
        close(tip(&[0.0, 0.0, FRAC_PI_2, 0.0, 0.0, 0.0]), [120.0, 0.0, 160.0]);
        // Wrist pitch 90°: only the tool turns.
        close(tip(&[0.0, 0.0, 0.0, 0.0, FRAC_PI_2, 0.0]), [30.0, 0.0, 250.0]);
        // q6 spins the tool about its own axis: one tip does not move.
        close(tip(&[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]), [0.0, 0.0, 280.0]);
    }

    #[test]
    fn fast_paths_agree_with_the_chain() {
        // Two fingertips at (±25, 0, tool) in the last link's frame.
        let arm = Config::default().arm;
        let (z, half) = (arm.tool_mm, 25.0);
        for q in [[0.3, -1.1, 0.7, 2.0, -0.4, 1.3], [3.0, 0.2, -2.5, -1.0, 1.5, -0.7]] {
            let t = Trig::of(&q);
            let m = axis_point(&arm, &t.cos, &t.sin, z);
            let e = tool_x_axis(&t.cos, &t.sin);
            close(point_in_base(&arm, &t, &[half, 0.0, z]), std::array::from_fn(|k| m[k] + half * e[k]));
            close(point_in_base(&arm, &t, &[-half, 0.0, z]), std::array::from_fn(|k| m[k] - half * e[k]));
        }
    }

    #[test]
    fn lanes_equal_single_configurations_bit_for_bit() {
        let arm = Config::default().arm;
        let qs = [[0.3, -1.1, 0.7, 2.0, -0.4, 1.3], [3.0, 0.2, -2.5, -1.0, 1.5, -0.7]];
        let q: [F64s; JOINTS] = std::array::from_fn(|p| {
            let mut v = F64s::default();
            for l in 0..LANES {
                v.0[l] = qs[l % qs.len()][p];
            }
            v
        });
        let lanes = TrigLanes::of(&q);
        let m = axis_point(&arm, &lanes.cos, &lanes.sin, 30.0);
        for l in 0..LANES {
            let t = Trig::of(&qs[l % qs.len()]);
            assert_eq!(lanes.lane(l).cos, t.cos);
            let one = axis_point(&arm, &t.cos, &t.sin, 30.0);
            assert_eq!(std::array::from_fn::<f64, 3, _>(|k| m[k].0[l]), one);
        }
    }
}
