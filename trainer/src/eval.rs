//! `perch eval`: runs an exported blob through perch-core's fixed-size actor — the code
//! path a deployed controller runs — on the task, without exploration noise unless asked
//! for (`--ou-sigma`: Ornstein–Uhlenbeck noise added to each action and clamped to the
//! task's bounds, as training episodes act): the float
//! `Actor` for an f32 blob, the int8 `QActor` for an int8 one (by the blob's data type). Blob files
//! are read, and their task chosen and checked, by `perch_tasks::blob` (shared with
//! `perch-deploy sim`).
//!
//! Invariants:
//! - episode `e` (from 1) of an evaluation with seed `s` resets the task with
//!   `train::episode_seed(s, e)`, so an evaluation is reproducible and the deploy crate's
//!   simulator can replay the same episodes; with noise, its one random stream is fixed
//!   by `s` too ([`NOISE_STREAM`]) and the noise restarts at its mean every episode, so
//!   the same seed gives the same noisy episodes;
//! - a blob is evaluated only on the task its header names, and only if its actor's shape
//!   is that task's ([`blob_task`], [`check_shape`]);
//! - an evaluation keeps O(1) memory in the number of episodes (statistics are running
//!   sums; episodes are handed to a callback, [`evaluate`] collects them), so any
//!   `--episodes` runs without allocating up front;
//! - an environment step error ends the evaluation with that error.

use crate::error::Error;
use crate::learn::with_noise;
use crate::train::episode_seed;
use crate::train::to_array;
use perch_core::blob;
use perch_core::noise::{OrnsteinUhlenbeck, OuParams};
use perch_core::shipped::{ShippedActor, decode_boxed_any};
use perch_tasks::blob::{blob_task, check_shape};
use perch_tasks::{Env, Task};
use rand::SeedableRng as _;
use serde::Serialize;

/// Statistics of an evaluation, as `perch eval --json` prints them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// The task evaluated on (the blob's).
    pub task: String,
    /// The actor's shape, `obs-h1-h2-act` (e.g. `4-64-64-1`).
    pub shape: String,
    /// The blob's weight data type, `f32` or `int8` (which actor ran).
    pub data_type: String,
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
    /// The exploration noise the actions carried, if any.
    pub noise: Option<Noise>,
}

/// Ornstein–Uhlenbeck noise of an evaluation (`perch eval --ou-sigma`), in action units
/// per environment step, as `perch train`'s flags of the same names.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Noise {
    /// Mean-reversion rate θ.
    pub theta: f64,
    /// Volatility σ.
    pub sigma: f64,
    /// Time step per environment step.
    pub dt: f64,
}

impl Noise {
    /// Checks the parameters as `perch train` does ([`crate::config::validate_ou`]).
    ///
    /// # Errors
    /// [`Error::InvalidConfig`] naming the flag.
    pub fn validate(&self) -> Result<(), Error> {
        crate::config::validate_ou(self.theta, self.sigma, self.dt)
    }

    fn params(&self) -> OuParams {
        OuParams {
            theta: self.theta as f32,
            sigma: self.sigma as f32,
            mu: 0.0,
            dt: self.dt as f32,
        }
    }
}

/// The stream index (of `train::episode_seed(seed, ·)`) that seeds a noisy evaluation's
/// noise: past any episode number an evaluation reaches.
pub const NOISE_STREAM: u64 = u64::MAX;

/// One evaluated episode: its return and the actions taken, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalEpisode {
    /// Undiscounted return.
    pub episode_return: f64,
    /// Actions the actor chose, one per step (`act_dim` values each).
    pub actions: Vec<Vec<f32>>,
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
    let report = evaluate_with(blob, Some(task), episodes, seed, None, |e| kept.push(e))?;
    Ok((report, kept))
}

