//! How the agent perceives a sensation (a compressive power of each value) and the distance
//! between two sensations: every agent-side comparison of sensations goes through these.

/// The agent's perception of a sensation: each value s becomes s^γ (γ = `map.sensation_exponent`,
/// in (0, 1]; 1 leaves the sensation as it is). Zero stays zero, so "no touch" is still the zero
/// vector, and the order of values within a field is kept. Every agent-side distance between
/// sensations (targets, δ, S^(i), the planner's goal test) is taken between perceived sensations.
///
/// Why: with two fingertips a field feels the nearer tip (Eq. 8), so most fields feel a tip far
/// away, with values of a few hundredths. Between raw values those fields hardly count, and the
/// farther tip's position is under-resolved: on the two-tip cube sensations within δ/2 of one
/// target came from tip pairs up to 85 mm apart (one tip mirrored across the cube), a set that
/// joins two far regions and short-cuts rho~. A compressive exponent (Stevens' power law) gives
/// weak fields their share: with γ = 0.2 the sets' spread is 7–16 mm (max ~60) instead of up to
/// 85, and rho~ itself ranks neighbours at T 0.991 instead of 0.983.
pub fn perceive(sensation: &mut [f32], exponent: f64) {
    if exponent == 1.0 {
        return;
    }
    let g = exponent as f32;
    for v in sensation {
        *v = if *v > 0.0 { v.powf(g) } else { 0.0 };
    }
}

/// The inverse of [`perceive`]: the sensation a perceived one came from.
pub fn unperceive(perceived: &mut [f32], exponent: f64) {
    if exponent == 1.0 {
        return;
    }
    let g = (1.0 / exponent) as f32;
    for v in perceived {
        *v = if *v > 0.0 { v.powf(g) } else { 0.0 };
    }
}

/// Squared Euclidean distance between two sensations.
#[inline]
pub fn sensation_distance2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perception_keeps_zero_and_order_and_inverts() {
        let raw = [0.0f32, 1e-4, 0.01, 0.3, 1.0];
        let mut p = raw;
        perceive(&mut p, 1.0);
        assert_eq!(p, raw);
        perceive(&mut p, 0.2);
        assert_eq!(p[0], 0.0);
        assert!(p.windows(2).all(|w| w[0] < w[1]) && p[4] == 1.0);
        assert!((p[2] - 0.01f32.powf(0.2)).abs() < 1e-6);
        unperceive(&mut p, 0.2);
        for (a, b) in p.iter().zip(raw) {
            assert!((a - b).abs() <= 1e-5 * b.max(1e-3), "{a} {b}");
        }
    }
}
