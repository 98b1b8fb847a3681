//! Fixed-width lanes of `f64` for lock-step computation: [`F64s`] holds one value per lane and
//! its operators act lane by lane, written as plain loops over a small array so that the
//! compiler emits vector instructions (four `f64` per AVX2 instruction) where the caller is
//! compiled for them, and scalar code otherwise. Every lane rounds exactly as the scalar
//! expression would (no fused multiply-adds: Rust never contracts `a * b + c`).
//!
//! The exploration runs [`LANES`] random walks side by side with it (`explore`), and the body's
//! kinematics has lane versions (`body::TrigLanes`).

use std::ops::{Add, Mul, Neg, Sub};

/// Values per [`F64s`].
pub const LANES: usize = 4;

/// One `f64` per lane.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C, align(32))]
pub struct F64s(pub [f64; LANES]);

/// One flag per lane.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Mask(pub [bool; LANES]);

impl F64s {
    #[inline(always)]
    pub fn splat(v: f64) -> F64s {
        F64s([v; LANES])
    }

    #[inline(always)]
    fn map2(self, o: F64s, f: impl Fn(f64, f64) -> f64) -> F64s {
        let mut out = [0.0; LANES];
        for l in 0..LANES {
            out[l] = f(self.0[l], o.0[l]);
        }
        F64s(out)
    }

    #[inline(always)]
    fn test(self, o: F64s, f: impl Fn(f64, f64) -> bool) -> Mask {
        let mut out = [false; LANES];
        for l in 0..LANES {
            out[l] = f(self.0[l], o.0[l]);
        }
        Mask(out)
    }

    #[inline(always)]
    pub fn abs(self) -> F64s {
        self.map2(self, |a, _| a.abs())
    }

    /// `f64::max` lane by lane.
    #[inline(always)]
    pub fn max(self, o: F64s) -> F64s {
        self.map2(o, f64::max)
    }

    /// `f64::min` lane by lane.
    #[inline(always)]
    pub fn min(self, o: F64s) -> F64s {
        self.map2(o, f64::min)
    }

    #[inline(always)]
    pub fn ge(self, o: F64s) -> Mask {
        self.test(o, |a, b| a >= b)
    }

    #[inline(always)]
    pub fn gt(self, o: F64s) -> Mask {
        self.test(o, |a, b| a > b)
    }

    #[inline(always)]
    pub fn le(self, o: F64s) -> Mask {
        self.test(o, |a, b| a <= b)
    }

    #[inline(always)]
    pub fn lt(self, o: F64s) -> Mask {
        self.test(o, |a, b| a < b)
    }
}

impl Mask {
    /// Lane l: `a` where set, else `b`.
    #[inline(always)]
    pub fn select(self, a: F64s, b: F64s) -> F64s {
        let mut out = [0.0; LANES];
        for l in 0..LANES {
            out[l] = if self.0[l] { a.0[l] } else { b.0[l] };
        }
        F64s(out)
    }

    #[inline(always)]
    pub fn and(self, o: Mask) -> Mask {
        let mut out = [false; LANES];
        for l in 0..LANES {
            out[l] = self.0[l] & o.0[l];
        }
        Mask(out)
    }

    /// Bit l set where lane l is.
    #[inline(always)]
    pub fn bits(self) -> u32 {
        let mut b = 0u32;
        for l in 0..LANES {
            b |= (self.0[l] as u32) << l;
        }
        b
    }
}

impl Add for F64s {
    type Output = F64s;
    #[inline(always)]
    fn add(self, o: F64s) -> F64s {
        self.map2(o, |a, b| a + b)
    }
}

impl Sub for F64s {
    type Output = F64s;
    #[inline(always)]
    fn sub(self, o: F64s) -> F64s {
        self.map2(o, |a, b| a - b)
    }
}

impl Mul for F64s {
    type Output = F64s;
    #[inline(always)]
    fn mul(self, o: F64s) -> F64s {
        self.map2(o, |a, b| a * b)
    }
}

impl Mul<f64> for F64s {
    type Output = F64s;
    #[inline(always)]
    fn mul(self, o: f64) -> F64s {
        self.map2(F64s::splat(o), |a, b| a * b)
    }
}

impl Add<f64> for F64s {
    type Output = F64s;
    #[inline(always)]
    fn add(self, o: f64) -> F64s {
        self.map2(F64s::splat(o), |a, b| a + b)
    }
}

impl Sub<f64> for F64s {
    type Output = F64s;
    #[inline(always)]
    fn sub(self, o: f64) -> F64s {
        self.map2(F64s::splat(o), |a, b| a - b)
    }
}

impl Neg for F64s {
    type Output = F64s;
    #[inline(always)]
    fn neg(self) -> F64s {
        self.map2(self, |a, _| -a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_round_as_scalars_do() {
        let a = F64s([1.5, -0.25, 3.0e-9, 7.0]);
        let b = F64s([0.1, 2.0, -1.0e9, 7.0]);
        for l in 0..LANES {
            let (x, y) = (a.0[l], b.0[l]);
            assert_eq!((a * b + a - b).0[l], x * y + x - y);
            assert_eq!((-a * 3.0 + 1.0).0[l], -x * 3.0 + 1.0);
            assert_eq!(a.abs().max(b).0[l], x.abs().max(y));
            assert_eq!(a.min(b).0[l], x.min(y));
            assert_eq!(a.ge(b).0[l], x >= y);
            assert_eq!(a.lt(b).select(a, b).0[l], if x < y { x } else { y });
        }
        assert_eq!(a.ge(b).bits(), 0b1101);
        assert_eq!(a.le(b).and(a.ge(b)).bits(), 0b1000);
        assert_eq!(a.gt(b).bits(), 0b0101);
    }
}
