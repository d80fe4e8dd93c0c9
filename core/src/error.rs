//! The crate's one error type. Variants are prefixed by the phase that raises them
//! (`Blob…`, `Replay…`, `Noise…`), as postcard does; each is documented. Errors are
//! `Copy` and carry plain numbers so they cost nothing on a microcontroller.

use core::fmt;

/// Everything that can go wrong in perch-core.
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error {
    // ---- blob (owned by `blob`; add variants here) ----
    /// `blob::encode`: the output buffer is smaller than the blob.
    BlobBufferTooSmall {
        /// Bytes the blob needs.
        needed: usize,
        /// Bytes the buffer has.
        available: usize,
    },
    /// `blob::encode`: a slice of the `BlobSpec` does not have the length its shape implies.
    BlobSpecLength {
        /// The offending field.
        field: crate::blob::Field,
        /// The length the shape implies.
        expected: usize,
        /// The slice's length.
        found: usize,
    },
    /// A shape with a zero dimension, a dimension over `u32::MAX`, or a size that
    /// overflows `usize`.
    BlobInvalidShape {
        /// The rejected shape.
        shape: crate::mlp::Shape,
    },
    /// A task name longer than `blob::MAX_TASK_LEN` bytes.
    BlobTaskTooLong {
        /// The name's length in bytes.
        len: usize,
        /// The maximum allowed.
        max: usize,
    },
    /// The input does not start with `blob::MAGIC`: not a perch blob.
    BlobBadMagic,
    /// The blob's format version is not one this reader supports.
    BlobUnsupportedVersion {
        /// The version in the blob.
        found: u16,
        /// The version this reader supports.
        supported: u16,
    },
    /// The input ends before the blob does (prefix, header or body cut short).
    BlobTruncated,
    /// The CRC is valid but the body is longer than the header's shape implies.
    BlobTrailingBytes {
        /// Bytes beyond the last field.
        extra: usize,
    },
    /// The CRC does not match, and the (unverified) header describes a blob of another
    /// length: the input was cut short or has bytes appended (or its header is corrupt).
    BlobLengthMismatch {
        /// The input's length in bytes.
        len: usize,
        /// The length of the blob its header describes.
        described: usize,
    },
    /// The CRC-32 stored in the last four bytes does not match the content.
    BlobBadCrc {
        /// The CRC found in the blob.
        stored: u32,
        /// The CRC computed over the content.
        computed: u32,
    },
    /// The header is not valid postcard for this version (bad varint, activation
    /// discriminant, bool or UTF-8).
    BlobMalformedHeader,
    /// The blob's shape differs from the destination actor's const generics.
    BlobShapeMismatch {
        /// The destination's shape.
        expected: crate::mlp::Shape,
        /// The blob's shape.
        found: crate::mlp::Shape,
    },
    /// A weight, bias, mean, std, scale or offset is NaN or infinite.
    BlobNonFinite {
        /// The field holding it.
        field: crate::blob::Field,
        /// Its index within the field.
        index: usize,
    },
    /// A normalisation std is zero or negative.
    BlobNonPositiveStd {
        /// Its index within the std.
        index: usize,
    },
    /// A version-2 blob whose data-type byte names no type this build reads.
    BlobUnsupportedDataType {
        /// The data-type byte found.
        found: u8,
    },
    /// A blob of another data type than the decoder's (a quantized blob given to the
    /// float path, or the reverse).
    BlobDataTypeMismatch {
        /// The decoder's data type.
        expected: crate::blob::DataType,
        /// The blob's data type.
        found: crate::blob::DataType,
    },
    /// Int8 blobs: a calibrated activation range of zero width (zero or negative).
    BlobZeroRange {
        /// The range field.
        field: crate::blob::Field,
        /// Its index within the field.
        index: usize,
    },
    /// Int8 blobs: a weight scale that is zero or negative.
    BlobNonPositiveScale {
        /// The scale field.
        field: crate::blob::Field,
        /// Its index (the output row).
        index: usize,
    },
    /// Int8 blobs: a hidden row whose requantisation factor `scale · 127 / range` is
    /// outside `[2^-33, 2^-1)`, which the integer requantisation cannot represent.
    BlobScaleOutOfRange {
        /// The weight-scale field of the layer.
        field: crate::blob::Field,
        /// The output row.
        index: usize,
    },
    /// Int8 blobs: an int32 bias so large that the row's accumulator could overflow.
    BlobBiasOutOfRange {
        /// The bias field.
        field: crate::blob::Field,
        /// Its index (the output row).
        index: usize,
    },
    /// Int8 blobs: a hidden layer with an activation the integer path does not compute
    /// (hidden layers take ReLU or identity; the output layer any activation).
    BlobUnsupportedActivation {
        /// The layer (1 or 2).
        layer: u8,
        /// Its activation.
        activation: crate::mlp::Activation,
    },
    /// `shipped::decode_boxed`: the blob's shape is not one of the shipped actor sizes.
    BlobUnshippedShape {
        /// The blob's shape.
        found: crate::mlp::Shape,
        /// The shapes this build can decode for the caller's observation/action sizes.
        shipped: &'static [crate::mlp::Shape],
    },
    /// `view::ActorView::from_blob`: the body's f32 arrays cannot be read in place, because
    /// byte `body_offset` of the blob (the first f32) is not at a 4-byte-aligned address
    /// (or the target is big-endian). Place the blob so that this byte is 4-byte aligned.
    BlobMisaligned {
        /// Offset of the body's first byte from the blob's start.
        body_offset: usize,
    },
    // ---- replay (owned by `replay`; add variants here) ----
    /// Sampling was asked of a replay buffer that holds no transition yet.
    ReplayEmpty,
    /// A replay capacity of zero, or above the type's bound `N`, was requested.
    ReplayBadCapacity {
        /// The capacity asked for.
        requested: usize,
        /// The largest capacity this buffer type allows.
        max: usize,
    },
    /// A batch size of zero, or larger than the buffer's capacity, was requested.
    ReplayBatchSize {
        /// The batch size asked for.
        requested: usize,
        /// The buffer's capacity (the largest batch allowed).
        capacity: usize,
    },
    /// A slot index at or beyond the buffer's current fill.
    ReplaySlotOutOfRange {
        /// The slot asked for.
        slot: usize,
        /// The number of filled slots.
        len: usize,
    },
    /// A priority that is negative, NaN or infinite; nothing was changed.
    ReplayBadPriority {
        /// Position of the offending priority in the argument (0 for a single update).
        index: usize,
    },
    /// `update_priorities` got a different number of slots and priorities.
    ReplayLengthMismatch {
        /// Number of slots given.
        slots: usize,
        /// Number of priorities given.
        priorities: usize,
    },
    /// The rank exponent alpha is not a finite number in `[0, 1]`.
    ReplayBadAlpha,
    /// The importance-sampling exponent beta is not a finite number in `[0, 1]`.
    ReplayBadBeta,
    /// A replay state to restore has inconsistent lengths (transitions, heap, pushes).
    ReplayStateLength {
        /// The length the push counter implies.
        expected: usize,
        /// The length found.
        found: usize,
    },
    /// A replay state to restore has an invalid heap entry: slot out of range or repeated,
    /// bad priority, or heap order violated.
    ReplayStateHeap {
        /// Heap position of the first offending entry.
        index: usize,
    },
    // ---- noise (owned by `noise`; add variants here) ----
    /// The OU mean-reversion rate theta is negative or not finite.
    NoiseBadTheta,
    /// The OU volatility sigma is negative or not finite.
    NoiseBadSigma,
    /// The OU long-run mean mu is not finite.
    NoiseBadMu,
    /// The OU time step dt is not a finite positive number.
    NoiseBadDt,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            // ---- blob ----
            Error::BlobBufferTooSmall { needed, available } => write!(
                f,
                "blob: buffer of {available} bytes too small, {needed} needed"
            ),
            Error::BlobSpecLength {
                field,
                expected,
                found,
            } => write!(
                f,
                "blob: {field} has {found} values, shape implies {expected}"
            ),
            Error::BlobInvalidShape { shape } => write!(
                f,
                "blob: invalid shape {shape} (zero or oversized dimension)"
            ),
            Error::BlobTaskTooLong { len, max } => {
                write!(f, "blob: task name of {len} bytes, at most {max} allowed")
            }
            Error::BlobBadMagic => f.write_str("blob: bad magic, not a perch blob"),
            Error::BlobUnsupportedVersion { found, supported } => write!(
                f,
                "blob: format version {found} unsupported (this reader reads versions 1 to \
                 {supported})"
            ),
            Error::BlobUnsupportedDataType { found } => {
                write!(f, "blob: data type {found} unsupported (0 = f32, 1 = int8)")
            }
            Error::BlobDataTypeMismatch { expected, found } => write!(
                f,
                "blob: an {found} blob given to the {expected} decoder (use the {found} one)"
            ),
            Error::BlobZeroRange { field, index } => {
                write!(
                    f,
                    "blob: {field}[{index}] is a zero-width range (must be > 0)"
                )
            }
            Error::BlobNonPositiveScale { field, index } => {
                write!(f, "blob: {field}[{index}] is not > 0")
            }
            Error::BlobScaleOutOfRange { field, index } => write!(
                f,
                "blob: {field}[{index}] over its output range is outside [2^-33, 2^-1)"
            ),
            Error::BlobBiasOutOfRange { field, index } => write!(
                f,
                "blob: {field}[{index}] is too large for an int32 accumulator"
            ),
            Error::BlobUnsupportedActivation { layer, activation } => write!(
                f,
                "blob: int8 layer {layer} has activation {activation:?} (hidden layers take \
                 ReLU or identity)"
            ),
            Error::BlobTruncated => f.write_str("blob: truncated"),
            Error::BlobTrailingBytes { extra } => {
                write!(f, "blob: {extra} trailing bytes after the last field")
            }
            Error::BlobLengthMismatch { len, described } if len < described => write!(
                f,
                "blob: truncated: {len} bytes of the {described} its header describes (or its \
                 header is corrupt)"
            ),
            Error::BlobLengthMismatch { len, described } => write!(
                f,
                "blob: {len} bytes, {} more than the {described} its header describes (bytes \
                 appended, or its header is corrupt)",
                len.saturating_sub(described)
            ),
            Error::BlobBadCrc { stored, computed } => write!(
                f,
                "blob: CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"
            ),
            Error::BlobMalformedHeader => f.write_str("blob: malformed header"),
            Error::BlobShapeMismatch { expected, found } => write!(
                f,
                "blob: shape {found} does not match the actor's shape {expected}"
            ),
            Error::BlobNonFinite { field, index } => {
                write!(f, "blob: {field}[{index}] is not finite")
            }
            Error::BlobNonPositiveStd { index } => {
                write!(f, "blob: normalisation std[{index}] is not > 0")
            }
            Error::BlobUnshippedShape { found, shipped } => {
                write!(f, "blob: actor shape {found} is not shipped; shipped:")?;
                for (i, s) in shipped.iter().enumerate() {
                    write!(f, "{} {s}", if i == 0 { "" } else { "," })?;
                }
                Ok(())
            }
            Error::BlobMisaligned { body_offset } => write!(
                f,
                "blob: its f32 body (byte {body_offset}) is not 4-byte aligned in memory, \
                 so it cannot be read in place"
            ),
            // ---- replay ----
            Error::ReplayEmpty => f.write_str("replay: sampling from an empty buffer"),
            Error::ReplayBadCapacity { requested, max } => {
                write!(f, "replay: capacity {requested} not in 1..={max}")
            }
            Error::ReplayBatchSize {
                requested,
                capacity,
            } => write!(
                f,
                "replay: batch size {requested} not in 1..={capacity} (the capacity)"
            ),
            Error::ReplaySlotOutOfRange { slot, len } => {
                write!(f, "replay: slot {slot} out of range (fill {len})")
            }
            Error::ReplayBadPriority { index } => {
                write!(f, "replay: priority #{index} is negative, NaN or infinite")
            }
            Error::ReplayLengthMismatch { slots, priorities } => {
                write!(f, "replay: {slots} slots but {priorities} priorities")
            }
            Error::ReplayBadAlpha => f.write_str("replay: alpha must be finite and in [0, 1]"),
            Error::ReplayBadBeta => f.write_str("replay: beta must be finite and in [0, 1]"),
            Error::ReplayStateLength { expected, found } => {
                write!(f, "replay state: length {found}, expected {expected}")
            }
            Error::ReplayStateHeap { index } => {
                write!(f, "replay state: invalid heap entry at position {index}")
            }
            // ---- noise ----
            Error::NoiseBadTheta => f.write_str("noise: theta must be finite and >= 0"),
            Error::NoiseBadSigma => f.write_str("noise: sigma must be finite and >= 0"),
            Error::NoiseBadMu => f.write_str("noise: mu must be finite"),
            Error::NoiseBadDt => f.write_str("noise: dt must be finite and > 0"),
        }
    }
}

impl core::error::Error for Error {}
