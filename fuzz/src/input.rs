//! Reading structured values off the fuzzer's bytes, and a seeded RNG.
//!
//! Invariant: [`Input`] never fails; once the bytes run out every read returns zero, so
//! any input (including the empty one) is a valid, deterministic program.

/// The unread rest of a fuzz input.
#[derive(Debug, Clone)]
pub struct Input<'a> {
    rest: &'a [u8],
}

impl<'a> Input<'a> {
    /// Wraps the fuzzer's bytes.
    pub fn new(data: &'a [u8]) -> Self {
        Self { rest: data }
    }

    /// Whether every byte has been read.
    pub fn is_empty(&self) -> bool {
        self.rest.is_empty()
    }

    /// The next `N` bytes, zero-padded past the end.
    pub fn bytes<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.rest.len());
        out[..n].copy_from_slice(&self.rest[..n]);
        self.rest = &self.rest[n..];
        out
    }

    /// The next byte (0 past the end).
    pub fn u8(&mut self) -> u8 {
        self.bytes::<1>()[0]
    }

    /// The next little-endian `u16`.
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.bytes())
    }

    /// The next little-endian `u32`.
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }

    /// The next little-endian `u64`.
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.bytes())
    }

    /// An `f32`: with probability about 3/4 one of [`SPECIAL_F32`] (zeros, subnormals,
    /// extremes, infinities, NaNs, negatives), otherwise four raw bytes as its bits.
    pub fn f32(&mut self) -> f32 {
        let pick = self.u8();
        match SPECIAL_F32.get(usize::from(pick) % (SPECIAL_F32.len() * 4 / 3)) {
            Some(v) => *v,
            None => f32::from_bits(self.u32()),
        }
    }

    /// Up to `max` bytes: a length byte, then that many bytes (fewer at the end).
    pub fn slice(&mut self, max: usize) -> &'a [u8] {
        let n = usize::from(self.u8()).min(max).min(self.rest.len());
        let (head, tail) = self.rest.split_at(n);
        self.rest = tail;
        head
    }
}

/// The floats most likely to break a numeric invariant.
pub const SPECIAL_F32: [f32; 24] = [
    0.0,
    -0.0,
    f32::from_bits(1),           // smallest subnormal
    f32::from_bits(0x007f_ffff), // largest subnormal
    f32::MIN_POSITIVE,
    f32::EPSILON,
    0.5,
    1.0,
    1.0 + f32::EPSILON,
    2.0,
    3.0,
    1e-20,
    1e20,
    f32::MAX,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::NAN,
    -f32::NAN,
    f32::from_bits(0x7f80_0001), // signalling NaN
    -f32::from_bits(1),
    -1.0,
    -f32::MAX,
    f32::MIN,
    0.7,
];

/// The seeded generator the replay sampler draws from (PCG, as the trainer uses).
pub fn rng(seed: u64) -> rand_pcg::Pcg64Mcg {
    rand_core::SeedableRng::seed_from_u64(seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_pad_with_zeros() {
        let mut i = Input::new(&[1, 2, 3]);
        assert_eq!(i.u16(), 0x0201);
        assert_eq!(i.u32(), 3);
        assert!(i.is_empty());
        assert_eq!((i.u8(), i.u64()), (0, 0));
        assert_eq!(i.slice(10), &[] as &[u8]);
    }

    #[test]
    fn floats_cover_the_specials_and_raw_bits() {
        assert_eq!(Input::new(&[0]).f32().to_bits(), 0);
        assert_eq!(Input::new(&[1]).f32().to_bits(), 0x8000_0000);
        assert!(Input::new(&[16]).f32().is_nan());
        let raw = Input::new(&[24, 0, 0, 0x80, 0x3f]).f32();
        assert_eq!(raw, 1.0);
    }
}
