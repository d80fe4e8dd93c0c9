//! `perch eval`: runs an exported blob through perch-core's fixed-size actor — the code
//! path a deployed controller runs — on the task, without exploration noise. Also the
//! input side every command that reads a user's file shares: [`read_input`] (bounded reads
//! of a file or stdin), [`read_blob`] and [`blob_task`].
//!
//! Invariants:
//! - episode `e` (from 1) of an evaluation with seed `s` resets the task with
//!   `train::episode_seed(s, e)`, so an evaluation is reproducible and the deploy crate's
//!   simulator can replay the same episodes;
//! - a blob is evaluated only on the task its header names: [`blob_task`] takes the task
//!   from the blob, and refuses a requested task that differs from it;
//! - no input is read without bound: [`read_input`] stops one byte past its limit and
//!   fails; a blob's limit is [`max_blob_len`], the largest blob of any shipped shape of any
//!   task, derived from perch-core's shipped shapes and blob layout;
//! - an evaluation keeps O(1) memory in the number of episodes (statistics are running
//!   sums; episodes are handed to a callback, [`evaluate`] collects them), so any
//!   `--episodes` runs without allocating up front;
//! - an environment step error ends the evaluation with that error.

use std::io::Read;
use std::path::Path;

use crate::env::{Env, Task};
use crate::error::Error;
use crate::train::episode_seed;
use perch_core::blob::{self, Header};
use perch_core::shipped::{ShippedActor, decode_boxed, shipped_shapes};
use serde::Serialize;

/// Statistics of an evaluation, as `perch eval --json` prints them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// The task evaluated on (the blob's).
    pub task: String,
    /// The actor's shape, `obs-h1-h2-act` (e.g. `4-64-64-1`).
    pub shape: String,
    /// Environment steps the actor was trained for (the blob's metadata).
    pub training_steps: u64,
    /// Mean undiscounted return.
    pub mean_return: f64,
    /// Population standard deviation of the returns.
    pub std_return: f64,
    /// Lowest return.
    pub min_return: f64,
    /// Highest return.
    pub max_return: f64,
    /// Mean episode length in steps.
    pub mean_length: f64,
    /// Episodes run.
    pub episodes: u64,
}

/// One evaluated episode: its return and the actions taken, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalEpisode {
    /// Undiscounted return.
    pub episode_return: f64,
    /// Actions the actor chose, one per step (`act_dim` values each).
    pub actions: Vec<Vec<f32>>,
}

/// The shipped shapes of `task`'s actors (its observation and action sizes fixed).
fn task_shapes(task: Task) -> &'static [perch_core::mlp::Shape] {
    crate::with_task_dims!(task, |OBS, ACT| shipped_shapes::<OBS, ACT>())
}

/// The largest blob any shipped shape of any task encodes to: the bound on a blob file's
/// size. Derived from perch-core's shipped shapes and its blob layout (for the pendulum,
/// the 4-400-300-1 actor with normalisation and the longest header).
pub fn max_blob_len() -> u64 {
    Task::ALL
        .iter()
        .flat_map(|t| task_shapes(*t))
        .map(|s| u64::try_from(blob::max_encoded_len(*s)).unwrap_or(u64::MAX))
        .max()
        .unwrap_or(0)
}

/// How [`read_input`] names standard input.
pub const STDIN_NAME: &str = "stdin";

/// Reads all of `path` (`-` is standard input), at most `limit` bytes.
///
/// Reads at most `limit + 1` bytes whatever the source (a device such as `/dev/zero`, a
/// pipe, a growing file), so it never reads without bound.
///
/// # Errors
/// [`Error::Io`] naming the file (or `stdin`): a folder, an unreadable file, or more than
/// `limit` bytes (the message names the bound and `what` the file should be).
pub fn read_input(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>, Error> {
    if path.as_os_str() == "-" {
        return read_limited(io_stdin(), Path::new(STDIN_NAME), limit, what);
    }
    if path.is_dir() {
        return Err(Error::Io {
            path: path.to_path_buf(),
            message: format!("is a folder, not a {what}"),
        });
    }
    let file = std::fs::File::open(path).map_err(Error::io(path))?;
    read_limited(file, path, limit, what)
}

fn io_stdin() -> std::io::StdinLock<'static> {
    std::io::stdin().lock()
}

fn read_limited(source: impl Read, name: &Path, limit: u64, what: &str) -> Result<Vec<u8>, Error> {
    let mut bytes = Vec::new();
    source
        .take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(Error::io(name))?;
    if bytes.len() as u64 > limit {
        return Err(Error::Io {
            path: name.to_path_buf(),
            message: format!("larger than {limit} bytes, the most a {what} can be"),
        });
    }
    Ok(bytes)
}

/// Reads a blob file, bounded by [`max_blob_len`].
///
/// # Errors
/// As [`read_input`].
pub fn read_blob(path: &Path) -> Result<Vec<u8>, Error> {
    read_input(path, max_blob_len(), "perch blob of a shipped shape")
}

