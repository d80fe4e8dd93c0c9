//! `perch eval`: runs an exported blob through perch-core's fixed-size actor — the code
//! path a deployed controller runs — on the task, without exploration noise.
//!
//! Invariant: episode `e` (from 1) of an evaluation with seed `s` resets the task with
//! `train::episode_seed(s, e)`, so an evaluation is reproducible and the deploy crate's
//! simulator can replay the same episodes.

use crate::env::Task;
use crate::error::Error;
use crate::train::episode_seed;
use perch_core::shipped::{ShippedActor, decode_boxed};
use serde::Serialize;

/// Statistics of an evaluation, as `perch eval --json` prints them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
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

/// Runs `episodes` episodes of the blob's actor on `task`.
pub fn evaluate(
    blob: &[u8],
    task: &str,
    episodes: u64,
    seed: u64,
) -> Result<(EvalReport, Vec<EvalEpisode>), Error> {
    match Task::from_name(task)? {
        Task::InvertedPendulum => {
            let actor = decode_boxed::<4, 1>(blob)?;
            run::<4, 1>(&*actor, Task::InvertedPendulum, episodes, seed)
        }
    }
}

fn run<const OBS: usize, const ACT: usize>(
    actor: &dyn ShippedActor<OBS, ACT>,
    task: Task,
    episodes: u64,
    seed: u64,
) -> Result<(EvalReport, Vec<EvalEpisode>), Error> {
    let mut env = task.make(seed)?;
    let mut out = Vec::with_capacity(episodes as usize);
    let mut lengths = Vec::with_capacity(episodes as usize);
    for e in 1..=episodes {
        let mut obs = env.reset(Some(episode_seed(seed, e)));
        let mut ep = EvalEpisode {
            episode_return: 0.0,
            actions: Vec::new(),
        };
        loop {
            let mut x = [0.0f32; OBS];
            for (xi, o) in x.iter_mut().zip(&obs) {
                *xi = *o as f32;
            }
            let a = actor.forward(&x);
            let step = env.step(&a.map(f64::from))?;
            ep.actions.push(a.to_vec());
            ep.episode_return += step.reward;
            let done = step.done();
            obs = step.obs;
            if done {
                break;
            }
        }
        lengths.push(ep.actions.len() as f64);
        out.push(ep);
    }
    let returns: Vec<f64> = out.iter().map(|e| e.episode_return).collect();
    let n = returns.len().max(1) as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    let report = EvalReport {
        mean_return: mean,
        std_return: var.sqrt(),
        min_return: returns.iter().copied().fold(f64::INFINITY, f64::min),
        max_return: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        mean_length: lengths.iter().sum::<f64>() / n,
        episodes,
    };
    Ok((report, out))
}
