//! The exported policy file: a versioned, CRC-checked postcard blob of an actor.
//!
//! Layout (full specification with byte offsets in `docs/blob-format.md`):
//!
//! ```text
//! MAGIC "PRCH" (4) | VERSION u16 LE (2) | header (postcard) | body (f32 LE …) | CRC-32 LE (4)
//! ```
//!
//! The header holds the [`Shape`], the three [`Activation`]s, whether normalisation is
//! present, and the [`Meta`]data (task name of at most [`MAX_TASK_LEN`] bytes, seed,
//! training steps). The body holds the f32 arrays in the order of [`Field`]: mean, std
//! (only if normalised), then each layer's weights (row-major `[out][in]`) and bias, then
//! action scale and offset. postcard is not self-describing, so the blob carries its own
//! magic, version and shapes, and the body's lengths follow from the header alone.
//!
//! Invariants:
//! - Encoding is deterministic: the same spec gives the same bytes.
//! - Whatever [`encode`] writes, [`decode_header`] accepts, and vice versa: both check
//!   the same rules (non-zero shapes, finite values, positive std).
//! - Decoding never panics and never allocates. It checks, in this order, length of the
//!   fixed prefix, magic, version, CRC, header, body length, (for [`decode_into`]) the
//!   shape against the destination's const generics, and every value; only then does it
//!   write, so **on any error the destination actor is untouched**.
//! - The CRC is read from the last four bytes of the slice: pass exactly the blob's bytes
//!   (anything appended after the CRC shows up as [`Error::BlobBadCrc`]).

use crate::Error;
use crate::mlp::{Activation, Actor, Normalisation, Shape};
use crc::{CRC_32_ISO_HDLC, Crc};
use serde::{Deserialize, Serialize};

/// The four bytes every blob starts with.
pub const MAGIC: [u8; 4] = *b"PRCH";

/// The format version this code writes and the only one it reads.
pub const VERSION: u16 = 1;

/// Maximum length of [`Meta::task`] in bytes (UTF-8).
pub const MAX_TASK_LEN: usize = 32;

/// Bytes of magic and version before the postcard header.
pub const PREFIX_LEN: usize = MAGIC.len() + 2;

/// Bytes of the trailing CRC-32.
pub const CRC_LEN: usize = 4;

/// Upper bound on the postcard header's length: four `u32` varints (≤ 5 bytes each),
/// three activations (1 byte each), the normalisation flag (1), the task name (length
/// varint, 1 byte since [`MAX_TASK_LEN`] < 128, plus the bytes) and two `u64` varints
/// (≤ 10 bytes each).
pub const MAX_HEADER_LEN: usize = 4 * 5 + 3 + 1 + 1 + MAX_TASK_LEN + 2 * 10;

/// CRC-32/ISO-HDLC (the zlib/PNG CRC: poly 0x04C11DB7 reflected, init and xorout
/// 0xFFFFFFFF), over magic, version, header and body.
const CRC32: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// One f32 array of the body, in wire order; named in errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Field {
    /// Normalisation mean, `obs` values.
    NormMean,
    /// Normalisation standard deviation, `obs` values, each finite and > 0.
    NormStd,
    /// Weights of layer 1, 2 or 3, row-major `[out][in]`.
    Weights(u8),
    /// Bias of layer 1, 2 or 3, `out` values.
    Bias(u8),
    /// Action scale, `act` values.
    ActionScale,
    /// Action offset, `act` values.
    ActionOffset,
}

impl core::fmt::Display for Field {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Field::NormMean => f.write_str("normalisation mean"),
            Field::NormStd => f.write_str("normalisation std"),
            Field::Weights(l) => write!(f, "layer {l} weights"),
            Field::Bias(l) => write!(f, "layer {l} bias"),
            Field::ActionScale => f.write_str("action scale"),
            Field::ActionOffset => f.write_str("action offset"),
        }
    }
}

/// Training metadata carried in the header.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Meta {
    /// Task name, at most [`MAX_TASK_LEN`] bytes (may be empty).
    pub task: heapless::String<MAX_TASK_LEN>,
    /// The training run's seed.
    pub seed: u64,
    /// Environment steps the actor was trained for.
    pub training_steps: u64,
}

