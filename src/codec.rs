//! The byte codec of every binary file the project writes (map snapshots, saved maps): little
//! endian, fixed-width numbers, lengths as `u64`. Written once so that every reader refuses a
//! short or overlong file the same way: a read past the end is `None`, never a panic.

/// Appends numbers to a byte buffer.
#[derive(Debug, Default, Clone)]
pub struct Writer {
    bytes: Vec<u8>,
}

impl Writer {
    pub fn new() -> Writer {
        Writer::default()
    }

    pub fn u32(&mut self, v: u32) -> &mut Writer {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn u64(&mut self, v: u64) -> &mut Writer {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f64(&mut self, v: f64) -> &mut Writer {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f32s(&mut self, v: &[f32]) -> &mut Writer {
        for x in v {
            self.bytes.extend_from_slice(&x.to_le_bytes());
        }
        self
    }

    pub fn bytes(&mut self, v: &[u8]) -> &mut Writer {
        self.bytes.extend_from_slice(v);
        self
    }

    pub fn len(&self) -> usize {
        self.bytes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }
}

/// Reads numbers back from a byte slice, in the order they were written.
#[derive(Debug, Clone)]
pub struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    pub fn new(bytes: &'a [u8]) -> Reader<'a> {
        Reader { bytes, at: 0 }
    }

    /// The next `n` bytes, or `None` if fewer are left.
    pub fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.at.checked_add(n)?;
        let out = self.bytes.get(self.at..end)?;
        self.at = end;
        Some(out)
    }

    fn array<const N: usize>(&mut self) -> Option<[u8; N]> {
        self.take(N).and_then(|b| b.try_into().ok())
    }

    pub fn u32(&mut self) -> Option<u32> {
        self.array().map(u32::from_le_bytes)
    }

    pub fn u64(&mut self) -> Option<u64> {
        self.array().map(u64::from_le_bytes)
    }

    pub fn f64(&mut self) -> Option<f64> {
        self.array().map(f64::from_le_bytes)
    }

    /// `n` values of `f32`.
    pub fn f32s(&mut self, n: usize) -> Option<Vec<f32>> {
        let b = self.take(n.checked_mul(4)?)?;
        Some(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }

    /// `N` values of `f32` as an array.
    pub fn f32_array<const N: usize>(&mut self) -> Option<[f32; N]> {
        let v = self.f32s(N)?;
        Some(std::array::from_fn(|p| v[p]))
    }

    /// A `u64` length that must fit in memory (refused past `limit`, so a corrupt length never
    /// asks for an absurd allocation).
    pub fn len_at_most(&mut self, limit: usize) -> Option<usize> {
        usize::try_from(self.u64()?).ok().filter(|&n| n <= limit)
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.bytes.len() - self.at
    }

    /// True once every byte has been read (a reader checks this to refuse trailing bytes).
    pub fn is_done(&self) -> bool {
        self.at == self.bytes.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_back_in_order() {
        let mut w = Writer::new();
        w.u32(7).u64(u64::MAX - 3).f64(-0.25).f32s(&[1.5, f32::NAN, -0.0]);
        let bytes = w.into_bytes();
        assert_eq!(bytes.len(), 4 + 8 + 8 + 12);
        let mut r = Reader::new(&bytes);
        assert_eq!(r.u32(), Some(7));
        assert_eq!(r.u64(), Some(u64::MAX - 3));
        assert_eq!(r.f64(), Some(-0.25));
        let v = r.f32s(3).expect("three floats");
        assert_eq!(v[0], 1.5);
        assert!(v[1].is_nan());
        assert!(v[2] == 0.0 && v[2].is_sign_negative());
        assert!(r.is_done());
    }

    #[test]
    fn a_short_or_absurd_input_is_none_not_a_panic() {
        let mut r = Reader::new(&[1, 2, 3]);
        assert_eq!(r.u32(), None);
        assert_eq!(r.remaining(), 3, "a failed read consumes nothing");
        assert_eq!(r.f32s(usize::MAX), None, "an overflowing length");
        let bytes = u64::MAX.to_le_bytes();
        assert_eq!(Reader::new(&bytes).len_at_most(1 << 20), None);
        let bytes = 12u64.to_le_bytes();
        assert_eq!(Reader::new(&bytes).len_at_most(12), Some(12));
    }
}