/// The task to run a blob on: the blob's own (`header.meta.task`), or `requested` if given.
///
/// # Errors
/// [`Error::InvalidConfig`] for `--task` if `requested` differs from the blob's task
/// (naming both), or if neither names a task; [`Error::UnknownTask`] if the task is not
/// one this build knows.
pub fn blob_task(header: &Header, requested: Option<&str>) -> Result<Task, Error> {
    let own = header.meta.task.as_str();
    match requested {
        Some(name) if !own.is_empty() && own != name => Err(Error::InvalidConfig {
            flag: "--task",
            why: format!(
                "the blob was trained on `{own}`, not `{name}`; leave --task out to use the \
                 blob's task"
            ),
        }),
        Some(name) => Task::from_name(name),
        None if own.is_empty() => Err(Error::InvalidConfig {
            flag: "--task",
            why: "the blob names no task; give one with --task".to_owned(),
        }),
        None => Task::from_name(own),
    }
}

/// Runs `episodes` episodes of the blob's actor on `task` (which must be the blob's, see
/// [`blob_task`]), returning the statistics and every episode.
///
/// # Errors
/// As [`evaluate_with`].
pub fn evaluate(
    blob: &[u8],
    task: &str,
    episodes: u64,
    seed: u64,
) -> Result<(EvalReport, Vec<EvalEpisode>), Error> {
    let mut kept = Vec::new();
    let report = evaluate_with(blob, Some(task), episodes, seed, |e| kept.push(e))?;
    Ok((report, kept))
}

/// Runs `episodes` episodes of the blob's actor on its task (or on `task`, which must
/// agree with it), handing each finished episode to `on_episode`.
///
/// # Errors
/// [`Error::InvalidConfig`] for no episode; the blob's [`Error::Core`]; [`blob_task`]'s
/// errors; an environment's error (building it or stepping it).
pub fn evaluate_with(
    blob: &[u8],
    task: Option<&str>,
    episodes: u64,
    seed: u64,
    on_episode: impl FnMut(EvalEpisode),
) -> Result<EvalReport, Error> {
    if episodes == 0 {
        return Err(Error::InvalidConfig {
            flag: "--episodes",
            why: "must be at least 1".to_owned(),
        });
    }
    let header = blob::decode_header(blob)?;
    let task = blob_task(&header, task)?;
    check_shape(&header, task)?;
    let stats = crate::with_task_dims!(task, |OBS, ACT| {
        let actor = decode_boxed::<OBS, ACT>(blob)?;
        run::<OBS, ACT>(&*actor, task, episodes, seed, on_episode)?
    });
    Ok(EvalReport {
        task: task.name().to_owned(),
        shape: header.shape.to_string(),
        training_steps: header.meta.training_steps,
        mean_return: stats.mean,
        std_return: stats.std(),
        min_return: stats.min,
        max_return: stats.max,
        mean_length: stats.mean_length,
        episodes,
    })
}

/// Refuses a blob whose actor does not take `task`'s observations or give its actions,
/// naming the blob's shape and the task's sizes.
pub fn check_shape(header: &Header, task: Task) -> Result<(), Error> {
    let spec = task.spec();
    if header.shape.obs == spec.obs_dim && header.shape.act == spec.action_dim {
        return Ok(());
    }
    Err(Error::InvalidConfig {
        flag: "--task",
        why: format!(
            "the blob's actor is {}, but task {} has {} observations and {} actions",
            header.shape, spec.name, spec.obs_dim, spec.action_dim
        ),
    })
}

/// Running statistics of the returns (Welford) and lengths.
pub(crate) struct Running {
    pub(crate) n: u64,
    pub(crate) mean: f64,
    m2: f64,
    pub(crate) min: f64,
    pub(crate) max: f64,
    pub(crate) mean_length: f64,
}

impl Running {
    fn new() -> Self {
        Self {
            n: 0,
            mean: 0.0,
            m2: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            mean_length: 0.0,
        }
    }

    fn push(&mut self, ret: f64, length: f64) {
        self.n = self.n.saturating_add(1);
        let n = self.n as f64;
        let delta = ret - self.mean;
        self.mean += delta / n;
        self.m2 += delta * (ret - self.mean);
        self.min = self.min.min(ret);
        self.max = self.max.max(ret);
        self.mean_length += (length - self.mean_length) / n;
    }

    /// Population standard deviation.
    pub(crate) fn std(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            (self.m2 / self.n as f64).max(0.0).sqrt()
        }
    }
}

fn run<const OBS: usize, const ACT: usize>(
    actor: &dyn ShippedActor<OBS, ACT>,
    task: Task,
    episodes: u64,
    seed: u64,
    on_episode: impl FnMut(EvalEpisode),
) -> Result<Running, Error> {
    let mut env = task.make(seed)?;
    let policy = |obs: &[f64]| {
        let mut x = [0.0f32; OBS];
        for (xi, o) in x.iter_mut().zip(obs) {
            *xi = *o as f32;
        }
        actor.forward(&x)
    };
    rollouts(&mut *env, episodes, seed, false, policy, on_episode)
}

