//! `perch experiment`: grids of ordinary `perch train` runs, each in its own run folder,
//! trained by child processes a few at a time; rerunning skips finished runs and resumes
//! interrupted ones. Three grids: the paper's ([`paper`], over [`SWEEPS`]), PER's parts
//! one at a time ([`ablations`], over [`ABLATIONS`]) and the task grid ([`tasks_grid`],
//! over [`TASK_GRIDS`]); all are [`Plan`]s that one runner executes.
//!
//! Invariants:
//! - A run *is* its `perch train` flags. Its configuration is what `perch train`'s own
//!   parser makes of them ([`parse_train_flags`]), so the command `--print-commands`
//!   prints, the child the experiment spawns and the configuration it checks a folder
//!   against are one thing. Everything a grid point does not set stays at the `perch
//!   train` default of the binary that runs it (read at run time, never copied here),
//!   or what the extra train flags after `--` set for every run; those may not touch the
//!   grid's own flags ([`GRID_FLAGS`] for the paper's; for the task grid the task's
//!   flags and `--replay`, `--seed`, `--out`, `--resume`).
//! - A run folder's name is a function of the configuration and the seed only:
//!   `{task}__{replay}__{label}__{hash}__{seed}`, where `label` names the grid point
//!   (`main`, `buffer-size-100000`, `tau-0.05`, ...) and `hash` is 8 hex digits of FNV-1a
//!   over the resolved configuration's JSON without seed and folder ([`config_hash`]),
//!   settings at the value their absence meant left out (`stop_at_solve: true`), so a
//!   new setting at its neutral value changes no folder name.
//!   New defaults therefore give new folders beside the old ones, never a mix in one.
//! - A folder with `summary.json` is finished and left alone; one with `checkpoint.bin`
//!   is resumed with `perch train --resume`; any other is started afresh, after the
//!   files an attempt that died before its first checkpoint left there are removed.
//!   Before skipping, resuming or clearing, its `config.json` is checked against the
//!   run's configuration ([`Error::ConfigMismatch`] otherwise).
//! - While a child trains a run, the run's log `DIR/logs/{name}.log` is locked, and the
//!   child holds the lock through its inherited stdout, so two experiments never train
//!   one folder at once (a folder locked by another process is counted as busy and left).
//! - Children run in their own process group; a signal to the experiment is passed on
//!   to them once per signal ([`stop_on_signals`]), and the experiment returns only once
//!   every child it started has exited, so none is left training behind it.
//! - A plan is a function of the options and, for the paper grid's further seeds of
//!   close points ([`close_points`]), of the finished runs already in `out`; those
//!   finished runs never change, so re-planning only ever adds runs.

use crate::config::TrainConfig;
use crate::error::{EXIT_ENVIRONMENT, Error};
use crate::lab::ablations::ABLATIONS;
use crate::lab::paper::{BUDGET, QUICK, SWEEPS, Sweep};
use crate::lab::tasks::{TASK_GRIDS, TaskGrid, known_tasks, task_grid};
use perch_core::replay::ReplayKind;
use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The flags the paper's grid sets itself, so extra train flags may not: the replay,
/// the swept settings, the seed, the folder, `--resume`, and the budget's
/// ([`BUDGET`]).
pub const GRID_FLAGS: &[&str] = &[
    "--replay",
    "--buffer-size",
    "--batch-size",
    "--tau",
    "--seed",
    "--out",
    "--resume",
    "--max-steps",
    "--stop-at-solve",
    "--eval-every",
    "--eval-episodes",
];

/// The flags every grid sets itself, whatever its points: the replay, the seed, the
/// folder, and `--resume`.
const RUNNER_FLAGS: &[&str] = &["--replay", "--seed", "--out", "--resume"];

/// Options of `perch experiment tasks`.
#[derive(Debug, Clone, PartialEq)]
pub struct TasksOptions {
    /// The tasks to run, by name (each must be in [`TASK_GRIDS`]); empty: all of them.
    pub tasks: Vec<String>,
    /// Seeds `0..seeds` per replay and task; `None`: each task's own [`TaskGrid::seeds`].
    pub seeds: Option<u64>,
    /// Apply each task's [`TaskGrid::quick`] changes.
    pub quick: bool,
    /// More `perch train` flags for every run; none a grid sets itself.
    pub train_flags: Vec<String>,
    /// The folder that holds the run folders.
    pub out: PathBuf,
}

/// Options of `perch experiment paper`.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperOptions {
    /// Seeds `0..seeds` of the main comparison.
    pub seeds: u64,
    /// Seeds `0..sensitivity_seeds` of every other grid point.
    pub sensitivity_seeds: u64,
    /// Seeds `0..close_seeds` of a sensitivity point whose first `sensitivity_seeds`
    /// runs of both replays have finished in `out` with a lean that rests on one run
    /// (one of them, gone otherwise, would change it: [`close_points`]); at most
    /// `sensitivity_seeds` is never.
    pub close_seeds: u64,
    /// Put [`QUICK`]'s values in place of the budget's (and add the others).
    pub quick: bool,
    /// More `perch train` flags for every run (e.g. `--preset lillicrap`); none of
    /// [`GRID_FLAGS`].
    pub train_flags: Vec<String>,
    /// The folder that holds the run folders.
    pub out: PathBuf,
}

/// Options of `perch experiment ablations`.
#[derive(Debug, Clone, PartialEq)]
pub struct AblationOptions {
    /// Seeds `0..seeds` of every point ([`ABLATIONS`]).
    pub seeds: u64,
    /// Put [`QUICK`]'s values in place of the budget's (and add the others).
    pub quick: bool,
    /// More `perch train` flags for every run; none of [`GRID_FLAGS`] and none a point
    /// sets.
    pub train_flags: Vec<String>,
    /// The folder that holds the run folders (the paper grid's, to share its main runs).
    pub out: PathBuf,
}

/// One configuration of a grid.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPoint {
    /// Short name: `main` or `{flag}-{value}` (e.g. `tau-0.05`).
    pub label: String,
    /// The `perch train` flags that make it, without `--seed` and `--out`.
    pub flags: Vec<String>,
    /// The resolved configuration those flags give (seed 0, no folder).
    pub config: TrainConfig,
}

/// One run: a grid point and a seed in a folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// Index of its grid point in [`Plan::points`].
    pub point: usize,
    /// Its seed.
    pub seed: u64,
    /// Folder name (see the module doc).
    pub name: String,
    /// The run folder, `out/name`.
    pub dir: PathBuf,
    /// The `perch train ...` arguments that start it (first `train`).
    pub args: Vec<String>,
}

/// Where a run stands, from its folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunState {
    /// `summary.json` is there: finished.
    Finished,
    /// A checkpoint but no summary: interrupted, to resume.
    Interrupted,
    /// Nothing to continue: to start.
    New,
}

/// A grid's runs, in the order they are run.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The distinct configurations.
    pub points: Vec<GridPoint>,
    /// Every run; the main comparison first, seed by seed.
    pub runs: Vec<Run>,
    /// The folder of the run folders.
    pub out: PathBuf,
}

/// Parses `perch train` flags (no `train` word) with `perch train`'s own parser.
pub fn parse_train_flags(flags: &[String]) -> Result<TrainConfig, Error> {
    use clap::Parser;
    #[derive(Parser)]
    #[command(no_binary_name = true)]
    struct Flags {
        #[command(flatten)]
        config: TrainConfig,
    }
    use clap::{CommandFactory, FromArgMatches};
    crate::config::negative_values(Flags::command())
        .try_get_matches_from(flags)
        .and_then(|m| Flags::from_arg_matches(&m))
        .map(|f| f.config)
        .map_err(|e| Error::InvalidConfig {
            flag: "perch train",
            why: train_flag_error(&e),
        })
}

/// clap's first line for a bad train flag (without its `error: `), and where the flags
/// are listed: clap's usage and tips would describe this inner parser, not a command the
/// user can run.
fn train_flag_error(e: &clap::Error) -> String {
    use clap::error::ErrorKind::{DisplayHelp, DisplayVersion};
    if matches!(e.kind(), DisplayHelp | DisplayVersion) {
        return "--help and --version are not train flags: `perch train --help` lists them".into();
    }
    let text = e.to_string();
    let first = text.lines().next().unwrap_or_default();
    let first = first.strip_prefix("error: ").unwrap_or(first);
    format!("{first} (the flags after `--` are those of `perch train`: `perch train --help`)")
}

