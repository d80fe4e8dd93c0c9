//! perch-deploy: runs an exported policy in a fixed-timestep control loop.
//!
//! The default build is `no_std` and allocation-free: a [`ControlLoop`] holds only
//! fixed-size arrays, so its memory is static and known at compile time. Each tick it
//! reads a [`Plant`], guards the observation, asks a [`Policy`] (a perch-core actor
//! decoded from a blob) for an action, clamps it to the action bounds and writes it
//! back, timing the work with a [`Clock`]. Nothing here panics on any input: bad
//! observations, failing plants and late ticks are counted in [`Stats`] and reported
//! in every [`TickRecord`].
//!
//! - [`policy`]: perch-core actors as policies, [`decode_loop`] from a blob, [`view_loop`]
//!   over a blob in place.
//! - [`task`]: a task's loop configuration ([`loop_config`]) from its definition in
//!   perch-tasks, shared by host and device.
//! - `demo` (feature `std`): hand-made stabilising demo actors and their blobs.
//! - `sim` (feature `sim`): the MuJoCo host simulator behind the `perch-deploy` binary.
//! - The Cortex-M4F firmware example is its own package in `deploy/firmware/`.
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

#[cfg(any(test, feature = "std"))]
extern crate std;

pub mod control;
#[cfg(feature = "std")]
pub mod demo;
pub mod error;
pub mod plant;
pub mod policy;
#[cfg(feature = "sim")]
pub mod sim;
pub mod stats;
pub mod task;

pub use control::{ControlLoop, Fault, LoopConfig, SafeAction, TickRecord};
pub use error::Error;
pub use plant::{Clock, Plant, Policy};
pub use policy::{decode_loop, task_qview_loop, task_view_loop, view_loop};
pub use stats::Stats;
pub use task::loop_config;
