//! [`ProjectedTargets`]: the exact "which target lies within δ/2" lookup once all N targets are
//! chosen. The targets' principal axes are a contraction, so a window on the first axis and a
//! bound on the first four prune all but a few targets before the full distance is taken.

/// Axes of the projection of [`ProjectedTargets`].
const PROJECTED_AXES: usize = 4;

/// Targets per block of [`ProjectedTargets`]: one AVX2 register of each projected axis.
const PROJECTED_BLOCK: usize = 8;

/// The targets projected on their first principal axes, sorted along the first: a query within
/// radius r only looks at targets within r on every axis of the projection (an orthonormal
/// projection never lengthens a distance), then takes the full distance of those. The window
/// on the first axis holds ~80 of the reference sphere's 1000 targets and the bound on four
/// axes keeps ~1.4 of them, so the window is tested a block of [`PROJECTED_BLOCK`] targets at a
/// time without a branch per target.
#[derive(Debug, Clone)]
pub(super) struct ProjectedTargets {
    fields: usize,
    mean: Vec<f32>,
    /// `fields` rows of PROJECTED_AXES values: field f's weight on each axis (orthonormal axes).
    weights: Vec<[f32; PROJECTED_AXES]>,
    /// Target ids sorted by their first coordinate.
    order: Vec<u32>,
    /// The sorted targets' coordinates, a block of PROJECTED_BLOCK per axis; the last block is
    /// padded with +∞ (never within any radius).
    blocks: Vec<[[f32; PROJECTED_BLOCK]; PROJECTED_AXES]>,
    /// Buckets of the first coordinate ([`ProjectedTargets::bucket`]): `bucket_start[b]` is the
    /// first target (in `order`) whose bucket is at least b, so no target before it lies at or
    /// past a key in bucket b.
    bucket_origin: f32,
    bucket_scale: f32,
    bucket_start: Vec<u32>,
}

/// Buckets of [`ProjectedTargets`] per target: ~0.25 targets of a bucket precede a key in it.
const BUCKETS_PER_TARGET: usize = 4;

impl ProjectedTargets {
    pub(super) fn new(targets: &[f32], fields: usize) -> ProjectedTargets {
        let n = targets.len() / fields;
        let mut mean = vec![0f64; fields];
        for t in targets.chunks_exact(fields) {
            for (m, &v) in mean.iter_mut().zip(t) {
                *m += v as f64 / n as f64;
            }
        }
        let mut cov = nalgebra::DMatrix::<f64>::zeros(fields, fields);
        for t in targets.chunks_exact(fields) {
            for a in 0..fields {
                for b in 0..fields {
                    cov[(a, b)] += (t[a] as f64 - mean[a]) * (t[b] as f64 - mean[b]);
                }
            }
        }
        let eig = nalgebra::SymmetricEigen::new(cov);
        let mut by_value: Vec<usize> = (0..fields).collect();
        by_value.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let mut weights = vec![[0f32; PROJECTED_AXES]; fields];
        for (k, &e) in by_value.iter().take(PROJECTED_AXES).enumerate() {
            for (f, w) in weights.iter_mut().enumerate() {
                w[k] = eig.eigenvectors[(f, e)] as f32;
            }
        }
        let mean: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
        let mut p = ProjectedTargets {
            fields,
            mean,
            weights,
            order: Vec::new(),
            blocks: Vec::new(),
            bucket_origin: 0.0,
            bucket_scale: 0.0,
            bucket_start: Vec::new(),
        };
        let projected: Vec<[f32; PROJECTED_AXES]> = targets.chunks_exact(fields).map(|t| p.project(t)).collect();
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.sort_by(|&a, &b| projected[a as usize][0].total_cmp(&projected[b as usize][0]).then(a.cmp(&b)));
        p.blocks = vec![[[f32::INFINITY; PROJECTED_BLOCK]; PROJECTED_AXES]; n.div_ceil(PROJECTED_BLOCK)];
        for (k, &id) in order.iter().enumerate() {
            for a in 0..PROJECTED_AXES {
                p.blocks[k / PROJECTED_BLOCK][a][k % PROJECTED_BLOCK] = projected[id as usize][a];
            }
        }
        p.order = order;
        let buckets = (n * BUCKETS_PER_TARGET).max(1);
        if n > 0 {
            let span = p.first(n - 1) - p.first(0);
            p.bucket_origin = p.first(0);
            p.bucket_scale = if span > 0.0 { buckets as f32 / span } else { 0.0 };
        }
        p.bucket_start = vec![0; buckets];
        let mut k = 0;
        for b in 0..buckets {
            while k < n && p.bucket(p.first(k)) < b {
                k += 1;
            }
            p.bucket_start[b] = k as u32;
        }
        p
    }