/// The configuration as a JSON object without `out` (and without `seed` unless
/// `with_seed`): what must agree for two runs to be the same configuration.
pub fn config_key(
    config: &TrainConfig,
    with_seed: bool,
) -> serde_json::Map<String, serde_json::Value> {
    let mut map = match serde_json::to_value(config) {
        Ok(serde_json::Value::Object(map)) => map,
        _ => serde_json::Map::new(),
    };
    map.remove("out");
    if !with_seed {
        map.remove("seed");
    }
    map
}

/// Settings at the value that their absence meant before they existed, left out of
/// [`key_hash`] so that adding them changed no configuration's hash (and no folder name):
/// `stop_at_solve: true` is what every run did before the flag, and DDPG (with no TD3
/// settings) what every run was before `--algo`; weighted replay, insertion at the
/// maximum priority, no cap on falls and no over-sampling of them what every run did
/// before the ablation settings. Values are JSON text.
const NEUTRAL: &[(&str, &str)] = &[
    ("stop_at_solve", "true"),
    ("algo", "\"ddpg\""),
    ("td3_noise", "null"),
    ("td3_noise_clip", "null"),
    ("td3_delay", "null"),
    ("batch_norm", "false"),
    ("is_weights", "true"),
    ("insert_priority", "\"max\""),
    ("cap_terminal_priority", "null"),
    ("terminal_oversample", "null"),
];

/// 8 hex digits of FNV-1a (64-bit) over the configuration's key JSON (keys sorted).
pub fn config_hash(config: &TrainConfig) -> String {
    key_hash(&config_key(config, false))
}

/// [`config_hash`] of a configuration already in JSON form (`config.json` without
/// `seed`, `out` and `perch_version`), as `perch report` reads it.
/// Settings at their [`NEUTRAL`] value are left out.
pub fn key_hash(key: &serde_json::Map<String, serde_json::Value>) -> String {
    let text = serde_json::Value::Object(without_neutral(key)).to_string();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{:08x}", h >> 32)
}

/// `key` without the settings at their [`NEUTRAL`] value: the same map for a run made
/// before those settings existed and one made after at their neutral value.
pub fn without_neutral(
    key: &serde_json::Map<String, serde_json::Value>,
) -> serde_json::Map<String, serde_json::Value> {
    let mut key = key.clone();
    for (name, value) in NEUTRAL {
        if key.get(*name).map(serde_json::Value::to_string).as_deref() == Some(*value) {
            key.remove(*name);
        }
    }
    key
}

/// The budget's flags ([`BUDGET`]), with [`QUICK`]'s in their place (and added) when
/// `quick`, then `extra`.
fn budget_flags(quick: bool, extra: &[String]) -> Vec<String> {
    let mut flags = merged(BUDGET, if quick { QUICK } else { &[] });
    flags.extend(extra.iter().cloned());
    flags
}

/// The paper's grid for both replays: the main comparison, then each sweep of
/// [`SWEEPS`] with every other setting at the train defaults, every run at the fixed
/// [`BUDGET`]. A sweep value that gives the main configuration again (e.g. the default
/// τ) is that configuration, not a second one.
pub fn paper(opts: &PaperOptions) -> Result<Plan, Error> {
    check_extra_flags(&opts.train_flags, GRID_FLAGS)?;
    let extra = budget_flags(opts.quick, &opts.train_flags);
    let mut points: Vec<GridPoint> = Vec::new();
    let mut main_points = Vec::new();
    for replay in ReplayKind::ALL {
        main_points.push(points.len());
        points.extend(replay_points(replay, &extra)?);
    }
    let main_seeds = opts.seeds.max(opts.sensitivity_seeds);
    let mut runs = Vec::new();
    for seed in 0..main_seeds {
        for &p in &main_points {
            runs.push(make_run(&points, p, seed, &opts.out));
        }
    }
    for seed in 0..opts.sensitivity_seeds {
        for p in (0..points.len()).filter(|p| !main_points.contains(p)) {
            runs.push(make_run(&points, p, seed, &opts.out));
        }
    }
    if opts.close_seeds > opts.sensitivity_seeds {
        let close = close_points(&points, opts.sensitivity_seeds, |p, seed| {
            crate::lab::report::episodes_to_solve(&make_run(&points, p, seed, &opts.out).dir)
        });
        for seed in opts.sensitivity_seeds..opts.close_seeds {
            for &(per, uniform) in &close {
                runs.push(make_run(&points, per, seed, &opts.out));
                runs.push(make_run(&points, uniform, seed, &opts.out));
            }
        }
    }
    Ok(Plan {
        points,
        runs,
        out: opts.out.clone(),
    })
}

/// The sensitivity points (PER's and uniform's point of one label, other than `main`)
/// whose first `seeds` runs of both replays have all finished, by `time(point, seed)`,
/// and lean one way or neither in a way that one of those runs, gone otherwise, would
/// change ([`crate::lab::report::one_run_could_flip`]): the points whose verdict is
/// within one run of flipping. In `points` order.
pub fn close_points(
    points: &[GridPoint],
    seeds: u64,
    time: impl Fn(usize, u64) -> Option<crate::lab::report::Obs>,
) -> Vec<(usize, usize)> {
    let of = |p: usize| (0..seeds).map(|s| time(p, s)).collect::<Option<Vec<_>>>();
    let mut close = Vec::new();
    for (per, point) in points.iter().enumerate() {
        if point.label == "main" || point.config.replay != ReplayKind::Rank {
            continue;
        }
        let Some(uniform) = points
            .iter()
            .position(|q| q.label == point.label && q.config.replay == ReplayKind::Uniform)
        else {
            continue;
        };
        if let (Some(a), Some(b)) = (of(per), of(uniform))
            && crate::lab::report::one_run_could_flip(&a, &b)
        {
            close.push((per, uniform));
        }
    }
    close
}

/// The task grid ([`TASK_GRIDS`], or the tasks `opts` names): per task, PER and
/// uniform with the task's flags, seed by seed. Every task name is checked before any
/// configuration is made; an unknown one is an error that lists the known ones.
pub fn tasks_grid(opts: &TasksOptions) -> Result<Plan, Error> {
    let grids = chosen_grids(&opts.tasks)?;
    let mut points: Vec<GridPoint> = Vec::new();
    let mut runs = Vec::new();
    for grid in grids {
        let flags = task_flags(grid, opts.quick);
        let mut own: Vec<&str> = RUNNER_FLAGS.to_vec();
        own.extend(flags.iter().step_by(2).map(String::as_str));
        // The preset is part of each task's grid, by its flag or (the double pendulum's)
        // as the task's default, which a given preset would replace.
        own.push("--preset");
        let variant_flags = grid.variants.iter().flat_map(|v| v.flags.iter());
        own.extend(variant_flags.map(|(f, _)| *f));
        check_extra_flags(&opts.train_flags, &own)?;
        let first = points.len();
        for variant in grid.variants {
            for replay in ReplayKind::ALL {
                let mut point = vec!["--replay".to_string(), replay.name().to_string()];
                point.extend(flags.iter().cloned());
                let own = variant.flags.iter();
                point.extend(own.flat_map(|(f, v)| [f.to_string(), v.to_string()]));
                point.extend(opts.train_flags.iter().cloned());
                points.push(grid_point(variant.name.into(), point)?);
            }
        }
        for seed in 0..opts.seeds.unwrap_or(grid.seeds) {
            for p in first..points.len() {
                runs.push(make_run(&points, p, seed, &opts.out));
            }
        }
    }
    Ok(Plan {
        points,
        runs,
        out: opts.out.clone(),
    })
}

