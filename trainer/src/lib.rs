//! perch-trainer: the host side of perch, in two parts.
//!
//! **The learner**: on perch-tasks' environments, the batched network engine ([`nn`]),
//! the DDPG agent ([`ddpg`]), the training loop ([`train`]) with its configuration
//! ([`config`]), its run-folder files ([`runlog`]) and checkpoints ([`checkpoint`]), blob
//! export ([`export`]) and its int8 quantisation ([`quantize`]), evaluation through perch-core's deployed actor ([`eval`]) and the
//! facts about the machine it runs on ([`host`], [`fpu`]).
//!
//! **The lab** ([`lab`]): multi-run experiments, their results pages and figures. The
//! lab reads what the learner writes and may call it; no learner module refers to the
//! lab (a test in [`lab`] checks every source file of the learner for it).

mod atomic;
pub mod checkpoint;
pub mod config;
pub mod ddpg;
pub mod error;
pub mod eval;
pub mod export;
pub mod fpu;
pub mod host;
pub mod lab;
mod learn;
pub mod nn;
pub mod quantize;
pub mod runlog;
mod terminals;
pub mod train;

pub use error::Error;

/// Replaces a file atomically (a reader sees the old or the new file, never a torn one).
pub fn atomic_write(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    atomic::write(path, bytes)
}