/// Runs `episodes` episodes of the deterministic `policy` on `env`, episode `e` reset
/// with `episode_seed(seed, e)`, and returns their statistics. A simulator instability
/// is an error, or with `end_on_instability` the end of that episode.
pub(crate) fn rollouts<const ACT: usize>(
    env: &mut dyn Env,
    episodes: u64,
    seed: u64,
    end_on_instability: bool,
    mut policy: impl FnMut(&[f64]) -> [f32; ACT],
    mut on_episode: impl FnMut(EvalEpisode),
) -> Result<Running, Error> {
    let mut stats = Running::new();
    for e in 1..=episodes {
        let mut obs = env.reset(Some(episode_seed(seed, e)));
        let mut ep = EvalEpisode {
            episode_return: 0.0,
            actions: Vec::new(),
        };
        loop {
            let a = policy(&obs);
            let step = match env.step(&a.map(f64::from)) {
                Ok(step) => step,
                Err(Error::Unstable { .. }) if end_on_instability => break,
                Err(e) => return Err(e),
            };
            ep.actions.push(a.to_vec());
            ep.episode_return += step.reward;
            let done = step.done();
            obs = step.obs;
            if done {
                break;
            }
        }
        stats.push(ep.episode_return, ep.actions.len() as f64);
        on_episode(ep);
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use perch_core::blob::{Meta, encode_actor, max_encoded_len};
    use perch_core::mlp::{Actor, Shape};

    fn header(task: &str) -> Header {
        type A = Actor<4, 16, 16, 1>;
        let meta = Meta::new(task, 0, 0).unwrap();
        let mut buf = vec![0u8; max_encoded_len(A::SHAPE)];
        let n = encode_actor(&A::zeroed(), &meta, &mut buf).unwrap();
        blob::decode_header(&buf[..n]).unwrap()
    }

    /// A pendulum-shaped blob that names the double pendulum is refused with both
    /// shapes named, before anything runs.
    #[test]
    fn a_blob_of_another_shape_than_its_task_is_refused_naming_both() {
        let wrong = header("inverted-double-pendulum");
        let task = Task::from_name("inverted-double-pendulum").unwrap();
        let err = check_shape(&wrong, task).unwrap_err().to_string();
        assert!(
            err.contains("4-16-16-1")
                && err.contains("inverted-double-pendulum has 9 observations"),
            "{err}"
        );
        assert!(check_shape(&header("inverted-pendulum"), Task::InvertedPendulum).is_ok());
    }

    #[test]
    fn the_blob_bound_is_the_largest_shipped_blob() {
        let largest = Task::ALL
            .iter()
            .map(|t| {
                let spec = t.spec();
                max_encoded_len(Shape::new(spec.obs_dim, 400, 300, spec.action_dim)) as u64
            })
            .max();
        assert_eq!(Some(max_blob_len()), largest);
    }

    #[test]
    fn the_task_is_the_blobs_unless_a_matching_one_is_given() {
        let own = header("inverted-pendulum");
        assert_eq!(blob_task(&own, None), Ok(Task::InvertedPendulum));
        assert_eq!(
            blob_task(&own, Some("inverted-pendulum")),
            Ok(Task::InvertedPendulum)
        );
        let other = header("hopper");
        let e = blob_task(&other, Some("inverted-pendulum")).unwrap_err();
        assert!(
            matches!(e, Error::InvalidConfig { flag: "--task", .. }),
            "{e:?}"
        );
        assert!(
            e.to_string().contains("`hopper`, not `inverted-pendulum`"),
            "{e}"
        );
        assert!(matches!(
            blob_task(&other, None),
            Err(Error::UnknownTask { .. })
        ));
        let nameless = header("");
        assert!(blob_task(&nameless, None).is_err());
        assert_eq!(
            blob_task(&nameless, Some("inverted-pendulum")),
            Ok(Task::InvertedPendulum)
        );
    }

    #[test]
    fn reads_stop_one_byte_past_the_limit() {
        let e = read_limited(std::io::repeat(0), Path::new("zeros"), 10, "thing").unwrap_err();
        assert_eq!(
            e.to_string(),
            "zeros: larger than 10 bytes, the most a thing can be"
        );
        let ok = read_limited(&[1u8; 10][..], Path::new("ten"), 10, "thing").unwrap();
        assert_eq!(ok.len(), 10);
    }

    #[test]
    fn running_statistics_match_the_two_pass_ones() {
        let xs = [3.0, 7.0, 7.0, 19.0, 0.5];
        let mut r = Running::new();
        for x in xs {
            r.push(x, 2.0 * x);
        }
        let mean = xs.iter().sum::<f64>() / 5.0;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 5.0;
        assert!((r.mean - mean).abs() < 1e-12);
        assert!((r.std() - var.sqrt()).abs() < 1e-12);
        assert_eq!((r.min, r.max), (0.5, 19.0));
        assert!((r.mean_length - 2.0 * mean).abs() < 1e-12);
    }
}