    /// The bucket of a first coordinate: monotone in `x` (a subtraction, a product by a
    /// positive scale and a saturating conversion all are), which is all the window needs.
    #[inline(always)]
    fn bucket(&self, x: f32) -> usize {
        (((x - self.bucket_origin) * self.bucket_scale) as usize).min(self.bucket_start.len() - 1)
    }

    /// The sorted first coordinate of target k (in `order`).
    fn first(&self, k: usize) -> f32 {
        self.blocks[k / PROJECTED_BLOCK][0][k % PROJECTED_BLOCK]
    }

    /// A start of the window for `key`: no target (in `order`) before it has a first coordinate
    /// at or past `key`, and on average a quarter of a target between it and the first that
    /// has. One lookup in the buckets (a binary search over the 1000 targets was a chain of ten
    /// dependent loads, a quarter of the membership lookup's time).
    #[inline(always)]
    fn window_start(&self, key: f32) -> usize {
        self.bucket_start[self.bucket(key)] as usize
    }

    /// Coordinates on the axes. Rounding may differ with the order of the sums (and between
    /// instruction sets); `within`'s window has a slack far above it.
    #[inline(always)]
    fn project(&self, s: &[f32]) -> [f32; PROJECTED_AXES] {
        // Four partial sums over the fields in turn (one chain of 20 multiply-adds waited on
        // each one's latency).
        let mut c = [[0f32; PROJECTED_AXES]; 4];
        let s = &s[..self.fields];
        let (w4, v4, m4) = (self.weights.chunks_exact(4), s.chunks_exact(4), self.mean.chunks_exact(4));
        let (w_rest, v_rest, m_rest) = (w4.remainder(), v4.remainder(), m4.remainder());
        for ((w, v), m) in w4.zip(v4).zip(m4) {
            for j in 0..4 {
                let d = v[j] - m[j];
                for a in 0..PROJECTED_AXES {
                    c[j][a] += w[j][a] * d;
                }
            }
        }
        for ((w, v), m) in w_rest.iter().zip(v_rest).zip(m_rest) {
            let d = v - m;
            for a in 0..PROJECTED_AXES {
                c[0][a] += w[a] * d;
            }
        }
        std::array::from_fn(|a| (c[0][a] + c[1][a]) + (c[2][a] + c[3][a]))
    }

    /// The nearest target within `radius` of `s` (id, squared distance), if any, ties to the
    /// lowest id. The squared distance is summed in order as kiddo sums it, so decisions match
    /// the k-d tree's.
    pub(super) fn within(&self, s: &[f32], targets: &[f32], radius: f64) -> Option<(usize, f32)> {
        #[cfg(target_arch = "x86_64")]
        if crate::isa::isa() != crate::isa::Isa::Portable {
            // SAFETY: isa() reports AVX2 (with FMA) or more only when the CPU has them.
            return unsafe { self.within_avx2(s, targets, radius) };
        }
        self.within_body(s, targets, radius)
    }

