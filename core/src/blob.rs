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
//!   fixed prefix, magic, version, CRC, data type (version 2), header, body length, (for [`decode_into`]) the
//!   shape against the destination's const generics, and every value; only then does it
//!   write, so **on any error the destination actor is untouched**.
//! - The CRC is read from the last four bytes of the slice: pass exactly the blob's bytes.
//!   When it does not match, the unverified header tells a cut or extended file from a
//!   corrupt one: a header that describes a blob of another length gives
//!   [`Error::BlobLengthMismatch`], a header cut short [`Error::BlobTruncated`], anything
//!   else [`Error::BlobBadCrc`]. No value of an unverified header is used otherwise.
//!
//! Versions: [`VERSION`] 1 is the float format above, which the float encoder still
//! writes. [`VERSION_TYPED`] 2 adds one [`DataType`] byte after the version (before the
//! postcard header, which is unchanged): [`DataType::F32`] has version 1's body,
//! [`DataType::Int8`] the quantized body of [`int8`]. The float readers
//! ([`decode_header`], [`decode_into`]) read versions 1 and 2-f32 and refuse a quantized
//! blob with [`Error::BlobDataTypeMismatch`]; [`int8::decode_into`] is the reverse;
//! [`decode_any_header`] validates a blob of either data type.

use crate::Error;
use crate::mlp::{Activation, Actor, Normalisation, Shape};
use crc::{CRC_32_ISO_HDLC, Crc};
use serde::{Deserialize, Serialize};

pub mod int8;

/// The four bytes every blob starts with.
pub const MAGIC: [u8; 4] = *b"PRCH";

/// Format version 1, the float format: the version the float encoder writes.
pub const VERSION: u16 = 1;

/// Format version 2: a [`DataType`] byte follows the version (written for int8 blobs).
pub const VERSION_TYPED: u16 = 2;

/// The newest version this code reads (it reads every version from 1 to this one).
pub const NEWEST_VERSION: u16 = VERSION_TYPED;

/// The element type of a blob's weights: byte 6 of a version-2 blob; version 1 is
/// always [`DataType::F32`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataType {
    /// f32 weights: version 1's body (byte `00`).
    F32,
    /// Symmetric int8 weights with per-row scales and calibrated activation ranges
    /// ([`int8`]; byte `01`).
    Int8,
}

impl DataType {
    /// The data-type byte of a version-2 blob.
    pub const fn byte(self) -> u8 {
        match self {
            DataType::F32 => 0,
            DataType::Int8 => 1,
        }
    }

    /// The data type of a version-2 data-type byte, or
    /// [`Error::BlobUnsupportedDataType`].
    pub const fn from_byte(b: u8) -> Result<Self, Error> {
        match b {
            0 => Ok(DataType::F32),
            1 => Ok(DataType::Int8),
            found => Err(Error::BlobUnsupportedDataType { found }),
        }
    }
}

impl core::fmt::Display for DataType {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            DataType::F32 => "f32",
            DataType::Int8 => "int8",
        })
    }
}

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
pub(crate) const CRC32: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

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
    /// Int8 blobs: the calibrated range (largest magnitude) of layer `k`'s input, one
    /// value per input unit (`0`: the normalised observation; `1`, `2`: the hidden
    /// layers' outputs), each finite and > 0.
    Range(u8),
    /// Int8 blobs: the per-output-row weight scale of layer 1, 2 or 3, each finite and > 0.
    WeightScale(u8),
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
            Field::Range(0) => f.write_str("input range"),
            Field::Range(l) => write!(f, "layer {l} output range"),
            Field::WeightScale(l) => write!(f, "layer {l} weight scale"),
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
    /// Format version ([`VERSION`] or [`VERSION_TYPED`]).
    pub version: u16,
    /// The weights' data type ([`DataType::F32`] for every version-1 blob).
    pub data_type: DataType,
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
pub(crate) struct WireHeader<'a> {
    pub(crate) obs: u32,
    pub(crate) h1: u32,
    pub(crate) h2: u32,
    pub(crate) act: u32,
    pub(crate) activations: [Activation; 3],
    pub(crate) normalised: bool,
    pub(crate) task: &'a str,
    pub(crate) seed: u64,
    pub(crate) training_steps: u64,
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
    let mut rest: &[(Field, usize)] = &fields;
    while let [(_, len), tail @ ..] = rest {
        let Some(sum) = total.checked_add(*len) else {
            return None;
        };
        total = sum;
        rest = tail;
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
pub(crate) fn check_value(field: Field, index: usize, v: f32) -> Result<(), Error> {
    if !v.is_finite() {
        return Err(Error::BlobNonFinite { field, index });
    }
    if field == Field::NormStd && v <= 0.0 {
        return Err(Error::BlobNonPositiveStd { index });
    }
    Ok(())
}

/// Converts a shape to its wire form, rejecting zero or over-`u32` dimensions.
pub(crate) fn wire_dims(shape: Shape) -> Result<[u32; 4], Error> {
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
    let body = body_len(spec.shape, normalised).ok_or(invalid)?;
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
    write_header(&wire, scratch, PREFIX_LEN, body, invalid)
}

/// Serialises `wire` into `scratch`; returns the header length and the total blob length
/// with `prefix` bytes before the header, `body` after it and the CRC (`invalid` if the
/// total overflows). Shared by the float and int8 encoders.
pub(crate) fn write_header(
    wire: &WireHeader<'_>,
    scratch: &mut [u8; MAX_HEADER_LEN],
    prefix: usize,
    body: usize,
    invalid: Error,
) -> Result<(usize, usize), Error> {
    // Cannot fail: MAX_HEADER_LEN bounds every header (see its doc).
    let header_len = postcard::to_slice(wire, scratch)
        .map_err(|_| Error::BlobMalformedHeader)?
        .len();
    let total = header_len
        .checked_add(prefix)
        .and_then(|n| n.checked_add(CRC_LEN))
        .and_then(|n| n.checked_add(body))
        .ok_or(invalid)?;
    Ok((header_len, total))
}

/// The exact length [`encode`] would write for `spec`, after the same validation.
pub fn encoded_len(spec: &BlobSpec<'_>) -> Result<usize, Error> {
    let mut scratch = [0u8; MAX_HEADER_LEN];
    prepare(spec, &mut scratch).map(|(_, total)| total)
}

/// Splits `n` bytes off the front of `rest`.
pub(crate) fn take<'b>(rest: &mut &'b mut [u8], n: usize) -> Option<&'b mut [u8]> {
    let (head, tail) = core::mem::take(rest).split_at_mut_checked(n)?;
    *rest = tail;
    Some(head)
}