impl Meta {
    /// Metadata from a task name, failing with [`Error::BlobTaskTooLong`] if the name is
    /// longer than [`MAX_TASK_LEN`] bytes.
    pub fn new(task: &str, seed: u64, training_steps: u64) -> Result<Self, Error> {
        let mut name = heapless::String::new();
        name.push_str(task).map_err(|_| Error::BlobTaskTooLong {
            len: task.len(),
            max: MAX_TASK_LEN,
        })?;
        Ok(Self {
            task: name,
            seed,
            training_steps,
        })
    }
}

/// What [`decode_header`] reports: everything but the arrays.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// Format version (always [`VERSION`] for a successfully decoded blob).
    pub version: u16,
    /// Layer sizes.
    pub shape: Shape,
    /// Activation after each of the three layers.
    pub activations: [Activation; 3],
    /// Whether the body carries a normalisation mean and std.
    pub normalised: bool,
    /// Training metadata.
    pub meta: Meta,
}

/// Observation normalisation given as slices of `obs` values each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalisationSpec<'a> {
    /// Per-dimension mean.
    pub mean: &'a [f32],
    /// Per-dimension standard deviation (finite, > 0).
    pub std: &'a [f32],
}

/// One dense layer given as slices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayerSpec<'a> {
    /// Row-major `[out][in]` weights, `out · in` values.
    pub weights: &'a [f32],
    /// `out` bias values.
    pub bias: &'a [f32],
}

/// A runtime-shaped description of an actor to encode (the host trainer's hidden sizes are
/// flags, so it has no const-generic [`Actor`]). Borrowed; nothing is copied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlobSpec<'a> {
    /// Layer sizes; every slice below must have the length this implies.
    pub shape: Shape,
    /// Activation after each layer (DDPG: ReLU, ReLU, tanh).
    pub activations: [Activation; 3],
    /// Optional observation normalisation.
    pub normalisation: Option<NormalisationSpec<'a>>,
    /// The three dense layers, input to output.
    pub layers: [LayerSpec<'a>; 3],
    /// Per-dimension action scale, `act` values.
    pub action_scale: &'a [f32],
    /// Per-dimension action offset, `act` values.
    pub action_offset: &'a [f32],
    /// Training metadata.
    pub meta: &'a Meta,
}

impl<'a> BlobSpec<'a> {
    /// A spec borrowing a const-generic actor's arrays.
    pub fn from_actor<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
        actor: &'a Actor<OBS, H1, H2, ACT>,
        meta: &'a Meta,
    ) -> Self {
        Self {
            shape: Actor::<OBS, H1, H2, ACT>::SHAPE,
            activations: actor.activations,
            normalisation: actor.normalisation.as_ref().map(|n| NormalisationSpec {
                mean: &n.mean,
                std: &n.std,
            }),
            layers: [
                LayerSpec {
                    weights: actor.layer1.weights.as_flattened(),
                    bias: &actor.layer1.bias,
                },
                LayerSpec {
                    weights: actor.layer2.weights.as_flattened(),
                    bias: &actor.layer2.bias,
                },
                LayerSpec {
                    weights: actor.layer3.weights.as_flattened(),
                    bias: &actor.layer3.bias,
                },
            ],
            action_scale: &actor.action_scale,
            action_offset: &actor.action_offset,
            meta,
        }
    }

    /// The body's slices in wire order; absent normalisation gives empty slices.
    fn fields(&self) -> [(Field, &'a [f32]); 10] {
        let (mean, std) = match self.normalisation {
            Some(n) => (n.mean, n.std),
            None => (&[][..], &[][..]),
        };
        let [l1, l2, l3] = self.layers;
        [
            (Field::NormMean, mean),
            (Field::NormStd, std),
            (Field::Weights(1), l1.weights),
            (Field::Bias(1), l1.bias),
            (Field::Weights(2), l2.weights),
            (Field::Bias(2), l2.bias),
            (Field::Weights(3), l3.weights),
            (Field::Bias(3), l3.bias),
            (Field::ActionScale, self.action_scale),
            (Field::ActionOffset, self.action_offset),
        ]
    }
}

/// The postcard header as it is on the wire (field order is the format).
#[derive(Debug, Serialize, Deserialize)]
struct WireHeader<'a> {
    obs: u32,
    h1: u32,
    h2: u32,
    act: u32,
    activations: [Activation; 3],
    normalised: bool,
    task: &'a str,
    seed: u64,
    training_steps: u64,
}

