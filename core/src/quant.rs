//! The int8 actor: fixed-size, integer inference of a quantized DDPG actor, the same on
//! every target bit for bit.
//!
//! A [`QActor<OBS, H1, H2, ACT>`] holds int8 weights `[[i8; IN]; OUT]` (row-major as the
//! float [`crate::mlp::Dense`]), one int32 bias and one f32 weight scale per output row,
//! the calibrated ranges of every layer's input, and the float actor's normalisation and
//! action scale and offset. It is filled only by [`crate::blob::int8::decode_into`] (or
//! [`quantize`]), which validates every value first, so the derived requantisation
//! constants always agree with the stored scales (fields are private).
//!
//! # The scheme (full rules in `docs/quantization.md`)
//!
//! Symmetric int8 everywhere, no zero points. Every layer's input unit `i` has a
//! calibrated range `r[i] > 0` (the largest magnitude seen during calibration) and is
//! represented as `q[i] = round(v[i] · 127 / r[i])`, saturated to `[-127, 127]`. That
//! per-unit scale is folded into the next layer's weights before they are quantized, so
//! a layer's weights are `W'[j][i] = W[j][i] · r[i] / 127`, quantized per output row with
//! the scale `s[j]`: `w[j][i] = round(W'[j][i] / s[j])`, and `bias[j] = round(b[j] / s[j])`.
//! Then the pre-activation of row `j` is `s[j] · acc[j]` with
//! `acc[j] = bias[j] + Σ_i w[j][i] · q[i]`.
//!
//! # Numerical contract (bit-identical host, Cortex-M4 and Cortex-M0+)
//!
//! 1. Input: `x = (obs − mean) / std` if normalised (the float actor's formula), then
//!    `q0[i] = sat(roundf(x[i] · m0[i]))` with `m0[i] = 127 / r0[i]` (one f32 division at
//!    decode), `roundf` rounding half away from zero (`libm`), `sat` clamping to
//!    `[-127, 127]` (NaN gives 0).
//! 2. Each layer: `acc[j] = bias[j] + Σ w[j][i] · q[i]` in int32. The decoder bounds every
//!    bias so that no sum can overflow (`|bias| ≤ i32::MAX − IN · 128 · 127`); the sum is
//!    exact, so its order is free (the Cortex-M4 kernel sums pairs with `SMLAD`).
//! 3. Hidden layers (ReLU or identity): with the row's factor `F = (s[j] · 127) / r[j]`
//!    (f32, computed at decode, required in `[2^-33, 2^-1)`) written exactly as
//!    `F = m · 2^−(32 + k)` (`m = ` its 24-bit significand `· 2^7`, so
//!    `2^30 ≤ m < 2^31`, and `0 ≤ k ≤ 31`): `h = (acc[j] · m + 2^31) >> 32` (int64, the
//!    rounded high word, `SMMULR`), then `q[j] = clamp((h + ⌊2^k / 2⌋) >> k, lo, 127)`
//!    (arithmetic shifts: each step rounds half up), `lo = 0` for ReLU, `−127` for
//!    identity. The two roundings differ from one rounding of `acc · F` by at most one
//!    step, in rare half-way cases; the contract is these two.
//! 4. Output layer: `z[j] = (acc[j] as f32) · s[j]`, `y = act(z)` with the float path's
//!    [`crate::mlp::Activation::apply`] (tanh: `libm::tanhf`, about one ulp; no table), then
//!    `a = action_scale · y + action_offset`.
//!
//! f32 appears only at the input, at the output and at decode, in correctly rounded IEEE
//! operations and portable `libm` routines, which a software float library (Cortex-M0+)
//! computes to the same bits as an FPU; everything between is integer.
//!
//! No allocation, no panic: iteration is by `zip` over fixed-size arrays, integer
//! operations are `wrapping_*` where the bounds above make wrapping impossible.

use crate::Error;
use crate::blob::Field;
use crate::mlp::{Activation, Actor, Normalisation, Shape};

#[cfg(perch_dsp)]
mod dsp;
pub mod packed;
mod view;

pub use view::{QActorView, QDenseRef, QTables};

/// The largest magnitude of a quantized activation.
pub const QMAX: i32 = 127;