/// The ablation grid ([`ABLATIONS`]) at the paper grid's budget, seed by seed. Its
/// main pair and its PER at replay 10^6 are runs of the paper's grid too (the same
/// folder names), so with the same `--out` the two grids share them.
pub fn ablations(opts: &AblationOptions) -> Result<Plan, Error> {
    let mut own: Vec<&str> = GRID_FLAGS.to_vec();
    own.extend(
        ABLATIONS
            .iter()
            .flat_map(|a| a.flags.iter().map(|(f, _)| *f)),
    );
    check_extra_flags(&opts.train_flags, &own)?;
    let extra = budget_flags(opts.quick, &opts.train_flags);
    let mut points = Vec::new();
    for a in &ABLATIONS {
        let mut flags = vec!["--replay".to_string(), a.replay.name().to_string()];
        flags.extend(extra.iter().cloned());
        flags.extend(
            a.flags
                .iter()
                .flat_map(|(f, v)| [f.to_string(), v.to_string()]),
        );
        points.push(grid_point(a.label.into(), flags)?);
    }
    let mut runs = Vec::new();
    for seed in 0..opts.seeds {
        for p in 0..points.len() {
            runs.push(make_run(&points, p, seed, &opts.out));
        }
    }
    Ok(Plan {
        points,
        runs,
        out: opts.out.clone(),
    })
}

/// The grids of the named tasks (all for none), in [`TASK_GRIDS`] order.
fn chosen_grids(names: &[String]) -> Result<Vec<&'static TaskGrid>, Error> {
    if let Some(bad) = names.iter().find(|n| task_grid(n).is_none()) {
        return Err(Error::InvalidConfig {
            flag: "--task",
            why: format!(
                "the task grid has no task '{bad}'; it has: {}",
                known_tasks()
            ),
        });
    }
    Ok(TASK_GRIDS
        .iter()
        .filter(|g| names.is_empty() || names.iter().any(|n| n == g.task))
        .collect())
}

/// A task's flags as arguments, `--quick`'s values in place of the full grid's.
fn task_flags(grid: &TaskGrid, quick: bool) -> Vec<String> {
    merged(grid.flags, if quick { grid.quick } else { &[] })
}

/// `base`'s flags and values as arguments, each flag `over` sets with `over`'s value
/// in its place, and `over`'s other flags after them.
fn merged(base: &[(&str, &str)], over: &[(&str, &str)]) -> Vec<String> {
    let mut pairs: Vec<(&str, &str)> = base.to_vec();
    for &(flag, value) in over {
        match pairs.iter_mut().find(|(f, _)| *f == flag) {
            Some(pair) => pair.1 = value,
            None => pairs.push((flag, value)),
        }
    }
    pairs
        .into_iter()
        .flat_map(|(f, v)| [f.to_string(), v.to_string()])
        .collect()
}

/// Refuses an extra train flag that is one of the grid's `own`, alone or as
/// `--flag=value`.
fn check_extra_flags(flags: &[String], own: &[&str]) -> Result<(), Error> {
    let bad = |why: String| {
        Err(Error::InvalidConfig {
            flag: "perch experiment",
            why,
        })
    };
    if let Some(flag) = flags.iter().find(|f| names_one_of(f, own)) {
        return bad(format!(
            "{flag} is set by the grid itself; it cannot be an extra train flag"
        ));
    }
    // Extra flags go to every run, and every grid has uniform runs, which refuse these.
    let prioritized = crate::config::PRIORITIZED_ONLY;
    if let Some(flag) = flags.iter().find(|f| names_one_of(f, &prioritized)) {
        return bad(format!(
            "{flag} sets prioritized replay; as an extra train flag it would reach the \
             grid's uniform runs too, which perch train refuses it for"
        ));
    }
    Ok(())
}

/// Whether `arg` is one of the `flags`, alone or as `--flag=value`.
fn names_one_of(arg: &str, flags: &[&str]) -> bool {
    flags.iter().any(|g| {
        arg == *g
            || arg
                .strip_prefix(g)
                .is_some_and(|rest| rest.starts_with('='))
    })
}

/// One replay's grid points: its main configuration first, then every sweep value that
/// gives another configuration.
fn replay_points(replay: ReplayKind, extra: &[String]) -> Result<Vec<GridPoint>, Error> {
    let base: Vec<String> = ["--replay", replay.name()]
        .iter()
        .map(|s| s.to_string())
        .chain(extra.iter().cloned())
        .collect();
    let main = grid_point("main".into(), base.clone())?;
    let main_key = config_key(&main.config, false);
    let mut points = vec![main];
    for Sweep { flag, values, .. } in &SWEEPS {
        for value in *values {
            let mut flags = base.clone();
            flags.extend([flag.to_string(), value.to_string()]);
            let label = format!("{}-{value}", flag.trim_start_matches('-'));
            let point = grid_point(label, flags)?;
            if config_key(&point.config, false) != main_key {
                points.push(point);
            }
        }
    }
    Ok(points)
}

fn grid_point(label: String, flags: Vec<String>) -> Result<GridPoint, Error> {
    let config = parse_train_flags(&flags)?.resolved();
    config.validate()?;
    Ok(GridPoint {
        label,
        flags,
        config,
    })
}

fn make_run(points: &[GridPoint], point: usize, seed: u64, out: &Path) -> Run {
    let p = &points[point];
    let name = format!(
        "{}__{}__{}__{}__{seed}",
        p.config.task,
        p.config.replay.name(),
        p.label,
        config_hash(&p.config)
    );
    let dir = out.join(&name);
    let mut args = vec!["train".to_string()];
    args.extend(p.flags.iter().cloned());
    args.extend([
        "--seed".into(),
        seed.to_string(),
        "--out".into(),
        dir.display().to_string(),
    ]);
    Run {
        point,
        seed,
        name,
        dir,
        args,
    }
}

impl Plan {
    /// Where `run` stands, from its folder.
    pub fn state(&self, run: &Run) -> RunState {
        if run.dir.join("summary.json").is_file() {
            RunState::Finished
        } else if run.dir.join(crate::train::CHECKPOINT).is_file() {
            RunState::Interrupted
        } else {
            RunState::New
        }
    }

    /// Checks that `run`'s folder, if it holds a configuration, holds the run's own.
    pub fn check_folder(&self, run: &Run) -> Result<(), Error> {
        let path = run.dir.join("config.json");
        let Ok(text) = std::fs::read_to_string(&path) else {
            return Ok(()); // nothing recorded yet: the run starts afresh
        };
        let found: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&text)
            .map_err(|e| Error::RunFile {
                path: path.clone(),
                why: e.to_string(),
            })?;
        let mut config = self.points[run.point].config.clone();
        config.seed = run.seed;
        // A run recorded before a setting existed has no key for it, which is the
        // setting's neutral value.
        let expected = without_neutral(&config_key(&config, true));
        let found = without_neutral(&found);
        let differs = expected
            .iter()
            .find(|(k, v)| found.get(*k) != Some(v))
            .map(|(k, _)| k.clone());
        match differs {
            None => Ok(()),
            Some(key) => Err(Error::ConfigMismatch {
                dir: run.dir.clone(),
                key,
            }),
        }
    }

    /// One shell command per run, `{exe} train ...`, in plan order.
    pub fn commands(&self, exe: &Path) -> Vec<String> {
        self.runs
            .iter()
            .map(|run| {
                std::iter::once(exe.display().to_string())
                    .chain(run.args.iter().cloned())
                    .map(|a| shell_quote(&a))
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .collect()
    }

    /// The folder of the runs' logs.
    pub fn logs(&self) -> PathBuf {
        self.out.join("logs")
    }
}

/// `arg` quoted for a POSIX shell when it needs to be.
pub fn shell_quote(arg: &str) -> String {
    let plain = !arg.is_empty()
        && arg
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_@%+=:,./-".contains(c));
    if plain {
        arg.to_string()
    } else {
        format!("'{}'", arg.replace('\'', r"'\''"))
    }
}

/// What [`execute`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Outcome {
    /// Runs already finished before this call.
    pub already_finished: usize,
    /// Runs trained (started or resumed) to the end by this call.
    pub trained: usize,
    /// Runs left alone because another process holds their lock.
    pub busy: usize,
}

/// Signals (SIGINT, SIGTERM, SIGHUP) received since [`stop_on_signals`].
static SIGNALS: AtomicUsize = AtomicUsize::new(0);

/// Makes SIGINT, SIGTERM and SIGHUP stop [`execute`]: it starts no further run, passes
/// each signal on (SIGTERM) to the `perch train` children training, so they stop at the
/// end of their episode with their checkpoint written (a second signal: at once), waits
/// for them and returns [`Error::GridInterrupted`]. The children run in their own process
/// group, so a terminal's Ctrl-C reaches them only through this, once per signal. Safe to
/// call more than once.
pub fn stop_on_signals() -> Result<(), String> {
    static SET: OnceLock<Result<(), String>> = OnceLock::new();
    SET.get_or_init(|| {
        ctrlc::set_handler(|| {
            SIGNALS.fetch_add(1, Ordering::Relaxed);
        })
        .map_err(|e| e.to_string())
    })
    .clone()
}

