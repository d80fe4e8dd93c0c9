//! The training loop around the learner ([`crate::learn`]): episodes of one environment
//! step and, once `--learning-starts` transitions are stored, one learning step each; the
//! solve criterion, evaluations, logs, blobs and checkpoints.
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
use crate::checkpoint;
use crate::config::TrainConfig;
use crate::ddpg::{Agent, DdpgParams, Networks, ObsNorm, Td3Params};
use crate::error::Error;
use crate::export;
use crate::learn::Learner;
use crate::nn::{AdamConfig, HiddenSizes};
use crate::runlog::{self, EpisodeRow, EvalRow, Progress, SamplingWindow, Summary};
use perch_core::noise::{OrnsteinUhlenbeck, OuParams};
use perch_core::replay::{HostReplay, ReplayParams, Sample, Transition};
use perch_tasks::{Env, Task};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Checkpoint file name inside a run folder.
pub const CHECKPOINT: &str = checkpoint::FILE;
pub use crate::learn::OBS_STD_FLOOR;
/// Updates per line of `sampling.csv`.
pub const SAMPLING_WINDOW: u64 = 5_000;

/// Set when a signal asked the run to stop; see [`stop_on_signals`].
static STOP: AtomicBool = AtomicBool::new(false);

/// Whether a signal asked training to stop.
fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// Makes SIGINT, SIGTERM and SIGHUP stop [`train`] at the end of the episode in
/// progress, with its logs, blobs and checkpoint written ([`Error::Interrupted`]); a
/// second signal ends the process at once (exit status 130) with one line saying so,
/// which the atomic writes make safe too. For the `perch train` command; call it once per process.
pub fn stop_on_signals() -> Result<(), String> {
    ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::Relaxed) {
            // write(2) itself, not std's stderr, whose lock the main thread may hold while
            // blocked on a full pipe: "at once" must not wait for it.
            const AT_ONCE: &[u8] = b"\nperch: stopped at once; the run folder keeps its last \
                checkpoint, if the run reached one (`perch train --resume` continues from it)\n";
            // SAFETY: fd 2 and a valid static buffer of the given length; a failed or short
            // write only loses the line.
            let _ = unsafe { libc::write(2, AT_ONCE.as_ptr().cast(), AT_ONCE.len()) };
            std::process::exit(130);
        }
        let _ = writeln!(
            std::io::stderr(),
            "\nperch: stopping at the end of this episode (signal again to stop at once)"
        );
    })
    .map_err(|e| e.to_string())
}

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

/// Counters and records of a run so far: part of the run's state and of its checkpoint.
#[derive(Clone, Serialize, Deserialize)]
struct History {
    total_steps: u64,
    updates: u64,
    rows: Vec<EpisodeRow>,
    windows: Vec<SamplingWindow>,
    window: SamplingWindow,
    solved_episode: Option<u64>,
    solved_steps: Option<u64>,
    best_avg: f64,
    /// Episodes ended by a simulator instability (see [`Error::Unstable`]).
    unstable_episodes: u64,
    /// The evaluations so far (`--eval-every`).
    evals: Vec<EvalRow>,
    /// The best evaluation's mean return (−∞ before the first).
    best_eval: f64,
}

/// A run's checkpoint.
type Checkpoint<const OBS: usize, const ACT: usize> = checkpoint::Checkpoint<OBS, ACT, History>;

/// What one episode did.
struct EpisodeResult {
    steps: u64,
    episode_return: f64,
    /// Means over the episode's updates (NaN if none).
    critic_loss: f64,
    actor_loss: f64,
    mean_abs_td: f64,
    /// It ended by termination (not the time limit, the step limit or an instability).
    terminated: bool,
}

/// What one environment step did.
struct EnvStep {
    reward: f64,
    /// The episode ended (terminated or truncated).
    done: bool,
    /// It ended by termination.
    terminated: bool,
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
    /// The calling thread's pool of `--threads` (it must step the run).
    _threads: crate::nn::pool::Threads,
}