/// Writes a blob of `total` bytes to the front of `out`: [`MAGIC`], the version
/// ([`VERSION`] without a `data_type`, else [`VERSION_TYPED`] and the data-type byte),
/// `header`, the body `write_body` writes into the bytes between the header and the CRC
/// (`None` from it: the buffer is too small), and the CRC of everything before it.
/// Returns `total`. The one framing of both encoders.
pub(crate) fn write_blob(
    out: &mut [u8],
    total: usize,
    data_type: Option<DataType>,
    header: &[u8],
    write_body: impl FnOnce(&mut &mut [u8]) -> Option<()>,
) -> Result<usize, Error> {
    let too_small = Error::BlobBufferTooSmall {
        needed: total,
        available: out.len(),
    };
    let (blob, _) = out.split_at_mut_checked(total).ok_or(too_small)?;
    let (covered, crc_bytes) = blob.split_last_chunk_mut::<CRC_LEN>().ok_or(too_small)?;
    let mut rest = &mut *covered;
    let version = match data_type {
        None => VERSION,
        Some(_) => VERSION_TYPED,
    };
    take(&mut rest, MAGIC.len())
        .ok_or(too_small)?
        .copy_from_slice(&MAGIC);
    take(&mut rest, 2)
        .ok_or(too_small)?
        .copy_from_slice(&version.to_le_bytes());
    if let Some(data_type) = data_type {
        take(&mut rest, 1)
            .ok_or(too_small)?
            .copy_from_slice(&[data_type.byte()]);
    }
    take(&mut rest, header.len())
        .ok_or(too_small)?
        .copy_from_slice(header);
    write_body(&mut rest).ok_or(too_small)?;
    *crc_bytes = CRC32.checksum(covered).to_le_bytes();
    Ok(total)
}

/// Encodes `spec` into the front of `out` and returns the number of bytes written.
///
/// Validates first (shape, slice lengths, finite values, positive std) and writes nothing
/// on error. Deterministic: the same spec always gives the same bytes.
pub fn encode(spec: &BlobSpec<'_>, out: &mut [u8]) -> Result<usize, Error> {
    let mut scratch = [0u8; MAX_HEADER_LEN];
    let (header_len, total) = prepare(spec, &mut scratch)?;
    let header = scratch
        .get(..header_len)
        .ok_or(Error::BlobMalformedHeader)?;
    write_blob(out, total, None, header, |rest| {
        for (_, values) in spec.fields() {
            let dst = take(rest, values.len().checked_mul(4)?)?;
            // postcard encodes an f32 as its 4 little-endian IEEE-754 bytes.
            for (d, v) in dst.chunks_exact_mut(4).zip(values) {
                d.copy_from_slice(&v.to_le_bytes());
            }
        }
        Some(())
    })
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
pub(crate) struct Parsed<'a> {
    pub(crate) header: Header,
    pub(crate) body: &'a [u8],
}

fn postcard_error(e: postcard::Error) -> Error {
    if matches!(e, postcard::Error::DeserializeUnexpectedEnd) {
        Error::BlobTruncated
    } else {
        Error::BlobMalformedHeader
    }
}

/// What follows a blob's prefix, read without the CRC check: the data type, the
/// header, the body as given and the body's length by the header.
struct Unsealed<'a> {
    data_type: DataType,
    wire: WireHeader<'a>,
    meta: Meta,
    shape: Shape,
    body: &'a [u8],
    expected: usize,
}

/// Reads `payload` (everything between the version and the CRC) of a blob of
/// `version` (1 or 2): data type, header, meta, shape and the body length it implies.
fn unseal(version: u16, payload: &[u8]) -> Result<Unsealed<'_>, Error> {
    let (data_type, payload) = if version == VERSION {
        (DataType::F32, payload)
    } else {
        let (b, rest) = payload.split_first().ok_or(Error::BlobTruncated)?;
        (DataType::from_byte(*b)?, rest)
    };
    let (wire, body) =
        postcard::take_from_bytes::<WireHeader<'_>>(payload).map_err(postcard_error)?;
    let meta = Meta::new(wire.task, wire.seed, wire.training_steps)?;
    let dim = |d: u32| usize::try_from(d).unwrap_or(usize::MAX);
    let shape = Shape::new(dim(wire.obs), dim(wire.h1), dim(wire.h2), dim(wire.act));
    wire_dims(shape)?;
    let expected = match data_type {
        DataType::F32 => body_len(shape, wire.normalised),
        DataType::Int8 => int8::body_len(shape, wire.normalised),
    }
    .ok_or(Error::BlobInvalidShape { shape })?;
    Ok(Unsealed {
        data_type,
        wire,
        meta,
        shape,
        body,
        expected,
    })
}