/// Sends SIGTERM to `child` (nothing if it has exited and been reaped: its pid is then
/// not ours to signal, and [`Execution::reap`] drops reaped children first).
fn terminate(child: &Child) {
    if let Ok(pid) = libc::pid_t::try_from(child.id()) {
        // SAFETY: kill(2) takes two integers and touches no memory of ours; `pid` is a
        // child not yet waited for, so it names that process and no other.
        unsafe {
            libc::kill(pid, libc::SIGTERM);
        }
    }
}

/// A child training one run.
struct Active {
    run: usize,
    child: Child,
    started: Instant,
    /// The locked log file; the lock lasts while this or the child's copy is open.
    _log: File,
}

/// Trains every unfinished run of `plan` with `exe` (the `perch` binary), `jobs` at a
/// time, printing progress lines to `progress`. A failed run does not stop the others,
/// unless it exited with [`EXIT_ENVIRONMENT`] (the machine failed it: a full disk, say),
/// after which no queued run is started, the running ones are left to end, and the
/// queued ones are counted as not started. Failures are reported at the end as
/// [`Error::RunsFailed`].
pub fn execute(
    plan: &Plan,
    exe: &Path,
    jobs: usize,
    progress: &mut dyn Write,
) -> Result<Outcome, Error> {
    let mut grid = Execution::survey(plan, jobs.max(1))?;
    let logs = plan.logs();
    std::fs::create_dir_all(&logs).map_err(Error::io(&logs))?;
    let _ = writeln!(
        progress,
        "{} runs of {} configurations in {}: {} finished, {} to resume, {} to start; {} at a time, logs in {}",
        plan.runs.len(),
        plan.points.len(),
        plan.out.display(),
        grid.outcome.already_finished,
        grid.to_resume,
        grid.queue.len() - grid.to_resume,
        grid.jobs,
        logs.display()
    );
    let mut last_line = Instant::now();
    loop {
        // Reap finished children, pass a signal on, start runs in the free slots, then say
        // where things stand: one progress line per change (and at least one a minute).
        let reaped = grid.reap(progress)?;
        grid.pass_on_signals(progress);
        let started = grid.fill(exe)?;
        if reaped || started || last_line.elapsed() >= Duration::from_secs(60) {
            let _ = writeln!(progress, "{}", grid.status_line());
            last_line = Instant::now();
        }
        if grid.active.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if grid.signals > 0 {
        Err(Error::GridInterrupted {
            out: plan.out.clone(),
            stopped: grid.stopped,
        })
    } else if grid.failed.is_empty() {
        Ok(grid.outcome)
    } else {
        Err(Error::RunsFailed {
            dirs: grid.failed,
            logs,
            not_started: grid.queue.len(),
        })
    }
}

/// Where [`execute`] stands: what is done, queued, training and failed.
struct Execution<'p> {
    plan: &'p Plan,
    jobs: usize,
    outcome: Outcome,
    /// Runs to train, by index into [`Plan::runs`], in plan order.
    queue: VecDeque<usize>,
    /// Of the queued runs at the start, those to resume.
    to_resume: usize,
    /// Seconds per run so far: the finished runs' own training time seeds the estimate.
    durations: Vec<f64>,
    active: Vec<Active>,
    failed: Vec<PathBuf>,
    /// A run exited with [`EXIT_ENVIRONMENT`], or a signal came: start no more.
    halted: bool,
    /// Signals passed on to the children so far ([`stop_on_signals`]).
    signals: usize,
    /// Runs training when the first signal came.
    stopped: usize,
    started: Instant,
}

impl<'p> Execution<'p> {
    /// Reads every run's state (checking its folder's configuration) and queues the
    /// unfinished ones.
    fn survey(plan: &'p Plan, jobs: usize) -> Result<Self, Error> {
        let mut grid = Execution {
            plan,
            jobs,
            outcome: Outcome::default(),
            queue: VecDeque::new(),
            to_resume: 0,
            durations: Vec::new(),
            active: Vec::new(),
            failed: Vec::new(),
            halted: false,
            signals: 0,
            stopped: 0,
            started: Instant::now(),
        };
        for (i, run) in plan.runs.iter().enumerate() {
            plan.check_folder(run)?;
            match plan.state(run) {
                RunState::Finished => {
                    grid.outcome.already_finished += 1;
                    grid.durations.extend(read_wall_s(&run.dir));
                }
                state => {
                    grid.to_resume += usize::from(state == RunState::Interrupted);
                    grid.queue.push_back(i);
                }
            }
        }
        Ok(grid)
    }

    /// Collects the children that have exited; whether any had.
    fn reap(&mut self, progress: &mut dyn Write) -> Result<bool, Error> {
        let mut changed = false;
        let mut k = 0;
        while k < self.active.len() {
            let run = &self.plan.runs[self.active[k].run];
            match self.active[k]
                .child
                .try_wait()
                .map_err(Error::io(&run.dir))?
            {
                None => k += 1,
                Some(status) => {
                    let a = self.active.swap_remove(k);
                    if status.success() {
                        self.outcome.trained += 1;
                        self.durations.push(a.started.elapsed().as_secs_f64());
                    } else if self.signals > 0 && status.code() == Some(130) {
                        // Stopped by the signal passed on: saved, not failed.
                    } else {
                        self.failed.push(run.dir.clone());
                        let log = self.plan.logs().join(format!("{}.log", run.name));
                        let _ = writeln!(
                            progress,
                            "run {} failed ({status}); see {}",
                            run.name,
                            log.display()
                        );
                        let environment = status.code() == Some(i32::from(EXIT_ENVIRONMENT));
                        if environment && !self.halted {
                            self.halted = true;
                            let _ = writeln!(
                                progress,
                                "run {} stopped for its environment (its log says why): \
                                 no further run is started",
                                run.name
                            );
                        }
                    }
                    changed = true;
                }
            }
        }
        Ok(changed)
    }

    /// Passes each signal received since the last call on to the training children, and
    /// after the first starts no further run.
    fn pass_on_signals(&mut self, progress: &mut dyn Write) {
        let received = SIGNALS.load(Ordering::Relaxed);
        if received <= self.signals {
            return;
        }
        if self.signals == 0 {
            self.halted = true;
            self.stopped = self.active.len();
            let _ = writeln!(
                progress,
                "perch: stopping: no further run starts; the {} run(s) training stop at the \
                 end of their episode with their checkpoint written (signal again to stop \
                 them at once)",
                self.active.len()
            );
        }
        for _ in self.signals..received {
            for a in &self.active {
                terminate(&a.child);
            }
        }
        self.signals = received;
    }

    /// Starts queued runs while slots are free; whether the queue moved.
    fn fill(&mut self, exe: &Path) -> Result<bool, Error> {
        let mut changed = false;
        while !self.halted && self.active.len() < self.jobs {
            let Some(i) = self.queue.pop_front() else {
                break;
            };
            match spawn(self.plan, i, exe)? {
                Spawned::Started(a) => self.active.push(a),
                Spawned::Busy => self.outcome.busy += 1,
                Spawned::Finished => self.outcome.already_finished += 1,
            }
            changed = true;
        }
        Ok(changed)
    }

    /// `done 3/10  running 2  left 5  elapsed 1m 30s  about 4m 10s left`.
    fn status_line(&self) -> String {
        let total = self.plan.runs.len();
        let done = self.outcome.already_finished + self.outcome.trained;
        let left = total - done - self.active.len() - self.failed.len() - self.outcome.busy;
        let eta = estimate_left(&self.durations, &self.active, left, self.jobs);
        format!(
            "done {done}/{total}  running {}  left {left}{}{}  elapsed {}  {}",
            self.active.len(),
            if self.failed.is_empty() {
                String::new()
            } else {
                format!("  failed {}", self.failed.len())
            },
            if self.outcome.busy == 0 {
                String::new()
            } else {
                format!("  busy elsewhere {}", self.outcome.busy)
            },
            format_duration(self.started.elapsed().as_secs_f64()),
            match eta {
                Some(s) => format!("about {} left", format_duration(s)),
                None => "time left: estimated after the first run".into(),
            }
        )
    }
}