    /// As `within_body`, with the window's blocks tested in one register per axis. Safe to call
    /// where AVX2 and FMA are enabled; elsewhere only after checking the processor has them.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn within_avx2(&self, s: &[f32], targets: &[f32], radius: f64) -> Option<(usize, f32)> {
        use std::arch::x86_64::*;
        let p = self.project(s);
        let r = (radius * (1.0 + 1e-3) + 1e-6) as f32;
        let r2 = _mm256_set1_ps(r * r);
        let lo = self.window_start(p[0] - r);
        let pv: [__m256; PROJECTED_AXES] = std::array::from_fn(|a| _mm256_set1_ps(p[a]));
        let mut best: Option<(usize, f32)> = None;
        for b in lo / PROJECTED_BLOCK..self.blocks.len() {
            let block = &self.blocks[b];
            if block[0][0] > p[0] + r {
                break;
            }
            let mut partial = _mm256_setzero_ps();
            for a in 0..PROJECTED_AXES {
                // SAFETY: a block row is PROJECTED_BLOCK = 8 f32s; unaligned load.
                let d = _mm256_sub_ps(unsafe { _mm256_loadu_ps(block[a].as_ptr()) }, pv[a]);
                partial = _mm256_fmadd_ps(d, d, partial);
            }
            let mut near = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(partial, r2)) as u32;
            while near != 0 {
                let k = b * PROJECTED_BLOCK + near.trailing_zeros() as usize;
                near &= near - 1;
                let id = self.order[k] as usize;
                let t = &targets[id * self.fields..(id + 1) * self.fields];
                let d2 = crate::map::sensation_distance2(t, s);
                if best.is_none_or(|(bid, bd)| d2 < bd || (d2 == bd && id < bid)) {
                    best = Some((id, d2));
                }
            }
        }
        best.filter(|&(_, d2)| (d2 as f64).sqrt() <= radius)
    }

    #[inline(always)]
    fn within_body(&self, s: &[f32], targets: &[f32], radius: f64) -> Option<(usize, f32)> {
        let p = self.project(s);
        // Slack for rounding in the projection (it can only make the window wider).
        let r = (radius * (1.0 + 1e-3) + 1e-6) as f32;
        let r2 = r * r;
        let lo = self.window_start(p[0] - r);
        let mut best: Option<(usize, f32)> = None;
        // Whole blocks from the one holding `lo`: a target before `lo` or past p[0] + r fails
        // the bound on the first axis anyway, or at worst (rounding) gets its full distance.
        for b in lo / PROJECTED_BLOCK..self.blocks.len() {
            let block = &self.blocks[b];
            if block[0][0] > p[0] + r {
                break;
            }
            let mut partial = [0f32; PROJECTED_BLOCK];
            for a in 0..PROJECTED_AXES {
                for l in 0..PROJECTED_BLOCK {
                    let d = block[a][l] - p[a];
                    partial[l] += d * d;
                }
            }
            let mut near = 0u32;
            for (l, &v) in partial.iter().enumerate() {
                near |= u32::from(v <= r2) << l;
            }
            while near != 0 {
                let k = b * PROJECTED_BLOCK + near.trailing_zeros() as usize;
                near &= near - 1;
                let id = self.order[k] as usize;
                let t = &targets[id * self.fields..(id + 1) * self.fields];
                let d2 = crate::map::sensation_distance2(t, s);
                if best.is_none_or(|(bid, bd)| d2 < bd || (d2 == bd && id < bid)) {
                    best = Some((id, d2));
                }
            }
        }
        best.filter(|&(_, d2)| (d2 as f64).sqrt() <= radius)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::online::testing::{contacts, scenario};
    use crate::map::online::OnlineMapper;
    use crate::map::sensation_distance2;

    /// The projected lookup finds exactly the target a scan of all targets finds within the
    /// radius (δ/2 for membership, and wider radii that hold several targets).
    #[test]
    fn projected_lookup_equals_a_scan_of_every_target() {
        for sets in [
            vec!["explore.walks=4", "explore.steps=50000", "map.targets=150", "map.calibration_contacts=600"],
            vec![
                "explore.walks=8",
                "explore.steps=100000",
                "end_effector.fingertips=2",
                "map.targets=30",
                "map.calibration_contacts=100",
            ],
        ] {
            let config = scenario(&sets);
            let c = contacts(&config);
            let mut m = OnlineMapper::new(&config).unwrap();
            m.ingest_contacts(&c, 500).unwrap();
            let projected = m.projected.clone().expect("all targets chosen");
            let delta = m.delta().unwrap();
            let mut members = 0;
            for radius in [delta / 2.0, delta, 3.0 * delta] {
                for k in 0..c.len() {
                    let s = c.sensation_of(k);
                    let scan = (0..m.len())
                        .map(|t| (t, sensation_distance2(&m.targets[t * m.fields..(t + 1) * m.fields], s)))
                        .filter(|&(_, d2)| (d2 as f64).sqrt() <= radius)
                        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
                    assert_eq!(projected.within(s, &m.targets, radius), scan, "{sets:?} contact {k} radius {radius}");
                    assert_eq!(
                        projected.within_body(s, &m.targets, radius),
                        scan,
                        "portable: {sets:?} contact {k} radius {radius}"
                    );
                    members += usize::from(radius == delta / 2.0 && scan.is_some());
                }
            }
            assert!(members > c.len() / 10, "{sets:?}: {members} of {} within δ/2", c.len());
        }
    }

    /// Asserts that for every key the window starts at or before the first target (in `order`)
    /// whose first coordinate reaches it; returns how many targets it starts early in all.
    fn assert_window_starts_in_time(p: &ProjectedTargets, keys: &[f32]) -> usize {
        let firsts: Vec<f32> = (0..p.order.len()).map(|k| p.first(k)).collect();
        let mut before = 0;
        for &key in keys {
            let first_reaching = firsts.partition_point(|&f| f < key);
            let start = p.window_start(key);
            assert!(
                start <= first_reaching,
                "{} targets, key {key}: start {start} past {first_reaching}",
                firsts.len()
            );
            before += first_reaching - start;
        }
        before
    }

    /// The window starts at or before the first target whose first coordinate reaches the key
    /// (for keys at, between, before and past the targets'), and on average less than one target
    /// before it.
    #[test]
    fn window_starts_at_or_just_before_the_first_target_reaching_the_key() {
        let config =
            scenario(&["explore.walks=4", "explore.steps=50000", "map.targets=150", "map.calibration_contacts=600"]);
        let c = contacts(&config);
        let mut m = OnlineMapper::new(&config).unwrap();
        m.ingest_contacts(&c, 500).unwrap();
        let p = m.projected.clone().expect("all targets chosen");
        let n = p.order.len();
        let firsts: Vec<f32> = (0..n).map(|k| p.first(k)).collect();
        assert!(firsts.windows(2).all(|w| w[0] <= w[1]));
        let (lo, hi) = (firsts[0], firsts[n - 1]);
        let mut keys: Vec<f32> = firsts.iter().flat_map(|&f| [f, f.next_down(), f.next_up()]).collect();
        keys.extend((0..=1000).map(|k| lo - 1.0 + (hi - lo + 2.0) * k as f32 / 1000.0));
        keys.extend([f32::NEG_INFINITY, f32::INFINITY]);
        let before = assert_window_starts_in_time(&p, &keys);
        assert!((before as f64) < keys.len() as f64, "{before} targets before the window over {} keys", keys.len());
    }

    /// The window's start for degenerate targets (one, all alike, two values) and keys (NaN,
    /// infinities, the targets' neighbouring floats) is never past the first target reaching
    /// the key.
    #[test]
    fn window_start_with_degenerate_targets_and_keys() {
        let fields = 3;
        let one = vec![0.25f32; fields];
        let alike: Vec<f32> = (0..50 * fields).map(|_| 0.5).collect();
        let two: Vec<f32> = (0..40 * fields).map(|k| if (k / fields) % 2 == 0 { 0.1 } else { 0.9 }).collect();
        for targets in [one, alike, two] {
            let p = ProjectedTargets::new(&targets, fields);
            let firsts: Vec<f32> = (0..p.order.len()).map(|k| p.first(k)).collect();
            let mut keys = vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 0.0, -0.0, f32::MAX, f32::MIN];
            keys.extend(firsts.iter().flat_map(|&f| [f, f.next_down(), f.next_up()]));
            assert_window_starts_in_time(&p, &keys);
        }
    }

    /// The lookup equals a scan for sensations whose length is not a multiple of the
    /// projection's four partial sums (7 fields: the remainder's fields count too).
    #[test]
    fn projected_lookup_equals_a_scan_with_seven_fields() {
        let mut rng = crate::rng::WalkRng::seed_from_u64(5);
        let fields = 7;
        let targets: Vec<f32> = (0..300 * fields).map(|_| rng.unit() as f32).collect();
        let p = ProjectedTargets::new(&targets, fields);
        for _ in 0..2000 {
            let s: Vec<f32> = (0..fields).map(|_| rng.unit() as f32).collect();
            let naive: Vec<f32> =
                (0..PROJECTED_AXES).map(|a| (0..fields).map(|f| p.weights[f][a] * (s[f] - p.mean[f])).sum()).collect();
            for (a, (&got, want)) in p.project(&s).iter().zip(naive).enumerate() {
                assert!((got - want).abs() < 1e-5, "axis {a}: {got} against {want}");
            }
            for radius in [0.1, 0.3, 0.6] {
                let scan = (0..300)
                    .map(|t| (t, sensation_distance2(&targets[t * fields..(t + 1) * fields], &s)))
                    .filter(|&(_, d2)| (d2 as f64).sqrt() <= radius)
                    .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
                assert_eq!(p.within(&s, &targets, radius), scan);
                assert_eq!(p.within_body(&s, &targets, radius), scan);
            }
        }
    }
}
