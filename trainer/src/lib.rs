//! perch-trainer: the host side of perch, on perch-tasks' environments. The batched network
//! engine ([`nn`]), the DDPG agent ([`ddpg`]), the training loop ([`train`]) with its
//! configuration ([`config`]) and logs ([`runlog`]), blob export ([`export`]) and
//! evaluation through perch-core's deployed actor ([`eval`]), checkpoints ([`checkpoint`]), multi-run experiments
//! ([`experiment`]), their results pages ([`report`]) and figures ([`plot`]).

mod atomic;
pub mod checkpoint;
pub mod config;
pub mod ddpg;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod fpu;
pub mod machine;
pub mod nn;
pub mod plot;
pub mod report;
pub mod runlog;
pub mod train;

pub use error::Error;
