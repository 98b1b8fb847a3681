//! The world: the reference arm's forward kinematics, the tactile body and its skin (DESIGN §2,
//! Eq. 7 and 8).
//!
//! This is the only module that knows where a fingertip is. The agent side (explore, map, plan)
//! receives sensations from it and never a position; positions leave it only as *truth*, for
//! evaluation and pictures.

use std::ops::{Add, Mul, Neg, Sub};

use crate::config::{ArmGeometry, BodySpec, Config, Fingertips, Shape};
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
fn axis_point<T: Scalar>(arm: &ArmGeometry, c: &[T; JOINTS], s: &[T; JOINTS], z_mm: f64) -> [T; 3] {
    let r = s[4] * z_mm;
    let (x, y, z) = (c[3] * r, s[3] * r, c[4] * z_mm + arm.forearm_mm);
    let (x, z) = (c[2] * x + s[2] * z, -s[2] * x + c[2] * z + arm.upper_arm_mm);
    let (x, z) = (c[1] * x + s[1] * z, -s[1] * x + c[1] * z + arm.shoulder_height_mm);
    [c[0] * x - s[0] * y, s[0] * x + c[0] * y, z]
}

/// R·(1, 0, 0), the last link's x axis in the base frame.
#[inline(always)]
fn tool_x_axis<T: Scalar>(c: &[T; JOINTS], s: &[T; JOINTS]) -> [T; 3] {
    let (x, y, z) = (c[4] * c[5], s[5], -s[4] * c[5]);
    let (x, y) = (c[3] * x - s[3] * y, s[3] * x + c[3] * y);
    let (x, z) = (c[2] * x + s[2] * z, -s[2] * x + c[2] * z);
    let (x, z) = (c[1] * x + s[1] * z, -s[1] * x + c[1] * z);
    [c[0] * x - s[0] * y, s[0] * x + c[0] * y, z]
}

/// The true fingertip positions of one configuration, mm, base frame (truth: analysis only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tips {
    pub count: usize,
    pub tip_in_base: [[f64; 3]; 2],
}

impl Tips {
    pub fn tips(&self) -> &[[f64; 3]] {
        &self.tip_in_base[..self.count]
    }
}

/// The arm, its fingertips and the tactile body, ready to evaluate.
#[derive(Debug, Clone)]
pub struct Body {
    arm: ArmGeometry,
    /// p_tool of each fingertip in the last link's frame.
    tool_points: Vec<[f64; 3]>,
    shape: Shape,
    center: [f64; 3],
    /// Sphere radius, or cube half-edge.
    half_size_mm: f64,
    size_mm: f64,
    skin_mm: f64,
    gain: f64,
    /// Receptive-field centres C_i in the base frame.
    fields_in_base: Vec<[f64; 3]>,
}

impl Body {
    pub fn new(config: &Config) -> Body {
        Body::from_parts(config.arm, config.fingertips, &config.body)
    }

    pub fn from_parts(arm: ArmGeometry, fingertips: Fingertips, spec: &BodySpec) -> Body {
        let tool_points = match fingertips {
            Fingertips::One => vec![[0.0, 0.0, arm.tool_mm]],
            Fingertips::Two { spacing_mm } => {
                vec![[spacing_mm / 2.0, 0.0, arm.tool_mm], [-spacing_mm / 2.0, 0.0, arm.tool_mm]]
            }
        };
        let c = spec.center_mm;
        Body {
            arm,
            tool_points,
            shape: spec.shape,
            center: c,
            half_size_mm: spec.size_mm / 2.0,
            size_mm: spec.size_mm,
            skin_mm: spec.skin_mm,
            gain: spec.gain,
            fields_in_base: spec.field_centers_mm.iter().map(|f| [c[0] + f[0], c[1] + f[1], c[2] + f[2]]).collect(),
        }
    }

