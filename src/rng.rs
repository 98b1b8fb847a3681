//! The random walks' random numbers: xoshiro256++ (Blackman & Vigna) and standard normal draws by
//! the ziggurat method (Marsaglia & Tsang 2000, 256 layers), in two forms that give the same
//! numbers bit for bit: one generator ([`WalkRng`]) and [`LANES`] generators stepped together
//! ([`LaneRngs`]), whose common case (a draw inside a layer's rectangle, ~99%) runs on vector
//! lanes.
//!
//! Why not `rand_xoshiro` + `rand_distr::StandardNormal`: six draws a motor sample were 40% of
//! the exploration's time, and those crates step one generator at a time with no access to its
//! state; the lock-step walks need the state of four generators side by side. Everything else in
//! the crate keeps using `rand`.

use std::sync::OnceLock;

use crate::lanes::{F64s, LANES};

/// Layers of the ziggurat.
const LAYERS: usize = 256;

/// SplitMix64's increment (the golden ratio in 64 bits).
pub const SPLITMIX_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output function (Steele, Lea, Flood 2014): a bijective mix of 64 bits. Every
/// counter-based draw and seed derivation in the crate goes through it.
#[inline]
pub fn splitmix64_mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
/// Where the base layer's tail starts (Marsaglia & Tsang's r for 256 layers, f(x) = e^{-x²/2}).
const TAIL_START: f64 = 3.654_152_885_361_009;
/// The area of each layer, base layer with its tail included.
const LAYER_AREA: f64 = 4.928_673_233_99e-3;

/// f(x) = e^{-x²/2}, the unnormalised density.
#[inline(always)]
fn density(x: f64) -> f64 {
    (-0.5 * x * x).exp()
}

/// The ziggurat's tables: layer i spans |x| < `x[i]` between the heights `f[i]` and `f[i + 1]`;
/// `ratio[i] = x[i + 1] / x[i]` is the part of it that lies under the curve whatever the height.
#[derive(Debug)]
pub struct Ziggurat {
    x: [f64; LAYERS + 1],
    f: [f64; LAYERS + 1],
    ratio: [f64; LAYERS],
}

impl Ziggurat {
    /// The tables, computed once.
    pub fn get() -> &'static Ziggurat {
        static TABLES: OnceLock<Ziggurat> = OnceLock::new();
        TABLES.get_or_init(Ziggurat::compute)
    }

    fn compute() -> Ziggurat {
        let mut x = [0.0; LAYERS + 1];
        // The base layer's width is virtual: its rectangle r·f(r) plus the tail have area v.
        x[0] = LAYER_AREA / density(TAIL_START);
        x[1] = TAIL_START;
        for i in 1..LAYERS - 1 {
            let h = LAYER_AREA / x[i] + density(x[i]);
            x[i + 1] = if h < 1.0 { (-2.0 * h.ln()).sqrt() } else { 0.0 };
        }
        x[LAYERS] = 0.0;
        let f = std::array::from_fn(|i| density(x[i]));
        let ratio = std::array::from_fn(|i| x[i + 1] / x[i]);
        Ziggurat { x, f, ratio }
    }
}

/// A uniform in [-1, 1) from the top 52 bits of `r` (exact: 2·[1, 2) - 3).
#[inline(always)]
fn signed_unit(r: u64) -> f64 {
    2.0 * f64::from_bits((r >> 12) | 0x3FF0_0000_0000_0000) - 3.0
}

