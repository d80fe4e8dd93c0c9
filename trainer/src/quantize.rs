//! `perch export --quantize int8`: an int8 blob made from a float blob, with activation
//! ranges calibrated on the observations the float policy visits.
//!
//! Calibration data: every observation of `episodes` noise-free evaluation episodes of
//! the float blob's actor on the blob's own task, episode `e` (from 1) reset with
//! `train::episode_seed(seed, e)` (the scheme of `perch eval`; the default calibration
//! seed, [`CALIBRATION_SEED`], differs from `perch eval`'s default 0, so the evaluation
//! episodes are not the calibration ones). The quantisation itself is perch-core's
//! (`perch_core::shipped::quantize_blob`, scheme in `docs/quantization.md`).
//!
//! `perch train --quantize int8` calls the same [`quantize_int8`] at the end of a run
//! ([`quantize_run`]): `policy-int8.perch` beside `policy.perch`, and `best-int8.perch`
//! beside `best.perch` when the run evaluates (`--eval-every` > 0), each calibrated as
//! `perch export --quantize int8` with the same episodes and seed would calibrate it.
//!
//! Invariants: only a float blob of its task's shape is quantized (an int8 blob is
//! refused, naming both data types); the result is deterministic for the same blob,
//! episodes and seed.

use std::path::{Path, PathBuf};

use crate::error::Error;
use crate::eval::rollouts;
use perch_core::blob;
use perch_core::shipped::{decode_boxed, quantize_blob};
use perch_tasks::blob::{blob_task, check_shape};

/// The default seed of the calibration episodes (`perch eval` defaults to seed 0).
pub const CALIBRATION_SEED: u64 = 1_000;

/// The default number of calibration episodes.
pub const CALIBRATION_EPISODES: u64 = 10;

/// What [`quantize_int8`] made.
#[derive(Debug, Clone, PartialEq)]
pub struct Quantized {
    /// The int8 blob.
    pub blob: Vec<u8>,
    /// Observations the ranges were calibrated on.
    pub observations: usize,
    /// The task.
    pub task: perch_tasks::Task,
}

/// Checks a calibration length (`--calibration-episodes`): at least one episode. `perch
/// train --quantize` calls it before training, so a bad value costs no run.
///
/// # Errors
/// [`Error::InvalidConfig`] naming the flag.
pub fn check_calibration(episodes: u64) -> Result<(), Error> {
    if episodes == 0 {
        return Err(Error::InvalidConfig {
            flag: "--calibration-episodes",
            why: "must be at least 1".to_owned(),
        });
    }
    Ok(())
}

/// Quantizes the float `blob` to int8, calibrated on `episodes` evaluation episodes of
/// its own actor from `seed` (module doc).
///
/// # Errors
/// [`Error::InvalidConfig`] for no episode; the blob's errors (a quantized blob is
/// `BlobDataTypeMismatch`); the task's; perch-core's quantisation errors (e.g. a layer
/// whose every calibrated range is zero).
pub fn quantize_int8(blob: &[u8], episodes: u64, seed: u64) -> Result<Quantized, Error> {
    check_calibration(episodes)?;
    let header = blob::decode_header(blob)?;
    let task = blob_task(&header, None)?;
    check_shape(&header, task)?;
    let (bytes, observations) = perch_tasks::with_task_dims!(task, |OBS, ACT| {
        let actor = decode_boxed::<OBS, ACT>(blob)?;
        let mut seen: Vec<[f32; OBS]> = Vec::new();
        let mut env = task.make(seed)?;
        let policy = |obs: &[f64], _step: usize| {
            let mut x = [0.0f32; OBS];
            for (xi, o) in x.iter_mut().zip(obs) {
                *xi = *o as f32;
            }
            seen.push(x);
            actor.forward(&x)
        };
        rollouts::<ACT>(&mut *env, episodes, seed, false, policy, |_| {})?;
        (quantize_blob::<OBS, ACT>(blob, &seen)?, seen.len())
    });
    Ok(Quantized {
        blob: bytes,
        observations,
        task,
    })
}

/// The run files [`quantize_run`] reads and the int8 blobs it writes beside them.
pub const RUN_INT8_BLOBS: [(&str, &str); 2] = [
    ("policy.perch", "policy-int8.perch"),
    ("best.perch", "best-int8.perch"),
];

/// Writes the int8 blobs of a finished run in `dir` (module doc): `policy-int8.perch`
/// always, `best-int8.perch` if `with_best`; each [`quantize_int8`] of its float blob
/// with `episodes` and `seed`, written atomically. Returns the paths and what was made.
///
/// # Errors
/// A float blob that cannot be read, [`quantize_int8`]'s errors, a failed write; the
/// blobs written before the error stay.
pub fn quantize_run(
    dir: &Path,
    with_best: bool,
    episodes: u64,
    seed: u64,
) -> Result<Vec<(PathBuf, Quantized)>, Error> {
    let mut written = Vec::new();
    for (float, int8) in RUN_INT8_BLOBS {
        if float == "best.perch" && !with_best {
            continue;
        }
        let src = dir.join(float);
        let bytes = std::fs::read(&src).map_err(Error::io(&src))?;
        let q = quantize_int8(&bytes, episodes, seed)?;
        let dst = dir.join(int8);
        crate::atomic::write(&dst, &q.blob).map_err(Error::io(&dst))?;
        written.push((dst, q));
    }
    Ok(written)
}