/// Runs `episodes` episodes of the blob's actor on its task (or on `task`, which must
/// agree with it), with `noise` added to its actions if given, handing each finished
/// episode to `on_episode` (its actions as taken, noise included).
///
/// # Errors
/// [`Error::InvalidConfig`] for no episode or bad noise parameters; the blob's
/// [`Error::Core`]; [`blob_task`]'s errors; an environment's error (building it or
/// stepping it).
pub fn evaluate_with(
    blob: &[u8],
    task: Option<&str>,
    episodes: u64,
    seed: u64,
    noise: Option<Noise>,
    on_episode: impl FnMut(EvalEpisode),
) -> Result<EvalReport, Error> {
    if episodes == 0 {
        return Err(Error::InvalidConfig {
            flag: "--episodes",
            why: "must be at least 1".to_owned(),
        });
    }
    if let Some(noise) = &noise {
        noise.validate()?;
    }
    let header = blob::decode_any_header(blob)?;
    let task = blob_task(&header, task)?;
    check_shape(&header, task)?;
    let stats = perch_tasks::with_task_dims!(task, |OBS, ACT| {
        let actor = decode_boxed_any::<OBS, ACT>(blob)?;
        run::<OBS, ACT>(&*actor, task, episodes, seed, noise, on_episode)?
    });
    Ok(EvalReport {
        task: task.name().to_owned(),
        shape: header.shape.to_string(),
        data_type: header.data_type.to_string(),
        training_steps: header.meta.training_steps,
        mean_return: stats.mean,
        std_return: stats.std(),
        min_return: stats.min,
        max_return: stats.max,
        mean_length: stats.mean_length,
        episodes,
        noise,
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
    noise: Option<Noise>,
    on_episode: impl FnMut(EvalEpisode),
) -> Result<Running, Error> {
    let mut env = task.make(seed)?;
    let bounds = env.action_bounds();
    let (low, high): ([f32; ACT], [f32; ACT]) = (to_array(&bounds.low), to_array(&bounds.high));
    let mut ou = match noise {
        Some(n) => Some(OrnsteinUhlenbeck::<ACT>::new(n.params())?),
        None => None,
    };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(episode_seed(seed, NOISE_STREAM));
    let policy = |obs: &[f64], step: usize| {
        let action = actor.forward(&to_array(obs));
        match ou.as_mut() {
            Some(ou) => {
                if step == 0 {
                    ou.reset();
                }
                with_noise(&action, &ou.sample(&mut rng), &low, &high)
            }
            None => action,
        }
    };
    rollouts(&mut *env, episodes, seed, false, policy, on_episode)
}

/// Runs `episodes` episodes of `policy` on `env`, episode `e` reset with
/// `episode_seed(seed, e)`, and returns their statistics. `policy` is given the
/// observation and the step's index within its episode (0 at each reset). A simulator
/// instability is an error, or with `end_on_instability` the end of that episode.
pub(crate) fn rollouts<const ACT: usize>(
    env: &mut dyn Env,
    episodes: u64,
    seed: u64,
    end_on_instability: bool,
    mut policy: impl FnMut(&[f64], usize) -> [f32; ACT],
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
            let a = policy(&obs, ep.actions.len());
            let step = match env.step(&a.map(f64::from)) {
                Ok(step) => step,
                Err(perch_tasks::Error::Unstable { .. }) if end_on_instability => break,
                Err(e) => return Err(e.into()),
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

    /// A 4-16-16-1 pendulum blob whose actor always acts 0.
    fn still_blob() -> Vec<u8> {
        use perch_core::blob::{Meta, encode_actor, max_encoded_len};
        type Small = perch_core::mlp::Actor<4, 16, 16, 1>;
        let mut actor = Small::zeroed();
        actor.action_scale = [3.0];
        let meta = Meta::new("inverted-pendulum", 0, 0).unwrap();
        let mut buf = vec![0u8; max_encoded_len(Small::SHAPE)];
        let n = encode_actor(&actor, &meta, &mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    fn actions(noise: Option<Noise>, seed: u64) -> Vec<f32> {
        let mut all = Vec::new();
        evaluate_with(&still_blob(), None, 3, seed, noise, |e| {
            all.extend(e.actions.into_iter().flatten());
        })
        .unwrap();
        all
    }

    /// With noise the actions are the actor's (0 here) plus the OU process, inside the
    /// task's bounds, the same for the same seed and other for another; σ = 0 is no noise.
    #[test]
    fn noisy_evaluations_add_seeded_bounded_noise() {
        let noise = |sigma| {
            Some(Noise {
                theta: 0.15,
                sigma,
                dt: 1.0,
            })
        };
        let still = actions(None, 4);
        assert!(still.iter().all(|&a| a == 0.0));
        let noisy = actions(noise(2.0), 4);
        assert!(noisy.iter().any(|&a| a != 0.0));
        assert!(noisy.iter().all(|a| (-3.0..=3.0).contains(a)), "{noisy:?}");
        // σ 2 with θ 0.15 reaches the bounds: the clamp acted.
        assert!(noisy.iter().any(|a| a.abs() == 3.0));
        assert_eq!(noisy, actions(noise(2.0), 4));
        assert_ne!(noisy, actions(noise(2.0), 5));
        assert_eq!(actions(noise(0.0), 4), still);
        // Bad parameters are refused by the flag that gave them, as `perch train` does.
        let bad = Noise {
            theta: 3.0,
            sigma: 0.2,
            dt: 1.0,
        };
        match evaluate_with(&still_blob(), None, 1, 0, Some(bad), |_| {}) {
            Err(Error::InvalidConfig { flag, .. }) => assert_eq!(flag, "--ou-theta"),
            other => panic!("{other:?}"),
        }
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
