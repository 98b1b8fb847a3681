//! The motor space, the vocabulary both sides share: a posture of the six joints, the wrap of
//! the angles (Eq. 9) and the motor distance every agent-side computation uses.
//!
//! Motor distance: the chordal distance of the joint angles on the torus, i.e. the Euclidean
//! distance between the points (cos q_p, sin q_p)_p of R^12: `d² = Σ_p 2 − 2 cos(q_p − q'_p)`.
//! It respects the wrap of Eq. 9 (−π+ε and π−ε are close), equals the plain angle distance to
//! second order for small differences, and, being Euclidean in R^12, allows k-d trees.
//!
//! Nothing here knows the arm's geometry: a posture is a list of angles, not a pose.

use std::f64::consts::PI;

/// Joints of the arm (the motor space's dimension).
pub const JOINTS: usize = 6;

/// A motor configuration q1..q6, rad, each in [-π, π) (what a command carries).
pub type Motor = [f64; JOINTS];

/// A motor configuration stored at single precision (what maps and the wire keep), rad.
pub type Posture = [f32; JOINTS];

/// Coordinates of a motor configuration in the chordal space R^12.
pub const CHORDAL: usize = 2 * JOINTS;

/// `mod(x + π, 2π) - π` for x no more than 2π outside [-π, π) (exact for any finite x).
#[inline(always)]
pub fn wrap_angle(x: f64) -> f64 {
    let mut y = x;
    if y >= PI {
        y -= 2.0 * PI;
    } else if y < -PI {
        y += 2.0 * PI;
    }
    if (-PI..PI).contains(&y) {
        y
    } else {
        (x + PI).rem_euclid(2.0 * PI) - PI
    }
}

/// The point (cos q1, sin q1, ..., cos q6, sin q6) of the chordal space.
#[inline]
pub fn chordal(q: &Posture) -> [f32; CHORDAL] {
    let mut out = [0f32; CHORDAL];
    for p in 0..JOINTS {
        let (s, c) = q[p].sin_cos();
        out[2 * p] = c;
        out[2 * p + 1] = s;
    }
    out
}

/// The wrap-aware motor distance between two configurations (chordal, see the module doc).
#[inline]
pub fn motor_distance(a: &Posture, b: &Posture) -> f32 {
    let mut d2 = 0f32;
    for p in 0..JOINTS {
        d2 += 2.0 - 2.0 * (a[p] - b[p]).cos();
    }
    d2.max(0.0).sqrt()
}

/// Squared Euclidean distance of two chordal points.
#[inline]
pub fn chordal_distance2(a: &[f32; CHORDAL], b: &[f32; CHORDAL]) -> f32 {
    let mut d2 = 0f32;
    for k in 0..CHORDAL {
        let d = a[k] - b[k];
        d2 += d * d;
    }
    d2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrapping_follows_eq9() {
        for x in [-3.5, -PI, -1.0, 0.0, 3.0, PI, 3.3, 9.0, -9.0, 1e6, -1e6] {
            let expected = (x + PI).rem_euclid(2.0 * PI) - PI;
            assert!((wrap_angle(x) - expected).abs() < 1e-9, "{x}: {} against {expected}", wrap_angle(x));
            assert!((-PI..PI).contains(&wrap_angle(x)), "{x}");
        }
    }

    #[test]
    fn the_motor_distance_wraps_and_equals_the_chordal_one() {
        let a: Posture = [3.1, -3.1, 0.0, 1.0, -2.0, 0.5];
        let b: Posture = [-3.1, 3.1, 0.1, 1.0, -2.0, 0.5];
        // Across the wrap the first two joints are 2π − 6.2 ≈ 0.083 rad apart, not 6.2.
        let d = motor_distance(&a, &b);
        assert!(d < 0.2, "{d}");
        let dc = chordal_distance2(&chordal(&a), &chordal(&b)).sqrt();
        assert!((d - dc).abs() < 1e-5, "{d} against {dc}");
        assert_eq!(motor_distance(&a, &a), 0.0);
    }
}
