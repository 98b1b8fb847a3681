//! The tactile body and its skin (docs/design.md#the-reference-agent, Eq. 7 and 8): where the fingertips are ([`Tips`],
//! through the arm's kinematics, [`super::arm`]), whether they touch, and what the receptive
//! fields sense.
//!
//! This is the only module that knows where a fingertip is. The agent side (explore, map, plan)
//! receives sensations from it and never a position; positions leave it only as *truth*, for
//! evaluation and pictures.

use crate::config::{ArmGeometry, BodySpec, Config, Fingertips, Shape, WorldSpec};
use crate::lanes::F64s;
use crate::motor::Motor;

use super::arm::{axis_point, point_in_base, tool_x_axis};
pub use super::arm::{Scalar, Trig, TrigLanes};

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
    /// Fields whose sensation stays 0 (`body.dead_fields`).
    dead_fields: Vec<usize>,
}

impl Body {
    /// The body at the start of the run.
    pub fn new(config: &Config) -> Body {
        Body::from_parts(config.arm, config.fingertips, &config.body)
    }

    /// The body a world describes (one of a scenario's scheduled changes, or one made at run time).
    pub fn of_world(world: &WorldSpec) -> Body {
        Body::from_parts(world.arm, world.fingertips, &world.body)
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
            dead_fields: spec.dead_fields.clone(),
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
        point_in_base(&self.arm, t, p)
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

    /// [`Body::axis_point_in_base`] of [`LANES`](crate::lanes::LANES) configurations (the same code: each lane equals
    /// the one-configuration result bit for bit).
    #[inline(always)]
    pub fn axis_point_in_base_lanes(&self, t: &TrigLanes, z_mm: f64) -> [F64s; 3] {
        axis_point(&self.arm, &t.cos, &t.sin, z_mm)
    }

    /// [`Body::tool_x_axis_in_base`] of [`LANES`](crate::lanes::LANES) configurations.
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

    /// [`Body::near_skin`] of [`LANES`](crate::lanes::LANES) points, as a bit mask (bit l set: point l could touch).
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
        for &i in &self.dead_fields {
            sensation[i] = 0.0;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::layouts::{icosahedron_fields, two_per_face_fields};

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
        // Eq. 8 by hand: each field senses the nearer tip, exp(-gain · d / size) (gain 5, size 100).
        let eq7 = |x: [f64; 3], f: &[f64; 3]| {
            (-5.0 * ((f[0] - x[0]).powi(2) + (f[1] - x[1]).powi(2) + (f[2] - x[2]).powi(2)).sqrt() / 100.0).exp()
        };
        for (si, f) in s.iter().zip(b.fields_in_base()) {
            let expected = eq7(top, f).max(eq7(bottom, f));
            assert!((*si as f64 - expected).abs() < 1e-6, "{si} != {expected}");
        }
        // The icosahedron's fields lie around the centre: the top tip is the nearer one for the
        // upper fields, the bottom tip for the lower ones, and no field senses less than either.
        for (si, f) in s.iter().zip(b.fields_in_base()) {
            let nearer = if f[2] > c[2] { top } else { bottom };
            assert!((*si as f64 - eq7(nearer, f)).abs() < 1e-6);
        }
        let half = Tips { count: 2, tip_in_base: [top, [0.0; 3]] };
        assert!(!b.sense_tips(&half, &mut s));
    }

    #[test]
    fn dead_fields_sense_nothing() {
        let mut c = Config::default();
        let alive = Body::new(&c);
        c.body.dead_fields = vec![3, 7];
        let b = Body::new(&c);
        let ctr = b.center_mm();
        let tips = Tips { count: 1, tip_in_base: [[ctr[0], ctr[1], ctr[2] + 49.0], [0.0; 3]] };
        let (mut s, mut t) = (vec![0f32; 20], vec![0f32; 20]);
        assert!(b.sense_tips(&tips, &mut s) && alive.sense_tips(&tips, &mut t));
        for i in 0..20 {
            if i == 3 || i == 7 {
                assert_eq!(s[i], 0.0);
                assert!(t[i] > 0.0);
            } else {
                assert_eq!(s[i], t[i]);
            }
        }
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
