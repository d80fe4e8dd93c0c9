//! The int8 blob: format version 2 with data type [`DataType::Int8`], holding a
//! [`QActor`] (the scheme and its numerical contract are in [`crate::quant`]).
//!
//! Layout (byte offsets in `docs/blob-format.md`):
//!
//! ```text
//! MAGIC (4) | VERSION_TYPED u16 LE (2) | data type 01 (1) | header (postcard, as v1) |
//! body: 4-byte arrays (f32/i32 LE), then int8 weights | CRC-32 LE (4)
//! ```
//!
//! The body's arrays, in this order, with nothing between them ([`Field`] names them):
//! mean and std (`obs` f32 each, only if normalised), `Range(0)` (`obs` f32), then for
//! each layer `k` its `WeightScale(k)` (`out` f32), `Bias(k)` (`out` i32) and, for the
//! hidden layers, `Range(k)` (`out` f32), then `ActionScale` and `ActionOffset` (`act`
//! f32 each), then `Weights(1..=3)` as int8 bytes, row-major `[out][in]`. The 4-byte
//! arrays come first so that they stay together; the weights need no alignment.
//!
//! Invariants (as for version 1): encoding is deterministic, encoder and decoder check
//! the same rules, decoding never panics or allocates and validates everything before
//! its first write, so **on any error the destination is untouched**. The rules beyond
//! version 1's: every range and weight scale finite and > 0 ([`Error::BlobZeroRange`],
//! [`Error::BlobNonPositiveScale`]), every hidden row's requantisation representable
//! ([`Error::BlobScaleOutOfRange`]), every bias within the accumulator bound
//! ([`Error::BlobBiasOutOfRange`]), hidden activations ReLU or identity
//! ([`Error::BlobUnsupportedActivation`]), and every layer input at most [`MAX_IN`].

use super::{
    CRC_LEN, DataType, Field, Header, MAX_HEADER_LEN, Meta, NormalisationSpec, PREFIX_LEN,
    WireHeader, check_value, parse_as, take, wire_dims, write_blob, write_header,
};
use crate::Error;
use crate::mlp::{Activation, Normalisation, Shape};
use crate::quant::{QActor, QDense, hidden, hidden_floor};

/// The largest layer input an int8 blob may have: `IN · 128 · 127` must fit an int32
/// accumulator with room for a bias.
pub const MAX_IN: usize = (i32::MAX as usize) / (2 * 128 * 127);

/// Number of arrays in an int8 body.
const FIELDS: usize = 16;

/// Element type of one body array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Elem {
    F32,
    I32,
    I8,
}

impl Elem {
    const fn bytes(self) -> usize {
        match self {
            Elem::F32 | Elem::I32 => 4,
            Elem::I8 => 1,
        }
    }
}

/// The body's arrays: field, element type, number of elements; `None` on overflow or a
/// layer input over [`MAX_IN`].
const fn layout(shape: Shape, normalised: bool) -> Option<[(Field, Elem, usize); FIELDS]> {
    if shape.obs > MAX_IN || shape.h1 > MAX_IN || shape.h2 > MAX_IN {
        return None;
    }
    let norm = if normalised { shape.obs } else { 0 };
    let Some(w1) = shape.h1.checked_mul(shape.obs) else {
        return None;
    };
    let Some(w2) = shape.h2.checked_mul(shape.h1) else {
        return None;
    };
    let Some(w3) = shape.act.checked_mul(shape.h2) else {
        return None;
    };
    Some([
        (Field::NormMean, Elem::F32, norm),
        (Field::NormStd, Elem::F32, norm),
        (Field::Range(0), Elem::F32, shape.obs),
        (Field::WeightScale(1), Elem::F32, shape.h1),
        (Field::Bias(1), Elem::I32, shape.h1),
        (Field::Range(1), Elem::F32, shape.h1),
        (Field::WeightScale(2), Elem::F32, shape.h2),
        (Field::Bias(2), Elem::I32, shape.h2),
        (Field::Range(2), Elem::F32, shape.h2),
        (Field::WeightScale(3), Elem::F32, shape.act),
        (Field::Bias(3), Elem::I32, shape.act),
        (Field::ActionScale, Elem::F32, shape.act),
        (Field::ActionOffset, Elem::F32, shape.act),
        (Field::Weights(1), Elem::I8, w1),
        (Field::Weights(2), Elem::I8, w2),
        (Field::Weights(3), Elem::I8, w3),
    ])
}