/// A uniform in (0, 1] from the top 53 bits of `r`.
#[inline(always)]
fn open_unit(r: u64) -> f64 {
    ((r >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// One xoshiro256++ generator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WalkRng {
    s: [u64; 4],
}

impl WalkRng {
    /// The state from `seed` by SplitMix64 (never all zero).
    pub fn seed_from_u64(seed: u64) -> WalkRng {
        let mut z = seed;
        let s = std::array::from_fn(|_| {
            z = z.wrapping_add(SPLITMIX_GAMMA);
            splitmix64_mix(z)
        });
        WalkRng { s }
    }

    #[inline(always)]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let out = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        out
    }

    /// A uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal draw.
    #[inline(always)]
    pub fn normal(&mut self, z: &Ziggurat) -> f64 {
        let r = self.next_u64();
        let i = (r & 0xFF) as usize;
        let u = signed_unit(r);
        if u.abs() < z.ratio[i] {
            u * z.x[i]
        } else {
            self.normal_rejected(z, r)
        }
    }

    /// The rest of a draw whose first number `r` fell outside its layer's rectangle.
    #[cold]
    #[inline(never)]
    fn normal_rejected(&mut self, z: &Ziggurat, mut r: u64) -> f64 {
        loop {
            let i = (r & 0xFF) as usize;
            let u = signed_unit(r);
            if u.abs() < z.ratio[i] {
                return u * z.x[i];
            }
            if i == 0 {
                // The tail beyond r (Marsaglia 1964).
                loop {
                    let x = -open_unit(self.next_u64()).ln() / TAIL_START;
                    let y = -open_unit(self.next_u64()).ln();
                    if 2.0 * y >= x * x {
                        return if u < 0.0 { -(TAIL_START + x) } else { TAIL_START + x };
                    }
                }
            }
            // The wedge between the rectangle and the layer's edge.
            let x = u * z.x[i];
            if z.f[i] + self.unit() * (z.f[i + 1] - z.f[i]) < density(x) {
                return x;
            }
            r = self.next_u64();
        }
    }
}

/// [`LANES`] xoshiro256++ generators stepped together (lane l: generator l).
#[derive(Debug, Clone)]
pub struct LaneRngs {
    s: [[u64; LANES]; 4],
}

impl LaneRngs {
    pub fn new(lanes: &[WalkRng; LANES]) -> LaneRngs {
        LaneRngs { s: std::array::from_fn(|k| std::array::from_fn(|l| lanes[l].s[k])) }
    }

    /// Generator `l`, as it stands.
    pub fn lane(&self, l: usize) -> WalkRng {
        WalkRng { s: std::array::from_fn(|k| self.s[k][l]) }
    }

    fn set_lane(&mut self, l: usize, g: &WalkRng) {
        for k in 0..4 {
            self.s[k][l] = g.s[k];
        }
    }

    #[inline(always)]
    pub fn next_u64s(&mut self) -> [u64; LANES] {
        let mut out = [0u64; LANES];
        let [s0, s1, s2, s3] = &mut self.s;
        for l in 0..LANES {
            out[l] = s0[l].wrapping_add(s3[l]).rotate_left(23).wrapping_add(s0[l]);
            let t = s1[l] << 17;
            s2[l] ^= s0[l];
            s3[l] ^= s1[l];
            s1[l] ^= s2[l];
            s0[l] ^= s3[l];
            s2[l] ^= t;
            s3[l] = s3[l].rotate_left(45);
        }
        out
    }

    /// One standard normal draw per lane: lane l gets what [`WalkRng::normal`] of generator l
    /// would.
    #[inline(always)]
    pub fn normals(&mut self, z: &Ziggurat) -> F64s {
        let r = self.next_u64s();
        let mut x = F64s::default();
        let mut rejected = 0u32;
        for l in 0..LANES {
            let i = (r[l] & 0xFF) as usize;
            let u = signed_unit(r[l]);
            x.0[l] = u * z.x[i];
            rejected |= ((u.abs() >= z.ratio[i]) as u32) << l;
        }
        if rejected != 0 {
            self.finish_rejected(z, r, rejected, &mut x);
        }
        x
    }

    /// [`LaneRngs::normals`] in AVX2 instructions (one 256-bit register per state word, the
    /// layer tables gathered), the same numbers bit for bit.
    ///
    /// # Safety
    ///
    /// The processor must run AVX2: callers without AVX2 enabled call it in an `unsafe` block
    /// after checking that with [`crate::isa`].
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub fn normals_avx2(&mut self, z: &Ziggurat) -> F64s {
        use std::arch::x86_64::*;
        const _: () = assert!(LANES == 4);
        let p = self.s.as_mut_ptr() as *mut __m256i;
        // SAFETY: `self.s` is four rows of four u64, 32 bytes each: `p.add(k)` for k < 4 is row k,
        // in bounds; the loads are unaligned ones.
        let (s0, s1, s2, s3) = unsafe {
            (
                _mm256_loadu_si256(p),
                _mm256_loadu_si256(p.add(1)),
                _mm256_loadu_si256(p.add(2)),
                _mm256_loadu_si256(p.add(3)),
            )
        };
        let sum = _mm256_add_epi64(s0, s3);
        let r = _mm256_add_epi64(_mm256_or_si256(_mm256_slli_epi64::<23>(sum), _mm256_srli_epi64::<41>(sum)), s0);
        let t = _mm256_slli_epi64::<17>(s1);
        let s2 = _mm256_xor_si256(s2, s0);
        let s3 = _mm256_xor_si256(s3, s1);
        let s1 = _mm256_xor_si256(s1, s2);
        let s0 = _mm256_xor_si256(s0, s3);
        let s2 = _mm256_xor_si256(s2, t);
        let s3 = _mm256_or_si256(_mm256_slli_epi64::<45>(s3), _mm256_srli_epi64::<19>(s3));
        // SAFETY: the same four rows as the loads above, unaligned stores.
        unsafe {
            _mm256_storeu_si256(p, s0);
            _mm256_storeu_si256(p.add(1), s1);
            _mm256_storeu_si256(p.add(2), s2);
            _mm256_storeu_si256(p.add(3), s3);
        }
        let layer = _mm256_and_si256(r, _mm256_set1_epi64x(0xFF));
        let one_two =
            _mm256_castsi256_pd(_mm256_or_si256(_mm256_srli_epi64::<12>(r), _mm256_set1_epi64x(0x3FF0_0000_0000_0000)));
        let u = _mm256_sub_pd(_mm256_mul_pd(_mm256_set1_pd(2.0), one_two), _mm256_set1_pd(3.0));
        // SAFETY: every index is `r & 0xFF` < 256 = LAYERS, and `z.x` has LAYERS + 1 entries,
        // `z.ratio` LAYERS: the gathers read inside both tables.
        let (width, ratio) = unsafe {
            (_mm256_i64gather_pd::<8>(z.x.as_ptr(), layer), _mm256_i64gather_pd::<8>(z.ratio.as_ptr(), layer))
        };
        let abs_u = _mm256_andnot_pd(_mm256_set1_pd(-0.0), u);
        let rejected = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(abs_u, ratio)) as u32;
        let mut x = F64s::default();
        // SAFETY: `x.0` holds four f64, 32 bytes: an unaligned store in bounds.
        unsafe { _mm256_storeu_pd(x.0.as_mut_ptr(), _mm256_mul_pd(u, width)) };
        if rejected != 0 {
            let mut first = [0u64; LANES];
            // SAFETY: `first` holds four u64, 32 bytes: an unaligned store in bounds.
            unsafe { _mm256_storeu_si256(first.as_mut_ptr() as *mut __m256i, r) };
            self.finish_rejected(z, first, rejected, &mut x);
        }
        x
    }

    #[cold]
    #[inline(never)]
    fn finish_rejected(&mut self, z: &Ziggurat, r: [u64; LANES], mut rejected: u32, x: &mut F64s) {
        while rejected != 0 {
            let l = rejected.trailing_zeros() as usize;
            rejected &= rejected - 1;
            let mut g = self.lane(l);
            x.0[l] = g.normal_rejected(z, r[l]);
            self.set_lane(l, &g);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Φ(x) by Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7).
    fn normal_cdf(x: f64) -> f64 {
        let t = 1.0 / (1.0 + 0.327_591_1 * x.abs() / std::f64::consts::SQRT_2);
        let poly =
            t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
        let erf = 1.0 - poly * (-(x * x) / 2.0).exp();
        if x >= 0.0 {
            0.5 * (1.0 + erf)
        } else {
            0.5 * (1.0 - erf)
        }
    }

    #[test]
    fn tables_are_a_ziggurat() {
        let z = Ziggurat::get();
        // Widths fall from the base to 0 at the top; every layer has the same area.
        assert!(z.x[0] > z.x[1] && z.x[1] == TAIL_START && z.x[LAYERS] == 0.0);
        for i in 1..LAYERS {
            assert!(z.x[i + 1] < z.x[i], "layer {i}");
            let area = z.x[i] * (z.f[i + 1] - z.f[i]);
            assert!((area - LAYER_AREA).abs() < 1e-9 * LAYER_AREA.max(1.0), "layer {i}: {area}");
        }
    }

    #[test]
    fn xoshiro_reference_output() {
        // xoshiro256++ from the state (1, 2, 3, 4): the reference implementation's first outputs.
        let mut g = WalkRng { s: [1, 2, 3, 4] };
        let got: Vec<u64> = (0..3).map(|_| g.next_u64()).collect();
        assert_eq!(got, [41_943_041, 58_720_359, 3_588_806_011_781_223]);
    }

    #[test]
    fn draws_are_standard_normal() {
        let z = Ziggurat::get();
        let mut g = WalkRng::seed_from_u64(42);
        let n = 1_000_000;
        let mut v: Vec<f64> = (0..n).map(|_| g.normal(z)).collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let kurt = v.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n as f64 / (var * var);
        assert!(mean.abs() < 0.005, "mean {mean}");
        assert!((var - 1.0).abs() < 0.006, "variance {var}");
        assert!((kurt - 3.0).abs() < 0.03, "kurtosis {kurt}");
        // Tails beyond the base layer (drawn by the tail algorithm): P(|x| > r) = 2.58e-4.
        let tail = v.iter().filter(|x| x.abs() > TAIL_START).count() as f64 / n as f64;
        assert!((tail - 2.0 * (1.0 - normal_cdf(TAIL_START))).abs() < 6e-5, "tail {tail}");
        // Kolmogorov–Smirnov distance to Φ: 1.63/√n is the 1% critical value.
        v.sort_by(f64::total_cmp);
        let ks = v
            .iter()
            .enumerate()
            .map(|(k, x)| {
                let c = normal_cdf(*x);
                (c - k as f64 / n as f64).abs().max(((k + 1) as f64 / n as f64 - c).abs())
            })
            .fold(0.0, f64::max);
        assert!(ks < 1.63 / (n as f64).sqrt(), "KS {ks}");
    }

    #[test]
    fn lanes_draw_what_each_generator_draws_alone() {
        let z = Ziggurat::get();
        let singles: [WalkRng; LANES] = std::array::from_fn(|l| WalkRng::seed_from_u64(100 + l as u64));
        let mut lanes = LaneRngs::new(&singles);
        let mut alone = singles.clone();
        let mut tails = 0;
        for _ in 0..200_000 {
            let x = lanes.normals(z);
            for l in 0..LANES {
                let y = alone[l].normal(z);
                assert_eq!(x.0[l].to_bits(), y.to_bits());
                tails += (y.abs() >= TAIL_START) as usize;
            }
        }
        for l in 0..LANES {
            assert_eq!(lanes.lane(l), alone[l]);
        }
        assert!(tails > 50, "the tail was drawn {tails} times");
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_lanes_draw_what_each_generator_draws_alone() {
        if !crate::isa::available().contains(&crate::isa::Isa::Avx2) {
            eprintln!("no AVX2 here: nothing to compare");
            return;
        }
        let z = Ziggurat::get();
        let singles: [WalkRng; LANES] = std::array::from_fn(|l| WalkRng::seed_from_u64(7 * l as u64 + 3));
        let mut lanes = LaneRngs::new(&singles);
        let mut alone = singles.clone();
        for _ in 0..200_000 {
            // SAFETY: AVX2 is present (`isa::available` lists it, checked above).
            let x = unsafe { lanes.normals_avx2(z) };
            for l in 0..LANES {
                assert_eq!(x.0[l].to_bits(), alone[l].normal(z).to_bits());
            }
        }
        for l in 0..LANES {
            assert_eq!(lanes.lane(l), alone[l]);
        }
    }
}
