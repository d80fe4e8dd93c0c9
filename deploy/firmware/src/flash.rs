//! The weight blob in flash and the task's control loop around its actor, read in place.
//!
//! Shared, as this one file, by the QEMU firmware (`deploy/firmware`, which the QEMU test
//! checks against the host bit for bit) and the STM32F4 board example
//! (`deploy/board-stm32f4`, `#[path]`-included): both build their loop here, and only
//! their plant and clock differ. It uses the crate root's generated `config.rs` (see
//! `build.rs`): `FwActor`, `OBS`, `ACT`, `TASK`, `BLOB_LEN` and `BLOB_PAD`.
//!
//! Invariant: the blob sits `BLOB_PAD` bytes into a 4-aligned static, which puts its
//! body at a 4-byte-aligned address, so `ActorView` (f32) or `QActorView` (int8, cfg
//! `fw_int8`, set by `build.rs`) borrows it without copying. The int8 view's derived
//! constants (input multipliers, requantisations) go into a static `QTables`, the only
//! RAM the actor takes.

use crate::{ACT, BLOB_LEN, BLOB_PAD, FwActor, OBS, TASK};
#[cfg(fw_int8)]
use crate::{FW_H1, FW_H2};
use perch_core::blob::Header;
use perch_deploy::ControlLoop;

/// The blob after `BLOB_PAD` bytes, in a 4-aligned static.
#[repr(C, align(4))]
pub struct Placed {
    _pad: [u8; BLOB_PAD],
    /// The blob's bytes.
    pub blob: [u8; BLOB_LEN],
}

/// The blob in flash (see `build.rs`; default `data/policy.blob`).
pub static PLACED: Placed = Placed {
    _pad: [0; BLOB_PAD],
    blob: *include_bytes!(concat!(env!("OUT_DIR"), "/policy.blob")),
};

/// What the loop runs: the actor read in place.
pub type FwPolicy = FwActor;

/// The int8 view's derived constants (see `perch_core::quant::QTables`).
#[cfg(fw_int8)]
pub type FwTables = perch_core::quant::QTables<OBS, { FW_H1 }, { FW_H2 }>;

/// The firmware's loop: the task's guard around the actor.
pub type FwLoop = ControlLoop<FwPolicy, OBS, ACT>;

/// Validates the blob once and builds the task's loop for a clock of `clock_hz` ticks per
/// second (perch-deploy's `task_view_loop`); returns it with the blob's header.
#[cfg(not(fw_int8))]
pub fn control_loop(clock_hz: u64) -> Result<(FwLoop, Header), perch_deploy::Error> {
    perch_deploy::task_view_loop(TASK, &PLACED.blob, clock_hz)
}

/// Validates the int8 blob once, fills `tables` with its derived constants and builds
/// the task's loop around the view for a clock of `clock_hz` ticks per second; returns
/// it with the blob's header.
#[cfg(fw_int8)]
pub fn control_loop_int8(
    clock_hz: u64,
    tables: &'static mut FwTables,
) -> Result<(FwLoop, Header), perch_deploy::Error> {
    perch_deploy::task_qview_loop(TASK, &PLACED.blob, tables, clock_hz)
}