/// Body length in bytes of an int8 blob of `shape`, or `None` (see [`layout`]).
pub(crate) const fn body_len(shape: Shape, normalised: bool) -> Option<usize> {
    let Some(fields) = layout(shape, normalised) else {
        return None;
    };
    let mut total: usize = 0;
    let mut rest: &[(Field, Elem, usize)] = &fields;
    while let [(_, elem, len), tail @ ..] = rest {
        let Some(bytes) = len.checked_mul(elem.bytes()) else {
            return None;
        };
        let Some(sum) = total.checked_add(bytes) else {
            return None;
        };
        total = sum;
        rest = tail;
    }
    Some(total)
}

/// The largest int8 blob of `shape` (normalised, longest task name, largest varints),
/// saturating at `usize::MAX`; `const`, for buffers sized at compile time.
pub const fn max_encoded_len(shape: Shape) -> usize {
    match body_len(shape, true) {
        Some(body) => body.saturating_add(PREFIX_LEN + 1 + MAX_HEADER_LEN + CRC_LEN),
        None => usize::MAX,
    }
}

/// One int8 layer given as slices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayerSpec<'a> {
    /// Row-major `[out][in]` int8 weights.
    pub weights: &'a [i8],
    /// `out` per-row weight scales (finite, > 0).
    pub scale: &'a [f32],
    /// `out` int32 biases, in units of the row's scale.
    pub bias: &'a [i32],
}

/// A runtime-shaped description of an int8 actor to encode. Borrowed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuantSpec<'a> {
    /// Layer sizes.
    pub shape: Shape,
    /// Activation after each layer (hidden: ReLU or identity).
    pub activations: [Activation; 3],
    /// Optional observation normalisation (applied before the input quantisation).
    pub normalisation: Option<NormalisationSpec<'a>>,
    /// Calibrated ranges of the three layers' inputs: `obs`, `h1`, `h2` values.
    pub ranges: [&'a [f32]; 3],
    /// The three layers.
    pub layers: [LayerSpec<'a>; 3],
    /// Per-dimension action scale, `act` values.
    pub action_scale: &'a [f32],
    /// Per-dimension action offset, `act` values.
    pub action_offset: &'a [f32],
    /// Training metadata.
    pub meta: &'a Meta,
}

impl<'a> QuantSpec<'a> {
    /// A spec borrowing a quantized actor's arrays.
    pub fn from_actor<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
        actor: &'a QActor<OBS, H1, H2, ACT>,
        meta: &'a Meta,
    ) -> Self {
        let layer = |w: &'a [i8], s: &'a [f32], b: &'a [i32]| LayerSpec {
            weights: w,
            scale: s,
            bias: b,
        };
        Self {
            shape: QActor::<OBS, H1, H2, ACT>::SHAPE,
            activations: actor.activations,
            normalisation: actor.normalisation.as_ref().map(|n| NormalisationSpec {
                mean: &n.mean,
                std: &n.std,
            }),
            ranges: [
                &actor.input_range,
                &actor.hidden1.range,
                &actor.hidden2.range,
            ],
            layers: [
                layer(
                    actor.layer1.weights.as_flattened(),
                    &actor.layer1.scale,
                    &actor.layer1.bias,
                ),
                layer(
                    actor.layer2.weights.as_flattened(),
                    &actor.layer2.scale,
                    &actor.layer2.bias,
                ),
                layer(
                    actor.layer3.weights.as_flattened(),
                    &actor.layer3.scale,
                    &actor.layer3.bias,
                ),
            ],
            action_scale: &actor.action_scale,
            action_offset: &actor.action_offset,
            meta,
        }
    }

    fn values(&self) -> [Values<'a>; FIELDS] {
        let (mean, std) = match self.normalisation {
            Some(n) => (n.mean, n.std),
            None => (&[][..], &[][..]),
        };
        let [r0, r1, r2] = self.ranges;
        let [l1, l2, l3] = self.layers;
        [
            Values::F32(mean),
            Values::F32(std),
            Values::F32(r0),
            Values::F32(l1.scale),
            Values::I32(l1.bias),
            Values::F32(r1),
            Values::F32(l2.scale),
            Values::I32(l2.bias),
            Values::F32(r2),
            Values::F32(l3.scale),
            Values::I32(l3.bias),
            Values::F32(self.action_scale),
            Values::F32(self.action_offset),
            Values::I8(l1.weights),
            Values::I8(l2.weights),
            Values::I8(l3.weights),
        ]
    }
}