/// The lengths of the body's fields in wire order, or `None` if one overflows `usize`.
const fn field_lens(shape: Shape, normalised: bool) -> Option<[(Field, usize); 10]> {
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
        (Field::NormMean, norm),
        (Field::NormStd, norm),
        (Field::Weights(1), w1),
        (Field::Bias(1), shape.h1),
        (Field::Weights(2), w2),
        (Field::Bias(2), shape.h2),
        (Field::Weights(3), w3),
        (Field::Bias(3), shape.act),
        (Field::ActionScale, shape.act),
        (Field::ActionOffset, shape.act),
    ])
}

/// Body length in bytes, or `None` on overflow.
const fn body_len(shape: Shape, normalised: bool) -> Option<usize> {
    let Some(fields) = field_lens(shape, normalised) else {
        return None;
    };
    let mut total: usize = 0;
    let mut i = 0;
    while i < fields.len() {
        let Some(sum) = total.checked_add(fields[i].1) else {
            return None;
        };
        total = sum;
        i += 1;
    }
    total.checked_mul(4)
}

/// The largest blob any actor of `shape` can encode to (normalisation present, longest
/// task name, largest varints), saturating at `usize::MAX`. `const`, so a buffer can be
/// sized at compile time:
///
/// ```
/// use perch_core::{blob, mlp::Actor};
/// static BLOB: [u8; blob::max_encoded_len(Actor::<4, 64, 64, 1>::SHAPE)] =
///     [0; blob::max_encoded_len(Actor::<4, 64, 64, 1>::SHAPE)];
/// assert!(BLOB.len() > 4 * (4 * 64 + 64 * 64 + 64));
/// ```
pub const fn max_encoded_len(shape: Shape) -> usize {
    match body_len(shape, true) {
        Some(body) => body.saturating_add(PREFIX_LEN + MAX_HEADER_LEN + CRC_LEN),
        None => usize::MAX,
    }
}

/// Checks one value of `field` at `index`: finite, and > 0 for a std.
fn check_value(field: Field, index: usize, v: f32) -> Result<(), Error> {
    if !v.is_finite() {
        return Err(Error::BlobNonFinite { field, index });
    }
    if field == Field::NormStd && v <= 0.0 {
        return Err(Error::BlobNonPositiveStd { index });
    }
    Ok(())
}

/// Converts a shape to its wire form, rejecting zero or over-`u32` dimensions.
fn wire_dims(shape: Shape) -> Result<[u32; 4], Error> {
    let invalid = Error::BlobInvalidShape { shape };
    let mut dims = [0u32; 4];
    for (d, s) in dims
        .iter_mut()
        .zip([shape.obs, shape.h1, shape.h2, shape.act])
    {
        *d = u32::try_from(s).map_err(|_| invalid)?;
        if *d == 0 {
            return Err(invalid);
        }
    }
    if max_encoded_len(shape) == usize::MAX {
        return Err(invalid);
    }
    Ok(dims)
}

/// Validates a spec and serialises its header into `scratch`, returning the header length
/// and the total blob length.
fn prepare(
    spec: &BlobSpec<'_>,
    scratch: &mut [u8; MAX_HEADER_LEN],
) -> Result<(usize, usize), Error> {
    let [obs, h1, h2, act] = wire_dims(spec.shape)?;
    let normalised = spec.normalisation.is_some();
    let invalid = Error::BlobInvalidShape { shape: spec.shape };
    let lens = field_lens(spec.shape, normalised).ok_or(invalid)?;
    for ((field, expected), (_, values)) in lens.iter().zip(spec.fields()) {
        if values.len() != *expected {
            return Err(Error::BlobSpecLength {
                field: *field,
                expected: *expected,
                found: values.len(),
            });
        }
        for (index, v) in values.iter().enumerate() {
            check_value(*field, index, *v)?;
        }
    }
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
    // Cannot fail: MAX_HEADER_LEN bounds every header (see its doc).
    let header_len = postcard::to_slice(&wire, scratch)
        .map_err(|_| Error::BlobMalformedHeader)?
        .len();
    let body = body_len(spec.shape, normalised).ok_or(invalid)?;
    let total = (PREFIX_LEN + header_len + CRC_LEN)
        .checked_add(body)
        .ok_or(invalid)?;
    Ok((header_len, total))
}

