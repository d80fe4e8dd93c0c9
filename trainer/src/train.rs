//! The training loop: episodes of exploration with Ornstein–Uhlenbeck noise, one DDPG
//! update per environment step once `--learning-starts` transitions are stored, the
//! solve criterion, logs, blobs and checkpoints.
//!
//! Invariants:
//! - Determinism: every random number comes from the run's seed — network
//!   initialisation, exploration noise and replay sampling each from their own PCG
//!   stream, and episode `e` resets the task with seed `episode_seed(seed, e)` — so the
//!   same seed and configuration give the same `episodes.csv` (but its `wall_s` column),
//!   bit for bit, on the same machine.
//! - Checkpoints are taken at episode boundaries, where the noise is reset and the next
//!   reset seed is known, so a checkpoint holds everything else: networks, Adam state,
//!   replay contents, both RNG states, counters and the history. Resuming from one gives
//!   the same results as never stopping.
//! - Every file that matters (blobs, checkpoint, CSVs, JSON) is written atomically; a
//!   non-finite loss or parameter stops the run with [`Error::NonFinite`] before any of
//!   them is overwritten, so the last good checkpoint and blobs survive.

use crate::atomic;
use crate::config::{IsNorm, ReplayKind, TrainConfig};
use crate::ddpg::{Agent, DdpgParams, Networks, ObsNorm};
use crate::env::{Env, Task};
use crate::error::Error;
use crate::export;
use crate::nn::{AdamConfig, HiddenSizes};
use crate::runlog::{self, EpisodeRow, Progress, SamplingWindow, Summary};
use perch_core::noise::{OrnsteinUhlenbeck, OuParams};
use perch_core::replay::{
    self, HeapEntry, HostReplay, ReplayParams, Sample, Transition, WeightNorm,
};
use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Checkpoint file name inside a run folder.
pub const CHECKPOINT: &str = "checkpoint.bin";
/// Format version of [`CHECKPOINT`]; bumped whenever its layout changes. Version 4 added
/// the sampled falls' ranks to the sampling windows; a version-3 checkpoint still
/// resumes, its windows marked as not having recorded them.
pub const CHECKPOINT_VERSION: u32 = 4;
/// The oldest checkpoint version this perch resumes.
const OLDEST_CHECKPOINT_VERSION: u32 = 3;
/// Smallest standard deviation an observation normalisation divides by.
pub const OBS_STD_FLOOR: f32 = 1e-3;
/// Updates per line of `sampling.csv`.
pub const SAMPLING_WINDOW: u64 = 5_000;