impl<const OBS: usize, const ACT: usize> Stepper<OBS, ACT> {
    /// A fresh run of `config` (validated first) at the start of its first episode, on
    /// the kernel path `PERCH_ISA` names (checked) and `config.threads` threads of which
    /// the calling thread is the first.
    pub fn new(config: TrainConfig) -> Result<Self, Error> {
        crate::nn::isa::select_from_env()?;
        let config = prepare(config)?;
        let threads = crate::nn::pool::Threads::start(config.threads)?;
        let mut run = Run::build(config, PathBuf::new(), None)?;
        let obs = run.reset(1);
        Ok(Self {
            run,
            obs,
            episode: 1,
            _threads: threads,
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
        self.run.learner.replay.len()
    }
}

/// The mutable state of a run.
struct Run<const OBS: usize, const ACT: usize> {
    config: TrainConfig,
    dir: PathBuf,
    env: Box<dyn Env>,
    /// The environment of the evaluations (`--eval-every`), apart from training's.
    eval_env: Option<Box<dyn Env>>,
    /// The agent, its replay and its exploration ([`crate::learn`]).
    learner: Learner<OBS, ACT>,
    history: History,
    wall_before: f64,
    /// The run folder's lock, held while the run trains (none for a [`Stepper`]).
    lock: Option<std::fs::File>,
}

/// Trains according to `config` (validated first), or resumes the run in
/// `resume` if given; returns the run folder and its summary.
pub fn train(config: TrainConfig, resume: Option<&Path>) -> Result<(PathBuf, Summary), Error> {
    crate::nn::isa::select_from_env()?;
    let config = match resume {
        // A resumed run keeps the configuration it was started with, but for the thread
        // count, which is not part of it (no result depends on it).
        Some(dir) => {
            crate::nn::pool::check(config.threads)?;
            crate::fpu::flush_subnormals();
            TrainConfig {
                threads: config.threads,
                ..checkpoint::read_config(dir)?
            }
        }
        None => prepare(config)?,
    };
    perch_tasks::with_task_dims!(Task::from_name(&config.task)?, |OBS, ACT| {
        train_task::<OBS, ACT>(config, resume)
    })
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
    let task = Task::from_name(&checkpoint::read_config(dir)?.task)?;
    perch_tasks::with_task_dims!(task, |OBS, ACT| {
        let ck: Checkpoint<OBS, ACT> = checkpoint::read(dir)?;
        Ok((ck.nets, ck.obs_norm))
    })
}

/// Decodes `bytes` as a whole checkpoint of the task its configuration names, with
/// every check [`checkpoint`] makes before a resume restores anything: the fuzz target's
/// entry point.
pub fn check_checkpoint(bytes: &[u8]) -> Result<(), String> {
    let config = checkpoint::decode_config(bytes)?;
    let task = Task::from_name(&config.task).map_err(|e| e.to_string())?;
    perch_tasks::with_task_dims!(task, |OBS, ACT| check_restore::<OBS, ACT>(bytes))
}

fn check_restore<const OBS: usize, const ACT: usize>(bytes: &[u8]) -> Result<(), String> {
    let ck: Checkpoint<OBS, ACT> = checkpoint::decode(bytes)?;
    check_restorable(&ck)?;
    let mut replay =
        HostReplay::<OBS, ACT>::with_capacity(replay_params(&ck.config), ck.config.buffer_size)
            .map_err(|e| e.to_string())?;
    replay
        .restore(ck.replay_pushes, &ck.replay_transitions, &ck.replay_heap)
        .map_err(|e| e.to_string())
}

/// What a resume checks of a decoded checkpoint before it builds anything from it
/// (the replay's own contents are checked as it restores them): the configuration
/// passes [`TrainConfig::validate`], the networks and the normalisation fit the task and
/// the configured sizes.
fn check_restorable<const OBS: usize, const ACT: usize>(
    ck: &Checkpoint<OBS, ACT>,
) -> Result<(), String> {
    ck.config
        .validate()
        .map_err(|e| format!("its configuration is invalid: {e}"))?;
    let hidden = HiddenSizes {
        h1: ck.config.hidden.h1,
        h2: ck.config.hidden.h2,
    };
    ck.nets
        .check(OBS, ACT, hidden, ck.config.algo == crate::config::Algo::Td3)?;
    match &ck.obs_norm {
        Some(norm) => norm.check(OBS),
        None => Ok(()),
    }
}

fn train_task<const OBS: usize, const ACT: usize>(
    config: TrainConfig,
    resume: Option<&Path>,
) -> Result<(PathBuf, Summary), Error> {
    let threads = crate::nn::pool::Threads::start(config.threads)?;
    let mut run = match resume {
        Some(dir) => Run::<OBS, ACT>::resume(dir, threads.count())?,
        None => Run::<OBS, ACT>::start(config)?,
    };
    let summary = run.run()?;
    drop(threads);
    Ok((run.dir, summary))
}

/// The text of `config.json` for `config` (with the perch version).
fn config_text(config: &TrainConfig) -> std::io::Result<String> {
    #[derive(Serialize)]
    struct ConfigFile<'a> {
        perch_version: &'static str,
        #[serde(flatten)]
        config: &'a TrainConfig,
    }
    runlog::json_text(&ConfigFile {
        perch_version: env!("CARGO_PKG_VERSION"),
        config,
    })
}

/// Writes `config.json` of run folder `dir` for `config` (with the perch version), unless
/// it already holds exactly that.
fn write_config(dir: &Path, config: &TrainConfig) -> Result<(), Error> {
    let path = dir.join("config.json");
    let text = config_text(config).map_err(Error::io(&path))?;
    if std::fs::read(&path).ok().as_deref() == Some(text.as_bytes()) {
        return Ok(());
    }
    crate::atomic::write(&path, text.as_bytes()).map_err(Error::io(&path))
}

/// The files a run writes into its folder (besides the lock and temporaries).
pub const RUN_FILES: &[&str] = &[
    "config.json",
    "episodes.csv",
    "evals.csv",
    "sampling.csv",
    "summary.json",
    "policy.perch",
    "best.perch",
    // Written by `perch train --quantize int8` at the end (crate::quantize::quantize_run).
    "policy-int8.perch",
    "best-int8.perch",
    CHECKPOINT,
];

/// The lock a trainer holds on its run folder for as long as it runs (an advisory
/// `flock` on this file, released by the operating system when the process ends).
pub const LOCK_FILE: &str = ".perch.lock";

/// What a folder `--out` names may hold when a run starts there.
#[derive(Debug, PartialEq, Eq)]
enum OutFolder {
    /// New, or empty (the lock file and temporaries of run files aside); or a folder
    /// that cannot be listed and holds none of the run's files.
    Empty,
    /// The files (of [`RUN_FILES`]) of an attempt at this very run that stopped before
    /// its first checkpoint; nothing else.
    Attempt(Vec<&'static str>),
}

/// Classifies a folder `--out` names, refusing it unless it is new or empty (the lock
/// file and a temporary of a run file, which a trainer that died may leave, aside), so no
/// record of another run is ever overwritten and no folder of other files becomes a run.
/// The message says what the folder holds: a run to resume, a run stopped before its
/// first checkpoint, a record of a run, or other files.
///
/// One case is taken: the files of an attempt at this very run (its `config.json` is
/// `config_text`, byte for byte) that stopped before its first checkpoint, as a killed
/// scheduler task leaves them. The same seed re-makes them, so the caller may clear them
/// (under the folder's lock, [`clear_attempt`]) and start the run afresh.
fn classify_out_folder(dir: &Path, config_text: &str) -> Result<OutFolder, Error> {
    let refuse = |why: String| Err(Error::InvalidConfig { flag: "--out", why });
    if dir.exists() && !dir.is_dir() {
        return refuse(format!("{} exists and is not a folder", dir.display()));
    }
    if dir.join(CHECKPOINT).exists() {
        return refuse(format!(
            "{} already holds a run; continue it with `perch train --resume {}` (if it has not \
             finished), or choose a new folder",
            dir.display(),
            dir.display()
        ));
    }
    let records: Vec<&'static str> = RUN_FILES
        .iter()
        .copied()
        .filter(|f| dir.join(f).exists())
        .collect();
    let unfinished = records.contains(&"config.json") && !records.contains(&"summary.json");
    let same_run = unfinished
        && std::fs::read(dir.join("config.json")).ok().as_deref() == Some(config_text.as_bytes());
    if unfinished && !same_run {
        return refuse(format!(
            "{} holds {} of a run that stopped before its first checkpoint; delete them to \
             start that run again, or choose a new folder",
            dir.display(),
            records.join(", ")
        ));
    }
    if let (false, Some(file)) = (same_run, records.first()) {
        return refuse(format!(
            "{} already holds {file} of another run; choose a new folder",
            dir.display()
        ));
    }
    let found = if records.is_empty() {
        OutFolder::Empty
    } else {
        OutFolder::Attempt(records.clone())
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        // Not there yet, or not listable (which creating the run's files reports): what
        // could be seen of it is all there is to say.
        return Ok(found);
    };
    let mut others = entries
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .filter(|name| {
            name != LOCK_FILE
                && !RUN_FILES
                    .iter()
                    .any(|f| crate::atomic::is_temporary(name, f))
                && !records.iter().any(|f| name == *f)
        });
    if let Some(first) = others.next() {
        let more = others.count();
        return refuse(format!(
            "{} is not empty (it holds {}{}); a run starts in a new or empty folder",
            dir.display(),
            first.to_string_lossy(),
            match more {
                0 => String::new(),
                1 => " and 1 more entry".to_string(),
                n => format!(" and {n} more entries"),
            }
        ));
    }
    Ok(found)
}

/// Removes the files of an attempt at this run ([`OutFolder::Attempt`]) from `dir`, and
/// says so. Called under the folder's lock.
fn clear_attempt(dir: &Path, records: &[&str]) -> Result<(), Error> {
    for f in records {
        let path = dir.join(f);
        std::fs::remove_file(&path).map_err(Error::io(&path))?;
    }
    let _ = writeln!(
        std::io::stderr(),
        "perch: note: {} held an attempt at this same run that stopped before its first \
         checkpoint; starting it again",
        dir.display()
    );
    Ok(())
}

/// Whether another trainer holds the lock of `dir` (which is never created here: a
/// folder without a lock file is held by no one).
fn held_by_another(dir: &Path) -> bool {
    let path = dir.join(LOCK_FILE);
    // Only a regular file (opening a FIFO of that name would wait for a reader);
    // `lock_folder` refuses anything else.
    if !std::fs::symlink_metadata(&path).is_ok_and(|m| m.file_type().is_file()) {
        return false;
    }
    let Ok(file) = std::fs::OpenOptions::new().write(true).open(&path) else {
        return false;
    };
    matches!(file.try_lock(), Err(std::fs::TryLockError::WouldBlock))
}

/// Takes the run folder's lock, or says which folder another trainer holds.
fn lock_folder(dir: &Path) -> Result<std::fs::File, Error> {
    let path = dir.join(LOCK_FILE);
    if let Ok(meta) = std::fs::symlink_metadata(&path)
        && !meta.file_type().is_file()
    {
        return Err(Error::InvalidConfig {
            flag: "--out",
            why: format!(
                "{} is not a regular file (a trainer's lock is); remove it",
                path.display()
            ),
        });
    }
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(Error::io(&path))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(Error::FolderBusy {
            dir: dir.to_path_buf(),
        }),
        Err(std::fs::TryLockError::Error(e)) => Err(Error::io(&path)(e)),
    }
}

/// A new folder `{runs}/{task}__{replay}__{seed}__{unix_time}`, with `-2`, `-3`, … after
/// it when runs started in the same second already took that name.
fn new_run_dir(runs: &Path, config: &TrainConfig) -> Result<PathBuf, Error> {
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let base = format!(
        "{}__{}__{}__{}",
        config.task,
        config.replay.name(),
        config.seed,
        unix
    );
    std::fs::create_dir_all(runs).map_err(Error::io(runs))?;
    for n in 1..=MAX_SAME_SECOND {
        let dir = runs.join(if n == 1 {
            base.clone()
        } else {
            format!("{base}-{n}")
        });
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(Error::io(&dir)(e)),
        }
    }
    Err(Error::InvalidConfig {
        flag: "--out",
        why: format!("{MAX_SAME_SECOND} runs named {base} exist; give the folder with --out"),
    })
}