    /// S, the number of receptive fields.
    pub fn fields(&self) -> usize {
        self.fields_in_base.len()
    }

    pub fn fingertip_count(&self) -> usize {
        self.tool_points.len()
    }

    pub fn size_mm(&self) -> f64 {
        self.size_mm
    }

    pub fn center_mm(&self) -> [f64; 3] {
        self.center
    }

    pub fn shape(&self) -> Shape {
        self.shape
    }

    pub fn fields_in_base(&self) -> &[[f64; 3]] {
        &self.fields_in_base
    }

    /// X = Rz(q1)·T(0,0,h)·Ry(q2)·T(0,0,a)·Ry(q3)·T(0,0,b)·Rz(q4)·Ry(q5)·Rz(q6)·p_tool.
    #[inline(always)]
    pub fn point_in_base(&self, t: &Trig, p: &[f64; 3]) -> [f64; 3] {
        let (c, s) = (&t.cos, &t.sin);
        // Rz(q6)
        let (x, y, z) = (c[5] * p[0] - s[5] * p[1], s[5] * p[0] + c[5] * p[1], p[2]);
        // Ry(q5)
        let (x, z) = (c[4] * x + s[4] * z, -s[4] * x + c[4] * z);
        // Rz(q4)
        let (x, y) = (c[3] * x - s[3] * y, s[3] * x + c[3] * y);
        let z = z + self.arm.forearm_mm;
        // Ry(q3)
        let (x, z) = (c[2] * x + s[2] * z, -s[2] * x + c[2] * z);
        let z = z + self.arm.upper_arm_mm;
        // Ry(q2)
        let (x, z) = (c[1] * x + s[1] * z, -s[1] * x + c[1] * z);
        let z = z + self.arm.shoulder_height_mm;
        // Rz(q1)
        [c[0] * x - s[0] * y, s[0] * x + c[0] * y, z]
    }

    /// [`Body::point_in_base`] for a point on the tool axis, (0, 0, z): the one-fingertip hot path.
    #[inline(always)]
    pub fn axis_point_in_base(&self, t: &Trig, z_mm: f64) -> [f64; 3] {
        axis_point(&self.arm, &t.cos, &t.sin, z_mm)
    }

    /// R·(1, 0, 0): the last link's x axis in the base frame (the direction from the second
    /// fingertip to the first).
    #[inline(always)]
    pub fn tool_x_axis_in_base(&self, t: &Trig) -> [f64; 3] {
        tool_x_axis(&t.cos, &t.sin)
    }

    /// [`Body::axis_point_in_base`] of [`LANES`] configurations (the same code: each lane equals
    /// the one-configuration result bit for bit).
    #[inline(always)]
    pub fn axis_point_in_base_lanes(&self, t: &TrigLanes, z_mm: f64) -> [F64s; 3] {
        axis_point(&self.arm, &t.cos, &t.sin, z_mm)
    }

    /// [`Body::tool_x_axis_in_base`] of [`LANES`] configurations.
    #[inline(always)]
    pub fn tool_x_axis_in_base_lanes(&self, t: &TrigLanes) -> [F64s; 3] {
        tool_x_axis(&t.cos, &t.sin)
    }

    /// Two fingertips at (±spacing/2, 0, z) in the last link's frame: (z, spacing/2).
    pub fn symmetric_pair_tips_mm(&self) -> Option<(f64, f64)> {
        match self.tool_points.as_slice() {
            [a, b] if a[1] == 0.0 && b[1] == 0.0 && a[2] == b[2] && a[0] == -b[0] => Some((a[2], a[0])),
            _ => None,
        }
    }

    /// The tool point of the one fingertip, when it lies on the tool axis.
    pub fn single_axis_tip_mm(&self) -> Option<f64> {
        match self.tool_points.as_slice() {
            [p] if p[0] == 0.0 && p[1] == 0.0 => Some(p[2]),
            _ => None,
        }
    }