/// The requantisation of one hidden row (module doc, step 3):
/// `q = clamp(((acc · mult + 2^31) >> 32 + ⌊2^shift / 2⌋) >> shift, lo, 127)`.
///
/// `repr(C)`, three words in this order, `half` derived from `shift`: the Cortex-M4
/// kernel loads a row's three with one `LDM` (`quant/dsp.rs`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C)]
pub struct Requant {
    /// `2^30 ≤ mult < 2^31`: the f32 factor's significand times 2^7.
    mult: i32,
    /// `⌊2^shift / 2⌋` (0 for shift 0, at most 2^30).
    half: i32,
    /// `0 ≤ shift ≤ 31`: the factor is `mult · 2^−(32 + shift)`.
    shift: u32,
}

/// The smallest requantisation factor, `2^-33` (f32 bits).
pub const REQUANT_MIN: f32 = f32::from_bits(94 << 23);

/// The bound the requantisation factor stays below, `2^-1`.
pub const REQUANT_MAX: f32 = 0.5;

impl Requant {
    /// The factor 1/4.
    pub const QUARTER: Self = Self {
        mult: 1 << 30,
        half: 0,
        shift: 0,
    };

    /// All zero: only a placeholder in an unfilled [`QTables`] (not a valid factor).
    pub(crate) const ZERO: Self = Self {
        mult: 0,
        half: 0,
        shift: 0,
    };

    /// The exact integer form of the f32 `factor`, or `None` unless it is in
    /// [`REQUANT_MIN`]` ..` [`REQUANT_MAX`] (so not zero, negative, subnormal, infinite or
    /// NaN either).
    pub const fn from_f32(factor: f32) -> Option<Self> {
        let bits = factor.to_bits();
        let exponent = (bits >> 23) & 0xff;
        // 2^-33 ≤ factor < 2^-1 ⇔ biased exponent in 94..=125 (and sign 0).
        if bits >> 31 != 0 || exponent < 94 || exponent > 125 {
            return None;
        }
        let significand = (bits & 0x007f_ffff) | 0x0080_0000;
        // factor = significand · 2^(exponent − 150) = mult · 2^−(157 − exponent);
        // exponent is in 94..=125 (checked above), so shift is in 0..=31.
        let shift = 125u32.wrapping_sub(exponent);
        Some(Self {
            // < 2^31: fits i32.
            mult: (significand << 7) as i32,
            // ⌊2^shift / 2⌋ ≤ 2^30: fits i32.
            half: (1u32.wrapping_shl(shift) >> 1) as i32,
            shift,
        })
    }

    /// Requantises an accumulator to `[lo, 127]`.
    #[inline(always)]
    pub fn apply(self, acc: i32, lo: i32) -> i8 {
        self.high(acc).clamp(lo, QMAX) as i8
    }

    /// The requantised value before the clamp.
    #[inline(always)]
    fn high(self, acc: i32) -> i32 {
        // |acc · mult| < 2^62, plus 2^31: no int64 overflow; the high word fits i32.
        let high = (i64::from(acc)
            .wrapping_mul(i64::from(self.mult))
            .wrapping_add(1 << 31)
            >> 32) as i32;
        // |high| < 2^30 and half ≤ 2^30: the sum does not wrap.
        high.wrapping_add(self.half).wrapping_shr(self.shift)
    }
}

/// Quantizes one input value: `sat(roundf(x · mult))` (module doc, step 1).
///
/// Computed without `roundf`, to the same integer: `t = x · mult` clamped to
/// `[-127, 127]` (NaN stays NaN), `i = t` rounded toward zero (`as`: NaN gives 0), then
/// one step away from zero if the remainder `t − i` (exact in f32, `|t| ≤ 127`) is at
/// least one half in magnitude: rounding half away from zero, then saturating, as the
/// module doc says (checked against `libm::roundf` in the tests).
#[inline]
pub fn quantize_input(x: f32, mult: f32) -> i8 {
    let t = (x * mult).clamp(-127.0, 127.0);
    let i = t as i32;
    let rest = t - i as f32;
    let q = if rest >= 0.5 {
        i.wrapping_add(1)
    } else if rest <= -0.5 {
        i.wrapping_sub(1)
    } else {
        i
    };
    // |t| ≤ 127 and |rest| < 1: q is in [-127, 127] (and 0 for NaN).
    q as i8
}

/// `init + Σ w[i] · x[i]` in int32 (exact under the decoder's bias bound).
#[inline(always)]
pub fn dot_i8<const N: usize>(w: &[i8; N], x: &[i8; N], init: i32) -> i32 {
    w.iter().zip(x).fold(init, |acc, (w, x)| {
        acc.wrapping_add(i32::from(*w).wrapping_mul(i32::from(*x)))
    })
}

