//! The crate's one error type. Variants are prefixed by the phase that raises them
//! (`Blob…`, `Replay…`, `Noise…`), as postcard does; each is documented. Errors are
//! `Copy` and carry plain numbers so they cost nothing on a microcontroller.

use core::fmt;

/// Everything that can go wrong in perch-core.
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error {
    // ---- blob (owned by `blob`; add variants here) ----
    // ---- replay (owned by `replay`; add variants here) ----
    /// Sampling was asked of a replay buffer that holds no transition yet.
    ReplayEmpty,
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
            // ---- replay ----
            Error::ReplayEmpty => f.write_str("replay: sampling from an empty buffer"),
            Error::ReplayBatchSize { requested, capacity } => write!(
                f,
                "replay: batch size {requested} not in 1..={capacity} (the capacity)"
            ),
            Error::ReplaySlotOutOfRange { slot, len } => {
                write!(f, "replay: slot {slot} out of range (fill {len})")
            }
            Error::ReplayBadPriority { index } => write!(
                f,
                "replay: priority #{index} is negative, NaN or infinite"
            ),
            Error::ReplayLengthMismatch { slots, priorities } => write!(
                f,
                "replay: {slots} slots but {priorities} priorities"
            ),
            Error::ReplayBadAlpha => f.write_str("replay: alpha must be finite and in [0, 1]"),
            Error::ReplayBadBeta => f.write_str("replay: beta must be finite and in [0, 1]"),
            Error::ReplayStateLength { expected, found } => write!(
                f,
                "replay state: length {found}, expected {expected}"
            ),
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