/// What [`spawn`] found.
enum Spawned {
    /// A child trains the run.
    Started(Active),
    /// Another process holds the run's lock.
    Busy,
    /// The run finished meanwhile (another process trained it).
    Finished,
}

/// Removes what an earlier attempt at `run` left in its folder before its first
/// checkpoint (`perch train` refuses a folder with any run file in it); only after
/// [`Plan::check_folder`] has found the folder's configuration to be the run's own.
fn clear_unstarted(plan: &Plan, run: &Run) -> Result<(), Error> {
    plan.check_folder(run)?;
    for name in crate::train::RUN_FILES {
        let path = run.dir.join(name);
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(Error::io(&path)(e)),
        }
    }
    Ok(())
}

/// Starts run `i`, resuming it if it has a checkpoint.
fn spawn(plan: &Plan, i: usize, exe: &Path) -> Result<Spawned, Error> {
    let run = &plan.runs[i];
    let log_path = plan.logs().join(format!("{}.log", run.name));
    let log = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(Error::io(&log_path))?;
    match log.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => return Ok(Spawned::Busy),
        Err(std::fs::TryLockError::Error(e)) => return Err(Error::io(&log_path)(e)),
    }
    // Decide after taking the lock: another process may have finished it meanwhile.
    let args: Vec<String> = match plan.state(run) {
        RunState::Finished => return Ok(Spawned::Finished),
        // The thread count is not part of the configuration: pass it on to the resume.
        RunState::Interrupted => {
            let threads = parse_train_flags(&run.args[1..]).map_or(1, |c| c.threads);
            vec![
                "train".into(),
                "--resume".into(),
                run.dir.display().to_string(),
                format!("--threads={threads}"),
            ]
        }
        RunState::New => {
            clear_unstarted(plan, run)?;
            run.args.clone()
        }
    };
    let mut header = log.try_clone().map_err(Error::io(&log_path))?;
    let _ = writeln!(
        header,
        "# {}",
        std::iter::once(exe.display().to_string())
            .chain(args.iter().cloned())
            .map(|a| shell_quote(&a))
            .collect::<Vec<_>>()
            .join(" ")
    );
    let stdout = log.try_clone().map_err(Error::io(&log_path))?;
    let stderr = log.try_clone().map_err(Error::io(&log_path))?;
    let child = Command::new(exe)
        .args(&args)
        // Its own process group: a terminal's Ctrl-C goes to the experiment alone, which
        // passes it on once (`stop_on_signals`).
        .process_group(0)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()
        .map_err(Error::io(exe))?;
    Ok(Spawned::Started(Active {
        run: i,
        child,
        started: Instant::now(),
        _log: log,
    }))
}

/// Seconds left: each running run needs what the mean run time so far leaves of it, each
/// run still to start the mean; see [`makespan`].
fn estimate_left(durations: &[f64], active: &[Active], left: usize, jobs: usize) -> Option<f64> {
    if durations.is_empty() {
        return None;
    }
    let mean = durations.iter().sum::<f64>() / durations.len() as f64;
    let busy: Vec<f64> = active
        .iter()
        .map(|a| (mean - a.started.elapsed().as_secs_f64()).max(0.0))
        .collect();
    Some(makespan(&busy, jobs, left, mean))
}

/// When the last of the work ends if `jobs` workers, busy for `busy` seconds each (idle
/// beyond those), take `left` runs of `each` seconds one after another, every run going
/// to the worker that is free first (as [`execute`] hands them out).
pub fn makespan(busy: &[f64], jobs: usize, left: usize, each: f64) -> f64 {
    let mut free_at: Vec<f64> = busy.to_vec();
    free_at.resize(jobs.max(busy.len()).max(1), 0.0);
    for _ in 0..left {
        let first = free_at
            .iter_mut()
            .min_by(|a, b| a.total_cmp(b))
            .expect("at least one worker");
        *first += each;
    }
    free_at.into_iter().fold(0.0, f64::max)
}

fn read_wall_s(dir: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(dir.join("summary.json")).ok()?;
    let summary: crate::runlog::Summary = serde_json::from_str(&text).ok()?;
    Some(summary.wall_s)
}