/// The error for a blob of `len` bytes whose CRC does not match: when its (unverified)
/// header can be read and describes a blob of another length, the file was cut short or
/// extended ([`Error::BlobLengthMismatch`]); when the header itself is cut short in an
/// input too short to hold the longest header, [`Error::BlobTruncated`]; otherwise the content is corrupt ([`Error::BlobBadCrc`]).
fn crc_error(len: usize, version: u16, payload: &[u8], stored: u32, computed: u32) -> Error {
    let bad_crc = Error::BlobBadCrc { stored, computed };
    match unseal(version, payload) {
        Ok(u) => {
            // `len` less the body as given is the prefix, header and CRC.
            let described = len
                .checked_sub(u.body.len())
                .and_then(|n| n.checked_add(u.expected));
            match described {
                Some(described) if described != len => Error::BlobLengthMismatch { len, described },
                _ => bad_crc,
            }
        }
        // Cut within its header: only an input shorter than the longest header can be
        // (a corrupt string length runs past the end of longer ones too).
        Err(Error::BlobTruncated) if payload.len() <= MAX_HEADER_LEN => Error::BlobTruncated,
        Err(_) => bad_crc,
    }
}

/// Checks everything but the values: prefix, magic, version, CRC, header, body length.
pub(crate) fn parse(bytes: &[u8]) -> Result<Parsed<'_>, Error> {
    let (magic, rest) = bytes.split_first_chunk::<4>().ok_or(Error::BlobTruncated)?;
    if *magic != MAGIC {
        return Err(Error::BlobBadMagic);
    }
    let (version, rest) = rest.split_first_chunk::<2>().ok_or(Error::BlobTruncated)?;
    let version = u16::from_le_bytes(*version);
    if version != VERSION && version != VERSION_TYPED {
        return Err(Error::BlobUnsupportedVersion {
            found: version,
            supported: NEWEST_VERSION,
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
        return Err(crc_error(bytes.len(), version, payload, stored, computed));
    }
    let u = unseal(version, payload)?;
    match u.body.len().checked_sub(u.expected) {
        None => return Err(Error::BlobTruncated),
        Some(0) => {}
        Some(extra) => return Err(Error::BlobTrailingBytes { extra }),
    }
    Ok(Parsed {
        header: Header {
            version,
            data_type: u.data_type,
            shape: u.shape,
            activations: u.wire.activations,
            normalised: u.wire.normalised,
            meta: u.meta,
        },
        body: u.body,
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

pub(crate) fn f32s(bytes: &[u8]) -> impl Iterator<Item = f32> + '_ {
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
///
/// A quantized blob is refused with [`Error::BlobDataTypeMismatch`] (after the checks of
/// its structure); [`decode_any_header`] accepts both.
pub fn decode_header(bytes: &[u8]) -> Result<Header, Error> {
    let parsed = parse_as(bytes, DataType::F32, None)?;
    check_body(&body_fields(&parsed.header, parsed.body)?)?;
    Ok(parsed.header)
}

/// Validates a whole blob of any data type this build reads (every value rule of its
/// data type included) and reports its header, whose [`Header::data_type`] says which
/// decoder takes it: [`decode_into`] for [`DataType::F32`], [`int8::decode_into`] for
/// [`DataType::Int8`].
pub fn decode_any_header(bytes: &[u8]) -> Result<Header, Error> {
    let parsed = parse(bytes)?;
    match parsed.header.data_type {
        DataType::F32 => check_body(&body_fields(&parsed.header, parsed.body)?)?,
        DataType::Int8 => {
            int8::check(&parsed.header, parsed.body)?;
        }
    }
    Ok(parsed.header)
}

/// Offset of the body from the start of a blob of `blob_len` bytes with this header,
/// whatever its data type ([`crate::view::body_offset`] for f32, [`int8::body_offset`]
/// for int8), or `None` if the blob is shorter than its header says. A blob placed so
/// that `address + offset` is a multiple of 4 can be read in place.
pub fn any_body_offset(header: &Header, blob_len: usize) -> Option<usize> {
    match header.data_type {
        DataType::F32 => crate::view::body_offset(header, blob_len),
        DataType::Int8 => int8::body_offset(header, blob_len),
    }
}

/// [`parse`] for the readers of one data type: a blob of another is
/// [`Error::BlobDataTypeMismatch`], and then, when `expected` is given, a blob of another
/// shape is [`Error::BlobShapeMismatch`] naming both.
pub(crate) fn parse_as(
    bytes: &[u8],
    data_type: DataType,
    expected: Option<Shape>,
) -> Result<Parsed<'_>, Error> {
    let parsed = parse(bytes)?;
    let found = parsed.header.data_type;
    if found != data_type {
        return Err(Error::BlobDataTypeMismatch {
            expected: data_type,
            found,
        });
    }
    match expected {
        Some(expected) if parsed.header.shape != expected => Err(Error::BlobShapeMismatch {
            expected,
            found: parsed.header.shape,
        }),
        _ => Ok(parsed),
    }
}

/// Validates a whole float blob exactly as [`decode_into`] does for an actor of shape
/// `expected` (same checks, same order, same errors) and returns its header with the
/// body's ten arrays as byte slices of `bytes`, in [`Field`] order (the normalisation's
/// two are empty when the blob has none). Nothing is copied: this is the input of the
/// zero-copy [`crate::view::ActorView`].
pub fn validated_fields(bytes: &[u8], expected: Shape) -> Result<(Header, [&[u8]; 10]), Error> {
    let parsed = parse_as(bytes, DataType::F32, Some(expected))?;
    let fields = body_fields(&parsed.header, parsed.body)?;
    check_body(&fields)?;
    Ok((parsed.header, fields.map(|(_, b)| b)))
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
    let parsed = parse_as(bytes, DataType::F32, Some(Actor::<OBS, H1, H2, ACT>::SHAPE))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::Dense;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;
    use std::boxed::Box;
    use std::format;
    use std::string::ToString;
    use std::vec;
    use std::vec::Vec;

    type Tiny = Actor<2, 3, 3, 1>;

    /// The golden actor: 2-3-3-1 with small dyadic weights (exact in f32), normalised.
    fn tiny() -> Tiny {
        Tiny {
            normalisation: Some(Normalisation {
                mean: [0.5, -0.25],
                std: [2.0, 0.125],
            }),
            layer1: Dense {
                weights: [[1.0, -1.0], [0.5, 0.25], [-2.0, 0.0]],
                bias: [0.0, 1.0, -0.5],
            },
            layer2: Dense {
                weights: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
                bias: [0.125, 0.0, 0.0],
            },
            layer3: Dense {
                weights: [[0.5, -0.5, 1.5]],
                bias: [0.0],
            },
            activations: Tiny::DDPG_ACTIVATIONS,
            action_scale: [2.0],
            action_offset: [-1.0],
        }
    }

    fn tiny_meta() -> Meta {
        Meta::new("pendulum", 7, 1000).unwrap()
    }

    fn tiny_blob() -> Vec<u8> {
        let mut buf = [0u8; max_encoded_len(Tiny::SHAPE)];
        let n = encode_actor(&tiny(), &tiny_meta(), &mut buf).unwrap();
        buf[..n].to_vec()
    }

    /// Recomputes the CRC of a (deliberately altered) blob so that the check behind it is
    /// reached.
    fn reseal(b: &mut [u8]) {
        let n = b.len() - CRC_LEN;
        let crc = CRC32.checksum(&b[..n]);
        b[n..].copy_from_slice(&crc.to_le_bytes());
    }

    /// A blob with an arbitrary header and body, built by hand (bypasses `encode`'s
    /// validation) and correctly sealed.
    fn raw_blob(header: &WireHeader<'_>, body: &[f32]) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&VERSION.to_le_bytes());
        let mut scratch = [0u8; 256];
        b.extend_from_slice(postcard::to_slice(header, &mut scratch).unwrap());
        for v in body {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&[0; CRC_LEN]);
        reseal(&mut b);
        b
    }

    fn tiny_wire(task: &str) -> WireHeader<'_> {
        WireHeader {
            obs: 2,
            h1: 3,
            h2: 3,
            act: 1,
            activations: Tiny::DDPG_ACTIVATIONS,
            normalised: false,
            task,
            seed: 0,
            training_steps: 0,
        }
    }

    /// Bit patterns of every value of an actor, in wire order (with a marker for
    /// normalisation presence), so equality is bit-for-bit (distinguishes −0.0, NaNs).
    fn bits<const O: usize, const H1: usize, const H2: usize, const A: usize>(
        a: &Actor<O, H1, H2, A>,
    ) -> Vec<u32> {
        let mut v = Vec::new();
        match &a.normalisation {
            Some(n) => {
                v.push(1);
                v.extend(n.mean.iter().chain(&n.std).map(|x| x.to_bits()));
            }
            None => v.push(0),
        }
        for s in [
            a.layer1.weights.as_flattened(),
            &a.layer1.bias,
            a.layer2.weights.as_flattened(),
            &a.layer2.bias,
            a.layer3.weights.as_flattened(),
            &a.layer3.bias,
            &a.action_scale,
            &a.action_offset,
        ] {
            v.extend(s.iter().map(|x| x.to_bits()));
        }
        v
    }

    /// Golden bytes of `tiny_blob()`, derived once from this implementation and checked
    /// independently (field by field against docs/blob-format.md, and the CRC with
    /// Python's `zlib.crc32`). They ARE the format: if this test fails, the wire format
    /// changed, which requires bumping `VERSION` and documenting the change, not editing
    /// these bytes.
    #[rustfmt::skip]
    const GOLDEN: &[u8] = &[
        0x50, 0x52, 0x43, 0x48,             // magic "PRCH"
        0x01, 0x00,                         // version 1, u16 LE
        0x02, 0x03, 0x03, 0x01,             // shape 2-3-3-1 (varint u32)
        0x01, 0x01, 0x02,                   // activations Relu, Relu, Tanh
        0x01,                               // normalised = true
        0x08, b'p', b'e', b'n', b'd', b'u', b'l', b'u', b'm', // task: len 8 + UTF-8
        0x07,                               // seed 7 (varint)
        0xe8, 0x07,                         // training_steps 1000 (varint)
        0x00, 0x00, 0x00, 0x3f, 0x00, 0x00, 0x80, 0xbe, // mean [0.5, -0.25]
        0x00, 0x00, 0x00, 0x40, 0x00, 0x00, 0x00, 0x3e, // std [2, 0.125]
        0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x80, 0xbf, // W1 row 0 [1, -1]
        0x00, 0x00, 0x00, 0x3f, 0x00, 0x00, 0x80, 0x3e, // W1 row 1 [0.5, 0.25]
        0x00, 0x00, 0x00, 0xc0, 0x00, 0x00, 0x00, 0x00, // W1 row 2 [-2, 0]
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0xbf, // b1
        0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // W2 row 0
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0x00, // W2 row 1
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x80, 0xbf, // W2 row 2
        0x00, 0x00, 0x00, 0x3e, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // b2
        0x00, 0x00, 0x00, 0x3f, 0x00, 0x00, 0x00, 0xbf, 0x00, 0x00, 0xc0, 0x3f, // W3
        0x00, 0x00, 0x00, 0x00,             // b3 [0]
        0x00, 0x00, 0x00, 0x40,             // action scale [2]
        0x00, 0x00, 0x80, 0xbf,             // action offset [-1]
        0x13, 0xb4, 0x3c, 0xd4,             // CRC-32/ISO-HDLC 0xd43cb413, LE
    ];

    #[test]
    fn golden_bytes() {
        let b = tiny_blob();
        assert_eq!(b, GOLDEN);
        assert_eq!(
            encoded_len(&BlobSpec::from_actor(&tiny(), &tiny_meta())),
            Ok(154)
        );
        let h = decode_header(GOLDEN).unwrap();
        assert_eq!(h.shape, Shape::new(2, 3, 3, 1));
        assert_eq!(h.meta, tiny_meta());
        assert!(h.normalised);
    }

    #[test]
    fn postcard_f32_is_little_endian_ieee() {
        // The body is written with to_le_bytes, claimed to equal postcard's f32 encoding.
        for v in [0.0f32, -0.0, 1.5, -3.25e-7, f32::MAX, f32::MIN_POSITIVE] {
            let mut buf = [0u8; 4];
            assert_eq!(postcard::to_slice(&v, &mut buf).unwrap(), &v.to_le_bytes());
        }
    }

    fn random_actor<const O: usize, const H1: usize, const H2: usize, const A: usize>(
        rng: &mut Pcg64,
        a: &mut Actor<O, H1, H2, A>,
        normalised: bool,
    ) {
        let mut fill = |s: &mut [f32]| {
            for v in s {
                // Random bit patterns of finite values, including subnormals and −0.0.
                *v = loop {
                    let x = f32::from_bits(rng.random());
                    if x.is_finite() {
                        break x;
                    }
                };
            }
        };
        fill(a.layer1.weights.as_flattened_mut());
        fill(&mut a.layer1.bias);
        fill(a.layer2.weights.as_flattened_mut());
        fill(&mut a.layer2.bias);
        fill(a.layer3.weights.as_flattened_mut());
        fill(&mut a.layer3.bias);
        fill(&mut a.action_scale);
        fill(&mut a.action_offset);
        a.normalisation = if normalised {
            let mut n = Normalisation::identity();
            fill(&mut n.mean);
            fill(&mut n.std);
            for s in &mut n.std {
                *s = s.abs().max(f32::MIN_POSITIVE);
            }
            Some(n)
        } else {
            None
        };
        a.activations = [Activation::Tanh, Activation::Identity, Activation::Relu];
    }

    #[test]
    fn round_trip_is_bit_exact_and_deterministic() {
        let mut rng = Pcg64::seed_from_u64(3);
        for case in 0..20 {
            let mut a = Actor::<3, 5, 4, 2>::zeroed();
            random_actor(&mut rng, &mut a, case % 2 == 0);
            let meta = Meta::new("case", case, u64::MAX - case).unwrap();
            let mut buf = [0u8; max_encoded_len(Actor::<3, 5, 4, 2>::SHAPE)];
            let n = encode_actor(&a, &meta, &mut buf).unwrap();
            // Decode into a destination that starts with the opposite normalisation state.
            let mut back = Actor::<3, 5, 4, 2>::zeroed();
            if case % 2 == 1 {
                back.normalisation = Some(Normalisation::identity());
            }
            let h = decode_into(&buf[..n], &mut back).unwrap();
            assert_eq!(bits(&back), bits(&a), "case {case}");
            assert_eq!(back.activations, a.activations);
            assert_eq!(h.meta, meta);
            assert_eq!(h.version, VERSION);
            // Deterministic: re-encoding either gives the same bytes.
            let mut again = [0u8; max_encoded_len(Actor::<3, 5, 4, 2>::SHAPE)];
            assert_eq!(encode_actor(&back, &meta, &mut again), Ok(n));
            assert_eq!(buf[..n], again[..n]);
        }
    }

    #[test]
    fn runtime_spec_encodes_like_the_actor() {
        // What the host trainer does: hidden sizes known only at run time, Vec storage.
        let (obs, h1, h2, act) = (2usize, 3usize, 3usize, 1usize);
        let a = tiny();
        let n = a.normalisation.as_ref().unwrap();
        let w1: Vec<f32> = a.layer1.weights.as_flattened().to_vec();
        let w2: Vec<f32> = a.layer2.weights.as_flattened().to_vec();
        let w3: Vec<f32> = a.layer3.weights.as_flattened().to_vec();
        let meta = tiny_meta();
        let spec = BlobSpec {
            shape: Shape::new(obs, h1, h2, act),
            activations: Tiny::DDPG_ACTIVATIONS,
            normalisation: Some(NormalisationSpec {
                mean: &n.mean,
                std: &n.std,
            }),
            layers: [
                LayerSpec {
                    weights: &w1,
                    bias: &a.layer1.bias,
                },
                LayerSpec {
                    weights: &w2,
                    bias: &a.layer2.bias,
                },
                LayerSpec {
                    weights: &w3,
                    bias: &a.layer3.bias,
                },
            ],
            action_scale: &a.action_scale,
            action_offset: &a.action_offset,
            meta: &meta,
        };
        let mut out = vec![0u8; encoded_len(&spec).unwrap()];
        assert_eq!(encode(&spec, &mut out), Ok(GOLDEN.len()));
        assert_eq!(out, GOLDEN);
    }

    #[test]
    #[cfg_attr(
        miri,
        ignore = "a 490 KB blob, too slow under Miri; the same code runs on the small blobs"
    )]
    fn paper_actor_round_trips_in_place_on_the_heap() {
        type Paper = Actor<4, 400, 300, 1>;
        let mut rng = Pcg64::seed_from_u64(11);
        let mut a: Box<Paper> = Box::default();
        random_actor(&mut rng, &mut a, true);
        let meta = Meta::new("InvertedPendulum-v5", 1, 1_000_000).unwrap();
        let mut buf = vec![0u8; max_encoded_len(Paper::SHAPE)];
        let n = encode_actor(&*a, &meta, &mut buf).unwrap();
        assert!(n <= buf.len() && n > 490_000, "{n}");
        let mut back: Box<Paper> = Box::default();
        decode_into(&buf[..n], &mut *back).unwrap();
        assert!(bits(&*back) == bits(&*a));
    }

    #[test]
    fn every_truncation_is_an_error() {
        let b = tiny_blob();
        for len in 0..b.len() {
            let mut dst = tiny();
            let before = bits(&dst);
            assert!(decode_header(&b[..len]).is_err(), "len {len}");
            assert!(decode_into(&b[..len], &mut dst).is_err(), "len {len}");
            assert_eq!(bits(&dst), before);
        }
        assert_eq!(decode_header(&b[..3]), Err(Error::BlobTruncated));
        assert_eq!(decode_header(&b[..5]), Err(Error::BlobTruncated));
        assert_eq!(decode_header(&b[..9]), Err(Error::BlobTruncated));
    }

    #[test]
    fn every_single_bit_flip_is_an_error() {
        let b = tiny_blob();
        let header_end = tiny_header_end(&b);
        // Under Miri every third byte (magic, version and body bytes all still flipped).
        for byte in (0..b.len()).step_by(if cfg!(miri) { 3 } else { 1 }) {
            for bit in 0..8 {
                let mut c = b.clone();
                c[byte] ^= 1 << bit;
                let e = decode_header(&c).unwrap_err();
                let mut dst = Tiny::zeroed();
                assert_eq!(decode_into(&c, &mut dst), Err(e));
                assert_eq!(dst, Tiny::zeroed());
                // A flipped header bit may make the unverified header describe another
                // length, or run past the input's end.
                let expected_kind = match byte {
                    0..4 => matches!(e, Error::BlobBadMagic),
                    4..6 => matches!(e, Error::BlobUnsupportedVersion { .. }),
                    _ if byte < header_end => matches!(
                        e,
                        Error::BlobBadCrc { .. }
                            | Error::BlobTruncated
                            | Error::BlobLengthMismatch { .. }
                    ),
                    _ => matches!(e, Error::BlobBadCrc { .. }),
                };
                assert!(expected_kind, "byte {byte} bit {bit}: {e:?}");
            }
        }
    }

    /// Where the tiny blob's body starts (the end of its header).
    fn tiny_header_end(b: &[u8]) -> usize {
        let h = decode_header(b).unwrap();
        b.len() - CRC_LEN - body_len(h.shape, h.normalised).unwrap()
    }

    #[test]
    fn appended_bytes_are_named_with_both_lengths() {
        let b = tiny_blob();
        for extra in [1, 2, 4, 100] {
            let mut c = b.clone();
            c.resize(b.len() + extra, 0x5a);
            assert_eq!(
                decode_header(&c),
                Err(Error::BlobLengthMismatch {
                    len: c.len(),
                    described: b.len()
                })
            );
        }
    }

    /// A corrupt task length that runs past the end of an input longer than any header
    /// is a corrupt blob, not a cut one.
    #[test]
    fn a_string_length_past_the_end_of_a_long_input_is_a_bad_crc() {
        let mut b = tiny_blob();
        assert!(
            b.len() > PREFIX_LEN + MAX_HEADER_LEN + CRC_LEN,
            "{}",
            b.len()
        );
        // The task's length varint follows the four dims, three activations and the flag.
        let at = PREFIX_LEN + 4 + 3 + 1;
        assert_eq!(usize::from(b[at]), tiny_meta().task.len());
        b[at] = 0xff;
        b[at + 1] = 0x7f; // 16,383 bytes
        assert!(matches!(decode_header(&b), Err(Error::BlobBadCrc { .. })));
    }

    /// A blob cut anywhere after its header names its own length; one cut within its
    /// header (or before its CRC could follow the header) is truncated. Neither is
    /// reported as a corrupt CRC.
    #[test]
    fn a_cut_blob_is_told_from_a_corrupt_one() {
        let b = tiny_blob();
        let header_end = tiny_header_end(&b);
        for len in 0..b.len() {
            let e = decode_header(&b[..len]).unwrap_err();
            if len >= header_end + CRC_LEN {
                assert_eq!(
                    e,
                    Error::BlobLengthMismatch {
                        len,
                        described: b.len()
                    },
                    "len {len}"
                );
            } else {
                assert_eq!(e, Error::BlobTruncated, "len {len}");
            }
        }
    }

    #[test]
    fn bad_magic_and_version() {
        let mut b = tiny_blob();
        b[0] = b'X';
        assert_eq!(decode_header(&b), Err(Error::BlobBadMagic));
        assert_eq!(decode_header(b"PR"), Err(Error::BlobTruncated));
        assert_eq!(decode_header(b"XY"), Err(Error::BlobTruncated));
        let mut b = tiny_blob();
        b[4] = 3;
        reseal(&mut b);
        assert_eq!(
            decode_header(&b),
            Err(Error::BlobUnsupportedVersion {
                found: 3,
                supported: 2
            })
        );
    }

    #[test]
    fn bad_crc_reports_both_values() {
        let mut b = tiny_blob();
        let last = b.len() - 1;
        b[last] ^= 0xff;
        assert_eq!(
            decode_header(&b),
            Err(Error::BlobBadCrc {
                stored: 0x2b3c_b413,
                computed: 0xd43c_b413
            })
        );
    }

    #[test]
    fn sealed_but_truncated_or_padded_body() {
        let body = [0.5f32; 26]; // 2-3-3-1 without normalisation needs 27 values
        let short = raw_blob(&tiny_wire(""), &body);
        assert_eq!(decode_header(&short), Err(Error::BlobTruncated));
        let long = raw_blob(&tiny_wire(""), &[0.5f32; 28]);
        assert_eq!(
            decode_header(&long),
            Err(Error::BlobTrailingBytes { extra: 4 })
        );
        let exact = raw_blob(&tiny_wire(""), &[0.5f32; 27]);
        assert!(decode_header(&exact).is_ok());
        // A header cut inside the postcard part (here: inside the task name).
        let mut cut = raw_blob(&tiny_wire("pendulum"), &[]);
        cut.truncate(PREFIX_LEN + 4 + 3 + 1 + 3);
        cut.extend_from_slice(&[0; CRC_LEN]);
        reseal(&mut cut);
        assert_eq!(decode_header(&cut), Err(Error::BlobTruncated));
    }

    #[test]
    fn malformed_header() {
        // Activation discriminant 7 does not exist.
        let mut b = tiny_blob();
        b[PREFIX_LEN + 4] = 7;
        reseal(&mut b);
        assert_eq!(decode_header(&b), Err(Error::BlobMalformedHeader));
        // normalised flag must be 0 or 1.
        let mut b = tiny_blob();
        b[PREFIX_LEN + 7] = 2;
        reseal(&mut b);
        assert_eq!(decode_header(&b), Err(Error::BlobMalformedHeader));
        // Task name not UTF-8.
        let mut b = tiny_blob();
        b[PREFIX_LEN + 9] = 0xff;
        reseal(&mut b);
        assert_eq!(decode_header(&b), Err(Error::BlobMalformedHeader));
    }

    #[test]
    fn task_name_length_is_bounded() {
        let long = "x".repeat(MAX_TASK_LEN + 1);
        assert_eq!(
            Meta::new(&long, 0, 0),
            Err(Error::BlobTaskTooLong { len: 33, max: 32 })
        );
        assert!(Meta::new(&long[1..], 0, 0).is_ok());
        let b = raw_blob(&tiny_wire(&long), &[0.5; 27]);
        assert_eq!(
            decode_header(&b),
            Err(Error::BlobTaskTooLong { len: 33, max: 32 })
        );
    }

    #[test]
    fn invalid_shapes() {
        let mut w = tiny_wire("");
        w.h2 = 0;
        let b = raw_blob(&w, &[]);
        let zero = Shape::new(2, 3, 0, 1);
        assert_eq!(
            decode_header(&b),
            Err(Error::BlobInvalidShape { shape: zero })
        );
        // A shape whose size overflows is rejected before any length arithmetic.
        let mut w = tiny_wire("");
        (w.obs, w.h1, w.h2) = (u32::MAX, u32::MAX, u32::MAX);
        let b = raw_blob(&w, &[]);
        assert!(matches!(
            decode_header(&b),
            Err(Error::BlobInvalidShape { .. })
        ));
        // Encoding a spec with a zero dimension.
        let meta = Meta::default();
        let spec = BlobSpec {
            shape: Shape::new(0, 1, 1, 1),
            activations: Tiny::DDPG_ACTIVATIONS,
            normalisation: None,
            layers: [LayerSpec {
                weights: &[],
                bias: &[],
            }; 3],
            action_scale: &[1.0],
            action_offset: &[0.0],
            meta: &meta,
        };
        assert_eq!(
            encoded_len(&spec),
            Err(Error::BlobInvalidShape { shape: spec.shape })
        );
    }

    #[test]
    fn shape_mismatch_names_both_shapes_and_leaves_actor_untouched() {
        let b = tiny_blob();
        let mut dst = Box::new(Actor::<4, 64, 64, 1>::zeroed());
        dst.layer2.bias[5] = 3.0;
        let before = dst.clone();
        let e = decode_into(&b, &mut *dst).unwrap_err();
        assert_eq!(
            e,
            Error::BlobShapeMismatch {
                expected: Shape::new(4, 64, 64, 1),
                found: Shape::new(2, 3, 3, 1)
            }
        );
        let msg = e.to_string();
        assert!(
            msg.contains("2-3-3-1") && msg.contains("4-64-64-1"),
            "{msg}"
        );
        assert_eq!(*dst, *before);
    }

    /// Index of body value `k` in `tiny_blob()` (normalised, so mean starts the body).
    fn tiny_value_offset(k: usize) -> usize {
        GOLDEN.len() - CRC_LEN - 31 * 4 + 4 * k
    }

    #[test]
    fn non_finite_and_non_positive_values_are_rejected_on_decode() {
        let cases: [(usize, f32, Error); 6] = [
            (
                0,
                f32::NAN,
                Error::BlobNonFinite {
                    field: Field::NormMean,
                    index: 0,
                },
            ),
            (
                3,
                f32::INFINITY,
                Error::BlobNonFinite {
                    field: Field::NormStd,
                    index: 1,
                },
            ),
            (2, 0.0, Error::BlobNonPositiveStd { index: 0 }),
            (3, -1.0, Error::BlobNonPositiveStd { index: 1 }),
            (
                4 + 6 + 3 + 9 + 3 + 1,
                f32::NEG_INFINITY,
                Error::BlobNonFinite {
                    field: Field::Weights(3),
                    index: 1,
                },
            ),
            (
                30,
                f32::NAN,
                Error::BlobNonFinite {
                    field: Field::ActionOffset,
                    index: 0,
                },
            ),
        ];
        for (k, v, want) in cases {
            let mut b = tiny_blob();
            let at = tiny_value_offset(k);
            b[at..at + 4].copy_from_slice(&v.to_le_bytes());
            reseal(&mut b);
            assert_eq!(decode_header(&b), Err(want), "value {k}");
            let mut dst = Tiny::zeroed();
            assert_eq!(decode_into(&b, &mut dst), Err(want));
            assert_eq!(dst, Tiny::zeroed(), "destination touched");
        }
        // Scale is index 29.
        let mut b = tiny_blob();
        let at = tiny_value_offset(29);
        b[at..at + 4].copy_from_slice(&f32::INFINITY.to_le_bytes());
        reseal(&mut b);
        assert_eq!(
            decode_header(&b),
            Err(Error::BlobNonFinite {
                field: Field::ActionScale,
                index: 0
            })
        );
    }

    #[test]
    fn encode_validates_and_writes_nothing_on_error() {
        let meta = tiny_meta();
        let mut a = tiny();
        a.layer2.weights[1][2] = f32::NAN;
        let mut out = [0xaau8; 200];
        assert_eq!(
            encode_actor(&a, &meta, &mut out),
            Err(Error::BlobNonFinite {
                field: Field::Weights(2),
                index: 5
            })
        );
        assert!(out.iter().all(|b| *b == 0xaa));
        let mut a = tiny();
        a.normalisation.as_mut().unwrap().std[1] = -0.0;
        assert_eq!(
            encode_actor(&a, &meta, &mut out),
            Err(Error::BlobNonPositiveStd { index: 1 })
        );
        let mut a = tiny();
        a.action_scale[0] = f32::INFINITY;
        assert_eq!(
            encode_actor(&a, &meta, &mut out),
            Err(Error::BlobNonFinite {
                field: Field::ActionScale,
                index: 0
            })
        );
        // Buffer one byte short.
        let mut short = [0xaau8; 153];
        assert_eq!(
            encode_actor(&tiny(), &meta, &mut short),
            Err(Error::BlobBufferTooSmall {
                needed: 154,
                available: 153
            })
        );
        assert!(short.iter().all(|b| *b == 0xaa));
        // A spec slice of the wrong length.
        let a = tiny();
        let mut spec = BlobSpec::from_actor(&a, &meta);
        spec.layers[1].bias = &a.layer2.bias[..2];
        assert_eq!(
            encoded_len(&spec),
            Err(Error::BlobSpecLength {
                field: Field::Bias(2),
                expected: 3,
                found: 2
            })
        );
    }

    #[test]
    fn max_encoded_len_bounds_every_blob() {
        let a = tiny();
        let meta = Meta::new(&"é".repeat(16), u64::MAX, u64::MAX).unwrap();
        let n = encoded_len(&BlobSpec::from_actor(&a, &meta)).unwrap();
        assert!(n <= max_encoded_len(Tiny::SHAPE));
        // The only slack left is the u32 varints of a tiny shape (1 byte used of 5).
        assert_eq!(max_encoded_len(Tiny::SHAPE) - n, 4 * 4);
        assert_eq!(max_encoded_len(Shape::new(usize::MAX, 2, 2, 2)), usize::MAX);
    }

    #[test]
    fn every_error_displays() {
        // Display arms exist and say which phase failed.
        let all = [
            Error::BlobBufferTooSmall {
                needed: 2,
                available: 1,
            },
            Error::BlobSpecLength {
                field: Field::Bias(1),
                expected: 3,
                found: 2,
            },
            Error::BlobInvalidShape {
                shape: Shape::new(0, 1, 1, 1),
            },
            Error::BlobTaskTooLong { len: 40, max: 32 },
            Error::BlobBadMagic,
            Error::BlobUnsupportedVersion {
                found: 9,
                supported: 1,
            },
            Error::BlobTruncated,
            Error::BlobTrailingBytes { extra: 3 },
            Error::BlobBadCrc {
                stored: 1,
                computed: 2,
            },
            Error::BlobMalformedHeader,
            Error::BlobShapeMismatch {
                expected: Tiny::SHAPE,
                found: Tiny::SHAPE,
            },
            Error::BlobNonFinite {
                field: Field::NormMean,
                index: 0,
            },
            Error::BlobNonPositiveStd { index: 0 },
            Error::BlobUnsupportedDataType { found: 7 },
            Error::BlobDataTypeMismatch {
                expected: DataType::F32,
                found: DataType::Int8,
            },
            Error::BlobZeroRange {
                field: Field::Range(1),
                index: 0,
            },
            Error::BlobNonPositiveScale {
                field: Field::WeightScale(2),
                index: 0,
            },
            Error::BlobScaleOutOfRange {
                field: Field::WeightScale(1),
                index: 0,
            },
            Error::BlobBiasOutOfRange {
                field: Field::Bias(3),
                index: 0,
            },
            Error::BlobUnsupportedActivation {
                layer: 1,
                activation: Activation::Tanh,
            },
        ];
        for e in all {
            let s = format!("{e}");
            assert!(s.starts_with("blob: "), "{s}");
        }
    }
}