/// One int8 dense layer: `acc[j] = bias[j] + Σ weights[j][i] · x[i]`, pre-activation
/// `scale[j] · acc[j]`.
///
/// `repr(C)` with the weights last: they start 8 · `OUT` bytes into a 4-aligned struct,
/// so at a 4-byte-aligned address, as the Cortex-M4's word-loading kernel wants.
#[derive(Debug, Clone, PartialEq)]
#[repr(C)]
pub struct QDense<const IN: usize, const OUT: usize> {
    pub(crate) bias: [i32; OUT],
    pub(crate) scale: [f32; OUT],
    pub(crate) weights: [[i8; IN]; OUT],
}

impl<const IN: usize, const OUT: usize> QDense<IN, OUT> {
    /// Zero weights and biases, scale 1.
    pub const fn zeroed() -> Self {
        Self {
            bias: [0; OUT],
            scale: [1.0; OUT],
            weights: [[0; IN]; OUT],
        }
    }

    /// The int8 weights, row-major `[out][in]`.
    pub fn weights(&self) -> &[[i8; IN]; OUT] {
        &self.weights
    }

    /// The int32 biases (in units of the row's scale).
    pub fn bias(&self) -> &[i32; OUT] {
        &self.bias
    }

    /// The per-row weight scales.
    pub fn scale(&self) -> &[f32; OUT] {
        &self.scale
    }

    /// The accumulators `bias[j] + Σ weights[j][i] · x[i]`; on a core with the DSP
    /// extension through the `SMLAD` kernel (`quant/dsp.rs`), elsewhere the portable
    /// [`dot_i8`]: the same integers either way.
    #[inline]
    pub fn accumulate(&self, x: &[i8; IN], acc: &mut [i32; OUT]) {
        self.map_rows(x, &[(); OUT], acc, |a, _| a, false);
    }

    /// [`QDense::accumulate`] through [`dot_i8`] on every target (the reference).
    #[inline]
    pub fn accumulate_portable(&self, x: &[i8; IN], acc: &mut [i32; OUT]) {
        self.map_rows(x, &[(); OUT], acc, |a, _| a, true);
    }

    #[inline(always)]
    fn map_rows<P, T>(
        &self,
        x: &[i8; IN],
        params: &[P; OUT],
        out: &mut [T; OUT],
        f: impl Fn(i32, &P) -> T,
        portable: bool,
    ) {
        map_rows(&self.weights, &self.bias, x, params, out, f, portable);
    }
}

/// `out[j] = f(bias[j] + Σ w[j][i] · x[i], &params[j])` for every row, each accumulator
/// handed on as it is computed (no array of them); `portable` forces [`dot_i8`] on every
/// target, otherwise the Cortex-M4 uses its unpacked `SMLAD` kernel.
#[inline(always)]
pub(crate) fn map_rows<const IN: usize, const OUT: usize, P, T>(
    w: &[[i8; IN]; OUT],
    bias: &[i32; OUT],
    x: &[i8; IN],
    params: &[P; OUT],
    out: &mut [T; OUT],
    f: impl Fn(i32, &P) -> T,
    portable: bool,
) {
    #[cfg(perch_dsp)]
    if !portable {
        dsp::map_rows(w, bias, x, params, out, f);
        return;
    }
    let _ = portable;
    for (((o, row), b), p) in out.iter_mut().zip(w).zip(bias).zip(params) {
        *o = f(dot_i8(row, x, *b), p);
    }
}

/// A quantized hidden layer's output ranges and their requantisations.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Hidden<const N: usize> {
    /// Calibrated range of each output unit.
    pub(crate) range: [f32; N],
    /// `(scale · 127) / range` of each row, in integer form.
    pub(crate) requant: [Requant; N],
}

impl<const N: usize> Hidden<N> {
    const fn unit() -> Self {
        Self {
            range: [508.0; N],
            requant: [Requant::QUARTER; N],
        }
    }
}

