//! [`QActorView`]: the int8 actor borrowing its arrays instead of owning them, so that an
//! int8 blob kept in flash runs in place and RAM holds none of its weights.
//!
//! [`QActorView::from_blob`] validates the blob once, exactly as
//! [`crate::blob::int8::decode_into`] does (same checks, same order, same errors), then
//! borrows the body's arrays: the int8 weights as `&[[i8; IN]; OUT]` (no alignment need)
//! and the f32/i32 arrays as `&[f32; N]`/`&[i32; N]` through `bytemuck`'s checked cast,
//! which needs the body at a 4-byte-aligned address (and a little-endian target);
//! otherwise the result is [`Error::BlobMisaligned`], never a copy.
//! [`crate::blob::int8::body_offset`] tells a build script how to place the blob.
//!
//! What the blob does not hold, the constants derived from it at validation (the input
//! multipliers `127 / r0` and every hidden row's [`Requant`]), go into a caller-provided
//! [`QTables`] (12 bytes per hidden row plus 4 per observation; 1,552 bytes for
//! 4-64-64-1), written only after every check passed, so on error it is untouched.
//!
//! [`QActorView::forward`] is the only forward pass of the int8 actor:
//! [`QActor::forward`] runs the view of itself ([`From<&QActor>`](QActorView::from)), so
//! a view over a blob and the actor decoded from the same blob compute the same bits.
//! Nothing here allocates or panics on any input.

use super::packed::{Emulated, Kernels, Pairs, packable};
use super::{QActor, QMAX, Requant, hidden_floor, map_rows, quantize_input};
use crate::Error;
use crate::blob::{Field, Header, int8};
use crate::mlp::{Activation, Shape, normalise};
use crate::view::{borrow_array as words, borrow_rows};

/// One int8 layer borrowed: row-major weights and int32 biases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QDenseRef<'a, const IN: usize, const OUT: usize> {
    /// Row-major `[out][in]` int8 weights.
    pub weights: &'a [[i8; IN]; OUT],
    /// One bias per output row, in units of the row's scale.
    pub bias: &'a [i32; OUT],
}

impl<'a, const IN: usize, const OUT: usize> From<&'a super::QDense<IN, OUT>>
    for QDenseRef<'a, IN, OUT>
{
    #[inline]
    fn from(l: &'a super::QDense<IN, OUT>) -> Self {
        Self {
            weights: &l.weights,
            bias: &l.bias,
        }
    }
}

/// The constants a view derives from its blob (module doc): filled by
/// [`QActorView::from_blob`]; a `static` in firmware.
#[derive(Debug, Clone, PartialEq)]
pub struct QTables<const OBS: usize, const H1: usize, const H2: usize> {
    input_mult: [f32; OBS],
    requant1: [Requant; H1],
    requant2: [Requant; H2],
}

impl<const OBS: usize, const H1: usize, const H2: usize> QTables<OBS, H1, H2> {
    /// All zero: a placeholder, never read (only a view reads tables, and
    /// [`QActorView::from_blob`] fills them before it makes one). Zero, so that a `static`
    /// of it takes no flash for its initial value (`.bss`).
    pub const fn new() -> Self {
        Self {
            input_mult: [0.0; OBS],
            requant1: [Requant::ZERO; H1],
            requant2: [Requant::ZERO; H2],
        }
    }
}

impl<const OBS: usize, const H1: usize, const H2: usize> Default for QTables<OBS, H1, H2> {
    fn default() -> Self {
        Self::new()
    }
}

/// A borrowed int8 actor (module doc). Invariant: every value satisfies the int8 blob's
/// rules (as for a decoded [`QActor`]) and the derived constants are those of its scales
/// and ranges. `Copy`: a view is a handful of pointers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QActorView<'a, const OBS: usize, const H1: usize, const H2: usize, const ACT: usize> {
    normalisation: Option<(&'a [f32; OBS], &'a [f32; OBS])>,
    input_mult: &'a [f32; OBS],
    layer1: QDenseRef<'a, OBS, H1>,
    requant1: &'a [Requant; H1],
    layer2: QDenseRef<'a, H1, H2>,
    requant2: &'a [Requant; H2],
    layer3: QDenseRef<'a, H2, ACT>,
    scale3: &'a [f32; ACT],
    activations: [Activation; 3],
    action_scale: &'a [f32; ACT],
    action_offset: &'a [f32; ACT],
}

impl<'a, const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>
    From<&'a QActor<OBS, H1, H2, ACT>> for QActorView<'a, OBS, H1, H2, ACT>
{
    #[inline]
    fn from(a: &'a QActor<OBS, H1, H2, ACT>) -> Self {
        Self {
            normalisation: a.normalisation.as_ref().map(|n| (&n.mean, &n.std)),
            input_mult: &a.input_mult,
            layer1: QDenseRef::from(&a.layer1),
            requant1: &a.hidden1.requant,
            layer2: QDenseRef::from(&a.layer2),
            requant2: &a.hidden2.requant,
            layer3: QDenseRef::from(&a.layer3),
            scale3: &a.layer3.scale,
            activations: a.activations,
            action_scale: &a.action_scale,
            action_offset: &a.action_offset,
        }
    }
}

