//! The packed int8 path: a layer's inputs widened once to int16 pairs in the order that a
//! row's weights take when sign-extended four at a time, so that every product is one
//! half of a dual 16-bit multiply-accumulate (`SMLAD`), and hidden rows requantised
//! straight into the next layer's pairs.
//!
//! # Layout ([`Pairs`])
//!
//! `SXTB16 w` makes the halfword pair `(w0, w2)` of a word holding the int8 weights
//! `w0..w3` (little-endian), and `SXTB16 w, ROR #8` makes `(w1, w3)`. So for every group
//! of four inputs `x[4g..4g + 4]` the pairs hold, as halfwords `4g..4g + 4`,
//! `x[4g], x[4g + 2], x[4g + 1], x[4g + 3]` ([`slot`]): read as two little-endian words
//! they are `(x0, x2)` and `(x1, x3)`, matching the weights' pairs. CMSIS-NN gets the
//! same match the other way round, by reordering the weights at export time
//! (`arm_nn_mat_mult_kernel_s8_s16_reordered`); here the activations, which are widened
//! once per layer anyway, take the order and the weights stay row-major as the blob
//! stores them, so a blob runs in place and no blob layout changes.
//!
//! # Kernels (`Kernels`)
//!
//! The same integers as the portable [`super::dot_i8`] path: integer addition is
//! associative and the decoder's bias bound keeps every sum exact, so the order of the
//! products is free. `Emulated` is the layout in plain Rust (the two instructions
//! emulated), run on every target by the tests against the portable path; on the
//! Cortex-M4 (`cfg(perch_dsp)`) `quant/dsp.rs` runs it in assembly. Both handle only
//! [`packable`] layers (every dimension a multiple of 4); the caller checks.

use super::{QMAX, Requant};

/// `N` int16 layer inputs in the pair order of the module doc; `N` a multiple of 4.
/// 4-byte aligned, so that a kernel loads it by words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C, align(4))]
pub struct Pairs<const N: usize>(pub [i16; N]);

impl<const N: usize> Pairs<N> {
    /// All zero.
    pub const ZERO: Self = Self([0; N]);

    /// Widens `x` into the pair order (for `N` a multiple of 4; otherwise the last,
    /// partial group's entries whose slot is out of range are dropped).
    #[inline]
    pub fn pack(x: &[i8; N]) -> Self {
        let mut p = Self::ZERO;
        for (j, v) in x.iter().enumerate() {
            if let Some(s) = p.0.get_mut(slot(j)) {
                *s = i16::from(*v);
            }
        }
        p
    }

    /// The inputs in their natural order (the inverse of [`Pairs::pack`], each value
    /// narrowed to int8 by truncation; kernels only store values in `[-127, 127]`).
    pub fn unpack(&self) -> [i8; N] {
        let mut x = [0i8; N];
        for (j, v) in x.iter_mut().enumerate() {
            *v = self.0.get(slot(j)).map_or(0, |s| *s as i8);
        }
        x
    }
}

/// The halfword that input `j` occupies: bits 0 and 1 of `j` swapped
/// (`4g + 0, 1, 2, 3 → 4g + 0, 2, 1, 3`).
#[inline(always)]
pub const fn slot(j: usize) -> usize {
    (j & !3) | ((j & 1) << 1) | ((j >> 1) & 1)
}

/// Whether a layer of `IN` inputs and `OUT` rows runs packed: both multiples of 4, and
/// at least 4.
pub const fn packable(inputs: usize, outputs: usize) -> bool {
    inputs >= 4 && inputs.is_multiple_of(4) && outputs >= 4 && outputs.is_multiple_of(4)
}

/// The two packed kernels (module doc).
pub(crate) trait Kernels {
    /// For every row `j` of a ReLU hidden layer ([`packable`]): `out[slot(j)] =
    /// clamp(requant[j].high(bias[j] + Σ_i w[j][i] · x[i]), 0, 127)`.
    fn hidden_relu<const IN: usize, const OUT: usize>(
        w: &[[i8; IN]; OUT],
        bias: &[i32; OUT],
        requant: &[Requant; OUT],
        x: &Pairs<IN>,
        out: &mut Pairs<OUT>,
    );

    /// `init + Σ_i w[i] · x[i]` for one row (`IN` a multiple of 4).
    fn row<const IN: usize>(w: &[i8; IN], x: &Pairs<IN>, init: i32) -> i32;
}

/// `SXTB16 x`: bytes 0 and 2 of `x`, sign-extended to the two halfwords.
#[inline(always)]
pub(crate) const fn sxtb16(x: u32) -> u32 {
    let lo = (x as u8) as i8 as i16 as u16;
    let hi = ((x >> 16) as u8) as i8 as i16 as u16;
    lo as u32 | ((hi as u32) << 16)
}

/// `SMLAD a, b, acc`: `acc + a.lo · b.lo + a.hi · b.hi` (signed halfwords, wrapping).
#[inline(always)]
pub(crate) const fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    let p0 = (a as u16 as i16 as i32).wrapping_mul(b as u16 as i16 as i32);
    let p1 = ((a >> 16) as u16 as i16 as i32).wrapping_mul((b >> 16) as u16 as i16 as i32);
    acc.wrapping_add(p0).wrapping_add(p1)
}

/// The packed kernels in plain Rust, instruction by instruction.
pub(crate) struct Emulated;

impl Emulated {
    /// Σ over the groups of four of one row against the pairs (module doc).
    #[inline(always)]
    fn groups<const IN: usize>(w: &[i8; IN], x: &Pairs<IN>, mut acc: i32) -> i32 {
        let (groups, _) = w.as_chunks::<4>();
        let (pairs, _) = x.0.as_chunks::<4>();
        // The two little-endian words of a group's halfwords `[a, b, c, d]`.
        let words = |h: &[i16; 4]| {
            let [a, b, c, d] = h.map(|v| u32::from(v as u16));
            (a | (b << 16), c | (d << 16))
        };
        for (wg, xg) in groups.iter().zip(pairs) {
            let word = u32::from_le_bytes(wg.map(|b| b.to_le_bytes()[0]));
            let (lo, hi) = words(xg);
            acc = smlad(sxtb16(word), lo, acc);
            acc = smlad(sxtb16(word >> 8), hi, acc);
        }
        acc
    }
}

impl Kernels for Emulated {
    fn hidden_relu<const IN: usize, const OUT: usize>(
        w: &[[i8; IN]; OUT],
        bias: &[i32; OUT],
        requant: &[Requant; OUT],
        x: &Pairs<IN>,
        out: &mut Pairs<OUT>,
    ) {
        for (j, ((row, b), r)) in w.iter().zip(bias).zip(requant).enumerate() {
            let q = r.high(Self::groups(row, x, *b)).clamp(0, QMAX);
            if let Some(o) = out.0.get_mut(slot(j)) {
                *o = q as i16;
            }
        }
    }

    fn row<const IN: usize>(w: &[i8; IN], x: &Pairs<IN>, init: i32) -> i32 {
        Self::groups(w, x, init)
    }
}