/// The int8 DDPG actor (module doc): `OBS` observations in, `ACT` actions out.
///
/// About a quarter of the float actor's size (int8 weights plus 12 bytes per row). Build
/// it in place ([`QActor::zeroed`] in a `static`) and fill it with
/// [`crate::blob::int8::decode_into`].
#[derive(Debug, Clone, PartialEq)]
pub struct QActor<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize> {
    pub(crate) normalisation: Option<Normalisation<OBS>>,
    /// Calibrated range of each (normalised) observation entry.
    pub(crate) input_range: [f32; OBS],
    /// `127 / input_range`.
    pub(crate) input_mult: [f32; OBS],
    pub(crate) layer1: QDense<OBS, H1>,
    pub(crate) hidden1: Hidden<H1>,
    pub(crate) layer2: QDense<H1, H2>,
    pub(crate) hidden2: Hidden<H2>,
    pub(crate) layer3: QDense<H2, ACT>,
    pub(crate) activations: [Activation; 3],
    pub(crate) action_scale: [f32; ACT],
    pub(crate) action_offset: [f32; ACT],
}

/// The lower clamp of a hidden activation the integer path computes, or `None`.
pub(crate) const fn hidden_floor(a: Activation) -> Option<i32> {
    match a {
        Activation::Relu => Some(0),
        Activation::Identity => Some(-QMAX),
        Activation::Tanh => None,
    }
}

impl<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>
    QActor<OBS, H1, H2, ACT>
{
    /// This type's shape as a runtime value.
    pub const SHAPE: Shape = Shape::new(OBS, H1, H2, ACT);

    /// Zero weights, unit ranges and scales, DDPG activations, no normalisation.
    pub const fn zeroed() -> Self {
        Self {
            normalisation: None,
            input_range: [127.0; OBS],
            input_mult: [1.0; OBS],
            layer1: QDense::zeroed(),
            hidden1: Hidden::unit(),
            layer2: QDense::zeroed(),
            hidden2: Hidden::unit(),
            layer3: QDense::zeroed(),
            activations: Actor::<OBS, H1, H2, ACT>::DDPG_ACTIVATIONS,
            action_scale: [1.0; ACT],
            action_offset: [0.0; ACT],
        }
    }

    /// The activations after each layer.
    pub fn activations(&self) -> [Activation; 3] {
        self.activations
    }

    /// The observation normalisation, if any.
    pub fn normalisation(&self) -> Option<&Normalisation<OBS>> {
        self.normalisation.as_ref()
    }

    /// The calibrated ranges of the three layers' inputs.
    pub fn ranges(&self) -> (&[f32; OBS], &[f32; H1], &[f32; H2]) {
        (&self.input_range, &self.hidden1.range, &self.hidden2.range)
    }

    /// The three layers.
    pub fn layers(&self) -> (&QDense<OBS, H1>, &QDense<H1, H2>, &QDense<H2, ACT>) {
        (&self.layer1, &self.layer2, &self.layer3)
    }

    /// Per-dimension action scale and offset.
    pub fn action_map(&self) -> (&[f32; ACT], &[f32; ACT]) {
        (&self.action_scale, &self.action_offset)
    }

    /// The quantized observation (module doc, step 1).
    #[inline]
    pub fn quantize_obs(&self, obs: &[f32; OBS]) -> [i8; OBS] {
        QActorView::from(self).quantize_obs(obs)
    }

    /// Computes the action for one observation (module doc): [`QActorView::forward`] of
    /// this actor's view, so the same bits as a view over its blob. Allocates nothing,
    /// cannot panic.
    #[inline]
    pub fn forward(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        QActorView::from(self).forward(obs)
    }

    /// [`QActor::forward`] with the portable integer kernel on every target: the
    /// reference the Cortex-M4 kernels are checked against.
    pub fn forward_portable(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        QActorView::from(self).forward_portable(obs)
    }

    /// The Cortex-M4's packed path with its instructions emulated in Rust
    /// ([`QActorView::forward_emulated`]).
    pub fn forward_emulated(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        QActorView::from(self).forward_emulated(obs)
    }
}

/// Calibration statistics for [`quantize`]: the largest magnitude of every layer's input
/// over the observations shown to [`Calibration::observe`].
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration<const OBS: usize, const H1: usize, const H2: usize> {
    /// Largest `|x[i]|` of the normalised observation.
    pub input: [f32; OBS],
    /// Largest `|h1[j]|` (after the activation).
    pub h1: [f32; H1],
    /// Largest `|h2[j]|` (after the activation).
    pub h2: [f32; H2],
    /// Observations seen.
    pub count: u64,
}