/// The requantisations of a hidden layer into `out`, or the first row's error (module
/// doc of [`crate::quant`], step 3).
fn requants(scale: &[f32], range: &[f32], layer: u8, out: &mut [Requant]) -> Result<(), Error> {
    for (index, ((q, s), r)) in out.iter_mut().zip(scale).zip(range).enumerate() {
        *q = Requant::from_f32((*s * 127.0) / *r).ok_or(Error::BlobScaleOutOfRange {
            field: Field::WeightScale(layer),
            index,
        })?;
    }
    Ok(())
}

impl<'a, const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>
    QActorView<'a, OBS, H1, H2, ACT>
{
    /// This type's shape as a runtime value.
    pub const SHAPE: Shape = Shape::new(OBS, H1, H2, ACT);

    /// Validates `bytes` (exactly one int8 blob), fills `tables` with its derived
    /// constants and borrows its arrays in place; returns the view and the header.
    ///
    /// # Errors
    /// Every error of [`crate::blob::int8::decode_into`] for an actor of this shape, in
    /// the same order (a float blob is [`Error::BlobDataTypeMismatch`]), then
    /// [`Error::BlobMisaligned`] if the body is not 4-byte aligned in memory. On error
    /// `tables` is untouched.
    pub fn from_blob(
        bytes: &'a [u8],
        tables: &'a mut QTables<OBS, H1, H2>,
    ) -> Result<(Self, Header), Error> {
        let (header, fields) = int8::validated(bytes, Self::SHAPE)?;
        let off = int8::body_offset(&header, bytes.len()).ok_or(Error::BlobTruncated)?;
        let [
            mean,
            std,
            r0,
            s1,
            b1,
            r1,
            s2,
            b2,
            r2,
            s3,
            b3,
            scale,
            offset,
            w1,
            w2,
            w3,
        ] = fields;
        let normalisation = if header.normalised {
            Some((words(mean, off)?, words(std, off)?))
        } else {
            None
        };
        let r0: &[f32; OBS] = words(r0, off)?;
        let (s1, r1): (&[f32; H1], &[f32; H1]) = (words(s1, off)?, words(r1, off)?);
        let (s2, r2): (&[f32; H2], &[f32; H2]) = (words(s2, off)?, words(r2, off)?);
        let layer1 = QDenseRef {
            weights: borrow_rows(w1, off)?,
            bias: words(b1, off)?,
        };
        let layer2 = QDenseRef {
            weights: borrow_rows(w2, off)?,
            bias: words(b2, off)?,
        };
        let layer3 = QDenseRef {
            weights: borrow_rows(w3, off)?,
            bias: words(b3, off)?,
        };
        let scale3 = words(s3, off)?;
        let action_scale = words(scale, off)?;
        let action_offset = words(offset, off)?;
        // Validated: from here on nothing fails (`int8::validated` checked every hidden
        // row's requantisation with the same expression `requants` computes).
        for (m, r) in tables.input_mult.iter_mut().zip(r0) {
            *m = 127.0 / *r;
        }
        requants(s1, r1, 1, &mut tables.requant1)?;
        requants(s2, r2, 2, &mut tables.requant2)?;
        let tables = &*tables;
        let view = Self {
            normalisation,
            input_mult: &tables.input_mult,
            layer1,
            requant1: &tables.requant1,
            layer2,
            requant2: &tables.requant2,
            layer3,
            scale3,
            activations: header.activations,
            action_scale,
            action_offset,
        };
        Ok((view, header))
    }

    /// The activations after each layer.
    pub fn activations(&self) -> [Activation; 3] {
        self.activations
    }

    /// The first layer's int8 weights (borrowed from the blob by [`QActorView::from_blob`]).
    pub fn layer1_weights(&self) -> &'a [[i8; OBS]; H1] {
        self.layer1.weights
    }

    /// The quantized observation (module doc of [`crate::quant`], step 1).
    #[inline]
    pub fn quantize_obs(&self, obs: &[f32; OBS]) -> [i8; OBS] {
        let x = match self.normalisation {
            Some((mean, std)) => normalise(mean, std, obs),
            None => *obs,
        };
        let mut q = [0i8; OBS];
        for ((q, x), m) in q.iter_mut().zip(&x).zip(self.input_mult) {
            *q = quantize_input(*x, *m);
        }
        q
    }

    /// Computes the action for one observation (the numerical contract of
    /// [`crate::quant`]). On a Cortex-M4 the packed assembly kernels (`quant/dsp.rs`)
    /// where the shape allows, elsewhere the portable integer path: the same bits either
    /// way. Allocates nothing, cannot panic.
    #[inline]
    pub fn forward(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        #[cfg(perch_dsp)]
        {
            self.forward_packed::<super::dsp::Asm>(obs)
        }
        #[cfg(not(perch_dsp))]
        {
            self.forward_with(obs, true)
        }
    }

    /// [`QActorView::forward`] through the portable [`super::dot_i8`] on every target:
    /// the bit-exact reference.
    pub fn forward_portable(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        self.forward_with(obs, true)
    }

    /// The packed path of the Cortex-M4 (`quant/packed.rs`: its input layout, its
    /// order of products, its requantisation into int16 pairs) with the two DSP
    /// instructions emulated in Rust, on every target: what the tests hold to
    /// [`QActorView::forward_portable`] where the assembly cannot run.
    pub fn forward_emulated(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        self.forward_packed::<Emulated>(obs)
    }

    /// The int8 path, one row at a time: `portable` forces [`super::dot_i8`], otherwise
    /// the Cortex-M4's unpacked `SMLAD` kernel where there is one.
    #[inline(always)]
    fn forward_with(&self, obs: &[f32; OBS], portable: bool) -> [f32; ACT] {
        let [act1, act2, _] = self.activations;
        let q0 = self.quantize_obs(obs);
        let q1 = hidden_layer(&self.layer1, self.requant1, &q0, act1, portable);
        let q2 = hidden_layer(&self.layer2, self.requant2, &q1, act2, portable);
        let mut acc = [0i32; ACT];
        let l3 = &self.layer3;
        map_rows(
            l3.weights,
            l3.bias,
            &q2,
            l3.bias,
            &mut acc,
            |a, _| a,
            portable,
        );
        self.output(&acc)
    }

    /// The packed path with kernels `K` where every layer allows it (hidden ReLU, sizes
    /// multiples of 4; the first layer may be unpacked, e.g. 9 observations), otherwise
    /// [`QActorView::forward_with`].
    #[inline(always)]
    fn forward_packed<K: Kernels>(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        let [act1, act2, _] = self.activations;
        if !packable(H1, H2) || act2 != Activation::Relu {
            return self.forward_unpacked(obs);
        }
        let q0 = self.quantize_obs(obs);
        let mut p1 = Pairs::<H1>::ZERO;
        let l1 = &self.layer1;
        if act1 == Activation::Relu && packable(OBS, H1) {
            K::hidden_relu(
                l1.weights,
                l1.bias,
                self.requant1,
                &Pairs::pack(&q0),
                &mut p1,
            );
        } else {
            p1 = Pairs::pack(&hidden_layer(l1, self.requant1, &q0, act1, false));
        }
        let mut p2 = Pairs::<H2>::ZERO;
        let l2 = &self.layer2;
        K::hidden_relu(l2.weights, l2.bias, self.requant2, &p1, &mut p2);
        let mut acc = [0i32; ACT];
        for ((a, row), b) in acc
            .iter_mut()
            .zip(self.layer3.weights)
            .zip(self.layer3.bias)
        {
            *a = K::row(row, &p2, *b);
        }
        self.output(&acc)
    }

    /// [`QActorView::forward_with`] on the Cortex-M4's unpacked kernel, in a frame of its
    /// own: inlined into the packed path, its buffers would add to the packed ones' stack.
    #[inline(never)]
    fn forward_unpacked(&self, obs: &[f32; OBS]) -> [f32; ACT] {
        self.forward_with(obs, false)
    }

    /// The output layer's accumulators to actions (step 4 of the contract).
    #[inline(always)]
    fn output(&self, acc: &[i32; ACT]) -> [f32; ACT] {
        let act3 = self.activations[2];
        let mut a = [0.0f32; ACT];
        for ((((a, acc), s), scale), offset) in a
            .iter_mut()
            .zip(acc)
            .zip(self.scale3)
            .zip(self.action_scale)
            .zip(self.action_offset)
        {
            *a = *scale * act3.apply(*acc as f32 * *s) + *offset;
        }
        a
    }
}

/// One hidden layer, unpacked: accumulate, then requantise with the activation's clamp
/// (ReLU: `[0, 127]`; the decoder admits only ReLU and identity, whose clamp is
/// `[-127, 127]`). The clamp is a constant of each loop, so the Cortex-M4 gets `USAT`.
#[inline(always)]
fn hidden_layer<const IN: usize, const OUT: usize>(
    layer: &QDenseRef<'_, IN, OUT>,
    requant: &[Requant; OUT],
    x: &[i8; IN],
    act: Activation,
    portable: bool,
) -> [i8; OUT] {
    let mut q = [0i8; OUT];
    let lo = hidden_floor(act).unwrap_or(-QMAX);
    let (w, b) = (layer.weights, layer.bias);
    if lo == 0 {
        let f = |acc: i32, r: &Requant| r.high(acc).clamp(0, QMAX) as i8;
        map_rows(w, b, x, requant, &mut q, f, portable);
    } else {
        let f = |acc: i32, r: &Requant| r.high(acc).clamp(-QMAX, QMAX) as i8;
        map_rows(w, b, x, requant, &mut q, f, portable);
    }
    q
}