/// The exact length [`encode`] would write for `spec`, after the same validation.
pub fn encoded_len(spec: &BlobSpec<'_>) -> Result<usize, Error> {
    let mut scratch = [0u8; MAX_HEADER_LEN];
    prepare(spec, &mut scratch).map(|(_, total)| total)
}

/// Splits `n` bytes off the front of `rest`.
fn take<'b>(rest: &mut &'b mut [u8], n: usize) -> Option<&'b mut [u8]> {
    let (head, tail) = core::mem::take(rest).split_at_mut_checked(n)?;
    *rest = tail;
    Some(head)
}

/// Encodes `spec` into the front of `out` and returns the number of bytes written.
///
/// Validates first (shape, slice lengths, finite values, positive std) and writes nothing
/// on error. Deterministic: the same spec always gives the same bytes.
pub fn encode(spec: &BlobSpec<'_>, out: &mut [u8]) -> Result<usize, Error> {
    let mut scratch = [0u8; MAX_HEADER_LEN];
    let (header_len, total) = prepare(spec, &mut scratch)?;
    let too_small = Error::BlobBufferTooSmall {
        needed: total,
        available: out.len(),
    };
    let (blob, _) = out.split_at_mut_checked(total).ok_or(too_small)?;
    let (covered, crc_bytes) = blob
        .split_at_mut_checked(total - CRC_LEN)
        .ok_or(too_small)?;
    let mut rest = &mut *covered;
    take(&mut rest, MAGIC.len())
        .ok_or(too_small)?
        .copy_from_slice(&MAGIC);
    take(&mut rest, 2)
        .ok_or(too_small)?
        .copy_from_slice(&VERSION.to_le_bytes());
    let header = scratch.get(..header_len).ok_or(too_small)?;
    take(&mut rest, header_len)
        .ok_or(too_small)?
        .copy_from_slice(header);
    for (_, values) in spec.fields() {
        let dst = take(&mut rest, values.len() * 4).ok_or(too_small)?;
        // postcard encodes an f32 as its 4 little-endian IEEE-754 bytes.
        for (d, v) in dst.chunks_exact_mut(4).zip(values) {
            d.copy_from_slice(&v.to_le_bytes());
        }
    }
    let crc = CRC32.checksum(covered);
    crc_bytes.copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

/// Encodes a const-generic actor; see [`encode`].
pub fn encode_actor<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    actor: &Actor<OBS, H1, H2, ACT>,
    meta: &Meta,
    out: &mut [u8],
) -> Result<usize, Error> {
    encode(&BlobSpec::from_actor(actor, meta), out)
}

/// A structurally valid blob: prefix, CRC, header and body length checked.
struct Parsed<'a> {
    header: Header,
    body: &'a [u8],
}

fn postcard_error(e: postcard::Error) -> Error {
    if matches!(e, postcard::Error::DeserializeUnexpectedEnd) {
        Error::BlobTruncated
    } else {
        Error::BlobMalformedHeader
    }
}

/// Checks everything but the values: prefix, magic, version, CRC, header, body length.
fn parse(bytes: &[u8]) -> Result<Parsed<'_>, Error> {
    let (magic, rest) = bytes.split_first_chunk::<4>().ok_or(Error::BlobTruncated)?;
    if *magic != MAGIC {
        return Err(Error::BlobBadMagic);
    }
    let (version, rest) = rest.split_first_chunk::<2>().ok_or(Error::BlobTruncated)?;
    let version = u16::from_le_bytes(*version);
    if version != VERSION {
        return Err(Error::BlobUnsupportedVersion {
            found: version,
            supported: VERSION,
        });
    }
    let (payload, stored) = rest
        .split_last_chunk::<CRC_LEN>()
        .ok_or(Error::BlobTruncated)?;
    let stored = u32::from_le_bytes(*stored);
    let mut digest = CRC32.digest();
    digest.update(&MAGIC);
    digest.update(&version.to_le_bytes());
    digest.update(payload);
    let computed = digest.finalize();
    if stored != computed {
        return Err(Error::BlobBadCrc { stored, computed });
    }
    let (wire, body) =
        postcard::take_from_bytes::<WireHeader<'_>>(payload).map_err(postcard_error)?;
    let meta = Meta::new(wire.task, wire.seed, wire.training_steps)?;
    let dim = |d: u32| usize::try_from(d).unwrap_or(usize::MAX);
    let shape = Shape::new(dim(wire.obs), dim(wire.h1), dim(wire.h2), dim(wire.act));
    wire_dims(shape)?;
    let expected = body_len(shape, wire.normalised).ok_or(Error::BlobInvalidShape { shape })?;
    if body.len() < expected {
        return Err(Error::BlobTruncated);
    }
    if body.len() > expected {
        return Err(Error::BlobTrailingBytes {
            extra: body.len() - expected,
        });
    }
    Ok(Parsed {
        header: Header {
            version,
            shape,
            activations: wire.activations,
            normalised: wire.normalised,
            meta,
        },
        body,
    })
}