impl<const OBS: usize, const H1: usize, const H2: usize> Calibration<OBS, H1, H2> {
    /// No observation yet: every range zero.
    pub const fn new() -> Self {
        Self {
            input: [0.0; OBS],
            h1: [0.0; H1],
            h2: [0.0; H2],
            count: 0,
        }
    }

    /// Runs the float actor's first two layers on `obs` (its own arithmetic) and widens
    /// the ranges; a non-finite value is ignored.
    pub fn observe<const ACT: usize>(&mut self, actor: &Actor<OBS, H1, H2, ACT>, obs: &[f32; OBS]) {
        let x = match &actor.normalisation {
            Some(n) => n.apply(obs),
            None => *obs,
        };
        let [act1, act2, _] = actor.activations;
        let h1 = actor.layer1.forward(&x, act1);
        let h2 = actor.layer2.forward(&h1, act2);
        widen(&mut self.input, &x);
        widen(&mut self.h1, &h1);
        widen(&mut self.h2, &h2);
        self.count = self.count.saturating_add(1);
    }
}

impl<const OBS: usize, const H1: usize, const H2: usize> Default for Calibration<OBS, H1, H2> {
    fn default() -> Self {
        Self::new()
    }
}

fn widen(range: &mut [f32], v: &[f32]) {
    for (r, v) in range.iter_mut().zip(v) {
        let m = libm::fabsf(*v);
        if m.is_finite() && m > *r {
            *r = m;
        }
    }
}

/// The calibrated ranges as stored: a unit never seen non-zero (a dead ReLU, a constant
/// observation entry) takes its layer's largest range; a layer with none is
/// [`Error::BlobZeroRange`] (nothing to calibrate from).
fn settle(range: &[f32], field: Field, out: &mut [f32]) -> Result<(), Error> {
    let widest = range.iter().fold(0.0f32, |m, r| m.max(*r));
    if widest <= 0.0 || !widest.is_finite() {
        return Err(Error::BlobZeroRange { field, index: 0 });
    }
    for (o, r) in out.iter_mut().zip(range) {
        *o = if *r > 0.0 { *r } else { widest };
    }
    Ok(())
}

/// The largest bias magnitude the quantizer writes, `2^29` (the decoder's bound is looser:
/// `i32::MAX − IN · 128 · 127`).
const QUANT_BIAS_MAX: f32 = 536_870_912.0;

/// Quantizes one float layer whose inputs have ranges `in_range` into `out`: folded
/// weights, per-row scales `max(max_i |W'[j][i]| / 127, |b[j]| / 2^29)` (1 for an
/// all-zero row; for a hidden layer, with output ranges `out_range`, at least
/// `r[j] · 2^-32 / 127` so that the requantisation factor is at least twice
/// [`REQUANT_MIN`]), rounded weights and biases.
fn quantize_layer<const IN: usize, const OUT: usize>(
    w: &[[f32; IN]; OUT],
    b: &[f32; OUT],
    in_range: &[f32; IN],
    out_range: Option<&[f32; OUT]>,
    out: &mut QDense<IN, OUT>,
) {
    for (j, (((row, bias), (qrow, qbias)), scale)) in w
        .iter()
        .zip(b)
        .zip(out.weights.iter_mut().zip(out.bias.iter_mut()))
        .zip(out.scale.iter_mut())
        .enumerate()
    {
        let mut folded = [0.0f32; IN];
        for ((f, w), r) in folded.iter_mut().zip(row).zip(in_range) {
            *f = *w * (*r / 127.0);
        }
        let widest = folded.iter().fold(0.0f32, |m, f| m.max(libm::fabsf(*f)));
        let mut s = (widest / 127.0).max(libm::fabsf(*bias) / QUANT_BIAS_MAX);
        if s.is_nan() || s <= 0.0 {
            s = 1.0;
        }
        if let Some(r) = out_range.and_then(|r| r.get(j)) {
            s = s.max(*r * (2.0 * REQUANT_MIN) / 127.0);
        }
        *scale = s;
        for (q, f) in qrow.iter_mut().zip(&folded) {
            *q = quantize_input(*f, 1.0 / s);
        }
        let qb = libm::roundf(*bias / s);
        // |qb| ≤ 2^29 by the choice of s (up to rounding), exact as i32.
        *qbias = qb.clamp(-QUANT_BIAS_MAX, QUANT_BIAS_MAX) as i32;
    }
}