/// One body array, as typed slices (encoding) or as wire bytes (decoding).
#[derive(Debug, Clone, Copy)]
enum Values<'a> {
    F32(&'a [f32]),
    I32(&'a [i32]),
    I8(&'a [i8]),
    Wire(&'a [u8], Elem),
}

impl Values<'_> {
    fn len(&self) -> usize {
        match *self {
            Values::F32(v) => v.len(),
            Values::I32(v) => v.len(),
            Values::I8(v) => v.len(),
            Values::Wire(b, Elem::I8) => b.len(),
            Values::Wire(b, _) => b.as_chunks::<4>().0.len(),
        }
    }

    fn f32_at(&self, i: usize) -> f32 {
        match *self {
            Values::F32(v) => v.get(i).copied().unwrap_or(0.0),
            Values::Wire(b, Elem::F32) => b
                .as_chunks::<4>()
                .0
                .get(i)
                .map_or(0.0, |c| f32::from_le_bytes(*c)),
            _ => 0.0,
        }
    }

    fn i32_at(&self, i: usize) -> i32 {
        match *self {
            Values::I32(v) => v.get(i).copied().unwrap_or(0),
            Values::Wire(b, Elem::I32) => b
                .as_chunks::<4>()
                .0
                .get(i)
                .map_or(0, |c| i32::from_le_bytes(*c)),
            _ => 0,
        }
    }

    /// Writes the values as little-endian bytes into `dst` (of exactly the right length).
    fn write(&self, dst: &mut [u8]) {
        match *self {
            Values::F32(v) => {
                for (d, v) in dst.as_chunks_mut::<4>().0.iter_mut().zip(v) {
                    *d = v.to_le_bytes();
                }
            }
            Values::I32(v) => {
                for (d, v) in dst.as_chunks_mut::<4>().0.iter_mut().zip(v) {
                    *d = v.to_le_bytes();
                }
            }
            Values::I8(v) => {
                for (d, v) in dst.iter_mut().zip(v) {
                    *d = v.to_le_bytes()[0];
                }
            }
            Values::Wire(b, _) => {
                for (d, b) in dst.iter_mut().zip(b) {
                    *d = *b;
                }
            }
        }
    }
}

/// The largest bias magnitude layer `k` (with `inputs` inputs) admits.
fn bias_bound(inputs: usize) -> i64 {
    // inputs ≤ MAX_IN, so the product is < 2^30.
    i64::from(i32::MAX).wrapping_sub((inputs as i64).wrapping_mul(128 * 127))
}

/// Every value rule of an int8 body (module doc), in field order, then the hidden rows'
/// requantisations; `fields` has the lengths of [`layout`].
fn check_fields(
    shape: Shape,
    activations: [Activation; 3],
    fields: &[(Field, Values<'_>); FIELDS],
) -> Result<(), Error> {
    let [act1, act2, _] = activations;
    for (layer, a) in [(1u8, act1), (2, act2)] {
        if hidden_floor(a).is_none() {
            return Err(Error::BlobUnsupportedActivation {
                layer,
                activation: a,
            });
        }
    }
    for (field, values) in fields {
        for index in 0..values.len() {
            match field {
                Field::Weights(_) => {}
                Field::Bias(k) => {
                    let inputs = match k {
                        1 => shape.obs,
                        2 => shape.h1,
                        _ => shape.h2,
                    };
                    let b = i64::from(values.i32_at(index));
                    if b.abs() > bias_bound(inputs) {
                        return Err(Error::BlobBiasOutOfRange {
                            field: *field,
                            index,
                        });
                    }
                }
                _ => {
                    let v = values.f32_at(index);
                    check_value(*field, index, v)?;
                    match field {
                        Field::Range(_) if v <= 0.0 => {
                            return Err(Error::BlobZeroRange {
                                field: *field,
                                index,
                            });
                        }
                        Field::WeightScale(_) if v <= 0.0 => {
                            return Err(Error::BlobNonPositiveScale {
                                field: *field,
                                index,
                            });
                        }
                        _ => {}
                    }
                }
            }
        }
    }
    // Hidden rows: (scale · 127) / range representable (checked on the values, as the
    // decoder computes them).
    for (layer, (scale, range)) in [(1u8, (3usize, 5usize)), (2, (6, 8))] {
        if let (Some((_, s)), Some((_, r))) = (fields.get(scale), fields.get(range)) {
            for index in 0..s.len() {
                let m = (s.f32_at(index) * 127.0) / r.f32_at(index);
                if crate::quant::Requant::from_f32(m).is_none() {
                    return Err(Error::BlobScaleOutOfRange {
                        field: Field::WeightScale(layer),
                        index,
                    });
                }
            }
        }
    }
    Ok(())
}

/// Validates a spec (shape, slice lengths, values) and serialises its header into
/// `scratch`; returns the header length and the total blob length.
fn prepare(
    spec: &QuantSpec<'_>,
    scratch: &mut [u8; MAX_HEADER_LEN],
) -> Result<(usize, usize), Error> {
    let [obs, h1, h2, act] = wire_dims(spec.shape)?;
    let normalised = spec.normalisation.is_some();
    let invalid = Error::BlobInvalidShape { shape: spec.shape };
    let lens = layout(spec.shape, normalised).ok_or(invalid)?;
    let values = spec.values();
    let mut fields = [(Field::NormMean, Values::F32(&[])); FIELDS];
    for ((slot, (field, _, expected)), v) in fields.iter_mut().zip(lens).zip(values) {
        if v.len() != expected {
            return Err(Error::BlobSpecLength {
                field,
                expected,
                found: v.len(),
            });
        }
        *slot = (field, v);
    }
    check_fields(spec.shape, spec.activations, &fields)?;
    let wire = WireHeader {
        obs,
        h1,
        h2,
        act,
        activations: spec.activations,
        normalised,
        task: spec.meta.task.as_str(),
        seed: spec.meta.seed,
        training_steps: spec.meta.training_steps,
    };
    let body = body_len(spec.shape, normalised).ok_or(invalid)?;
    // The prefix and the data-type byte before the header.
    write_header(&wire, scratch, PREFIX_LEN + 1, body, invalid)
}

/// The exact length [`encode`] would write for `spec`, after the same validation.
pub fn encoded_len(spec: &QuantSpec<'_>) -> Result<usize, Error> {
    let mut scratch = [0u8; MAX_HEADER_LEN];
    prepare(spec, &mut scratch).map(|(_, total)| total)
}

/// Encodes `spec` as a version-2 int8 blob into the front of `out`; returns the number
/// of bytes written. Validates first and writes nothing on error; deterministic.
pub fn encode(spec: &QuantSpec<'_>, out: &mut [u8]) -> Result<usize, Error> {
    let mut scratch = [0u8; MAX_HEADER_LEN];
    let (header_len, total) = prepare(spec, &mut scratch)?;
    let header = scratch
        .get(..header_len)
        .ok_or(Error::BlobMalformedHeader)?;
    let lens = layout(spec.shape, spec.normalisation.is_some())
        .ok_or(Error::BlobInvalidShape { shape: spec.shape })?;
    write_blob(out, total, Some(DataType::Int8), header, |rest| {
        for ((_, elem, len), v) in lens.iter().zip(spec.values()) {
            v.write(take(rest, len.checked_mul(elem.bytes())?)?);
        }
        Some(())
    })
}

/// Encodes a quantized actor; see [`encode`].
pub fn encode_actor<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    actor: &QActor<OBS, H1, H2, ACT>,
    meta: &Meta,
    out: &mut [u8],
) -> Result<usize, Error> {
    encode(&QuantSpec::from_actor(actor, meta), out)
}

/// Splits an int8 body into its arrays (wire bytes), in order.
fn body_fields<'a>(
    header: &Header,
    body: &'a [u8],
) -> Result<[(Field, Values<'a>); FIELDS], Error> {
    let shape = header.shape;
    let lens = layout(shape, header.normalised).ok_or(Error::BlobInvalidShape { shape })?;
    let mut out = [(Field::NormMean, Values::Wire(&[], Elem::F32)); FIELDS];
    let mut rest = body;
    for (o, (field, elem, len)) in out.iter_mut().zip(lens) {
        let bytes = len.checked_mul(elem.bytes()).ok_or(Error::BlobTruncated)?;
        let (head, tail) = rest.split_at_checked(bytes).ok_or(Error::BlobTruncated)?;
        *o = (field, Values::Wire(head, elem));
        rest = tail;
    }
    Ok(out)
}

/// Every value rule of a parsed int8 blob (for [`super::decode_any_header`]).
pub(crate) fn check(header: &Header, body: &[u8]) -> Result<(), Error> {
    check_fields(
        header.shape,
        header.activations,
        &body_fields(header, body)?,
    )
}

/// Validates an int8 blob and reports its header. `Ok` means [`decode_into`] a
/// [`QActor`] of `header.shape` succeeds; a float blob is
/// [`Error::BlobDataTypeMismatch`].
pub fn decode_header(bytes: &[u8]) -> Result<Header, Error> {
    let parsed = parse_as(bytes, DataType::Int8, None)?;
    check(&parsed.header, parsed.body)?;
    Ok(parsed.header)
}

/// Offset of the body (the first 4-byte array) from the start of an int8 blob of
/// `blob_len` bytes with this header, or `None` if the blob is shorter than its header
/// says. A blob placed so that `address + body_offset` is a multiple of 4 can be viewed
/// in place ([`crate::quant::QActorView`]).
pub fn body_offset(header: &Header, blob_len: usize) -> Option<usize> {
    let body = body_len(header.shape, header.normalised)?;
    blob_len.checked_sub(body.checked_add(CRC_LEN)?)
}

/// Every check of [`decode_into`] for an actor of shape `expected`, in its order; the
/// header and the body's arrays as wire bytes (in [`layout`] order, lengths checked).
pub(crate) fn validated(bytes: &[u8], expected: Shape) -> Result<(Header, [&[u8]; FIELDS]), Error> {
    let parsed = parse_as(bytes, DataType::Int8, Some(expected))?;
    let fields = body_fields(&parsed.header, parsed.body)?;
    check_fields(expected, parsed.header.activations, &fields)?;
    let wire = fields.map(|(_, v)| match v {
        Values::Wire(b, _) => b,
        _ => &[][..],
    });
    Ok((parsed.header, wire))
}

/// Decodes an int8 blob into `actor` in place (no allocation) and returns the header.
///
/// Checks in the order of `docs/blob-format.md`: structure (as [`super::decode_header`]),
/// data type ([`Error::BlobDataTypeMismatch`] for a float blob), shape
/// ([`Error::BlobShapeMismatch`]), then every value; on error `actor` is untouched.
pub fn decode_into<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &[u8],
    actor: &mut QActor<OBS, H1, H2, ACT>,
) -> Result<Header, Error> {
    let (header, fields) = validated(bytes, QActor::<OBS, H1, H2, ACT>::SHAPE)?;
    let lens = layout(header.shape, header.normalised).ok_or(Error::BlobInvalidShape {
        shape: header.shape,
    })?;
    let mut typed = [Values::Wire(&[], Elem::F32); FIELDS];
    for ((t, b), (_, elem, _)) in typed.iter_mut().zip(fields).zip(lens) {
        *t = Values::Wire(b, elem);
    }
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
    ] = typed;
    let f32_into = |dst: &mut [f32], src: Values<'_>| {
        for (i, d) in dst.iter_mut().enumerate() {
            *d = src.f32_at(i);
        }
    };
    let i32_into = |dst: &mut [i32], src: Values<'_>| {
        for (i, d) in dst.iter_mut().enumerate() {
            *d = src.i32_at(i);
        }
    };
    let i8_into = |dst: &mut [i8], src: Values<'_>| {
        if let Values::Wire(b, _) = src {
            for (d, b) in dst.iter_mut().zip(b) {
                *d = i8::from_le_bytes([*b]);
            }
        }
    };
    // The requantisations first (they were checked above, so these cannot fail; doing
    // them before any write keeps the actor untouched even if they did).
    let mut range1 = [0.0f32; H1];
    let mut scale1 = [0.0f32; H1];
    let mut range2 = [0.0f32; H2];
    let mut scale2 = [0.0f32; H2];
    f32_into(&mut range1, r1);
    f32_into(&mut scale1, s1);
    f32_into(&mut range2, r2);
    f32_into(&mut scale2, s2);
    let hidden1 = hidden(&scale1, &range1, 1)?;
    let hidden2 = hidden(&scale2, &range2, 2)?;

    // Validated: from here on nothing fails.
    actor.activations = header.activations;
    if header.normalised {
        let n = actor
            .normalisation
            .get_or_insert_with(Normalisation::identity);
        f32_into(&mut n.mean, mean);
        f32_into(&mut n.std, std);
    } else {
        actor.normalisation = None;
    }
    f32_into(&mut actor.input_range, r0);
    for (m, r) in actor.input_mult.iter_mut().zip(&actor.input_range) {
        *m = 127.0 / *r;
    }
    fill_layer(
        &mut actor.layer1,
        w1,
        s1,
        b1,
        &i8_into,
        &f32_into,
        &i32_into,
    );
    fill_layer(
        &mut actor.layer2,
        w2,
        s2,
        b2,
        &i8_into,
        &f32_into,
        &i32_into,
    );
    fill_layer(
        &mut actor.layer3,
        w3,
        s3,
        b3,
        &i8_into,
        &f32_into,
        &i32_into,
    );
    actor.hidden1 = hidden1;
    actor.hidden2 = hidden2;
    f32_into(&mut actor.action_scale, scale);
    f32_into(&mut actor.action_offset, offset);
    Ok(header)
}

fn fill_layer<const IN: usize, const OUT: usize>(
    layer: &mut QDense<IN, OUT>,
    w: Values<'_>,
    s: Values<'_>,
    b: Values<'_>,
    i8_into: &impl Fn(&mut [i8], Values<'_>),
    f32_into: &impl Fn(&mut [f32], Values<'_>),
    i32_into: &impl Fn(&mut [i32], Values<'_>),
) {
    i8_into(layer.weights.as_flattened_mut(), w);
    f32_into(&mut layer.scale, s);
    i32_into(&mut layer.bias, b);
}

#[cfg(test)]
mod tests;