/// `90` → `1m 30s`, `7300` → `2h 01m`.
pub fn format_duration(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m {:02}s", s / 60, s % 60),
        _ => format!("{}h {:02}m", s / 3600, (s % 3600) / 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(quick: bool) -> Plan {
        paper(&PaperOptions {
            seeds: 3,
            sensitivity_seeds: 2,
            close_seeds: 0,
            quick,
            train_flags: Vec::new(),
            out: PathBuf::from("grid"),
        })
        .unwrap()
    }

    /// The committed task records' folder names are the names today's task grid gives
    /// its runs: a new setting (or a new default) changed no configuration's hash (the
    /// paper grid's are checked below).
    #[test]
    fn the_committed_task_runs_are_runs_of_todays_grid() {
        let plan = task_plan(&[], Some(10), false, &[]).unwrap();
        assert_kept_runs_are_of(&[&plan], "tasks", 10);
    }

    /// Every run folder of `docs/runs/{folder}` is named as one of the `plans`' runs, and
    /// there are at least `min` of them.
    fn assert_kept_runs_are_of(plans: &[&Plan], folder: &str, min: usize) {
        let runs = plans.iter().flat_map(|p| p.runs.iter());
        let names: Vec<&str> = runs.map(|r| r.name.as_str()).collect();
        let docs = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../docs/runs")
            .join(folder);
        let mut seen = 0;
        for entry in std::fs::read_dir(docs).unwrap() {
            let name = entry.unwrap().file_name().to_string_lossy().into_owned();
            if name.contains("__") {
                assert!(names.contains(&name.as_str()), "{name}");
                seen += 1;
            }
        }
        assert!(seen >= min, "{seen} runs in docs/runs/{folder}");
    }

    /// The records of the paper grid and its ablations, kept in one folder
    /// (docs/runs/paper), are runs of today's `perch experiment paper` or
    /// `perch experiment ablations`: a setting that changed their hash would orphan them.
    #[test]
    fn the_kept_runs_of_the_new_paper_grid_are_runs_of_todays_grid() {
        // Ten seeds everywhere: a superset of the grids' names (a name holds its seed).
        let plan = paper(&PaperOptions {
            seeds: 10,
            sensitivity_seeds: 10,
            close_seeds: 0,
            quick: false,
            train_flags: Vec::new(),
            out: PathBuf::from("grid"),
        })
        .unwrap();
        let ablations = ablation_plan_seeds(10);
        assert_kept_runs_are_of(&[&plan, &ablations], "paper", 119);
    }

    /// A sensitivity point gets its further seeds only when all its first runs of both
    /// replays have finished and one of them, gone otherwise, would change their lean;
    /// `main` never.
    #[test]
    fn close_points_are_the_finished_points_one_run_could_flip() {
        use crate::lab::report::Obs;
        let plan = plan(false);
        let label = |p: usize| plan.points[p].label.as_str();
        let of = |want: &str, replay: ReplayKind| {
            plan.points
                .iter()
                .position(|g| g.label == want && g.config.replay == replay)
                .unwrap()
        };
        let tau = (
            of("tau-0.05", ReplayKind::Rank),
            of("tau-0.05", ReplayKind::Uniform),
        );
        let big = (
            of("buffer-size-1000000", ReplayKind::Rank),
            of("buffer-size-1000000", ReplayKind::Uniform),
        );
        // Every run finished: PER solves at 500 + seed, uniform at 600 + seed, except at
        // τ 0.05, where uniform's seed 0 solves at 400 (PER sooner in 6 of 9 pairs).
        let time = |p: usize, seed: u64| {
            let per = plan.points[p].config.replay == ReplayKind::Rank;
            let v = if per {
                500
            } else if p == tau.1 && seed == 0 {
                400
            } else {
                600
            };
            Some(Obs::solved((v + seed) as f64))
        };
        assert_eq!(close_points(&plan.points, 3, time), vec![tau]);
        // A point with an unfinished run is not decided yet, whatever its others say.
        let unfinished =
            |p: usize, seed: u64| (p != tau.0 || seed != 2).then(|| time(p, seed)).flatten();
        assert!(close_points(&plan.points, 3, unfinished).is_empty());
        // Nothing solved anywhere: every sensitivity point is a tie one run could break,
        // and `main` is never among them.
        let never = |_: usize, _: u64| Some(Obs::censored(2000.0));
        let all = close_points(&plan.points, 3, never);
        assert_eq!(all.len(), 6);
        assert!(all.contains(&big));
        assert!(
            all.iter()
                .all(|&(a, b)| label(a) == label(b) && label(a) != "main")
        );
    }

    /// A plan asks for no further seed when no run has finished in `out`.
    #[test]
    fn close_seeds_add_nothing_before_the_first_runs_finish() {
        let opts = |close_seeds| PaperOptions {
            seeds: 2,
            sensitivity_seeds: 1,
            close_seeds,
            quick: true,
            train_flags: Vec::new(),
            out: PathBuf::from("no-such-grid-folder"),
        };
        assert_eq!(paper(&opts(5)).unwrap(), paper(&opts(0)).unwrap());
    }

    /// The full ablation grid with `seeds` seeds per point.
    fn ablation_plan_seeds(seeds: u64) -> Plan {
        ablations(&AblationOptions {
            seeds,
            quick: false,
            train_flags: Vec::new(),
            out: PathBuf::from("grid"),
        })
        .unwrap()
    }

    /// A fake `perch` that notes each start in `starts` and exits with `code`, and the
    /// quick paper plan with its folders under a fresh `root`.
    fn failing_grid(root: &Path, code: i32) -> (Plan, PathBuf, PathBuf) {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::remove_dir_all(root);
        std::fs::create_dir_all(root).unwrap();
        let starts = root.join("starts");
        let exe = root.join("fake-perch");
        std::fs::write(
            &exe,
            format!(
                "#!/bin/sh\necho \"$@\" >> '{}'\nexit {code}\n",
                starts.display()
            ),
        )
        .unwrap();
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
        let mut p = plan(true);
        p.out = root.join("grid");
        for run in &mut p.runs {
            run.dir = p.out.join(&run.name);
        }
        (p, exe, starts)
    }

    /// A run that exits with [`EXIT_ENVIRONMENT`] (a full disk, say) stops the grid from
    /// starting more runs, which would all fail the same way; the rest are counted as
    /// not started, for the rerun to do.
    #[test]
    fn a_run_stopped_by_its_environment_starts_no_further_run() {
        let root = std::env::temp_dir().join(format!("perch-env-{}", std::process::id()));
        let (p, exe, starts) = failing_grid(&root, i32::from(EXIT_ENVIRONMENT));
        let mut progress = Vec::new();
        let err = execute(&p, &exe, 1, &mut progress).unwrap_err();
        let started = std::fs::read_to_string(&starts).unwrap().lines().count();
        assert_eq!(started, 1);
        match err {
            Error::RunsFailed {
                dirs, not_started, ..
            } => {
                assert_eq!(dirs, vec![p.runs[0].dir.clone()]);
                assert_eq!(not_started, p.runs.len() - 1);
            }
            other => panic!("{other:?}"),
        }
        let text = String::from_utf8(progress).unwrap();
        assert!(text.contains("no further run is started"), "{text}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    /// Any other failure is the run's own: the grid goes on with the others.
    #[test]
    fn a_run_that_fails_on_its_own_leaves_the_others_running() {
        let root = std::env::temp_dir().join(format!("perch-own-{}", std::process::id()));
        let (p, exe, starts) = failing_grid(&root, 1);
        let err = execute(&p, &exe, 2, &mut Vec::new()).unwrap_err();
        let started = std::fs::read_to_string(&starts).unwrap().lines().count();
        assert_eq!(started, p.runs.len());
        assert!(
            matches!(err, Error::RunsFailed { ref dirs, not_started: 0, .. } if dirs.len() == p.runs.len()),
            "{err:?}"
        );
        std::fs::remove_dir_all(&root).unwrap();
    }

    /// A run that died before its first checkpoint left files `perch train` would refuse
    /// to start over: they are cleared when the folder is the run's own, and kept (with
    /// a mismatch error) when it is not.
    #[test]
    fn an_unstarted_folder_is_cleared_only_when_it_is_the_runs_own() {
        let root = std::env::temp_dir().join(format!("perch-clear-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let mut p = plan(true);
        p.out = root.clone();
        for run in &mut p.runs {
            run.dir = root.join(&run.name);
        }
        let run = &p.runs[0];
        std::fs::create_dir_all(&run.dir).unwrap();
        let config = parse_train_flags(&run.args[1..]).unwrap().resolved();
        let mut json = serde_json::to_value(&config).unwrap();
        std::fs::write(run.dir.join("config.json"), json.to_string()).unwrap();
        std::fs::write(run.dir.join("episodes.csv"), "episode\n").unwrap();
        std::fs::write(run.dir.join("notes.txt"), "mine").unwrap();
        clear_unstarted(&p, run).unwrap();
        assert!(!run.dir.join("config.json").exists());
        assert!(!run.dir.join("episodes.csv").exists());
        assert!(run.dir.join("notes.txt").exists(), "not a run file: kept");

        json["tau"] = serde_json::json!(0.5);
        std::fs::write(run.dir.join("config.json"), json.to_string()).unwrap();
        assert!(matches!(
            clear_unstarted(&p, run),
            Err(Error::ConfigMismatch { .. })
        ));
        assert!(run.dir.join("config.json").exists());
        let _ = std::fs::remove_dir_all(root);
    }

    #[test]
    fn every_swept_flag_is_one_the_grid_sets_itself() {
        for sweep in &SWEEPS {
            assert!(GRID_FLAGS.contains(&sweep.flag), "{}", sweep.flag);
            // The flag names the config.json key it sets.
            assert_eq!(
                sweep.flag.trim_start_matches('-').replace('-', "_"),
                sweep.key
            );
        }
    }

    #[test]
    fn the_grid_dedupes_points_that_are_the_main_configuration() {
        let p = plan(false);
        let d = TrainConfig::default();
        // Per replay: main + 3 sweeps of 3 values, minus those equal to the defaults.
        let mut per_replay = 1;
        for Sweep { flag, values, .. } in &SWEEPS {
            let default = match *flag {
                "--buffer-size" => d.buffer_size.to_string(),
                "--batch-size" => d.batch_size.to_string(),
                _ => d.tau.to_string(),
            };
            per_replay += values.iter().filter(|v| **v != default).count();
        }
        assert_eq!(p.points.len(), 2 * per_replay);
        let keys: Vec<_> = p
            .points
            .iter()
            .map(|g| config_key(&g.config, false))
            .collect();
        for (i, a) in keys.iter().enumerate() {
            assert!(
                keys[i + 1..].iter().all(|b| b != a),
                "{} twice",
                p.points[i].label
            );
        }
        // Everything but the grid's own settings (the budget) is the train default.
        let main = &p.points[0].config;
        let budget = parse_train_flags(&budget_flags(false, &[])).unwrap();
        assert_eq!(main, &budget.clone().resolved());
        assert_eq!(
            (main.max_steps, main.stop_at_solve, main.eval_every),
            (Some(400_000), false, 20_000)
        );
        assert_eq!(
            TrainConfig {
                max_steps: None,
                stop_at_solve: true,
                eval_every: 0,
                eval_episodes: 10,
                ..budget
            },
            TrainConfig::default()
        );
        // 3 seeds of the 2 main points, 2 of every other point, main first.
        assert_eq!(p.runs.len(), 3 * 2 + 2 * (p.points.len() - 2));
        assert!(
            p.runs[..6]
                .iter()
                .all(|r| p.points[r.point].label == "main")
        );
    }

    #[test]
    fn names_are_deterministic_distinct_and_follow_the_configuration() {
        let (a, b) = (plan(false), plan(false));
        assert_eq!(a, b);
        let mut names: Vec<&str> = a.runs.iter().map(|r| r.name.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), a.runs.len());
        let tau = a
            .runs
            .iter()
            .find(|r| a.points[r.point].label == "tau-0.05")
            .unwrap();
        assert!(
            tau.name.starts_with("inverted-pendulum__rank__tau-0.05__"),
            "{}",
            tau.name
        );
        assert!(tau.name.ends_with("__0"));
        // --quick changes the configuration, so it changes every hash.
        let q = plan(true);
        assert_ne!(a.runs[0].name, q.runs[0].name);
        assert_eq!(q.points[0].config.hidden.h1, 16);
    }

    #[test]
    fn a_run_is_its_flags() {
        let p = plan(true);
        for run in &p.runs {
            let mut config = parse_train_flags(&run.args[1..]).unwrap().resolved();
            assert_eq!(config.out.as_deref(), Some(run.dir.as_path()));
            assert_eq!(config.seed, run.seed);
            config.seed = 0;
            config.out = None;
            assert_eq!(config, p.points[run.point].config);
        }
    }

    #[test]
    fn folders_of_another_configuration_are_refused() {
        let dir = std::env::temp_dir().join(format!("perch-exp-unit-{}", std::process::id()));
        let p = paper(&PaperOptions {
            seeds: 1,
            sensitivity_seeds: 1,
            close_seeds: 0,
            quick: true,
            train_flags: Vec::new(),
            out: dir.clone(),
        })
        .unwrap();
        let run = &p.runs[0];
        assert_eq!(p.state(run), RunState::New);
        std::fs::create_dir_all(&run.dir).unwrap();
        let mut config = p.points[run.point].config.clone();
        config.out = Some(PathBuf::from("elsewhere")); // the folder's spelling may differ
        std::fs::write(
            run.dir.join("config.json"),
            serde_json::to_string(&config).unwrap(),
        )
        .unwrap();
        p.check_folder(run).unwrap();
        // A config.json from before `--algo` (no key for it or TD3's settings) is DDPG's.
        let mut old = serde_json::to_value(&config).unwrap();
        for key in ["algo", "td3_noise", "td3_noise_clip", "td3_delay"] {
            old.as_object_mut().unwrap().remove(key);
        }
        std::fs::write(run.dir.join("config.json"), old.to_string()).unwrap();
        p.check_folder(run).unwrap();
        config.tau = 0.5;
        std::fs::write(
            run.dir.join("config.json"),
            serde_json::to_string(&config).unwrap(),
        )
        .unwrap();
        assert_eq!(
            p.check_folder(run),
            Err(Error::ConfigMismatch {
                dir: run.dir.clone(),
                key: "tau".into()
            })
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn commands_quote_what_the_shell_would_split() {
        assert_eq!(shell_quote("--tau"), "--tau");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
        let p = plan(false);
        let cmds = p.commands(Path::new("/opt/perch"));
        assert_eq!(cmds.len(), p.runs.len());
        assert!(cmds[0].starts_with("/opt/perch train --replay rank --max-steps 400000 "));
        assert!(cmds[0].contains(" --seed 0 --out grid/"), "{}", cmds[0]);
    }

    #[test]
    fn extra_train_flags_reach_every_run_but_not_the_grids_own() {
        let opts = |flags: &[&str]| PaperOptions {
            seeds: 1,
            sensitivity_seeds: 1,
            close_seeds: 0,
            quick: false,
            train_flags: flags.iter().map(|f| f.to_string()).collect(),
            out: PathBuf::from("grid"),
        };
        let p = paper(&opts(&["--preset", "lillicrap"])).unwrap();
        assert!(p.runs.iter().all(|r| {
            let c = &p.points[r.point].config;
            c.preset == Some(crate::config::Preset::Lillicrap) && c.actor_lr == Some(1e-4)
        }));
        // Another configuration, so other folders than the default grid's.
        assert_ne!(p.runs[0].name, plan(false).runs[0].name);
        for bad in [&["--tau", "0.5"][..], &["--seed=3"], &["--out", "x"]] {
            assert!(
                matches!(paper(&opts(bad)), Err(Error::InvalidConfig { .. })),
                "{bad:?}"
            );
        }
        // Unknown flags are perch train's own parse errors.
        assert!(paper(&opts(&["--no-such-flag"])).is_err());
        // --tau-like prefixes of other flags are not mistaken for --tau.
        assert!(paper(&opts(&["--batch-sizes"])).is_err());
    }

    fn task_plan(
        tasks: &[&str],
        seeds: Option<u64>,
        quick: bool,
        extra: &[&str],
    ) -> Result<Plan, Error> {
        tasks_grid(&TasksOptions {
            tasks: tasks.iter().map(|t| t.to_string()).collect(),
            seeds,
            quick,
            train_flags: extra.iter().map(|f| f.to_string()).collect(),
            out: PathBuf::from("grid"),
        })
    }

    /// The task grid: both replays per task with the table's settings, each task's own
    /// seeds, --quick's values in place of the full ones, and its runs are their flags.
    #[test]
    fn the_task_grid_is_its_table() {
        let p = task_plan(&[], None, false, &[]).unwrap();
        let variants = |g: &TaskGrid| g.variants.len() as u64;
        let runs: u64 = TASK_GRIDS.iter().map(|g| g.seeds * variants(g)).sum();
        assert_eq!(p.runs.len() as u64, 2 * runs);
        let points: u64 = TASK_GRIDS.iter().map(variants).sum();
        assert_eq!(p.points.len() as u64, 2 * points);
        // Each task's variants: DDPG, then TD3 on the same flags.
        let td3 = &p.points[4].config;
        assert_eq!(
            (td3.algo, td3.replay, td3.hidden.h1),
            (crate::config::Algo::Td3, ReplayKind::Rank, 64)
        );
        assert_eq!(p.points[0].config.algo, crate::config::Algo::Ddpg);
        assert!(
            p.runs[4]
                .name
                .starts_with("inverted-double-pendulum__rank__td3__")
        );
        // The double pendulum's main runs at its own actor rate, the variant and TD3 at
        // the preset's.
        assert_eq!(p.points[0].config.actor_lr, Some(1e-5));
        assert_eq!(p.points[2].config.actor_lr, Some(1e-4));
        assert_eq!(p.points[4].config.actor_lr, Some(1e-4));
        let dp = &p.points[0].config;
        assert_eq!(
            (dp.task.as_str(), dp.replay),
            ("inverted-double-pendulum", ReplayKind::Rank)
        );
        assert_eq!(
            (dp.hidden.h1, dp.max_steps, dp.eval_every),
            (64, Some(300_000), 5_000)
        );
        assert!(!dp.stop_at_solve);
        let hopper = &p.points[7].config;
        assert_eq!(
            (hopper.task.as_str(), hopper.replay),
            ("hopper", ReplayKind::Uniform)
        );
        assert_eq!(
            (hopper.hidden.h1, hopper.batch_size, hopper.max_steps),
            (400, 64, Some(1_000_000))
        );
        assert!(
            p.runs[0]
                .name
                .starts_with("inverted-double-pendulum__rank__main__")
        );
        assert!(
            p.runs
                .last()
                .unwrap()
                .name
                .starts_with("hopper__uniform__td3__")
        );
        let q = task_plan(&["hopper"], Some(2), true, &[]).unwrap();
        assert_eq!(q.runs.len(), 8);
        let c = &q.points[0].config;
        assert_eq!(
            (c.hidden.h1, c.max_steps, c.buffer_size, c.batch_size),
            (16, Some(3_000), 10_000, 64)
        );
        for run in &q.runs {
            let mut config = parse_train_flags(&run.args[1..]).unwrap().resolved();
            (config.seed, config.out) = (0, None);
            assert_eq!(config, q.points[run.point].config);
        }
    }

    /// An unknown task is refused naming the known ones; extra flags may not set what the
    /// task grid sets itself.
    #[test]
    fn the_task_grid_refuses_unknown_tasks_and_its_own_flags() {
        let e = task_plan(&["hopper", "cartpole"], None, false, &[]).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("'cartpole'") && text.contains("inverted-double-pendulum, hopper"),
            "{text}"
        );
        for own in ["--hidden", "--max-steps=5", "--replay", "--seed"] {
            assert!(task_plan(&[], None, false, &[own, "1"]).is_err(), "{own}");
        }
        assert!(task_plan(&[], None, false, &["--tau", "0.05"]).is_ok());
    }

    /// `stop_at_solve: true` (what runs did before the setting existed) is no part of a
    /// hash; `false` is.
    #[test]
    fn the_neutral_stop_at_solve_leaves_hashes_as_they_were() {
        let config = TrainConfig::default().resolved();
        let mut key = config_key(&config, false);
        assert_eq!(
            key.get("stop_at_solve"),
            Some(&serde_json::Value::Bool(true))
        );
        let with = key_hash(&key);
        key.remove("stop_at_solve");
        assert_eq!(key_hash(&key), with);
        key.insert("stop_at_solve".into(), serde_json::Value::Bool(false));
        assert_ne!(key_hash(&key), with);
    }

    fn ablation_plan(quick: bool, extra: &[&str]) -> Result<Plan, Error> {
        ablations(&AblationOptions {
            seeds: 2,
            quick,
            train_flags: extra.iter().map(|f| f.to_string()).collect(),
            out: PathBuf::from("grid"),
        })
    }

    /// The ablation grid: each point is the main configuration of its replay with only
    /// its own flags changed, no two points are one configuration, and the points the
    /// paper grid has too are the paper grid's runs (same folder names).
    #[test]
    fn the_ablation_grid_is_its_table_and_shares_the_paper_grids_runs() {
        let a = ablation_plan(false, &[]).unwrap();
        assert_eq!(a.points.len(), ABLATIONS.len());
        assert_eq!(a.runs.len(), 2 * ABLATIONS.len());
        let keys: Vec<_> = a
            .points
            .iter()
            .map(|g| config_key(&g.config, false))
            .collect();
        for (i, k) in keys.iter().enumerate() {
            assert!(
                keys[i + 1..].iter().all(|b| b != k),
                "{}",
                a.points[i].label
            );
        }
        let main = |replay: ReplayKind| {
            a.points
                .iter()
                .find(|g| g.label == "main" && g.config.replay == replay)
                .unwrap()
                .config
                .clone()
        };
        for (point, spec) in a.points.iter().zip(&ABLATIONS) {
            assert_eq!(point.config.replay, spec.replay);
            for (flag, _) in spec.flags {
                assert!(!RUNNER_FLAGS.contains(flag) && !BUDGET.iter().any(|(f, _)| f == flag));
            }
            // Only the point's own settings (and, for proportional replay, the
            // replay) differ from the main configuration it was changed from.
            let base = config_key(&main(spec.reference_replay()), false);
            let own = config_key(&point.config, false);
            let differ: Vec<&String> = own.keys().filter(|k| own.get(*k) != base.get(*k)).collect();
            let allowed: Vec<String> = spec
                .flags
                .iter()
                .map(|(f, _)| f.trim_start_matches('-').replace('-', "_"))
                .chain(["rebalance_every".to_string()]) // derived from the replay size
                .chain((spec.replay != spec.reference_replay()).then(|| "replay".to_string()))
                .collect();
            assert!(
                differ.iter().all(|k| allowed.contains(k)),
                "{}: {differ:?}",
                point.label
            );
            assert_eq!(differ.is_empty(), spec.flags.is_empty(), "{}", point.label);
        }
        let l2 = a
            .points
            .iter()
            .find(|g| g.label == "critic-l2-0.01")
            .unwrap();
        assert_eq!(l2.config.critic_l2, Some(1e-2));
        assert_eq!(l2.config.preset, Some(crate::config::Preset::Paper));
        let rebalance = &a.points[8].config;
        assert_eq!(
            (rebalance.buffer_size, rebalance.rebalance_every),
            (1_000_000, Some(1_000))
        );
        assert_eq!(a.points[7].config.rebalance_every, Some(31_250));
        // Shared runs: the same folder names as the paper grid's.
        let paper = plan(false);
        let names: Vec<&str> = paper.runs.iter().map(|r| r.name.as_str()).collect();
        for label in ["main", "buffer-size-1000000"] {
            let shared: Vec<&Run> = a
                .runs
                .iter()
                .filter(|r| a.points[r.point].label == label)
                .collect();
            assert!(!shared.is_empty());
            for run in shared {
                assert!(names.contains(&run.name.as_str()), "{}", run.name);
            }
        }
        // --quick in place of the budget; a run is its flags.
        let q = ablation_plan(true, &[]).unwrap();
        assert_eq!(q.points[0].config.max_steps, Some(5_400));
        for run in &q.runs {
            let mut config = parse_train_flags(&run.args[1..]).unwrap().resolved();
            (config.seed, config.out) = (0, None);
            assert_eq!(config, q.points[run.point].config);
        }
        for own in [
            "--alpha",
            "--max-steps",
            "--terminal-oversample=2",
            "--replay",
        ] {
            assert!(ablation_plan(false, &[own, "1"]).is_err(), "{own}");
        }
        assert!(ablation_plan(false, &["--ou-sigma", "0.3"]).is_ok());
    }

    /// Extra train flags that every run of a grid could not take are refused when the
    /// grid is planned: prioritized-replay flags (the uniform runs refuse them) in every
    /// grid, and `--preset` in the task grid (a task's preset is part of its grid).
    #[test]
    fn extra_flags_some_runs_would_refuse_are_refused_up_front() {
        for flag in crate::config::PRIORITIZED_ONLY {
            let why = |r: Result<Plan, Error>| r.err().map(|e| e.to_string()).unwrap_or_default();
            let paper_err = why(paper(&PaperOptions {
                seeds: 1,
                sensitivity_seeds: 0,
                close_seeds: 0,
                quick: true,
                train_flags: vec![flag.to_string(), "1".into()],
                out: PathBuf::from("grid"),
            }));
            assert!(paper_err.contains("uniform runs"), "{flag}: {paper_err}");
            let joined = format!("{flag}=1");
            let task_err = why(task_plan(&[], None, true, &[&joined]));
            assert!(task_err.contains(flag), "{flag}: {task_err}");
        }
        for task in ["inverted-double-pendulum", "hopper"] {
            let err = task_plan(&[task], None, false, &["--preset", "paper"]).unwrap_err();
            assert!(err.to_string().contains("--preset"), "{task}: {err}");
        }
        assert!(task_plan(&[], None, false, &["--ou-sigma", "0.3"]).is_ok());
    }

    /// A bad flag after `--` is named, with where the flags are listed, and nothing of
    /// the inner parser's own usage (a `perch-trainer` command no user can run).
    #[test]
    fn a_bad_train_flag_is_named_without_the_inner_parsers_usage() {
        for (flags, says) in [
            (&["--bogus", "1"][..], "unexpected argument '--bogus'"),
            (&["--tau", "x"][..], "'x'"),
            (&["--help"][..], "are not train flags"),
        ] {
            let flags: Vec<String> = flags.iter().map(|f| f.to_string()).collect();
            let why = parse_train_flags(&flags).unwrap_err().to_string();
            assert!(why.contains(says), "{why}");
            assert!(why.contains("perch train --help"), "{why}");
            assert!(
                !why.contains("perch-trainer") && !why.contains("Usage"),
                "{why}"
            );
            assert!(!why.contains('\n'), "{why}");
        }
    }

    /// The ablation settings at their defaults change no configuration's hash.
    #[test]
    fn the_ablation_settings_at_their_defaults_leave_hashes_as_they_were() {
        let config = TrainConfig::default().resolved();
        let mut key = config_key(&config, false);
        let with = key_hash(&key);
        for name in [
            "is_weights",
            "insert_priority",
            "cap_terminal_priority",
            "terminal_oversample",
        ] {
            assert!(key.remove(name).is_some(), "{name}");
        }
        assert_eq!(key_hash(&key), with);
        key.insert("is_weights".into(), serde_json::Value::Bool(false));
        assert_ne!(key_hash(&key), with);
    }

    #[test]
    fn the_time_left_is_when_the_last_worker_is_done() {
        // One run left on two workers takes one run's time, not half of it.
        assert_eq!(makespan(&[], 2, 1, 60.0), 60.0);
        // Three runs on two idle workers: two rounds.
        assert_eq!(makespan(&[], 2, 3, 60.0), 120.0);
        // A worker busy for 50 s more and one idle: the idle one takes the next run, the
        // busy one the one after.
        assert_eq!(makespan(&[50.0], 2, 2, 60.0), 110.0);
        // Nothing left but the running ones: the longest of them.
        assert_eq!(makespan(&[10.0, 30.0], 2, 0, 60.0), 30.0);
        assert_eq!(makespan(&[], 0, 2, 5.0), 10.0);
    }

    #[test]
    fn durations_read_like_a_clock() {
        assert_eq!(format_duration(42.4), "42s");
        assert_eq!(format_duration(90.0), "1m 30s");
        assert_eq!(format_duration(7300.0), "2h 01m");
    }
}