/// The seed with which episode `episode` (from 1) resets the task.
pub fn episode_seed(seed: u64, episode: u64) -> u64 {
    // SplitMix64's finaliser over (seed, episode): distinct, well-mixed seeds.
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(episode);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Everything a run needs to continue exactly where it stopped. `W` is the sampling
/// window's layout: [`SamplingWindow`] now, [`SamplingWindowV3`] to read version 3.
#[derive(Serialize, Deserialize)]
struct Checkpoint<const OBS: usize, const ACT: usize, W = SamplingWindow> {
    version: u32,
    config: TrainConfig,
    nets: Networks,
    obs_norm: Option<ObsNorm>,
    explore_rng: Pcg64,
    replay_rng: Pcg64,
    replay_pushes: u64,
    replay_transitions: Vec<Transition<OBS, ACT>>,
    replay_heap: Vec<HeapEntry>,
    history: History<W>,
    wall_s: f64,
}

/// Counters and records of a run so far: part of the run's state and of its checkpoint.
#[derive(Clone, Serialize, Deserialize)]
struct History<W = SamplingWindow> {
    total_steps: u64,
    updates: u64,
    rows: Vec<EpisodeRow>,
    windows: Vec<W>,
    window: W,
    solved_episode: Option<u64>,
    solved_steps: Option<u64>,
    best_avg: f64,
}

/// A sampling window as checkpoint version 3 stored it: without the falls' ranks.
#[derive(Deserialize)]
#[cfg_attr(test, derive(Serialize))]
struct SamplingWindowV3 {
    total_steps: u64,
    updates: u64,
    fill: u64,
    rank_bins: Vec<u64>,
    age_bins: Vec<u64>,
}

impl From<SamplingWindowV3> for SamplingWindow {
    fn from(w: SamplingWindowV3) -> Self {
        Self {
            total_steps: w.total_steps,
            updates: w.updates,
            fill: w.fill,
            rank_bins: w.rank_bins,
            age_bins: w.age_bins,
            fall_rank_bins: Vec::new(),
        }
    }
}

impl<const OBS: usize, const ACT: usize, W> Checkpoint<OBS, ACT, W> {
    /// The same checkpoint as `version`, its sampling windows mapped by `f`.
    fn map_windows<V>(self, version: u32, mut f: impl FnMut(W) -> V) -> Checkpoint<OBS, ACT, V> {
        let h = self.history;
        Checkpoint {
            version,
            config: self.config,
            nets: self.nets,
            obs_norm: self.obs_norm,
            explore_rng: self.explore_rng,
            replay_rng: self.replay_rng,
            replay_pushes: self.replay_pushes,
            replay_transitions: self.replay_transitions,
            replay_heap: self.replay_heap,
            history: History {
                total_steps: h.total_steps,
                updates: h.updates,
                rows: h.rows,
                windows: h.windows.into_iter().map(&mut f).collect(),
                window: f(h.window),
                solved_episode: h.solved_episode,
                solved_steps: h.solved_steps,
                best_avg: h.best_avg,
            },
            wall_s: self.wall_s,
        }
    }
}

/// What one environment step did.
struct EnvStep {
    reward: f64,
    /// The episode ended (terminated or truncated).
    done: bool,
    /// The update made after the step, if learning had started.
    update: Option<crate::ddpg::UpdateOutcome>,
}

/// A training run driven one environment step at a time, writing no files: the
/// training benchmark's handle on the very act → step → store → update path that
/// [`train`] runs. Episodes follow one another as in a run (episode `e` resets with
/// `episode_seed(seed, e)`); the step and episode limits are not applied.
pub struct Stepper<const OBS: usize, const ACT: usize> {
    run: Run<OBS, ACT>,
    obs: [f32; OBS],
    episode: u64,
}

impl<const OBS: usize, const ACT: usize> Stepper<OBS, ACT> {
    /// A fresh run of `config` (validated first) at the start of its first episode.
    pub fn new(config: TrainConfig) -> Result<Self, Error> {
        let mut run = Run::build(prepare(config)?, PathBuf::new(), None)?;
        let obs = run.reset(1);
        Ok(Self {
            run,
            obs,
            episode: 1,
        })
    }

    /// One environment step, with one update once learning has started (returned as
    /// `true`); an episode that ends is followed by the next one's reset.
    pub fn step(&mut self) -> Result<bool, Error> {
        let step = self.run.env_step(&mut self.obs)?;
        if step.done {
            self.episode += 1;
            self.obs = self.run.reset(self.episode);
        }
        Ok(step.update.is_some())
    }

    /// Transitions stored in the replay.
    pub fn replay_len(&self) -> usize {
        self.run.replay.len()
    }
}

/// The mutable state of a run.
struct Run<const OBS: usize, const ACT: usize> {
    config: TrainConfig,
    dir: PathBuf,
    env: Box<dyn Env>,
    agent: Agent,
    replay: HostReplay<OBS, ACT>,
    noise: OrnsteinUhlenbeck<ACT>,
    explore_rng: Pcg64,
    replay_rng: Pcg64,
    samples: Vec<Sample<OBS, ACT>>,
    slots: Vec<usize>,
    priorities: Vec<f32>,
    action_low: [f32; ACT],
    action_high: [f32; ACT],
    h: History,
    wall_before: f64,
}

/// Trains according to `config` (validated first), or resumes the run in
/// `resume` if given; returns the run folder and its summary.
pub fn train(config: TrainConfig, resume: Option<&Path>) -> Result<(PathBuf, Summary), Error> {
    let config = match resume {
        // A resumed run keeps the configuration it was started with.
        Some(dir) => {
            crate::fpu::flush_subnormals();
            peek(dir)?
        }
        None => prepare(config)?,
    };
    match Task::from_name(&config.task)? {
        Task::InvertedPendulum => train_task::<4, 1>(config, resume),
    }
}

/// What every new run starts with: subnormals flushed on this thread, the preset
/// filled in and every value checked.
fn prepare(config: TrainConfig) -> Result<TrainConfig, Error> {
    crate::fpu::flush_subnormals();
    let config = config.resolved();
    config.validate()?;
    Ok(config)
}

/// The networks and observation normalisation of the checkpoint in run folder `dir`.
pub fn load_networks(dir: &Path) -> Result<(Networks, Option<ObsNorm>), Error> {
    match Task::from_name(&peek(dir)?.task)? {
        Task::InvertedPendulum => {
            let ck = read_checkpoint::<4, 1>(dir)?;
            Ok((ck.nets, ck.obs_norm))
        }
    }
}

/// The configuration recorded in `dir`'s checkpoint (its first fields). The version
/// is read first, so a checkpoint of another layout is named as such.
fn peek(dir: &Path) -> Result<TrainConfig, Error> {
    let path = dir.join(CHECKPOINT);
    let bytes = std::fs::read(&path).map_err(Error::io(&path))?;
    let bad = |why: String| Error::Checkpoint {
        path: path.clone(),
        why,
    };
    let (version, rest) =
        postcard::take_from_bytes::<u32>(&bytes).map_err(|e| bad(e.to_string()))?;
    supported_version(version).map_err(bad)?;
    let (config, _) =
        postcard::take_from_bytes::<TrainConfig>(rest).map_err(|e| bad(e.to_string()))?;
    Ok(config)
}

fn read_checkpoint<const OBS: usize, const ACT: usize>(
    dir: &Path,
) -> Result<Checkpoint<OBS, ACT>, Error> {
    let path = dir.join(CHECKPOINT);
    let bytes = std::fs::read(&path).map_err(Error::io(&path))?;
    let bad = |e: postcard::Error| Error::Checkpoint {
        path: path.clone(),
        why: e.to_string(),
    };
    let (version, _) = postcard::take_from_bytes::<u32>(&bytes).map_err(bad)?;
    match version {
        CHECKPOINT_VERSION => postcard::from_bytes(&bytes).map_err(bad),
        OLDEST_CHECKPOINT_VERSION => {
            postcard::from_bytes::<Checkpoint<OBS, ACT, SamplingWindowV3>>(&bytes)
                .map(|ck| ck.map_windows(CHECKPOINT_VERSION, SamplingWindow::from))
                .map_err(bad)
        }
        v => Err(Error::Checkpoint {
            path,
            why: supported_version(v).err().unwrap_or_default(),
        }),
    }
}

/// `Ok` for a checkpoint version this perch reads, else the reason it does not.
fn supported_version(version: u32) -> Result<(), String> {
    if (OLDEST_CHECKPOINT_VERSION..=CHECKPOINT_VERSION).contains(&version) {
        Ok(())
    } else {
        Err(format!(
            "version {version} (this perch reads {OLDEST_CHECKPOINT_VERSION} to {CHECKPOINT_VERSION})"
        ))
    }
}

fn train_task<const OBS: usize, const ACT: usize>(
    config: TrainConfig,
    resume: Option<&Path>,
) -> Result<(PathBuf, Summary), Error> {
    let mut run = match resume {
        Some(dir) => Run::<OBS, ACT>::resume(dir)?,
        None => Run::<OBS, ACT>::start(config)?,
    };
    let summary = run.run()?;
    Ok((run.dir, summary))
}

fn default_run_dir(config: &TrainConfig) -> PathBuf {
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from("runs").join(format!(
        "{}__{}__{}__{}",
        config.task,
        config.replay.name(),
        config.seed,
        unix
    ))
}

fn replay_params(config: &TrainConfig) -> ReplayParams {
    ReplayParams {
        kind: match config.replay {
            ReplayKind::Rank => replay::ReplayKind::Rank,
            ReplayKind::Uniform => replay::ReplayKind::Uniform,
        },
        alpha: config.alpha as f32,
        weight_norm: match config.is_norm {
            IsNorm::Batch => WeightNorm::Batch,
            IsNorm::Buffer => WeightNorm::Buffer,
        },
    }
}

fn ddpg_params(config: &TrainConfig, task: Task) -> DdpgParams {
    let adam = |lr: Option<f64>, l2: f64| AdamConfig {
        lr: lr.unwrap_or(1e-3) as f32,
        weight_decay: l2 as f32,
        ..AdamConfig::default()
    };
    DdpgParams {
        gamma: config.gamma as f32,
        tau: config.tau as f32,
        target_range: config.clip_targets.then(|| {
            let (r_min, r_max) = task.reward_range();
            let horizon = 1.0 / (1.0 - config.gamma);
            ((r_min * horizon) as f32, (r_max * horizon) as f32)
        }),
        actor_opt: adam(config.actor_lr, 0.0),
        critic_opt: adam(config.critic_lr, config.critic_l2.unwrap_or(0.0)),
    }
}

fn ou_params(config: &TrainConfig) -> OuParams {
    OuParams {
        theta: config.ou_theta as f32,
        sigma: config.ou_sigma as f32,
        mu: 0.0,
        dt: config.ou_dt as f32,
    }
}

/// The run's three independent random streams, from its seed.
fn streams(seed: u64) -> (Pcg64, Pcg64, Pcg64) {
    let stream = |k: u64| Pcg64::seed_from_u64(episode_seed(seed, u64::MAX - k));
    (stream(0), stream(1), stream(2))
}

fn to_array<const N: usize>(v: &[f64]) -> [f32; N] {
    let mut out = [0.0f32; N];
    for (o, x) in out.iter_mut().zip(v) {
        *o = *x as f32;
    }
    out
}

impl<const OBS: usize, const ACT: usize> Run<OBS, ACT> {
    fn build(config: TrainConfig, dir: PathBuf, nets: Option<Networks>) -> Result<Self, Error> {
        let task = Task::from_name(&config.task)?;
        let env = task.make(config.seed)?;
        if env.obs_dim() != OBS || env.action_dim() != ACT {
            return Err(Error::InvalidConfig {
                flag: "--task",
                why: "dimension mismatch".into(),
            });
        }
        let bounds = env.action_bounds();
        let action_low: [f32; ACT] = to_array(&bounds.low);
        let action_high: [f32; ACT] = to_array(&bounds.high);
        let (mut init_rng, explore_rng, replay_rng) = streams(config.seed);
        let hidden = HiddenSizes {
            h1: config.hidden.h1,
            h2: config.hidden.h2,
        };
        let params = ddpg_params(&config, task);
        let agent = match nets {
            Some(nets) => Agent::from_networks(nets, params),
            None => Agent::new(
                OBS,
                &action_low,
                &action_high,
                hidden,
                params,
                &mut init_rng,
            ),
        };
        let replay =
            HostReplay::<OBS, ACT>::with_capacity(replay_params(&config), config.buffer_size)?;
        let noise = OrnsteinUhlenbeck::new(ou_params(&config))?;
        Ok(Self {
            samples: vec![Sample::EMPTY; config.batch_size],
            slots: Vec::with_capacity(config.batch_size),
            priorities: Vec::with_capacity(config.batch_size),
            config,
            dir,
            env,
            agent,
            replay,
            noise,
            explore_rng,
            replay_rng,
            action_low,
            action_high,
            h: History {
                total_steps: 0,
                updates: 0,
                rows: Vec::new(),
                windows: Vec::new(),
                window: SamplingWindow::new(),
                solved_episode: None,
                solved_steps: None,
                best_avg: f64::NEG_INFINITY,
            },
            wall_before: 0.0,
        })
    }

    fn start(config: TrainConfig) -> Result<Self, Error> {
        let dir = config
            .out
            .clone()
            .unwrap_or_else(|| default_run_dir(&config));
        std::fs::create_dir_all(&dir).map_err(Error::io(&dir))?;
        if dir.join(CHECKPOINT).exists() {
            return Err(Error::InvalidConfig {
                flag: "--out",
                why: format!(
                    "{} already holds a run; use --resume {} to continue it",
                    dir.display(),
                    dir.display()
                ),
            });
        }
        #[derive(Serialize)]
        struct ConfigFile<'a> {
            perch_version: &'static str,
            #[serde(flatten)]
            config: &'a TrainConfig,
        }
        runlog::write_json(
            &dir,
            "config.json",
            &ConfigFile {
                perch_version: env!("CARGO_PKG_VERSION"),
                config: &config,
            },
        )
        .map_err(Error::io(&dir))?;
        Self::build(config, dir, None)
    }

    fn resume(dir: &Path) -> Result<Self, Error> {
        let ck = read_checkpoint::<OBS, ACT>(dir)?;
        let mut run = Self::build(ck.config, dir.to_path_buf(), Some(ck.nets))?;
        run.replay
            .restore(ck.replay_pushes, &ck.replay_transitions, &ck.replay_heap)?;
        run.agent.set_obs_norm(ck.obs_norm);
        run.explore_rng = ck.explore_rng;
        run.replay_rng = ck.replay_rng;
        run.h = ck.history;
        run.wall_before = ck.wall_s;
        Ok(run)
    }

    fn checkpoint(&self, wall_s: f64) -> Result<(), Error> {
        let ck = Checkpoint::<OBS, ACT> {
            version: CHECKPOINT_VERSION,
            config: self.config.clone(),
            nets: self.agent.networks().clone(),
            obs_norm: self.agent.obs_norm().cloned(),
            explore_rng: self.explore_rng.clone(),
            replay_rng: self.replay_rng.clone(),
            replay_pushes: self.replay.pushes(),
            replay_transitions: self.replay.transitions().to_vec(),
            replay_heap: self.replay.heap_entries().to_vec(),
            history: self.h.clone(),
            wall_s,
        };
        let path = self.dir.join(CHECKPOINT);
        let bytes = postcard::to_stdvec(&ck).map_err(|e| Error::Checkpoint {
            path: path.clone(),
            why: e.to_string(),
        })?;
        atomic::write(&path, &bytes).map_err(Error::io(&path))
    }

    fn write_logs(&self) -> Result<(), Error> {
        let csv = runlog::episodes_csv(&self.h.rows);
        let path = self.dir.join("episodes.csv");
        atomic::write(&path, csv.as_bytes()).map_err(Error::io(&path))?;
        let path = self.dir.join("sampling.csv");
        atomic::write(&path, runlog::sampling_csv(&self.h.windows).as_bytes())
            .map_err(Error::io(&path))
    }

    fn write_blob(&self, name: &str) -> Result<(), Error> {
        let bytes = export::actor_blob(
            &self.agent.networks().actor,
            self.agent.obs_norm(),
            &self.config.task,
            self.config.seed,
            self.h.total_steps,
        )?;
        let path = self.dir.join(name);
        atomic::write(&path, &bytes).map_err(Error::io(&path))
    }

    /// β at the current step: linear from β0 to 1 over `beta_steps`.
    fn beta(&self) -> f32 {
        let steps = self
            .config
            .beta_steps
            .unwrap_or(self.config.max_steps)
            .max(1) as f64;
        let frac = (self.h.total_steps as f64 / steps).min(1.0);
        (self.config.beta0 + (1.0 - self.config.beta0) * frac) as f32
    }

    /// Whether enough transitions are stored for updates to run.
    fn learning(&self) -> bool {
        self.replay.len() as u64
            >= self
                .config
                .learning_starts
                .max(self.config.batch_size as u64)
    }

    fn finished(&self) -> bool {
        self.h.solved_episode.is_some()
            || self.h.rows.len() as u64 >= self.config.max_episodes
            || self.h.total_steps >= self.config.max_steps
    }

    fn run(&mut self) -> Result<Summary, Error> {
        let started = Instant::now();
        let wall = |before: f64| before + started.elapsed().as_secs_f64();
        let mut progress = Progress::new(self.config.log_every);
        let window = self.config.solve_window;
        let mut recent: VecDeque<f64> = self
            .h
            .rows
            .iter()
            .rev()
            .take(window)
            .map(|r| r.episode_return)
            .rev()
            .collect();
        let steps_at_start = self.h.total_steps;
        while !self.finished() {
            let episode = self.h.rows.len() as u64 + 1;
            let (steps, ret, losses) = self.episode(episode)?;
            if recent.len() == window {
                recent.pop_front();
            }
            recent.push_back(ret);
            let avg = recent.iter().sum::<f64>() / recent.len() as f64;
            let wall_s = wall(self.wall_before);
            let row = EpisodeRow {
                episode,
                steps,
                episode_return: ret,
                avg100: avg,
                total_steps: self.h.total_steps,
                wall_s,
                critic_loss: losses[0],
                actor_loss: losses[1],
                mean_abs_td: losses[2],
            };
            let sps = (self.h.total_steps - steps_at_start) as f64
                / started.elapsed().as_secs_f64().max(1e-9);
            progress.episode(&row, std::time::Duration::from_secs_f64(wall_s), sps);
            self.h.rows.push(row);
            if recent.len() == window && avg > self.h.best_avg {
                self.h.best_avg = avg;
                self.write_blob("best.perch")?;
            }
            if recent.len() == window
                && avg >= self.config.solve_threshold
                && self.h.solved_episode.is_none()
            {
                self.h.solved_episode = Some(episode);
                self.h.solved_steps = Some(self.h.total_steps);
            }
            let every = self.config.checkpoint_every;
            if every > 0 && episode.is_multiple_of(every) && !self.finished() {
                self.write_logs()?;
                self.write_blob("policy.perch")?;
                self.checkpoint(wall(self.wall_before))?;
            }
        }
        if self.h.best_avg == f64::NEG_INFINITY {
            // Fewer episodes than the window: the final policy is the best we know.
            self.write_blob("best.perch")?;
        }
        self.write_blob("policy.perch")?;
        self.write_logs()?;
        let wall_s = wall(self.wall_before);
        self.checkpoint(wall_s)?;
        let summary = Summary {
            solved: self.h.solved_episode.is_some(),
            solved_episode: self.h.solved_episode,
            solved_steps: self.h.solved_steps,
            final_avg100: recent.iter().sum::<f64>() / recent.len().max(1) as f64,
            episodes: self.h.rows.len() as u64,
            total_steps: self.h.total_steps,
            updates: self.h.updates,
            wall_s,
            steps_per_s: self.h.total_steps as f64 / wall_s.max(1e-9),
            best_avg100: if self.h.best_avg.is_finite() {
                self.h.best_avg
            } else {
                f64::NAN
            },
            machine: Some(crate::machine::Machine::this()),
        };
        runlog::write_json(&self.dir, "summary.json", &summary).map_err(Error::io(&self.dir))?;
        progress.finish(&match summary.solved_episode {
            Some(e) => format!(
                "solved at episode {e} ({} steps); run folder {}",
                summary.solved_steps.unwrap_or(0),
                self.dir.display()
            ),
            None => format!(
                "not solved after {} episodes; run folder {}",
                summary.episodes,
                self.dir.display()
            ),
        });
        Ok(summary)
    }

    /// Runs one episode; returns its steps, return and mean (critic loss, actor loss, |δ|).
    fn episode(&mut self, episode: u64) -> Result<(u64, f64, [f64; 3]), Error> {
        let mut obs = self.reset(episode);
        let (mut steps, mut ret) = (0u64, 0.0f64);
        let mut sums = [0.0f64; 3];
        let mut n_updates = 0u64;
        loop {
            let step = self.env_step(&mut obs)?;
            steps += 1;
            ret += step.reward;
            if let Some(out) = step.update {
                sums[0] += f64::from(out.critic_loss);
                sums[1] += f64::from(out.actor_loss);
                sums[2] += f64::from(out.mean_abs_td);
                n_updates += 1;
            }
            if step.done || self.h.total_steps >= self.config.max_steps {
                break;
            }
        }
        let means = if n_updates == 0 {
            [f64::NAN; 3]
        } else {
            sums.map(|s| s / n_updates as f64)
        };
        Ok((steps, ret, means))
    }

    /// Starts episode `episode`: resets the task with its seed and the noise; returns the
    /// first observation.
    fn reset(&mut self, episode: u64) -> [f32; OBS] {
        self.noise.reset();
        to_array(
            &self
                .env
                .reset(Some(episode_seed(self.config.seed, episode))),
        )
    }

    /// One environment step from `obs` (which becomes the next observation): act, step
    /// the task, store the transition and, once learning, make one update.
    fn env_step(&mut self, obs: &mut [f32; OBS]) -> Result<EnvStep, Error> {
        // Act: uniform random actions until learning starts (if --random-start),
        // then μ(s) plus OU noise (in action units), clamped to the bounds.
        let mut action = [0.0f32; ACT];
        if self.config.random_start && !self.learning() {
            for (i, a) in action.iter_mut().enumerate() {
                let u = (self.explore_rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32;
                *a = self.action_low[i] + u * (self.action_high[i] - self.action_low[i]);
            }
        } else {
            let noise = self.noise.sample(&mut self.explore_rng);
            let mu = self.agent.act(obs);
            for i in 0..ACT {
                action[i] = (mu[i] + noise[i]).clamp(self.action_low[i], self.action_high[i]);
            }
        }
        let action_f64 = action.map(f64::from);
        let step = self.env.step(&action_f64)?;
        let next_obs: [f32; OBS] = to_array(&step.obs);
        self.replay.push(Transition {
            obs: *obs,
            action,
            reward: step.reward as f32,
            next_obs,
            terminated: step.terminated,
        });
        self.h.total_steps += 1;
        *obs = next_obs;

        let mut update = None;
        if self.learning() {
            if self.config.obs_norm && self.agent.obs_norm().is_none() {
                // Freeze the statistics of everything stored so far (see --obs-norm).
                let rows = self.replay.transitions().iter().map(|t| &t.obs[..]);
                let norm = ObsNorm::from_rows(rows, OBS, OBS_STD_FLOOR);
                self.agent.set_obs_norm(Some(norm));
            }
            update = Some(self.update()?);
        }
        Ok(EnvStep {
            reward: step.reward,
            done: step.done(),
            update,
        })
    }

    fn update(&mut self) -> Result<crate::ddpg::UpdateOutcome, Error> {
        let beta = self.beta();
        self.replay
            .sample(&mut self.replay_rng, beta, &mut self.samples)?;
        let train_actor = self.h.updates >= self.config.actor_delay;
        let out = self.agent.update(&self.samples, train_actor);
        self.h.updates += 1;
        if !(out.critic_loss.is_finite() && out.actor_loss.is_finite() && self.agent.is_finite()) {
            return Err(Error::NonFinite {
                update: self.h.updates,
            });
        }
        // New priorities |δ| + ε for the sampled slots.
        self.slots.clear();
        self.priorities.clear();
        let eps = self.config.priority_eps as f32;
        for (s, d) in self.samples.iter().zip(self.agent.td_errors()) {
            self.slots.push(s.slot);
            self.priorities.push(d.abs() + eps);
            self.h
                .window
                .record(s.rank as u64, s.age as u64, s.transition.terminated);
        }
        if self.config.replay == ReplayKind::Rank {
            self.replay
                .update_priorities(&self.slots, &self.priorities)?;
            let every = self.config.rebalance_every.unwrap_or(0);
            if every > 0 && self.h.updates.is_multiple_of(every) {
                self.replay.rebalance();
            }
        }
        self.h.window.updates += 1;
        if self.h.window.updates >= SAMPLING_WINDOW {
            self.h.window.total_steps = self.h.total_steps;
            self.h.window.fill = self.replay.len() as u64;
            self.h.windows.push(std::mem::take(&mut self.h.window));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(out: &Path, max_episodes: u64) -> TrainConfig {
        TrainConfig {
            out: Some(out.to_path_buf()),
            seed: 9,
            hidden: crate::nn::HiddenSizes { h1: 16, h2: 16 },
            max_steps: 16_000,
            max_episodes,
            learning_starts: 300,
            buffer_size: 2_000,
            checkpoint_every: 0,
            ..TrainConfig::default()
        }
    }

    fn without_wall_clock(dir: &Path) -> Vec<String> {
        let csv = std::fs::read_to_string(dir.join("episodes.csv")).unwrap();
        csv.lines()
            .map(|l| {
                let mut cols: Vec<&str> = l.split(',').collect();
                cols.remove(5);
                cols.join(",")
            })
            .collect()
    }

    /// A version-3 checkpoint (made here from a version-4 one by dropping the fall
    /// ranks) resumes to the same episodes as an uninterrupted run; the windows from
    /// before the resume, the one then in progress included, have no fall ranks, the
    /// later ones have them.
    #[test]
    fn a_version_3_checkpoint_resumes_without_fall_ranks_before_it() {
        let base = std::env::temp_dir().join(format!("perch-ck3-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let (whole, part) = (base.join("whole"), base.join("part"));
        let (_, summary) = train(small(&whole, 1_000_000), None).unwrap();
        // The same run stopped at the first episode past the first sampling window's end
        // (learning starts at step 300, a window is SAMPLING_WINDOW updates).
        let first_window_end = 300 + SAMPLING_WINDOW;
        let episodes = without_wall_clock(&whole);
        let stop = episodes[1..]
            .iter()
            .position(|l| {
                l.split(',').nth(4).unwrap().parse::<u64>().unwrap() > first_window_end + 500
            })
            .unwrap() as u64
            + 1;
        assert!(stop < summary.episodes, "the run goes on past the stop");
        train(small(&part, stop), None).unwrap();
        let path = part.join(CHECKPOINT);
        let ck: Checkpoint<4, 1> = postcard::from_bytes(&std::fs::read(&path).unwrap()).unwrap();
        assert!(
            !ck.history.windows.is_empty(),
            "a finished window to convert"
        );
        let old = |w: SamplingWindow| SamplingWindowV3 {
            total_steps: w.total_steps,
            updates: w.updates,
            fill: w.fill,
            rank_bins: w.rank_bins,
            age_bins: w.age_bins,
        };
        let mut v3 = ck.map_windows(3, old);
        // The prepared configuration, with the uninterrupted run's episode limit.
        v3.config.max_episodes = 1_000_000;
        let converted = v3.history.windows.len();
        std::fs::write(&path, postcard::to_stdvec(&v3).unwrap()).unwrap();
        train(TrainConfig::default(), Some(&part)).unwrap();
        assert_eq!(without_wall_clock(&part), without_wall_clock(&whole));
        let windows = crate::report::runs::parse_sampling(
            &std::fs::read_to_string(part.join("sampling.csv")).unwrap(),
        )
        .unwrap();
        let whole_windows = crate::report::runs::parse_sampling(
            &std::fs::read_to_string(whole.join("sampling.csv")).unwrap(),
        )
        .unwrap();
        assert_eq!(windows.len(), whole_windows.len());
        assert!(windows.len() > converted + 1, "windows after the resume");
        for (i, (w, full)) in windows.iter().zip(&whole_windows).enumerate() {
            assert_eq!(w.rank_bins, full.rank_bins, "window {i}");
            if i <= converted {
                assert!(
                    w.fall_rank_bins.is_empty(),
                    "window {i} predates the resume"
                );
            } else {
                assert_eq!(w.fall_rank_bins, full.fall_rank_bins, "window {i}");
            }
        }
        let _ = std::fs::remove_dir_all(base);
    }
}