    /// Where the fingertips are (truth).
    pub fn tips(&self, q: &Motor) -> Tips {
        self.tips_trig(&Trig::of(q))
    }

    pub fn tips_trig(&self, t: &Trig) -> Tips {
        let mut tips = Tips { count: self.tool_points.len(), tip_in_base: [[0.0; 3]; 2] };
        for (i, p) in self.tool_points.iter().enumerate() {
            tips.tip_in_base[i] = self.point_in_base(t, p);
        }
        tips
    }

    /// How far inside the body's surface a point lies, mm (negative outside).
    #[inline(always)]
    pub fn depth_mm(&self, x: &[f64; 3]) -> f64 {
        let d = [x[0] - self.center[0], x[1] - self.center[1], x[2] - self.center[2]];
        match self.shape {
            Shape::Sphere => self.half_size_mm - (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
            Shape::Cube => self.half_size_mm - d[0].abs().max(d[1].abs()).max(d[2].abs()),
        }
    }

    /// A point touches when it lies inside the body within the skin thickness of its surface.
    #[inline(always)]
    pub fn touches(&self, x: &[f64; 3]) -> bool {
        let depth = self.depth_mm(x);
        (0.0..=self.skin_mm).contains(&depth)
    }

    /// Whether a point could touch once `margin_mm` of rounding (of an approximate pose) is allowed
    /// for. Cheaper than [`Body::depth_mm`]: no square root.
    #[inline(always)]
    pub fn near_skin(&self, x: &[f64; 3], margin_mm: f64) -> bool {
        let d = [x[0] - self.center[0], x[1] - self.center[1], x[2] - self.center[2]];
        match self.shape {
            Shape::Sphere => {
                let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let outer = self.half_size_mm + margin_mm;
                let inner = (self.half_size_mm - self.skin_mm - margin_mm).max(0.0);
                r2 <= outer * outer && r2 >= inner * inner
            }
            Shape::Cube => {
                let depth = self.half_size_mm - d[0].abs().max(d[1].abs()).max(d[2].abs());
                depth >= -margin_mm && depth <= self.skin_mm + margin_mm
            }
        }
    }

    /// [`Body::near_skin`] of [`LANES`] points, as a bit mask (bit l set: point l could touch).
    #[inline(always)]
    pub fn near_skin_lanes(&self, x: &[F64s; 3], margin_mm: f64) -> u32 {
        let d = [x[0] - self.center[0], x[1] - self.center[1], x[2] - self.center[2]];
        match self.shape {
            Shape::Sphere => {
                let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let outer = self.half_size_mm + margin_mm;
                let inner = (self.half_size_mm - self.skin_mm - margin_mm).max(0.0);
                r2.le(F64s::splat(outer * outer)).and(r2.ge(F64s::splat(inner * inner))).bits()
            }
            Shape::Cube => {
                let depth = F64s::splat(self.half_size_mm) - d[0].abs().max(d[1].abs()).max(d[2].abs());
                depth.ge(F64s::splat(-margin_mm)).and(depth.le(F64s::splat(self.skin_mm + margin_mm))).bits()
            }
        }
    }

    /// Eq. 7 (one tip) and Eq. 8 (two tips: both must touch, s_i = max over tips). Writes S values
    /// into `sensation` and returns whether the configuration touches; on no touch, zeros.
    pub fn sense(&self, q: &Motor, sensation: &mut [f32]) -> bool {
        self.sense_trig(&Trig::of(q), sensation)
    }

    pub fn sense_trig(&self, t: &Trig, sensation: &mut [f32]) -> bool {
        let tips = self.tips_trig(t);
        self.sense_tips(&tips, sensation)
    }

    pub fn sense_tips(&self, tips: &Tips, sensation: &mut [f32]) -> bool {
        let sensation = &mut sensation[..self.fields()];
        sensation.fill(0.0);
        if !tips.tips().iter().all(|x| self.touches(x)) {
            return false;
        }
        for x in tips.tips() {
            for (s, c) in sensation.iter_mut().zip(&self.fields_in_base) {
                let d = ((x[0] - c[0]).powi(2) + (x[1] - c[1]).powi(2) + (x[2] - c[2]).powi(2)).sqrt();
                let v = (-self.gain * d / self.size_mm).exp() as f32;
                if v > *s {
                    *s = v;
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::layouts::{icosahedron_fields, two_per_face_fields};
    use std::f64::consts::FRAC_PI_2;

    fn body(tips: Fingertips) -> Body {
        let c = Config::default();
        Body::from_parts(c.arm, tips, &c.body)
    }

    fn close(a: [f64; 3], b: [f64; 3]) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-9, "{a:?} != {b:?}");
        }
    }

    #[test]
    fn forward_kinematics_by_hand() {
        let b = body(Fingertips::One);
        // Straight up: 60 + 100 + 90 + 30.
        close(b.tips(&[0.0; 6]).tip_in_base[0], [0.0, 0.0, 280.0]);
        // Shoulder pitched 90°: the arm lies along +x at the shoulder's height.
        close(b.tips(&[0.0, FRAC_PI_2, 0.0, 0.0, 0.0, 0.0]).tip_in_base[0], [220.0, 0.0, 60.0]);
        // ... then turned 90° about z: along +y.
        close(b.tips(&[FRAC_PI_2, FRAC_PI_2, 0.0, 0.0, 0.0, 0.0]).tip_in_base[0], [0.0, 220.0, 60.0]);
        // Elbow 90°: upper arm up, forearm+tool along +x at 160.
        close(b.tips(&[0.0, 0.0, FRAC_PI_2, 0.0, 0.0, 0.0]).tip_in_base[0], [120.0, 0.0, 160.0]);
        // Wrist pitch 90°: only the tool turns.
        close(b.tips(&[0.0, 0.0, 0.0, 0.0, FRAC_PI_2, 0.0]).tip_in_base[0], [30.0, 0.0, 250.0]);
        // q6 spins the tool about its own axis: one tip does not move.
        close(b.tips(&[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]).tip_in_base[0], [0.0, 0.0, 280.0]);
    }

    #[test]
    fn two_fingertips_are_rigid() {
        let b = body(Fingertips::Two { spacing_mm: 50.0 });
        let t = b.tips(&[0.0; 6]);
        close(t.tip_in_base[0], [25.0, 0.0, 280.0]);
        close(t.tip_in_base[1], [-25.0, 0.0, 280.0]);
        let q = [0.3, -1.1, 0.7, 2.0, -0.4, 1.3];
        let t = b.tips(&q);
        let d: f64 = (0..3).map(|k| (t.tip_in_base[0][k] - t.tip_in_base[1][k]).powi(2)).sum::<f64>().sqrt();
        assert!((d - 50.0).abs() < 1e-9);
        // q6 turns the pair about the tool axis: the midpoint stays.
        let t2 = b.tips(&[0.3, -1.1, 0.7, 2.0, -0.4, 0.1]);
        let mid = |t: &Tips| -> [f64; 3] { std::array::from_fn(|k| (t.tip_in_base[0][k] + t.tip_in_base[1][k]) / 2.0) };
        close(mid(&t), mid(&t2));
    }

    #[test]
    fn fast_paths_agree_with_the_chain() {
        let b = body(Fingertips::Two { spacing_mm: 50.0 });
        let (z, half) = b.symmetric_pair_tips_mm().unwrap();
        for q in [[0.3, -1.1, 0.7, 2.0, -0.4, 1.3], [3.0, 0.2, -2.5, -1.0, 1.5, -0.7]] {
            let t = Trig::of(&q);
            let tips = b.tips_trig(&t);
            let m = b.axis_point_in_base(&t, z);
            let e = b.tool_x_axis_in_base(&t);
            close(tips.tip_in_base[0], std::array::from_fn(|k| m[k] + half * e[k]));
            close(tips.tip_in_base[1], std::array::from_fn(|k| m[k] - half * e[k]));
        }
    }

    #[test]
    fn field_layouts() {
        let ico = icosahedron_fields(50.0);
        assert_eq!(ico.len(), 20);
        for p in &ico {
            assert!(((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 50.0).abs() < 1e-9);
        }
        let cube = two_per_face_fields(100.0);
        assert_eq!(cube.len(), 12);
        assert!(cube.contains(&[50.0, 25.0, 0.0]));
        assert!(cube.contains(&[0.0, -50.0, -25.0]));
        assert!(cube.contains(&[-25.0, 0.0, 50.0]));
    }

    #[test]
    fn skin_contact_and_eq7() {
        let b = body(Fingertips::One);
        let c = b.center_mm();
        // 1 mm under the top of the sphere: touches; 4 mm under (skin 3): does not; outside: no.
        assert!(b.touches(&[c[0], c[1], c[2] + 49.0]));
        assert!(!b.touches(&[c[0], c[1], c[2] + 46.0]));
        assert!(!b.touches(&[c[0], c[1], c[2] + 50.5]));
        let tips = Tips { count: 1, tip_in_base: [[c[0], c[1], c[2] + 49.0], [0.0; 3]] };
        let mut s = vec![0f32; 20];
        assert!(b.sense_tips(&tips, &mut s));
        for (si, f) in s.iter().zip(b.fields_in_base()) {
            let d = ((f[0] - c[0]).powi(2) + (f[1] - c[1]).powi(2) + (f[2] - c[2] - 49.0).powi(2)).sqrt();
            assert!((*si as f64 - (-5.0 * d / 100.0).exp()).abs() < 1e-6);
        }
        let away = Tips { count: 1, tip_in_base: [[0.0, 0.0, 0.0], [0.0; 3]] };
        assert!(!b.sense_tips(&away, &mut s));
        assert!(s.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn eq8_both_must_touch_and_max() {
        let b = body(Fingertips::Two { spacing_mm: 50.0 });
        let c = b.center_mm();
        let top = [c[0], c[1], c[2] + 49.0];
        let bottom = [c[0], c[1], c[2] - 49.0];
        let mut s = vec![0f32; 20];
        let both = Tips { count: 2, tip_in_base: [top, bottom] };
        assert!(b.sense_tips(&both, &mut s));
        let mut s1 = vec![0f32; 20];
        let mut s2 = vec![0f32; 20];
        let one = body(Fingertips::One);
        one.sense_tips(&Tips { count: 1, tip_in_base: [top, [0.0; 3]] }, &mut s1);
        one.sense_tips(&Tips { count: 1, tip_in_base: [bottom, [0.0; 3]] }, &mut s2);
        for i in 0..20 {
            assert_eq!(s[i], s1[i].max(s2[i]));
        }
        let half = Tips { count: 2, tip_in_base: [top, [0.0; 3]] };
        assert!(!b.sense_tips(&half, &mut s));
    }

    #[test]
    fn cube_skin() {
        let mut c = Config::default();
        c.body.shape = Shape::Cube;
        let b = Body::from_parts(c.arm, Fingertips::One, &c.body);
        let ctr = b.center_mm();
        assert!(b.touches(&[ctr[0] + 48.0, ctr[1] + 10.0, ctr[2] - 30.0]));
        assert!(!b.touches(&[ctr[0] + 40.0, ctr[1] + 10.0, ctr[2] - 30.0]));
        assert!(!b.touches(&[ctr[0] + 51.0, ctr[1], ctr[2]]));
        // Near an edge: distance to the nearest face counts.
        assert!(b.touches(&[ctr[0] + 45.0, ctr[1] + 49.0, ctr[2]]));
    }
}
