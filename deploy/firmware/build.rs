//! Build script: picks the embedded blob and observation file and names the actor type.
//!
//! Inputs (paths relative to this crate, overridable for measurements):
//! - `PERCH_FIRMWARE_BLOB`, default `data/policy.blob`: the weight blob;
//! - `PERCH_FIRMWARE_OBS`, default `data/obs.bin`: observations to replay, raw
//!   little-endian f32, `obs` values per tick;
//! - `PERCH_FIRMWARE_BENCH`, default 0: extra back-to-back inferences for instruction
//!   counting (`scripts/firmware-measure.sh`).
//!
//! Outputs in `OUT_DIR`: `policy.blob`, `obs.bin` (copies, so `include_bytes!` has fixed
//! paths) and `config.rs` with `type FwActor = ActorView<'static, obs, h1, h2, act>`
//! (`QActorView<'static, obs, h1, h2, act>` for an int8 blob, with the cfg `fw_int8`),
//! the blob's length and the padding that aligns its body in flash, and the task
//! `TASK` (whose loop configuration the firmware runs), both read from the blob's header.
//! A blob that does not decode, names no registered task or does not fit its task fails
//! the build with a message saying so.

use std::env;
use std::fs;
use std::path::{Path, PathBuf};

/// Writes `OUT_DIR`'s files (module doc); `pub` so that the board example's build script
/// (`deploy/board-stm32f4/build.rs`) runs this one.
pub fn main() {
    let manifest = PathBuf::from(env::var_os("CARGO_MANIFEST_DIR").expect("set by cargo"));
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("set by cargo"));
    for var in [
        "PERCH_FIRMWARE_BLOB",
        "PERCH_FIRMWARE_OBS",
        "PERCH_FIRMWARE_BENCH",
    ] {
        println!("cargo::rerun-if-env-changed={var}");
    }
    println!("cargo::rerun-if-changed=memory.x");
    let pick = |var: &str, default: &str| -> PathBuf {
        let p = env::var_os(var).map_or_else(|| PathBuf::from(default), PathBuf::from);
        let p = if p.is_absolute() { p } else { manifest.join(p) };
        println!("cargo::rerun-if-changed={}", p.display());
        p
    };
    let blob_path = pick("PERCH_FIRMWARE_BLOB", "data/policy.blob");
    let obs_path = pick("PERCH_FIRMWARE_OBS", "data/obs.bin");
    let bench: u32 = match env::var("PERCH_FIRMWARE_BENCH") {
        Ok(s) => s
            .trim()
            .parse()
            .unwrap_or_else(|e| panic!("PERCH_FIRMWARE_BENCH={s:?} is not a count: {e}")),
        Err(_) => 0,
    };

    let blob = read(&blob_path);
    let header = perch_core::blob::decode_any_header(&blob)
        .unwrap_or_else(|e| panic!("{}: {e}", blob_path.display()));
    // The host tools' own checks: the blob's task is registered and its actor fits it.
    let task = perch_tasks::blob::blob_task(&header, None)
        .and_then(|task| perch_tasks::blob::check_shape(&header, task).map(|()| task))
        .unwrap_or_else(|e| panic!("{}: {e}", blob_path.display()));
    let obs = read(&obs_path);
    let row = 4 * header.shape.obs;
    if obs.is_empty() || !obs.len().is_multiple_of(row) {
        panic!(
            "{}: {} bytes is not a whole number of {}-value f32 rows",
            obs_path.display(),
            obs.len(),
            header.shape.obs
        );
    }
    // Either actor runs in place from flash (perch_core::view::ActorView for f32,
    // perch_core::quant::QActorView for int8): the blob's body (its first f32, or its
    // first 4-byte array for int8) must sit at a 4-byte-aligned address, so the firmware
    // puts this many bytes before the blob in a 4-aligned static.
    println!("cargo::rustc-check-cfg=cfg(fw_int8)");
    let (actor_type, body_offset) = match header.data_type {
        perch_core::blob::DataType::F32 => (
            "perch_core::view::ActorView<'static, ",
            perch_core::view::body_offset(&header, blob.len()),
        ),
        perch_core::blob::DataType::Int8 => {
            println!("cargo::rustc-cfg=fw_int8");
            (
                "perch_core::quant::QActorView<'static, ",
                perch_core::blob::int8::body_offset(&header, blob.len()),
            )
        }
    };
    let body_offset = body_offset
        .unwrap_or_else(|| panic!("{}: shorter than its header says", blob_path.display()));
    let pad = (4 - body_offset % 4) % 4;
    fs::write(out.join("policy.blob"), &blob).expect("write OUT_DIR/policy.blob");
    fs::write(out.join("obs.bin"), &obs).expect("write OUT_DIR/obs.bin");
    let s = header.shape;
    let config = format!(
        "/// The actor type of the embedded blob (its header's shape and data type).\n\
         pub type FwActor = {actor_type}{}, {}, {}, {}>;\n\
         /// Bytes of the blob.\npub const BLOB_LEN: usize = {};\n\
         /// Bytes before the blob in its 4-aligned static, so that its body is aligned.\n\
         pub const BLOB_PAD: usize = {pad};\n\
         /// Observation entries per tick.\npub const OBS: usize = {};\n\
         /// Action entries per tick.\npub const ACT: usize = {};\n\
         /// First hidden layer's size (the int8 view's tables).\n#[allow(dead_code)]\npub const FW_H1: usize = {};\n\
         /// Second hidden layer's size.\n#[allow(dead_code)]\npub const FW_H2: usize = {};\n\
         /// The task the blob was trained on (its loop configuration is the firmware's).\n\
         pub const TASK: perch_tasks::Task = perch_tasks::Task::{task:?};\n\
         /// Extra back-to-back inferences after the replay (0: none).\n\
         pub const BENCH: u32 = {bench};\n",
        s.obs,
        s.h1,
        s.h2,
        s.act,
        blob.len(),
        s.obs,
        s.act,
        s.h1,
        s.h2
    );
    fs::write(out.join("config.rs"), config).expect("write OUT_DIR/config.rs");
}

fn read(path: &Path) -> Vec<u8> {
    fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}
