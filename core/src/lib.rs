//! perch-core: the `no_std`, allocation-free heart of perch.
//!
//! Principle (after heapless): every capacity and every shape is in a type, nothing
//! allocates, and anything that can run out or be malformed returns a [`Result`] with
//! the crate's one [`Error`] enum. Nothing here panics on any input.
//!
//! - [`mlp`]: fixed-size dense layers and the deployed [`mlp::Actor`].
//! - [`replay`]: ring storage plus an indexed max-heap, rank-based and uniform sampling.
//! - [`noise`]: the Ornstein–Uhlenbeck exploration process.
//! - [`blob`]: the exported weight-blob format (postcard, CRC-32), float and int8.
//! - [`quant`]: the int8 actor [`quant::QActor`] (integer inference, bit-exact on every
//!   target; a `SMLAD` kernel on cores with the DSP extension) and its quantizer.
//! - [`view`]: [`view::ActorView`], the float actor read in place from a blob's bytes
//!   (flash).
//! - `shipped` (feature `alloc`): decoding a blob into whichever of the shipped actor
//!   sizes its header names, for host tools.
//! - Feature `clap` (host only, needs std): `clap::ValueEnum` for [`replay::ReplayKind`]
//!   and [`replay::WeightNorm`], so host command lines take these enums themselves.
#![no_std]
// Panic-free gate: outside tests, library code may not unwrap, expect, panic,
// index or slice unchecked, or do integer arithmetic that can overflow or divide by zero.
// Each exception is a local `#[allow(.., reason = "..")]` saying why it cannot fire.
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::unreachable,
        clippy::todo,
        clippy::unimplemented,
        clippy::indexing_slicing,
        clippy::arithmetic_side_effects
    )
)]

#[cfg(test)]
extern crate std;

#[cfg(feature = "alloc")]
extern crate alloc;

pub mod blob;
pub mod error;
pub mod mlp;
pub mod noise;
pub mod quant;
pub mod replay;
#[cfg(feature = "alloc")]
pub mod shipped;
pub mod view;

pub use error::Error;
