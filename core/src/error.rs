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
    // ---- noise (owned by `noise`; add variants here) ----
}

impl fmt::Display for Error {
    fn fmt(&self, _f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {}
    }
}

impl core::error::Error for Error {}