/// The stream of [`episode_seed`] the evaluations' start states come from (apart from
/// the training episodes' and the three random streams').
const EVAL_SEED_STREAM: u64 = u64::MAX - 3;

/// Runs of one name (task, replay, seed) that may start in the same second.
const MAX_SAME_SECOND: u32 = 1_000;

fn replay_params(config: &TrainConfig) -> ReplayParams {
    ReplayParams {
        kind: config.replay,
        alpha: config.alpha as f32,
        weight_norm: config.is_norm,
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
        td3: (config.algo == crate::config::Algo::Td3).then(|| Td3Params {
            noise: config.td3_noise.unwrap_or(0.2) as f32,
            noise_clip: config.td3_noise_clip.unwrap_or(0.5) as f32,
        }),
        batch_norm: config.batch_norm,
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

/// The run's independent random streams, from its seed: initial networks, exploration,
/// replay sampling, TD3's target smoothing.
fn streams(seed: u64) -> [Pcg64; 4] {
    [0, 1, 2, 3].map(|k| Pcg64::seed_from_u64(episode_seed(seed, u64::MAX - k)))
}

/// The first `N` values of `v` (zeros past its end) as f32.
pub(crate) fn to_array<const N: usize>(v: &[f64]) -> [f32; N] {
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
        let eval_env = match config.eval_every {
            0 => None,
            _ => Some(task.make(config.seed)?),
        };
        if env.obs_dim() != OBS || env.action_dim() != ACT {
            return Err(Error::InvalidConfig {
                flag: "--task",
                why: "dimension mismatch".into(),
            });
        }
        let bounds = env.action_bounds();
        let action_low: [f32; ACT] = to_array(&bounds.low);
        let action_high: [f32; ACT] = to_array(&bounds.high);
        let [mut init_rng, explore_rng, replay_rng, target_rng] = streams(config.seed);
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
        let learner = Learner::new(
            agent,
            replay,
            noise,
            [explore_rng, replay_rng, target_rng],
            (action_low, action_high),
            config.batch_size,
            config.terminal_oversample.is_some(),
        );
        Ok(Self {
            config,
            dir,
            env,
            eval_env,
            learner,
            history: History {
                total_steps: 0,
                updates: 0,
                rows: Vec::new(),
                windows: Vec::new(),
                window: SamplingWindow::new(),
                solved_episode: None,
                solved_steps: None,
                best_avg: f64::NEG_INFINITY,
                unstable_episodes: 0,
                evals: Vec::new(),
                best_eval: f64::NEG_INFINITY,
            },
            wall_before: 0.0,
            lock: None,
        })
    }

    fn start(config: TrainConfig) -> Result<Self, Error> {
        let text = config_text(&config).map_err(|e| Error::Io {
            path: PathBuf::from("config.json"),
            message: e.to_string(),
            kind: e.kind(),
        })?;
        let dir = match &config.out {
            Some(dir) => {
                // A folder a trainer is using is named as that, not as a run to resume.
                if held_by_another(dir) {
                    return Err(Error::FolderBusy { dir: dir.clone() });
                }
                classify_out_folder(dir, &text)?;
                // An I/O error, so a full disk still reads as the machine's fault.
                std::fs::create_dir_all(dir).map_err(|e| Error::Io {
                    path: dir.clone(),
                    message: format!("cannot create the run folder: {e}"),
                    kind: e.kind(),
                })?;
                dir.clone()
            }
            None => new_run_dir(Path::new("runs"), &config)?,
        };
        let lock = lock_folder(&dir)?;
        // Again under the lock: another trainer may have started here meanwhile.
        if let OutFolder::Attempt(records) = classify_out_folder(&dir, &text)? {
            clear_attempt(&dir, &records)?;
        }
        write_config(&dir, &config)?;
        let mut run = Self::build(config, dir, None)?;
        run.lock = Some(lock);
        Ok(run)
    }

    fn resume(dir: &Path, threads: usize) -> Result<Self, Error> {
        let lock = lock_folder(dir)?;
        let ck: Checkpoint<OBS, ACT> = checkpoint::read(dir)?;
        check_restorable(&ck).map_err(|why| Error::Checkpoint {
            path: dir.join(CHECKPOINT),
            why,
        })?;
        // The run's record says what the run is: an edited, broken or missing
        // config.json is made again from the checkpoint's configuration, which the run
        // goes on with.
        write_config(dir, &ck.config)?;
        let config = TrainConfig {
            threads,
            ..ck.config
        };
        let mut run = Self::build(config, dir.to_path_buf(), Some(ck.nets))?;
        run.learner
            .replay
            .restore(ck.replay_pushes, &ck.replay_transitions, &ck.replay_heap)
            .map_err(|e| Error::Checkpoint {
                path: dir.join(CHECKPOINT),
                why: format!("its replay contents: {e}"),
            })?;
        run.learner.replay_restored();
        run.learner.agent.set_obs_norm(ck.obs_norm);
        run.learner.explore_rng = ck.explore_rng;
        run.learner.replay_rng = ck.replay_rng;
        run.learner.target_rng = ck.target_rng;
        run.history = ck.history;
        run.wall_before = ck.wall_s;
        run.lock = Some(lock);
        Ok(run)
    }

    fn checkpoint(&self, wall_s: f64) -> Result<(), Error> {
        let ck = Checkpoint::<OBS, ACT> {
            version: checkpoint::VERSION,
            config: self.config.clone(),
            nets: self.learner.agent.networks().clone(),
            obs_norm: self.learner.agent.obs_norm().cloned(),
            explore_rng: self.learner.explore_rng.clone(),
            replay_rng: self.learner.replay_rng.clone(),
            target_rng: self.learner.target_rng.clone(),
            replay_pushes: self.learner.replay.pushes(),
            replay_transitions: self.learner.replay.transitions().to_vec(),
            replay_heap: self.learner.replay.heap_entries().to_vec(),
            history: self.history.clone(),
            wall_s,
        };
        checkpoint::write(&self.dir, &ck)
    }

    fn write_logs(&self) -> Result<(), Error> {
        let csv = runlog::episodes_csv(&self.history.rows);
        let path = self.dir.join("episodes.csv");
        atomic::write(&path, csv.as_bytes()).map_err(Error::io(&path))?;
        if self.config.eval_every > 0 {
            let path = self.dir.join("evals.csv");
            atomic::write(&path, runlog::evals_csv(&self.history.evals).as_bytes())
                .map_err(Error::io(&path))?;
        }
        let path = self.dir.join("sampling.csv");
        atomic::write(
            &path,
            runlog::sampling_csv(&self.history.windows).as_bytes(),
        )
        .map_err(Error::io(&path))
    }

    /// One evaluation of the current actor, without noise, on `--eval-episodes` episodes
    /// whose start states are the same at every evaluation; the best one so far is
    /// exported as `best.perch`. Training's environment and random streams are untouched,
    /// so a run trains the same with evaluations as without.
    fn evaluate(&mut self) -> Result<(), Error> {
        let Some(env) = self.eval_env.as_mut() else {
            return Ok(());
        };
        let agent = &mut self.learner.agent;
        let policy = |obs: &[f64], _step: usize| {
            let mut action = [0.0f32; ACT];
            for (a, m) in action.iter_mut().zip(agent.act(&to_array::<OBS>(obs))) {
                *a = *m;
            }
            action
        };
        let seed = episode_seed(self.config.seed, EVAL_SEED_STREAM);
        let stats = crate::eval::rollouts(
            &mut **env,
            self.config.eval_episodes,
            seed,
            true,
            policy,
            |_| {},
        )?;
        let row = EvalRow {
            total_steps: self.history.total_steps,
            episode: self.history.rows.len() as u64,
            mean_return: stats.mean,
            std_return: stats.std(),
            min_return: stats.min,
            max_return: stats.max,
            mean_length: stats.mean_length,
        };
        if row.mean_return > self.history.best_eval {
            self.history.best_eval = row.mean_return;
            self.write_blob("best.perch")?;
        }
        self.history.evals.push(row);
        Ok(())
    }

    fn write_blob(&self, name: &str) -> Result<(), Error> {
        let bytes = export::actor_blob(
            &self.learner.agent.networks().actor,
            self.learner.agent.obs_norm(),
            &self.config.task,
            self.config.seed,
            self.history.total_steps,
        )?;
        let path = self.dir.join(name);
        atomic::write(&path, &bytes).map_err(Error::io(&path))
    }

    /// The average that counts as solved (the task's unless the flag set one).
    fn solve_threshold(&self) -> f64 {
        let task = Task::from_name(&self.config.task).map(|t| t.spec().solve_threshold);
        self.config
            .solve_threshold
            .unwrap_or_else(|| task.unwrap_or(f64::INFINITY))
    }

    fn finished(&self) -> bool {
        (self.config.stop_at_solve && self.history.solved_episode.is_some())
            || self.history.rows.len() as u64 >= self.config.episode_limit()
            || self.history.total_steps >= self.config.step_limit()
    }

    fn run(&mut self) -> Result<Summary, Error> {
        let started = Instant::now();
        let wall = |before: f64| before + started.elapsed().as_secs_f64();
        let mut progress = Progress::new(self.config.log_every);
        let window = self.config.solve_window;
        let mut recent: VecDeque<f64> = self
            .history
            .rows
            .iter()
            .rev()
            .take(window)
            .map(|r| r.episode_return)
            .rev()
            .collect();
        let steps_at_start = self.history.total_steps;
        if self.finished()
            && let Some(summary) = self.kept_summary()
        {
            // A resume of a run that had ended: its records stay as they are.
            progress.note(&format!(
                "{} holds a finished run ({} episodes, {} steps); nothing to do, nothing \
                 written (a finished run is not extended: a larger budget is a new run)",
                self.dir.display(),
                summary.episodes,
                summary.total_steps
            ));
            return Ok(summary);
        }
        progress.note(&self.opening_line());
        while !self.finished() {
            if stop_requested() {
                self.write_logs()?;
                self.write_blob("policy.perch")?;
                self.checkpoint(wall(self.wall_before))?;
                progress.finish(&format!(
                    "stopped after episode {} ({} steps)",
                    self.history.rows.len(),
                    self.history.total_steps
                ));
                return Err(Error::Interrupted {
                    dir: self.dir.clone(),
                    flags: Vec::new(),
                });
            }
            let episode = self.history.rows.len() as u64 + 1;
            let result = match self.episode(episode) {
                Err(Error::NonFinite { update, .. }) => {
                    return Err(Error::NonFinite {
                        update,
                        checkpoint: self.dir.join(CHECKPOINT).is_file(),
                    });
                }
                other => other?,
            };
            if recent.len() == window {
                recent.pop_front();
            }
            recent.push_back(result.episode_return);
            let avg = recent.iter().sum::<f64>() / recent.len() as f64;
            let wall_s = wall(self.wall_before);
            let row = EpisodeRow {
                episode,
                steps: result.steps,
                episode_return: result.episode_return,
                avg100: avg,
                total_steps: self.history.total_steps,
                wall_s,
                critic_loss: result.critic_loss,
                actor_loss: result.actor_loss,
                mean_abs_td: result.mean_abs_td,
                terminated: result.terminated,
            };
            let sps = (self.history.total_steps - steps_at_start) as f64
                / started.elapsed().as_secs_f64().max(1e-9);
            progress.episode(&row, std::time::Duration::from_secs_f64(wall_s), sps);
            self.history.rows.push(row);
            if recent.len() == window && avg > self.history.best_avg {
                self.history.best_avg = avg;
                if self.config.eval_every == 0 {
                    self.write_blob("best.perch")?;
                }
            }
            if recent.len() == window
                && avg >= self.solve_threshold()
                && self.history.solved_episode.is_none()
            {
                self.history.solved_episode = Some(episode);
                self.history.solved_steps = Some(self.history.total_steps);
            }
            let every = self.config.checkpoint_every;
            if every > 0 && episode.is_multiple_of(every) && !self.finished() {
                self.write_logs()?;
                self.write_blob("policy.perch")?;
                self.checkpoint(wall(self.wall_before))?;
            }
        }
        let no_best = match self.config.eval_every {
            0 => self.history.best_avg == f64::NEG_INFINITY,
            _ => self.history.best_eval == f64::NEG_INFINITY,
        };
        if no_best {
            // Fewer episodes than the window, or no evaluation yet: the final policy is the
            // best we know.
            self.write_blob("best.perch")?;
        }
        self.write_blob("policy.perch")?;
        self.write_logs()?;
        let wall_s = wall(self.wall_before);
        self.checkpoint(wall_s)?;
        let summary = Summary {
            solved: self.history.solved_episode.is_some(),
            solved_episode: self.history.solved_episode,
            solved_steps: self.history.solved_steps,
            final_avg100: recent.iter().sum::<f64>() / recent.len().max(1) as f64,
            episodes: self.history.rows.len() as u64,
            total_steps: self.history.total_steps,
            updates: self.history.updates,
            wall_s,
            steps_per_s: self.history.total_steps as f64 / wall_s.max(1e-9),
            best_avg100: if self.history.best_avg.is_finite() {
                self.history.best_avg
            } else {
                f64::NAN
            },
            best_eval: (!self.history.evals.is_empty()).then_some(self.history.best_eval),
            final_eval: self.history.evals.last().map(|e| e.mean_return),
            unstable_episodes: self.history.unstable_episodes,
            machine: Some(runlog::Machine::this()),
            isa: Some(crate::nn::isa::current().name().to_string()),
            threads: Some(self.config.threads),
        };
        runlog::write_json(&self.dir, "summary.json", &summary).map_err(Error::io(&self.dir))?;
        progress.finish(&format!(
            "{}; run folder {}",
            self.closing_line(),
            self.dir.display()
        ));
        Ok(summary)
    }

    /// The run's `summary.json`, if it has a readable one (a run that ended).
    fn kept_summary(&self) -> Option<Summary> {
        let text = std::fs::read_to_string(self.dir.join("summary.json")).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// What the run is, printed as it starts or resumes.
    fn opening_line(&self) -> String {
        let c = &self.config;
        let verb = if self.history.rows.is_empty() {
            "training".to_owned()
        } else {
            format!(
                "resuming after episode {} ({} steps)",
                self.history.rows.len(),
                self.history.total_steps
            )
        };
        format!(
            "{verb} in {}: task {}, {} replay, seed {}; {} (average of {} episodes >= {}), \
             at {} steps or at {} episodes",
            self.dir.display(),
            c.task,
            c.replay.name(),
            c.seed,
            if c.stop_at_solve {
                "stops when solved"
            } else {
                "notes the first solve and trains on"
            },
            c.solve_window,
            self.solve_threshold(),
            c.step_limit(),
            c.episode_limit()
        )
    }

    /// Why the run stopped, once [`Run::finished`].
    fn closing_line(&self) -> String {
        let history = &self.history;
        let mut line = match (history.solved_episode, history.solved_steps) {
            (Some(e), Some(s)) if self.config.stop_at_solve => {
                format!("solved at episode {e} ({s} steps)")
            }
            (Some(e), Some(s)) => format!(
                "first solved at episode {e} ({s} steps); trained on to {} steps, {} episodes",
                history.total_steps,
                history.rows.len()
            ),
            _ if history.total_steps >= self.config.step_limit() => format!(
                "not solved: step limit (--max-steps {}) reached after {} episodes",
                self.config.step_limit(),
                history.rows.len()
            ),
            _ => format!(
                "not solved: episode limit (--max-episodes {}) reached after {} steps",
                self.config.episode_limit(),
                history.total_steps
            ),
        };
        if let Some(last) = history.evals.last() {
            line.push_str(&format!(
                "; evaluation at {} steps {:.1} (best {:.1})",
                last.total_steps, last.mean_return, history.best_eval
            ));
        }
        if history.unstable_episodes > 0 {
            line.push_str(&format!(
                "; {} episodes ended by a simulator instability",
                history.unstable_episodes
            ));
        }
        line
    }

    /// Runs one episode.
    fn episode(&mut self, episode: u64) -> Result<EpisodeResult, Error> {
        let mut obs = self.reset(episode);
        let (mut steps, mut ret) = (0u64, 0.0f64);
        let mut sums = [0.0f64; 3];
        let (mut n_updates, mut n_actor) = (0u64, 0u64);
        let terminated = loop {
            let step = self.env_step(&mut obs)?;
            steps += 1;
            ret += step.reward;
            if let Some(out) = step.update {
                sums[0] += f64::from(out.critic_loss);
                if let Some(loss) = out.actor_loss {
                    sums[1] += f64::from(loss);
                    n_actor += 1;
                }
                sums[2] += f64::from(out.mean_abs_td);
                n_updates += 1;
            }
            if step.done || self.history.total_steps >= self.config.step_limit() {
                break step.terminated;
            }
        };
        let mean = |sum: f64, n: u64| if n == 0 { f64::NAN } else { sum / n as f64 };
        let [critic_loss, mean_abs_td] = [sums[0], sums[2]].map(|s| mean(s, n_updates));
        let actor_loss = mean(sums[1], n_actor);
        Ok(EpisodeResult {
            steps,
            episode_return: ret,
            critic_loss,
            actor_loss,
            mean_abs_td,
            terminated,
        })
    }

    /// Starts episode `episode`: resets the task with its seed and the noise; returns the
    /// first observation.
    fn reset(&mut self, episode: u64) -> [f32; OBS] {
        self.learner.noise.reset();
        to_array(
            &self
                .env
                .reset(Some(episode_seed(self.config.seed, episode))),
        )
    }

    /// One environment step from `obs` (which becomes the next observation): act, step
    /// the task, store the transition and, once learning, take one learning step.
    fn env_step(&mut self, obs: &mut [f32; OBS]) -> Result<EnvStep, Error> {
        let action = self.learner.explore(&self.config, obs);
        let step = match self.env.step(&action.map(f64::from)) {
            Ok(step) => step,
            // MuJoCo reset the simulation: no transition to store (its next state would be
            // the restart), the episode ends here, and the run counts it.
            Err(unstable @ perch_tasks::Error::Unstable { .. }) => {
                self.history.total_steps += 1;
                self.history.unstable_episodes += 1;
                let _ = writeln!(
                    std::io::stderr(),
                    "warning: episode {}: {unstable}",
                    self.history.rows.len() + 1
                );
                return Ok(EnvStep {
                    reward: 0.0,
                    done: true,
                    terminated: false,
                    update: None,
                });
            }
            Err(e) => return Err(e.into()),
        };
        let next_obs: [f32; OBS] = to_array(&step.obs);
        self.learner.remember(
            &self.config,
            Transition {
                obs: *obs,
                action,
                reward: step.reward as f32,
                next_obs,
                terminated: step.terminated,
            },
        )?;
        self.history.total_steps += 1;
        *obs = next_obs;

        let mut update = None;
        if self.learner.learning(&self.config) {
            self.learner.freeze_obs_norm(&self.config);
            let out = self.learner.learning_step(
                &self.config,
                self.history.total_steps,
                self.history.updates,
            )?;
            self.history.updates += 1;
            self.history.record_minibatch(
                self.learner.minibatch(),
                self.history.total_steps,
                self.learner.replay.len(),
            );
            update = Some(out);
        }
        if self.config.eval_every > 0
            && self
                .history
                .total_steps
                .is_multiple_of(self.config.eval_every)
        {
            self.evaluate()?;
        }
        Ok(EnvStep {
            reward: step.reward,
            done: step.done(),
            terminated: step.terminated,
            update,
        })
    }
}

impl History {
    /// Counts one minibatch in the current sampling window (its ranks, ages and falls),
    /// closing the window into `sampling.csv`'s rows after [`SAMPLING_WINDOW`] updates.
    fn record_minibatch<const OBS: usize, const ACT: usize>(
        &mut self,
        samples: &[Sample<OBS, ACT>],
        total_steps: u64,
        fill: usize,
    ) {
        for s in samples {
            self.window
                .record(s.rank as u64, s.age as u64, s.transition.terminated);
        }
        self.window.updates += 1;
        if self.window.updates >= SAMPLING_WINDOW {
            self.window.total_steps = total_steps;
            self.window.fill = fill as u64;
            self.windows.push(std::mem::take(&mut self.window));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use perch_core::replay::ReplayKind;

    fn small(out: &Path, max_episodes: u64) -> TrainConfig {
        TrainConfig {
            out: Some(out.to_path_buf()),
            seed: 9,
            hidden: crate::nn::HiddenSizes { h1: 16, h2: 16 },
            max_steps: Some(16_000),
            max_episodes: Some(max_episodes),
            learning_starts: 300,
            buffer_size: 2_000,
            checkpoint_every: 0,
            ..TrainConfig::default()
        }
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("perch-train-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// Every file of `dir` with its bytes, sorted by name.
    fn contents(dir: &Path) -> Vec<(std::ffi::OsString, Vec<u8>)> {
        let mut files: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (e.file_name(), std::fs::read(e.path()).unwrap_or_default())
            })
            .collect();
        files.sort();
        files
    }

    /// A short finished run of [`small`] in a fresh folder `name`.
    fn finished_run(name: &str) -> PathBuf {
        let dir = scratch(name);
        train(small(&dir, 12), None).unwrap();
        dir
    }

    #[test]
    fn a_folder_holding_any_record_of_a_run_is_refused_and_left_as_it_was() {
        let done = finished_run("used");
        for keep in RUN_FILES.iter().filter(|f| **f != CHECKPOINT) {
            // A run folder as a kept record: one of the files, no checkpoint.
            let dir = scratch(&format!("used-{keep}"));
            std::fs::create_dir_all(&dir).unwrap();
            match std::fs::copy(done.join(keep), dir.join(keep)) {
                Ok(_) => {}
                // A file this run did not write (evals.csv without --eval-every).
                Err(_) => std::fs::write(dir.join(keep), "kept").unwrap(),
            }
            let before = contents(&dir);
            match train(small(&dir, 12), None) {
                Err(Error::InvalidConfig { flag: "--out", why }) => {
                    assert!(why.contains(keep), "{keep}: {why}")
                }
                other => panic!("{keep}: expected a refusal, got {:?}", other.map(|r| r.0)),
            }
            assert_eq!(contents(&dir), before, "{keep}: the folder changed");
            let _ = std::fs::remove_dir_all(dir);
        }
        // With its checkpoint the refusal says how to continue the run.
        let before = contents(&done);
        match train(small(&done, 12), None) {
            Err(Error::InvalidConfig { why, .. }) => assert!(why.contains("--resume"), "{why}"),
            other => panic!("expected a refusal, got {:?}", other.map(|r| r.0)),
        }
        assert_eq!(contents(&done), before);
        // A file where the folder should be.
        let file = done.join("summary.json");
        assert!(matches!(
            train(small(&file, 12), None),
            Err(Error::InvalidConfig { flag: "--out", .. })
        ));
        let _ = std::fs::remove_dir_all(done);
    }

    #[test]
    fn a_folder_of_other_files_is_refused_and_a_new_or_empty_one_taken() {
        let dir = scratch("notes");
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(dir.join("notes.txt"), "mine").unwrap();
        let before = contents(&dir);
        match train(small(&dir, 12), None) {
            Err(Error::InvalidConfig { flag: "--out", why }) => {
                assert!(
                    why.contains("not empty") && why.contains("1 more entry"),
                    "{why}"
                )
            }
            other => panic!("expected a refusal, got {:?}", other.map(|r| r.0)),
        }
        assert_eq!(contents(&dir), before, "the folder changed");
        // What a trainer that died before writing a record leaves: its lock and a
        // temporary. Such a folder counts as empty.
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(LOCK_FILE), "").unwrap();
        std::fs::write(dir.join(".config.json.tmp77"), "{").unwrap();
        train(small(&dir, 12), None).unwrap();
        assert!(dir.join("summary.json").is_file());
        let _ = std::fs::remove_dir_all(&dir);
        // A run that stopped before its first checkpoint is named as such.
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("config.json"), "{}").unwrap();
        match train(small(&dir, 12), None) {
            Err(Error::InvalidConfig { why, .. }) => {
                assert!(why.contains("before its first checkpoint"), "{why}")
            }
            other => panic!("expected a refusal, got {:?}", other.map(|r| r.0)),
        }
        let _ = std::fs::remove_dir_all(dir);
    }

    /// What a scheduler task killed before its first checkpoint leaves (the run's own
    /// config.json and logs, no checkpoint) is cleared by the same command, which then
    /// makes the same run.
    #[test]
    fn an_attempt_at_the_same_run_before_its_first_checkpoint_is_started_again() {
        let dir = finished_run("attempt");
        let policy = std::fs::read(dir.join("policy.perch")).unwrap();
        for f in [CHECKPOINT, "summary.json"] {
            std::fs::remove_file(dir.join(f)).unwrap();
        }
        std::fs::write(dir.join("episodes.csv"), "cut short").unwrap();
        train(small(&dir, 12), None).unwrap();
        assert_eq!(std::fs::read(dir.join("policy.perch")).unwrap(), policy);
        assert!(dir.join("summary.json").is_file());
        // Another seed's attempt is not this run's: refused, left as it was.
        for f in [CHECKPOINT, "summary.json"] {
            std::fs::remove_file(dir.join(f)).unwrap();
        }
        let before = contents(&dir);
        let other = TrainConfig {
            seed: 10,
            ..small(&dir, 12)
        };
        match train(other, None) {
            Err(Error::InvalidConfig { why, .. }) => {
                assert!(why.contains("before its first checkpoint"), "{why}")
            }
            r => panic!("expected a refusal, got {:?}", r.map(|r| r.0)),
        }
        assert_eq!(contents(&dir), before);
        let _ = std::fs::remove_dir_all(dir);
    }

    /// A lock file that is not a regular file (opening a FIFO for writing would wait for
    /// a reader) is refused at once.
    #[test]
    fn a_lock_that_is_not_a_regular_file_is_refused_without_waiting() {
        let dir = scratch("fifo-lock");
        std::fs::create_dir_all(&dir).unwrap();
        let made = std::process::Command::new("mkfifo")
            .arg(dir.join(LOCK_FILE))
            .status()
            .unwrap();
        assert!(made.success());
        match train(small(&dir, 12), None) {
            Err(Error::InvalidConfig { why, .. }) => {
                assert!(why.contains("not a regular file"), "{why}")
            }
            other => panic!("expected a refusal, got {:?}", other.map(|r| r.0)),
        }
        // A resume there ends too (the folder holds no checkpoint), without waiting.
        assert!(train(TrainConfig::default(), Some(&dir)).is_err());
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_folder_another_trainer_holds_is_refused_for_a_start_and_a_resume() {
        let done = finished_run("busy");
        let held = lock_folder(&done).unwrap();
        assert_eq!(
            train(TrainConfig::default(), Some(&done)).err(),
            Some(Error::FolderBusy { dir: done.clone() })
        );
        // A start there too is told the folder is in use, not to resume it.
        assert_eq!(
            train(small(&done, 12), None).err(),
            Some(Error::FolderBusy { dir: done.clone() })
        );
        let fresh = scratch("busy-fresh");
        std::fs::create_dir_all(&fresh).unwrap();
        let other = lock_folder(&fresh).unwrap();
        assert_eq!(
            train(small(&fresh, 12), None).err(),
            Some(Error::FolderBusy { dir: fresh.clone() })
        );
        drop((held, other));
        // Released: the finished run resumes (and ends at once, writing nothing), the
        // fresh one starts.
        let before = contents(&done);
        train(TrainConfig::default(), Some(&done)).unwrap();
        assert_eq!(
            contents(&done),
            before,
            "a resume of a finished run rewrote its records"
        );
        train(small(&fresh, 12), None).unwrap();
        for d in [done, fresh] {
            let _ = std::fs::remove_dir_all(d);
        }
    }

    /// `episodes.csv` records how each episode ended; on the pendulum, whose rewards tell
    /// it too, the two agree for every episode.
    #[test]
    fn episodes_record_their_termination() {
        let dir = finished_run("terminated");
        let text = std::fs::read_to_string(dir.join("episodes.csv")).unwrap();
        let episodes = crate::runlog::parse_episodes(&text).unwrap();
        let mut previous = 0;
        for e in &episodes {
            let steps = e.total_steps - previous;
            previous = e.total_steps;
            let by_reward = Task::InvertedPendulum.ended_by_termination(steps, e.episode_return);
            assert_eq!(e.terminated, Some(by_reward), "episode {}", e.episode);
        }
        assert!(episodes.iter().any(|e| e.terminated == Some(true)));
        let _ = std::fs::remove_dir_all(dir);
    }

    /// With `--stop-at-solve false` a run notes its first solve and trains on to its
    /// budget; with the default it stops there. Both record the same first solve.
    #[test]
    fn a_run_that_does_not_stop_at_the_solve_notes_it_and_trains_on() {
        let config = |dir: &Path, stop| TrainConfig {
            max_steps: Some(2_000),
            solve_window: 2,
            solve_threshold: Some(5.0),
            stop_at_solve: stop,
            ..small(dir, 1_000)
        };
        let (on, off) = (scratch("stop-on"), scratch("stop-off"));
        let (_, stopped) = train(config(&on, true), None).unwrap();
        let (_, went_on) = train(config(&off, false), None).unwrap();
        assert!(stopped.solved && went_on.solved);
        assert_eq!(stopped.solved_steps, went_on.solved_steps);
        assert_eq!(stopped.total_steps, stopped.solved_steps.unwrap());
        assert_eq!(went_on.total_steps, 2_000);
        assert!(went_on.episodes > stopped.episodes);
        for dir in [on, off] {
            let _ = std::fs::remove_dir_all(dir);
        }
    }

    /// Evaluations leave training as it was (the same episodes and sampling, bit for
    /// bit), come at every multiple of --eval-every steps, hold best.perch to the best of
    /// them, and resume from a checkpoint to the same rows.
    #[test]
    fn evaluations_leave_training_unchanged_and_resume_exactly() {
        let plain = scratch("eval-off");
        let with = scratch("eval-on");
        let part = scratch("eval-part");
        let eval = |dir: &Path, episodes: u64| TrainConfig {
            eval_every: 100,
            eval_episodes: 3,
            ..small(dir, episodes)
        };
        train(small(&plain, 60), None).unwrap();
        let (_, summary) = train(eval(&with, 60), None).unwrap();
        let no_wall = |dir: &Path| -> Vec<String> {
            std::fs::read_to_string(dir.join("episodes.csv"))
                .unwrap()
                .lines()
                .map(|l| {
                    let mut cols: Vec<&str> = l.split(',').collect();
                    cols.remove(5);
                    cols.join(",")
                })
                .collect()
        };
        assert_eq!(no_wall(&plain), no_wall(&with));
        let read = |dir: &Path, f: &str| std::fs::read(dir.join(f)).unwrap();
        assert_eq!(read(&plain, "sampling.csv"), read(&with, "sampling.csv"));
        assert_eq!(read(&plain, "policy.perch"), read(&with, "policy.perch"));
        assert!(!plain.join("evals.csv").exists());

        let evals = std::fs::read_to_string(with.join("evals.csv")).unwrap();
        let rows: Vec<Vec<f64>> = evals
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
            .collect();
        assert!(rows.len() >= 3, "{evals}");
        assert_eq!(rows.len() as u64, summary.total_steps / 100, "{evals}");
        for (k, r) in rows.iter().enumerate() {
            assert_eq!(r[0], 100.0 * (k + 1) as f64, "row {k}");
            assert!(
                r[4] <= r[2] && r[2] <= r[5],
                "min <= mean <= max in row {k}"
            );
        }
        let best = rows.iter().map(|r| r[2]).fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(summary.best_eval, Some(best));
        assert_eq!(summary.final_eval, rows.last().map(|r| r[2]));

        // Stopped after 30 episodes and resumed with the whole run's limit.
        train(eval(&part, 30), None).unwrap();
        let mut ck: Checkpoint<4, 1> = checkpoint::decode(&read(&part, CHECKPOINT)).unwrap();
        ck.config.max_episodes = Some(60);
        std::fs::write(part.join(CHECKPOINT), checkpoint::encode(&ck).unwrap()).unwrap();
        std::fs::remove_file(part.join("summary.json")).unwrap();
        train(TrainConfig::default(), Some(&part)).unwrap();
        assert_eq!(no_wall(&part), no_wall(&with));
        for f in ["evals.csv", "best.perch", "policy.perch"] {
            assert_eq!(read(&part, f), read(&with, f), "{f}");
        }
        for d in [plain, with, part] {
            let _ = std::fs::remove_dir_all(d);
        }
    }

    /// Runs of one seed with either replay (and any ablation) start from the same
    /// networks and store the same transitions until learning starts: the report's
    /// pairing by seed rests on it.
    #[test]
    fn one_seed_gives_the_same_networks_and_prefill_for_every_replay() {
        let prefill = |config: TrainConfig| {
            let config = prepare(config).unwrap();
            let mut run = Run::<4, 1>::build(config, PathBuf::new(), None).unwrap();
            // The weights (the optimisers' settings, e.g. critic L2, are not a network).
            let n = run.learner.agent.networks();
            let nets = (
                n.actor.clone(),
                n.actor_target.clone(),
                n.critic.clone(),
                n.critic_target.clone(),
            );
            let mut obs = run.reset(1);
            let mut episode = 1;
            while !run.learner.learning(&run.config) {
                if run.env_step(&mut obs).unwrap().done {
                    episode += 1;
                    obs = run.reset(episode);
                }
            }
            (nets, run.learner.replay.transitions().to_vec())
        };
        let base = small(Path::new("unused"), 10);
        let rank = prefill(base.clone());
        for (case, other) in [
            TrainConfig {
                replay: ReplayKind::Uniform,
                ..base.clone()
            },
            TrainConfig {
                replay: ReplayKind::Uniform,
                terminal_oversample: Some(14.4),
                ..base.clone()
            },
            TrainConfig {
                insert_priority: crate::config::InsertPriority::Td,
                cap_terminal_priority: Some(crate::config::TerminalCap::Median),
                ..base.clone()
            },
            // The ablation grid's other settings (`perch experiment ablations`).
            TrainConfig {
                replay: ReplayKind::Proportional,
                alpha: 0.6,
                beta0: 0.4,
                ..base.clone()
            },
            TrainConfig {
                is_weights: false,
                beta_steps: Some(100_000),
                alpha: 0.4,
                ..base.clone()
            },
            TrainConfig {
                buffer_size: 1_000_000,
                rebalance_every: Some(1_000),
                ..base.clone()
            },
            TrainConfig {
                critic_l2: Some(1e-2),
                ..base.clone()
            },
            TrainConfig {
                actor_delay: 0,
                ..base.clone()
            },
            TrainConfig {
                clip_targets: false,
                ..base.clone()
            },
            TrainConfig {
                obs_norm: true,
                ..base.clone()
            },
        ]
        .into_iter()
        .enumerate()
        {
            let got = prefill(other);
            assert!(got.0 == rank.0, "case {case}: the initial networks differ");
            assert_eq!(got.1.len(), 300);
            assert!(got.1 == rank.1, "case {case}: the prefill differs");
        }
        // Batch normalisation adds its own layers (so the networks are others), but the
        // prefill, drawn before any network acts, is the same.
        let bn = prefill(TrainConfig {
            batch_norm: true,
            ..base.clone()
        });
        assert!(bn.1 == rank.1, "batch norm's prefill differs");
        let seed1 = prefill(TrainConfig { seed: 1, ..base });
        assert!(seed1.1 != rank.1);
    }

    /// The ablations derive what they need from the replay's contents, so a run with
    /// them resumed from a checkpoint is the run that never stopped.
    #[test]
    fn ablation_runs_resume_exactly() {
        for (name, ablation) in [
            (
                "oversample",
                TrainConfig {
                    replay: ReplayKind::Uniform,
                    terminal_oversample: Some(14.4),
                    ..TrainConfig::default()
                },
            ),
            (
                "td-cap",
                TrainConfig {
                    insert_priority: crate::config::InsertPriority::Td,
                    cap_terminal_priority: Some(crate::config::TerminalCap::Median),
                    is_weights: false,
                    ..TrainConfig::default()
                },
            ),
        ] {
            // Learning from the 50th step, so both halves of the run take updates.
            let config = |dir: &Path, episodes: u64| TrainConfig {
                learning_starts: 50,
                batch_size: 8,
                ..small(dir, episodes)
            };
            let with = |c: TrainConfig| TrainConfig {
                replay: ablation.replay,
                terminal_oversample: ablation.terminal_oversample,
                insert_priority: ablation.insert_priority,
                cap_terminal_priority: ablation.cap_terminal_priority,
                is_weights: ablation.is_weights,
                ..c
            };
            let (whole, part) = (
                scratch(&format!("{name}-whole")),
                scratch(&format!("{name}-part")),
            );
            train(with(config(&whole, 40)), None).unwrap();
            train(with(config(&part, 20)), None).unwrap();
            let read = |dir: &Path, f: &str| std::fs::read(dir.join(f)).unwrap();
            let mut ck: Checkpoint<4, 1> = checkpoint::decode(&read(&part, CHECKPOINT)).unwrap();
            ck.config.max_episodes = Some(40);
            std::fs::write(part.join(CHECKPOINT), checkpoint::encode(&ck).unwrap()).unwrap();
            std::fs::remove_file(part.join("summary.json")).unwrap();
            train(TrainConfig::default(), Some(&part)).unwrap();
            // The losses and |δ| of every episode (the actor is still held back, so the
            // blobs would not tell), without the wall-clock column.
            let no_wall = |dir: &Path| -> Vec<String> {
                let csv = String::from_utf8(read(dir, "episodes.csv")).unwrap();
                csv.lines()
                    .map(|l| {
                        let mut cols: Vec<&str> = l.split(',').collect();
                        cols.remove(5);
                        cols.join(",")
                    })
                    .collect()
            };
            assert_eq!(no_wall(&part), no_wall(&whole), "{name}");
            for d in [whole, part] {
                let _ = std::fs::remove_dir_all(d);
            }
        }
    }

    #[test]
    fn runs_started_in_the_same_second_get_their_own_folders() {
        let parent = scratch("names");
        let config = TrainConfig::default().resolved();
        let dirs: Vec<PathBuf> = (0..3)
            .map(|_| new_run_dir(&parent, &config).unwrap())
            .collect();
        assert!(dirs.iter().all(|d| d.is_dir()));
        assert_ne!(dirs[0], dirs[1]);
        assert_ne!(dirs[1], dirs[2]);
        assert_ne!(dirs[0], dirs[2]);
        let _ = std::fs::remove_dir_all(parent);
    }

    /// Every single-bit flip of a checkpoint (all bits of its first and last 256 bytes,
    /// and 4,000 spread over the rest) is refused before anything is restored.
    #[test]
    fn a_checkpoint_with_any_flipped_bit_is_refused() {
        let dir = finished_run("flips");
        let bytes = std::fs::read(dir.join(CHECKPOINT)).unwrap();
        check_checkpoint(&bytes).unwrap();
        let n = bytes.len() * 8;
        let edges = (0..2048).chain(n - 2048..n);
        let spread = (0..4000).map(|k| 2048 + k * (n - 4096) / 4000);
        for bit in edges.chain(spread) {
            let mut bad = bytes.clone();
            bad[bit / 8] ^= 1 << (bit % 8);
            assert!(check_checkpoint(&bad).is_err(), "bit {bit} went unnoticed");
        }
        for len in [0, 1, 4, 5, bytes.len() / 2, bytes.len() - 1] {
            assert!(
                check_checkpoint(&bytes[..len]).is_err(),
                "truncated to {len}"
            );
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(check_checkpoint(&longer).is_err());

        // Through a resume: a typed error naming the file, and nothing written.
        let mut bad = bytes.clone();
        bad[bytes.len() / 3] ^= 0x10;
        std::fs::write(dir.join(CHECKPOINT), &bad).unwrap();
        let before = contents(&dir);
        match train(TrainConfig::default(), Some(&dir)) {
            Err(Error::Checkpoint { path, why }) => {
                assert_eq!(path, dir.join(CHECKPOINT));
                assert!(why.contains("checksum"), "{why}");
            }
            other => panic!("expected a checkpoint error, got {:?}", other.map(|r| r.0)),
        }
        assert_eq!(contents(&dir), before);
        let _ = std::fs::remove_dir_all(dir);
    }

    /// A checkpoint whose (checksummed) configuration is out of range — edited by hand or
    /// written by a buggy tool — is refused as invalid, never trained (it used to panic).
    #[test]
    fn a_resumed_configuration_is_validated() {
        let dir = finished_run("resume-invalid");
        let good = std::fs::read(dir.join(CHECKPOINT)).unwrap();
        type Ck = Checkpoint<4, 1>;
        type Spoiler = (&'static str, fn(&mut TrainConfig));
        let spoilers: [Spoiler; 4] = [
            ("--gamma", |c| c.gamma = 1.5),
            ("--gamma", |c| c.gamma = f64::NAN),
            ("--tau", |c| c.tau = 2.0),
            ("--max-steps", |c| c.max_steps = Some(0)),
        ];
        for (flag, spoil) in spoilers {
            let mut ck: Ck = checkpoint::decode(&good).unwrap();
            spoil(&mut ck.config);
            ck.config.max_episodes = Some(1_000);
            std::fs::write(dir.join(CHECKPOINT), checkpoint::encode(&ck).unwrap()).unwrap();
            let before = contents(&dir);
            match train(TrainConfig::default(), Some(&dir)) {
                Err(Error::Checkpoint { why, .. }) => {
                    assert!(why.contains("invalid") && why.contains(flag), "{why}")
                }
                other => panic!("{flag}: expected a refusal, got {:?}", other.map(|r| r.0)),
            }
            assert_eq!(contents(&dir), before, "{flag}");
        }
        let _ = std::fs::remove_dir_all(dir);
    }

    /// An environment that reports an instability at its `at`-th step after each reset.
    struct Unsteady {
        inner: Box<dyn Env>,
        at: usize,
        steps: usize,
    }

    impl Env for Unsteady {
        fn obs_dim(&self) -> usize {
            self.inner.obs_dim()
        }
        fn action_dim(&self) -> usize {
            self.inner.action_dim()
        }
        fn action_bounds(&self) -> perch_tasks::ActionBounds {
            self.inner.action_bounds()
        }
        fn max_episode_steps(&self) -> usize {
            self.inner.max_episode_steps()
        }
        fn control_dt(&self) -> f64 {
            self.inner.control_dt()
        }
        fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
            self.steps = 0;
            self.inner.reset(seed)
        }
        fn step(&mut self, action: &[f64]) -> Result<perch_tasks::Step, perch_tasks::Error> {
            self.steps += 1;
            if self.steps == self.at {
                return Err(perch_tasks::Error::Unstable {
                    warning: "bad qacc",
                    dof: 0,
                    step: self.steps,
                });
            }
            self.inner.step(action)
        }
        fn observation(&self) -> Vec<f64> {
            self.inner.observation()
        }
        fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), perch_tasks::Error> {
            self.inner.set_state(qpos, qvel)
        }
    }

    /// An instability ends the episode as an event the run counts: the step's
    /// transition (whose next state would be MuJoCo's restart) is not stored, the
    /// next episode starts, and the run goes on.
    #[test]
    fn an_instability_ends_the_episode_and_is_counted() {
        let mut stepper = Stepper::<4, 1>::new(TrainConfig {
            random_start: true,
            ..small(Path::new(""), 10)
        })
        .unwrap();
        let inner = std::mem::replace(&mut stepper.run.env, Box::new(Dummy));
        stepper.run.env = Box::new(Unsteady {
            inner,
            at: 3,
            steps: 0,
        });
        for _ in 0..2 {
            stepper.step().unwrap();
        }
        assert_eq!((stepper.episode, stepper.replay_len()), (1, 2));
        stepper.step().unwrap();
        assert_eq!(stepper.episode, 2, "the unstable step ends the episode");
        assert_eq!(stepper.replay_len(), 2, "and stores nothing");
        assert_eq!(stepper.run.history.unstable_episodes, 1);
        assert_eq!(stepper.run.history.total_steps, 3);
        stepper.step().unwrap();
        assert_eq!(stepper.replay_len(), 3, "the next episode trains as before");
    }

    /// A placeholder environment, swapped in while the real one is moved.
    struct Dummy;

    impl Env for Dummy {
        fn obs_dim(&self) -> usize {
            0
        }
        fn action_dim(&self) -> usize {
            0
        }
        fn action_bounds(&self) -> perch_tasks::ActionBounds {
            perch_tasks::ActionBounds {
                low: Vec::new(),
                high: Vec::new(),
            }
        }
        fn max_episode_steps(&self) -> usize {
            0
        }
        fn control_dt(&self) -> f64 {
            0.0
        }
        fn reset(&mut self, _: Option<u64>) -> Vec<f64> {
            Vec::new()
        }
        fn step(&mut self, _: &[f64]) -> Result<perch_tasks::Step, perch_tasks::Error> {
            Err(perch_tasks::Error::WrongActionLength {
                expected: 0,
                found: 0,
            })
        }
        fn observation(&self) -> Vec<f64> {
            Vec::new()
        }
        fn set_state(&mut self, _: &[f64], _: &[f64]) -> Result<(), perch_tasks::Error> {
            Ok(())
        }
    }
}