/// Splits the body into its fields' byte slices, in wire order.
fn body_fields<'a>(header: &Header, body: &'a [u8]) -> Result<[(Field, &'a [u8]); 10], Error> {
    let shape = header.shape;
    let lens = field_lens(shape, header.normalised).ok_or(Error::BlobInvalidShape { shape })?;
    let mut out = [(Field::NormMean, &[][..]); 10];
    let mut rest = body;
    for (o, (field, len)) in out.iter_mut().zip(lens) {
        let (head, tail) = rest
            .split_at_checked(len.checked_mul(4).ok_or(Error::BlobTruncated)?)
            .ok_or(Error::BlobTruncated)?;
        *o = (field, head);
        rest = tail;
    }
    Ok(out)
}

fn f32s(bytes: &[u8]) -> impl Iterator<Item = f32> + '_ {
    bytes
        .as_chunks::<4>()
        .0
        .iter()
        .map(|b| f32::from_le_bytes(*b))
}

/// Checks every value of the body (finite, positive std).
fn check_body(fields: &[(Field, &[u8]); 10]) -> Result<(), Error> {
    for (field, bytes) in fields {
        for (index, v) in f32s(bytes).enumerate() {
            check_value(*field, index, v)?;
        }
    }
    Ok(())
}

/// Validates a whole blob and reports its header, so a host tool can pick the right
/// const-generic [`Actor`] type. `Ok` here means [`decode_into`] an actor of
/// `header.shape` succeeds.
pub fn decode_header(bytes: &[u8]) -> Result<Header, Error> {
    let parsed = parse(bytes)?;
    check_body(&body_fields(&parsed.header, parsed.body)?)?;
    Ok(parsed.header)
}

/// Decodes a blob into `actor` in place, streaming the f32s straight into its arrays (no
/// copy of the actor on the stack, no allocation), and returns the header.
///
/// Everything is validated before the first write, so on error `actor` is untouched. A
/// blob of another shape fails with [`Error::BlobShapeMismatch`] naming both shapes.
pub fn decode_into<const OBS: usize, const H1: usize, const H2: usize, const ACT: usize>(
    bytes: &[u8],
    actor: &mut Actor<OBS, H1, H2, ACT>,
) -> Result<Header, Error> {
    let parsed = parse(bytes)?;
    let expected = Actor::<OBS, H1, H2, ACT>::SHAPE;
    if parsed.header.shape != expected {
        return Err(Error::BlobShapeMismatch {
            expected,
            found: parsed.header.shape,
        });
    }
    let fields = body_fields(&parsed.header, parsed.body)?;
    check_body(&fields)?;

    // Validated: from here on nothing fails.
    actor.activations = parsed.header.activations;
    let [mean, std, w1, b1, w2, b2, w3, b3, scale, offset] = fields.map(|(_, b)| b);
    let fill = |dst: &mut [f32], src: &[u8]| {
        for (d, v) in dst.iter_mut().zip(f32s(src)) {
            *d = v;
        }
    };
    if parsed.header.normalised {
        let n = actor
            .normalisation
            .get_or_insert_with(Normalisation::identity);
        fill(&mut n.mean, mean);
        fill(&mut n.std, std);
    } else {
        actor.normalisation = None;
    }
    fill(actor.layer1.weights.as_flattened_mut(), w1);
    fill(&mut actor.layer1.bias, b1);
    fill(actor.layer2.weights.as_flattened_mut(), w2);
    fill(&mut actor.layer2.bias, b2);
    fill(actor.layer3.weights.as_flattened_mut(), w3);
    fill(&mut actor.layer3.bias, b3);
    fill(&mut actor.action_scale, scale);
    fill(&mut actor.action_offset, offset);
    Ok(parsed.header)
}