/// Quantizes a float actor with calibrated ranges into `out` (the scheme of the module
/// doc). The result encodes with [`crate::blob::int8::encode_actor`] and decodes to the
/// same actor.
///
/// # Errors
/// [`Error::BlobZeroRange`] for a layer whose calibrated ranges are all zero (naming the
/// layer's range field, index 0); [`Error::BlobUnsupportedActivation`] for a hidden
/// tanh; [`Error::BlobScaleOutOfRange`] for a row whose requantisation factor is not
/// representable. `out` is unchanged on error.
pub fn quantize<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    actor: &Actor<OBS, H1, H2, ACT>,
    calibration: &Calibration<OBS, H1, H2>,
    out: &mut QActor<OBS, H1, H2, ACT>,
) -> Result<(), Error> {
    let [act1, act2, _] = actor.activations;
    for (layer, a) in [(1u8, act1), (2, act2)] {
        if hidden_floor(a).is_none() {
            return Err(Error::BlobUnsupportedActivation {
                layer,
                activation: a,
            });
        }
    }
    let mut r0 = [0.0f32; OBS];
    let mut r1 = [0.0f32; H1];
    let mut r2 = [0.0f32; H2];
    settle(&calibration.input, Field::Range(0), &mut r0)?;
    settle(&calibration.h1, Field::Range(1), &mut r1)?;
    settle(&calibration.h2, Field::Range(2), &mut r2)?;
    let mut l1 = QDense::<OBS, H1>::zeroed();
    let mut l2 = QDense::<H1, H2>::zeroed();
    let mut l3 = QDense::<H2, ACT>::zeroed();
    quantize_layer(
        &actor.layer1.weights,
        &actor.layer1.bias,
        &r0,
        Some(&r1),
        &mut l1,
    );
    widen_for_requant(&l1.scale, &mut r1);
    quantize_layer(
        &actor.layer2.weights,
        &actor.layer2.bias,
        &r1,
        Some(&r2),
        &mut l2,
    );
    widen_for_requant(&l2.scale, &mut r2);
    quantize_layer(
        &actor.layer3.weights,
        &actor.layer3.bias,
        &r2,
        None,
        &mut l3,
    );
    let h1 = hidden(&l1.scale, &r1, 1)?;
    let h2 = hidden(&l2.scale, &r2, 2)?;
    let mut input_mult = [0.0f32; OBS];
    for (m, r) in input_mult.iter_mut().zip(&r0) {
        *m = 127.0 / *r;
    }
    *out = QActor {
        normalisation: actor.normalisation.clone(),
        input_range: r0,
        input_mult,
        layer1: l1,
        hidden1: h1,
        layer2: l2,
        hidden2: h2,
        layer3: l3,
        activations: actor.activations,
        action_scale: actor.action_scale,
        action_offset: actor.action_offset,
    };
    Ok(())
}

/// Widens each output range `r[j]` (a clip value: any larger one is valid) until the
/// row's requantisation factor `(s[j] · 127) / r[j]` is below [`REQUANT_MAX`]: a row
/// whose output range is under two of its input steps gets a coarser output step.
fn widen_for_requant(scale: &[f32], range: &mut [f32]) {
    for (s, r) in scale.iter().zip(range.iter_mut()) {
        while (*s * 127.0) / *r >= REQUANT_MAX && r.is_finite() {
            *r = (*s * 127.0) / (0.5 * REQUANT_MAX);
            if (*s * 127.0) / *r >= REQUANT_MAX {
                *r *= 2.0;
            }
        }
    }
}

/// The requantisations of a hidden layer with row scales `scale` and output ranges
/// `range`: `(scale · 127) / range` (module doc, step 3), or
/// [`Error::BlobScaleOutOfRange`] naming the first row that is not representable.
pub(crate) fn hidden<const N: usize>(
    scale: &[f32; N],
    range: &[f32; N],
    layer: u8,
) -> Result<Hidden<N>, Error> {
    let mut requant = [Requant::QUARTER; N];
    for (index, ((q, s), r)) in requant.iter_mut().zip(scale).zip(range).enumerate() {
        *q = Requant::from_f32((*s * 127.0) / *r).ok_or(Error::BlobScaleOutOfRange {
            field: Field::WeightScale(layer),
            index,
        })?;
    }
    Ok(Hidden {
        range: *range,
        requant,
    })
}

#[cfg(test)]
mod tests;
