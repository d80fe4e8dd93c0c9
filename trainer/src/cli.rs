//! The `perch` command line: argument definitions (clap derive) and the subcommands' code.
//!
//! One [`Command`] variant per subcommand; [`run`] dispatches. This is the binary edge, so
//! errors are `anyhow` here; the library below returns `perch_trainer::Error`.
//!
//! `perch eval` contract:
//! - the blob is read up to [`perch_tasks::blob::max_blob_len`] bytes (the largest
//!   shipped blob), never further;
//! - the task is the blob's own; `--task`, if given, must name the same task (a blob of
//!   another task is refused naming both);
//! - the output names the blob's task, shape and training steps, and the returns' mean,
//!   population standard deviation (`std`), min and max; `--json` prints the same fields.
//!
//! `perch export` contract:
//! - the input is a float blob (read up to [`perch_tasks::blob::max_blob_len`] bytes);
//!   `--quantize int8` writes an int8 blob to `--out` (atomically; an existing file is
//!   refused unless `--force`), calibrated on `--calibration-episodes` evaluation
//!   episodes of the float policy from `--calibration-seed` (`perch_trainer::quantize`);
//! - an int8 blob as input, a bad blob, or a calibration that leaves a layer's ranges all
//!   zero is an error naming its cause, and nothing is written.
//!
//! `perch eval` runs an int8 blob through perch-core's int8 actor and says so (`int8` in
//! the text and `data_type` in the JSON).
//!
//! `perch train --quantize int8` writes, after the run, `policy-int8.perch` (and
//! `best-int8.perch` if the run evaluates) into the run folder: the export of each float
//! blob with the same `--calibration-*` flags (`perch_trainer::quantize::quantize_run`);
//! a quantisation error is reported after the float blobs are safely written.
//!
//! `perch experiment paper|ablations|tasks`: `--out` is a folder (new or existing); an existing file there
//! is refused before anything is written.
//!
//! `perch rollout` contract:
//! - the start state is `reset(seed)` (`--seed N`) or exactly `--qpos A,B --qvel C,D`;
//! - actions come from `--actions FILE` (or `-` for stdin): one action per line, a bare
//!   number or a JSON array (`[0.5]`; required when a task has several actuators); every line
//!   is parsed and checked (count, finiteness; blank lines are errors; at least one line)
//!   before the first step, so bad input prints no steps. The input is read up to
//!   [`max_actions_len`] bytes (room for [`ACTION_FILE_EPISODES`] episodes of actions at
//!   [`ACTION_LINE_BYTES`] per entry), never further;
//! - without `--actions` the zero action is applied;
//! - the first stdout line is the start observation, what Gymnasium's `reset` returns:
//!   `{"t":null,"obs":[...]}` (no reward, no flags: no step has run). Then one JSON object
//!   per step, `{"t":0,"obs":[...],"reward":1.0,"terminated":false,"truncated":false}`, what
//!   `step` returns, where `t` counts steps from 0. So the `obs` column read top to bottom
//!   is o_0 (reset), o_1, ..., as Gymnasium gives them, and each step line carries the
//!   outcome of its action. Floats use the shortest representation that parses back to the
//!   same `f64`;
//! - actions outside the task's bounds are legal and clamped by MuJoCo (as in Gymnasium);
//!   the first such action applied prints one note on stderr per rollout;
//! - it stops after the step that terminates or truncates the episode, or when the actions
//!   run out (remaining actions after the episode ends are ignored); exit status 0.
//! - Any bad input, and any error of an environment step, is reported on stderr with a
//!   non-zero exit status (the lines of the steps before it stay printed).

use std::io::{self, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail, ensure};

/// `eprintln!` that drops a failed write to standard error (there is nowhere left to
/// say it) instead of panicking.
macro_rules! tell {
    ($($arg:tt)*) => {{
        let _ = std::io::Write::write_fmt(&mut std::io::stderr().lock(), format_args!("{}\n", format_args!($($arg)*)));
    }};
}

/// `println!` (and `say_raw!`: `print!`) that hands a failed write to standard output (a
/// full disk, a closed pipe) back as an error instead of panicking.
macro_rules! say {
    ($($arg:tt)*) => {
        std::io::Write::write_fmt(&mut std::io::stdout().lock(), format_args!("{}\n", format_args!($($arg)*)))
            .context("writing to standard output")
    };
}

/// `print!` that hands a failed write back as an error (see `say!`).
macro_rules! say_raw {
    ($($arg:tt)*) => {
        std::io::Write::write_fmt(&mut std::io::stdout().lock(), format_args!($($arg)*))
            .context("writing to standard output")
    };
}
use clap::{ArgGroup, Args, Parser, Subcommand};
use serde::Serialize;

/// The command line's definition: [`Cli`]'s, with negative numbers taken as values
/// ([`perch_trainer::config::negative_values`]).
pub fn command() -> clap::Command {
    perch_trainer::config::negative_values(<Cli as clap::CommandFactory>::command())
}

/// perch: DDPG with prioritized replay on MuJoCo tasks, deployable to microcontrollers.
#[derive(Debug, Parser)]
#[command(name = "perch", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train DDPG (or TD3) with prioritized (rank-based or proportional) or uniform
    /// replay until solved or a limit.
    Train(Box<TrainArgs>),
    /// Evaluate an exported blob through perch-core's deployed actor (float or int8, as
    /// the blob says), without noise (or with `--ou-sigma`).
    Eval(EvalArgs),
    /// Convert an exported float blob: `--quantize int8` writes an int8 blob, its
    /// activation ranges calibrated on evaluation episodes of the float policy.
    Export(ExportArgs),
    /// Replay actions through a task, printing the start observation, then one JSON object
    /// per step.
    ///
    /// The first stdout line is the start observation (Gymnasium's `reset`):
    /// `{"t":null,"obs":[...]}`. Then one line per step (Gymnasium's `step`):
    /// `{"t":0,"obs":[...],"reward":1.0,"terminated":false,"truncated":false}`. The rollout
    /// stops after the step that ends the episode, or when the actions run out. Actions:
    /// one per line, a number or a JSON array; all lines are checked before the first step
    /// (an empty file, blank, non-numeric or non-finite lines are errors). Actions outside
    /// the task's bounds are clamped by MuJoCo, noted once on stderr.
    Rollout(RolloutArgs),
    /// List the tasks perch can train and run, with their sizes, limits and defaults.
    Tasks,
    /// Run a grid of `perch train` runs (one folder each) as child processes.
    ///
    /// Rerunning skips finished runs (summary.json) and resumes interrupted ones
    /// (checkpoint.bin). Run folders are named {task}__{replay}__{label}__{config}__{seed},
    /// where config is a hash of the configuration.
    Experiment(ExperimentArgs),
    /// Write results.md with tables and figures (SVG and PNG) from the run folders under DIR.
    Report(ReportArgs),
    /// Draw any set of runs on one figure (SVG or PNG, by the file name).
    Plot(PlotArgs),
}

/// `perch train`'s defaults for `task`: its preset and learning rates (actor, critic).
fn task_rates(task: perch_tasks::Task) -> (String, f64, f64) {
    use clap::ValueEnum;
    let config = perch_trainer::config::TrainConfig {
        task: task.name().into(),
        ..perch_trainer::config::TrainConfig::default()
    }
    .resolved();
    // `resolved` fills all three; the preset is named as `--preset` names it.
    let preset = config.preset.and_then(|p| p.to_possible_value());
    let rate = |lr: Option<f64>| lr.unwrap_or(f64::NAN);
    (
        preset.map_or_else(String::new, |v| v.get_name().to_owned()),
        rate(config.actor_lr),
        rate(config.critic_lr),
    )
}

/// `perch tasks`: one line per registered task, in registry order, with the sizes, limits
/// and training defaults (`perch train --task T` without other flags).
fn tasks_table() -> String {
    let mut out = String::from(
        "task                      gymnasium                  obs  act  period  time-limit  \
         solved-at  max-steps  beta-steps  preset     actor-lr  critic-lr\n",
    );
    for task in perch_tasks::Task::ALL {
        let s = task.spec();
        let (preset, actor, critic) = task_rates(*task);
        out += &format!(
            "{:<25} {:<26} {:>3}  {:>3}  {:>3} ms  {:>10}  {:>9}  {:>9}  {:>10}  {:<9}  {:>8}  {:>9}\n",
            s.name,
            s.gymnasium_id,
            s.obs_dim,
            s.action_dim,
            s.control_period_us / 1000,
            s.time_limit,
            s.solve_threshold,
            s.default_max_steps,
            s.default_beta_steps,
            preset,
            format!("{actor:e}"),
            format!("{critic:e}"),
        );
    }
    out
}

/// Arguments of `perch experiment`.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Which grid.
    #[command(subcommand)]
    pub grid: Grid,
}

/// The grids `perch experiment` knows.
#[derive(Debug, Subcommand)]
pub enum Grid {
    /// Hou et al. (2017) for both replays: the main comparison (Fig. 2), replay size
    /// 10^4/10^5/10^6 (Figs. 3-4), minibatch 16/32/64 (Figs. 5-6) and tau 0.01/0.05/0.1
    /// (Figs. 7-8), every run 400,000 steps (not stopping at the solve, evaluated every
    /// 20,000), everything else at the `perch train` defaults.
    Paper(PaperArgs),
    /// PER's parts one at a time (docs/experiments.md): the main PER and uniform runs
    /// and PER with IS weights off, beta over 100,000 steps, alpha 0.4 and 1.0,
    /// insertion at |delta|, replay 10^6 sorted every 1,000 updates and by default, falls
    /// capped at the median priority; uniform drawing falls 14.4 times as often; critic
    /// L2 1e-2 with both replays; at the paper grid's budget.
    Ablations(AblationArgs),
    /// PER and uniform on the tasks beyond the pendulum, each with its own settings
    /// (docs/experiments.md): inverted-double-pendulum (5 seeds, 300,000 steps) and hopper
    /// (3 seeds, 1,000,000 steps), evaluated periodically, not stopping at the solve.
    Tasks(TasksArgs),
}

/// Arguments of `perch experiment tasks`.
#[derive(Debug, Args)]
pub struct TasksArgs {
    /// Only this task (repeatable) [default: every task of the grid].
    #[arg(long = "task", value_name = "TASK")]
    pub tasks: Vec<String>,
    /// Seeds 0..N per replay and task [default: the task's (5, 3); 2 with --quick].
    #[arg(long, value_name = "N")]
    pub seeds: Option<u64>,
    /// Runs at a time [default: the number of cores].
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Folder of the run folders (and of logs/).
    #[arg(long, value_name = "DIR", default_value = "runs/tasks")]
    pub out: PathBuf,
    /// Tiny networks (--hidden 16,16), 3,000 steps and short evaluations, for tests.
    #[arg(long)]
    pub quick: bool,
    /// Print one `perch train` command per run (all runs, in order) and exit.
    #[arg(long)]
    pub print_commands: bool,
    /// More `perch train` flags for every run, after `--`; not the grid's own (--replay,
    /// --seed, --out, and the task's flags docs/experiments.md lists).
    #[arg(last = true, value_name = "TRAIN_FLAGS")]
    pub train_flags: Vec<String>,
}

/// Arguments of `perch experiment paper`.
#[derive(Debug, Args)]
pub struct PaperArgs {
    /// Seeds 0..N of each configuration of the main comparison [default: 10; 2 with
    /// --quick].
    #[arg(long, value_name = "N")]
    pub seeds: Option<u64>,
    /// Seeds of each other configuration [default: 3, or --seeds if fewer].
    #[arg(long, value_name = "N")]
    pub sensitivity_seeds: Option<u64>,
    /// Seeds of a sensitivity point whose verdict (which replay tends to solve sooner)
    /// rests on one run (one of its first --sensitivity-seeds runs, gone otherwise,
    /// would change it), decided once those have finished: the grid then adds its next
    /// seeds of both replays, and --print-commands lists them only once it has
    /// [default: 5; none with --quick].
    #[arg(long, value_name = "N")]
    pub close_seeds: Option<u64>,
    /// Where and how the grid runs.
    #[command(flatten)]
    pub run: PaperRunArgs,
    /// More `perch train` flags for every run, after `--` (e.g. `-- --preset lillicrap`);
    /// not the grid's own (--replay, --buffer-size, --batch-size, --tau, --seed, --out,
    /// and the budget's --max-steps, --stop-at-solve, --eval-every, --eval-episodes).
    #[arg(last = true, value_name = "TRAIN_FLAGS")]
    pub train_flags: Vec<String>,
}

/// What `perch experiment paper` and `ablations` share: where the runs go and how they
/// run.
#[derive(Debug, Args)]
pub struct PaperRunArgs {
    /// Runs at a time [default: the number of cores].
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Folder of the run folders (and of logs/).
    #[arg(long, value_name = "DIR", default_value = "runs/paper")]
    pub out: PathBuf,
    /// Tiny networks (--hidden 16,16) and 5,400 steps per run, for tests.
    #[arg(long)]
    pub quick: bool,
    /// Print one `perch train` command per run (all runs, in order) and exit.
    #[arg(long)]
    pub print_commands: bool,
}

/// Arguments of `perch experiment ablations`.
#[derive(Debug, Args)]
pub struct AblationArgs {
    /// Seeds 0..N of each configuration [default: 5; 2 with --quick].
    #[arg(long, value_name = "N")]
    pub seeds: Option<u64>,
    /// Where and how the grid runs (the paper grid's folder by default, whose main runs
    /// and PER at replay 10^6 it shares).
    #[command(flatten)]
    pub run: PaperRunArgs,
    /// More `perch train` flags for every run, after `--`; not the paper grid's own nor
    /// a flag an ablation sets.
    #[arg(last = true, value_name = "TRAIN_FLAGS")]
    pub train_flags: Vec<String>,
}

/// Arguments of `perch report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Folder holding run folders (searched recursively).
    pub dir: PathBuf,
    /// The results page; figures go to figures/ beside it, and the MuJoCo tasks' runs to a
    /// second page, FILE's stem with `-tasks.md` [default: DIR/results.md, or ./results.md
    /// when DIR is itself a run folder].
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Arguments of `perch plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Run folders (a folder that is not a run stands for the runs under it).
    #[arg(required = true, value_name = "RUN_DIR")]
    pub runs: Vec<PathBuf>,
    /// The figure: .svg or .png.
    #[arg(long, value_name = "FILE", default_value = "plot.svg")]
    pub out: PathBuf,
    /// What the y axis shows.
    #[arg(long, value_enum, default_value_t = perch_trainer::lab::report::Metric::Avg100)]
    pub metric: perch_trainer::lab::report::Metric,
    /// What the x axis shows.
    #[arg(long, value_enum, default_value_t = perch_trainer::lab::report::XAxis::Episode)]
    pub x: perch_trainer::lab::report::XAxis,
    /// Figure title [default: "N runs"].
    #[arg(long)]
    pub title: Option<String>,
}

/// Arguments of `perch train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Continue the run in this folder from its checkpoint. The run keeps the
    /// configuration its checkpoint records: every other flag given with --resume is
    /// ignored (with a warning), and so is an edited config.json.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// The run's configuration.
    #[command(flatten)]
    pub config: perch_trainer::config::TrainConfig,
    /// At the end of the run, also write int8 blobs into the run folder, calibrated as
    /// `perch export --quantize int8` does: `policy-int8.perch` beside `policy.perch`,
    /// and `best-int8.perch` beside `best.perch` if the run evaluates (--eval-every > 0).
    /// Not part of the run's configuration (config.json).
    #[arg(long, value_enum)]
    pub quantize: Option<Quantize>,
    /// With --quantize: evaluation episodes of each float policy whose observations
    /// calibrate the ranges.
    #[arg(long, default_value_t = perch_trainer::quantize::CALIBRATION_EPISODES, requires = "quantize")]
    pub calibration_episodes: u64,
    /// With --quantize: seed of the calibration episodes' resets.
    #[arg(long, default_value_t = perch_trainer::quantize::CALIBRATION_SEED, requires = "quantize")]
    pub calibration_seed: u64,
}

/// Arguments of `perch eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The weight blob (`policy.perch`, `best.perch`).
    pub blob: PathBuf,
    /// Task to evaluate on; must be the blob's own [default: the blob's task].
    #[arg(long)]
    pub task: Option<String>,
    /// Episodes to run.
    #[arg(long, default_value_t = 100)]
    pub episodes: u64,
    /// Seed of the episodes' reset noise (and of the action noise, with --ou-sigma).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Act under Ornstein–Uhlenbeck noise of this volatility (action units), added to
    /// each action and clamped to the task's bounds, as `perch train`'s episodes act:
    /// how well the controller holds under actuator noise [default: no noise].
    #[arg(long, value_name = "SIGMA")]
    pub ou_sigma: Option<f64>,
    /// The noise's mean-reversion rate θ (with --ou-sigma; `perch train`'s default).
    #[arg(long, default_value_t = 0.15, requires = "ou_sigma")]
    pub ou_theta: f64,
    /// The noise's time step per environment step (with --ou-sigma; `perch train`'s
    /// default).
    #[arg(long, default_value_t = 1.0, requires = "ou_sigma")]
    pub ou_dt: f64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// The data types `perch export --quantize` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Quantize {
    /// Symmetric int8 weights with per-row scales (docs/quantization.md).
    Int8,
}

/// Arguments of `perch export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The float weight blob (`policy.perch`, `best.perch`).
    pub blob: PathBuf,
    /// The data type to write.
    #[arg(long, value_enum)]
    pub quantize: Quantize,
    /// Where to write the converted blob.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Evaluation episodes of the float policy whose observations calibrate the ranges.
    #[arg(long, default_value_t = perch_trainer::quantize::CALIBRATION_EPISODES)]
    pub calibration_episodes: u64,
    /// Seed of the calibration episodes' resets (not `perch eval`'s default 0).
    #[arg(long, default_value_t = perch_trainer::quantize::CALIBRATION_SEED)]
    pub calibration_seed: u64,
    /// Replace `--out` if it exists.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `perch rollout`.
#[derive(Debug, Args)]
#[command(group(ArgGroup::new("start").required(true).args(["seed", "qpos"])))]
pub struct RolloutArgs {
    /// Task name, e.g. `inverted-pendulum`.
    #[arg(long)]
    pub task: String,

    /// Start from the task's noisy reset state drawn with this seed.
    #[arg(long, conflicts_with_all = ["qpos", "qvel"])]
    pub seed: Option<u64>,

    /// Start from these exact positions (comma-separated; needs --qvel).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        requires = "qvel"
    )]
    pub qpos: Option<Vec<f64>>,

    /// Start from these exact velocities (comma-separated; needs --qpos).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        requires = "qpos"
    )]
    pub qvel: Option<Vec<f64>>,

    /// File of actions, one per line (`-` reads stdin); at least one line, and at most
    /// 2000 episodes' worth at 40 bytes per action entry (80 MB for the pendulum).
    /// Default: the zero action until the episode ends.
    #[arg(long, value_name = "FILE|-")]
    pub actions: Option<PathBuf>,
}

/// Runs the parsed command line.
pub fn run(cli: Cli, matches: &clap::ArgMatches) -> anyhow::Result<()> {
    match cli.command {
        Command::Train(args) => {
            if let Some(Quantize::Int8) = args.quantize {
                // Before training: a bad value must not cost the run.
                perch_trainer::quantize::check_calibration(args.calibration_episodes)?;
            }
            let given = matches
                .subcommand_matches("train")
                .map_or(Vec::new(), given_flags);
            match &args.resume {
                Some(dir) => warn_resume_ignores(dir, &given)?,
                None => {
                    refuse_unused_replay_flags(&args.config, &given)?;
                    // Only for a configuration that is valid (else its error says more).
                    let resolved = args.config.clone().resolved();
                    if resolved.validate().is_ok() {
                        for why in resolved.unreachable() {
                            tell!("warning: {why}");
                        }
                    }
                }
            }
            perch_trainer::train::stop_on_signals()
                .map_err(|e| anyhow::anyhow!("cannot handle signals: {e}"))?;
            let sub = matches.subcommand_matches("train");
            let repeat = sub.map_or(Vec::new(), |m| repeated_flags(&args, m));
            let (dir, summary) =
                match perch_trainer::train::train(args.config, args.resume.as_deref()) {
                    Err(perch_trainer::Error::Interrupted { dir, .. }) => {
                        return Err(perch_trainer::Error::Interrupted { dir, flags: repeat }.into());
                    }
                    other => other?,
                };
            ensure!(summary.episodes > 0, "no episode ran in {}", dir.display());
            if let Some(Quantize::Int8) = args.quantize {
                // The run's own configuration (a resume keeps its checkpoint's).
                let config = perch_trainer::checkpoint::read_config(&dir)?;
                let written = perch_trainer::quantize::quantize_run(
                    &dir,
                    config.eval_every > 0,
                    args.calibration_episodes,
                    args.calibration_seed,
                )
                .with_context(|| format!("quantizing the blobs of {}", dir.display()))?;
                for (path, q) in &written {
                    say!(
                        "{}: int8 blob of {} bytes, ranges calibrated on {} observations of {} \
                         episodes of {} from seed {}",
                        path.display(),
                        q.blob.len(),
                        q.observations,
                        args.calibration_episodes,
                        q.task,
                        args.calibration_seed
                    )?;
                }
            }
            Ok(())
        }
        Command::Eval(args) => eval(&args),
        Command::Export(args) => export(&args),
        Command::Tasks => {
            say_raw!("{}", tasks_table())?;
            Ok(())
        }
        Command::Experiment(ExperimentArgs {
            grid: Grid::Paper(args),
        }) => experiment_paper(&args),
        Command::Experiment(ExperimentArgs {
            grid: Grid::Tasks(args),
        }) => experiment_tasks(&args),
        Command::Experiment(ExperimentArgs {
            grid: Grid::Ablations(args),
        }) => experiment_ablations(&args),
        Command::Report(args) => {
            // A page inside a run folder is refused, so one run's default is here, where
            // it must not replace a page of other runs.
            let out = match args.out {
                Some(out) => out,
                None if args.dir.join("config.json").is_file() => {
                    let here = PathBuf::from("results.md");
                    ensure!(
                        !here.exists(),
                        "./results.md exists (the default page for one run folder is \
                         ./results.md); give --out to say where the page goes"
                    );
                    here
                }
                None => args.dir.join("results.md"),
            };
            let written = perch_trainer::lab::report::report(&args.dir, &out)?;
            for warning in &written.warnings {
                tell!("warning: {warning}");
            }
            if matches!(perch_trainer::lab::plot::font(), Ok(None)) {
                tell!("warning: {}", perch_trainer::lab::plot::NO_FONT);
            }
            // The counts are of both pages together when there are two.
            let pages = match written
                .task_page
                .as_ref()
                .filter(|p| **p != written.results)
            {
                Some(tasks) => format!(
                    "{} (the pendulum) and {} (the other tasks)",
                    written.results.display(),
                    tasks.display()
                ),
                None => written.results.display().to_string(),
            };
            say!(
                "{pages}: {} configurations from {} finished runs ({} unfinished, {} skipped), {} figures",
                written.configurations,
                written.finished,
                written.unfinished,
                written.skipped,
                written.figures.len()
            )?;
            Ok(())
        }
        Command::Plot(args) => {
            let plotted = perch_trainer::lab::report::plot_runs(
                &args.runs,
                &args.out,
                args.metric,
                args.x,
                args.title.as_deref(),
            )?;
            for warning in &plotted.warnings {
                tell!("warning: {warning}");
            }
            say!(
                "{}: {} run{}, {} skipped",
                args.out.display(),
                plotted.runs,
                if plotted.runs == 1 { "" } else { "s" },
                plotted.skipped
            )?;
            if matches!(perch_trainer::lab::plot::font(), Ok(None)) {
                tell!("warning: {}", perch_trainer::lab::plot::NO_FONT);
            }
            Ok(())
        }
        Command::Rollout(args) => {
            let stdout = io::stdout().lock();
            match rollout(&args, &mut io::BufWriter::new(stdout)) {
                // `perch rollout | head` closes the pipe early: that is not a failure.
                Err(e) if is_broken_pipe(&e) => Ok(()),
                other => other,
            }
        }
    }
}

/// Whether the argument `id` was given on the command line (not a default or the
/// environment).
fn given_on_command_line(matches: &clap::ArgMatches, id: &str) -> bool {
    matches.value_source(id) == Some(clap::parser::ValueSource::CommandLine)
}

/// The flags of a `perch train` command line that act beside the run's configuration
/// (`--threads`, `--quantize` and its calibration flags), as given, for the command that
/// continues an interrupted run.
fn repeated_flags(args: &TrainArgs, matches: &clap::ArgMatches) -> Vec<String> {
    let given = |id: &str| given_on_command_line(matches, id);
    let mut flags = Vec::new();
    if given("threads") {
        flags.push(format!("--threads {}", args.config.threads));
    }
    if let Some(Quantize::Int8) = args.quantize {
        flags.push("--quantize int8".to_string());
        if given("calibration_episodes") {
            flags.push(format!(
                "--calibration-episodes {}",
                args.calibration_episodes
            ));
        }
        if given("calibration_seed") {
            flags.push(format!("--calibration-seed {}", args.calibration_seed));
        }
    }
    flags
}

/// The flags given on the command line (not defaults), as `--name`, but `--resume` and
/// `--threads`.
fn given_flags(matches: &clap::ArgMatches) -> Vec<String> {
    matches
        .ids()
        // --threads is not part of the configuration: a resume uses the one given (and
        // giving it marks the flattened group `TrainConfig` as given too).
        // Nor are --quantize and its calibration flags, which act after the run.
        .filter(|id| {
            !matches!(
                id.as_str(),
                "resume"
                    | "threads"
                    | "TrainConfig"
                    | "quantize"
                    | "calibration_episodes"
                    | "calibration_seed"
            )
        })
        .filter(|id| given_on_command_line(matches, id.as_str()))
        .map(|id| format!("--{}", id.as_str().replace('_', "-")))
        .collect()
}

/// Refuses, before any work, a flag of [`perch_trainer::config::PRIORITIZED_ONLY`] given with `--replay
/// uniform`: the run would ignore it, and whoever gave it meant a prioritized run.
fn refuse_unused_replay_flags(
    config: &perch_trainer::config::TrainConfig,
    given: &[String],
) -> Result<(), perch_trainer::Error> {
    if config.replay != perch_core::replay::ReplayKind::Uniform {
        return Ok(());
    }
    match perch_trainer::config::PRIORITIZED_ONLY
        .iter()
        .find(|f| given.iter().any(|g| g == *f))
    {
        Some(flag) => Err(perch_trainer::Error::InvalidConfig {
            flag,
            why: "sets prioritized replay, which --replay uniform does not use; give \
                  --replay rank or proportional, or drop the flag"
                .into(),
        }),
        None => Ok(()),
    }
}

/// Warns, before a resume, about every setting it will not use: the flags given with
/// `--resume` and the keys of an edited `config.json` that differ from the checkpoint's
/// configuration (which wins).
fn warn_resume_ignores(dir: &std::path::Path, given: &[String]) -> anyhow::Result<()> {
    let kept = perch_trainer::checkpoint::read_config(dir)?;
    for flag in given {
        tell!(
            "warning: {flag} ignored: a resumed run keeps the configuration its checkpoint records"
        );
    }
    let path = dir.join("config.json");
    let Ok(text) = std::fs::read_to_string(&path) else {
        tell!(
            "warning: {} cannot be read; it is written again from the checkpoint",
            path.display()
        );
        return Ok(());
    };
    let (Ok(serde_json::Value::Object(file)), Ok(serde_json::Value::Object(ck))) = (
        serde_json::from_str::<serde_json::Value>(&text),
        serde_json::to_value(&kept),
    ) else {
        tell!(
            "warning: {} is not a JSON object; the checkpoint's configuration is used and \
             the file is written again from it",
            path.display()
        );
        return Ok(());
    };
    for (key, value) in &ck {
        if file.get(key) != Some(value) {
            tell!(
                "warning: {} sets `{key}` to {}, the checkpoint {value}: the checkpoint's is used \
                 and the file is written again from it",
                path.display(),
                file.get(key)
                    .map_or("nothing".to_owned(), |v| v.to_string())
            );
        }
    }
    Ok(())
}

/// `perch eval`: the blob's statistics on its task (module doc).
fn eval(args: &EvalArgs) -> anyhow::Result<()> {
    ensure!(args.episodes > 0, "--episodes must be at least 1");
    let noise = args.ou_sigma.map(|sigma| perch_trainer::eval::Noise {
        theta: args.ou_theta,
        sigma,
        dt: args.ou_dt,
    });
    if let Some(noise) = &noise {
        // Before the blob is read: a bad flag is the command line's fault, not the blob's.
        noise.validate()?;
    }
    let bytes = perch_tasks::blob::read_blob(&args.blob)?;
    let report = perch_trainer::eval::evaluate_with(
        &bytes,
        args.task.as_deref(),
        args.episodes,
        args.seed,
        noise,
        |_| {},
    )
    .with_context(|| format!("evaluating {}", args.blob.display()))?;
    if args.json {
        say!("{}", serde_json::to_string(&report)?)?;
    } else {
        let noise = report.noise.map_or(String::new(), |n| {
            format!(
                ", under OU noise σ {} (θ {}, dt {})",
                n.sigma, n.theta, n.dt
            )
        });
        say!(
            "{} {} (task {}, {} training steps), {} episode{}{noise}: return {:.1} (std {:.1}, \
             min {:.1}, max {:.1}), mean length {:.1}",
            report.shape,
            report.data_type,
            report.task,
            report.training_steps,
            report.episodes,
            if report.episodes == 1 { "" } else { "s" },
            report.mean_return,
            report.std_return,
            report.min_return,
            report.max_return,
            report.mean_length
        )?;
    }
    Ok(())
}

/// `perch export`: a converted blob (module doc).
fn export(args: &ExportArgs) -> anyhow::Result<()> {
    ensure!(
        !args.out.is_dir(),
        "--out {}: is a folder; give the blob file to write",
        args.out.display()
    );
    // The blob read is never the one written, even with --force: replacing it would lose
    // the float weights the int8 ones come from.
    let same = |a: &Path, b: &Path| matches!((a.canonicalize(), b.canonicalize()), (Ok(a), Ok(b)) if a == b);
    ensure!(
        !same(&args.out, &args.blob),
        "--out {}: is the blob being converted; writing there would replace it",
        args.out.display()
    );
    ensure!(
        args.force || !args.out.exists(),
        "--out {}: exists (give --force to replace it)",
        args.out.display()
    );
    let bytes = perch_tasks::blob::read_blob(&args.blob)?;
    let Quantize::Int8 = args.quantize;
    ensure!(
        !matches!(
            perch_core::blob::decode_any_header(&bytes),
            Ok(h) if h.data_type == perch_core::blob::DataType::Int8
        ),
        "{} is already an int8 blob; export converts float blobs",
        args.blob.display()
    );
    let q = perch_trainer::quantize::quantize_int8(
        &bytes,
        args.calibration_episodes,
        args.calibration_seed,
    )
    .with_context(|| format!("quantizing {}", args.blob.display()))?;
    perch_trainer::atomic_write(&args.out, &q.blob)
        .with_context(|| format!("writing {}", args.out.display()))?;
    say!(
        "{}: int8 blob of {} bytes (from {} f32 bytes), ranges calibrated on {} observations \
         of {} episodes of {} from seed {}",
        args.out.display(),
        q.blob.len(),
        bytes.len(),
        q.observations,
        args.calibration_episodes,
        q.task,
        args.calibration_seed
    )?;
    Ok(())
}

/// `--out` of `perch experiment`: a folder, new or existing, never a file.
fn check_grid_out(out: &std::path::Path) -> anyhow::Result<()> {
    ensure!(
        !out.exists() || out.is_dir(),
        "--out {}: is a file, not a folder; the experiment writes its run folders under \
         --out, give a folder (new or existing)",
        out.display()
    );
    Ok(())
}

/// `perch experiment paper`: print the commands, or run the grid.
fn experiment_paper(args: &PaperArgs) -> anyhow::Result<()> {
    use perch_trainer::lab::experiment;
    // `--sensitivity-seeds 0` is a grid of the main comparison alone.
    check_counts(&[("--seeds", args.seeds)], args.run.jobs)?;
    check_grid_out(&args.run.out)?;
    let (main, sensitivity) = perch_trainer::lab::paper::SEEDS;
    let seeds = args.seeds.unwrap_or(if args.run.quick { 2 } else { main });
    let opts = experiment::PaperOptions {
        seeds,
        sensitivity_seeds: args.sensitivity_seeds.unwrap_or(sensitivity.min(seeds)),
        close_seeds: args.close_seeds.unwrap_or(if args.run.quick {
            0
        } else {
            perch_trainer::lab::paper::CLOSE_SEEDS
        }),
        quick: args.run.quick,
        train_flags: args.train_flags.clone(),
        out: args.run.out.clone(),
    };
    let mut plan = experiment::paper(&opts)?;
    // The close points' further seeds are planned from finished runs, so once a pass
    // has run, the grid is planned again; it grows at most once per point.
    loop {
        run_grid(&plan, args.run.print_commands, args.run.jobs)?;
        if args.run.print_commands {
            return Ok(());
        }
        let next = experiment::paper(&opts)?;
        if next.runs.len() == plan.runs.len() {
            return Ok(());
        }
        plan = next;
    }
}

/// `perch experiment ablations`: print the commands, or run the grid.
fn experiment_ablations(args: &AblationArgs) -> anyhow::Result<()> {
    use perch_trainer::lab::{ablations, experiment};
    check_counts(&[("--seeds", args.seeds)], args.run.jobs)?;
    check_grid_out(&args.run.out)?;
    let plan = experiment::ablations(&experiment::AblationOptions {
        seeds: args
            .seeds
            .unwrap_or(if args.run.quick { 2 } else { ablations::SEEDS }),
        quick: args.run.quick,
        train_flags: args.train_flags.clone(),
        out: args.run.out.clone(),
    })?;
    run_grid(&plan, args.run.print_commands, args.run.jobs)
}

/// `perch experiment tasks`: print the commands, or run the grid.
fn experiment_tasks(args: &TasksArgs) -> anyhow::Result<()> {
    use perch_trainer::lab::experiment;
    check_counts(&[("--seeds", args.seeds)], args.jobs)?;
    check_grid_out(&args.out)?;
    let plan = experiment::tasks_grid(&experiment::TasksOptions {
        tasks: args.tasks.clone(),
        seeds: args.seeds.or(args.quick.then_some(2)),
        quick: args.quick,
        train_flags: args.train_flags.clone(),
        out: args.out.clone(),
    })?;
    run_grid(&plan, args.print_commands, args.jobs)
}

/// Refuses a seed count or `--jobs` of 0 before anything else (a grid of no run would
/// otherwise print nothing and succeed, and `--jobs 0` fail only once runs start).
fn check_counts(seeds: &[(&str, Option<u64>)], jobs: Option<usize>) -> anyhow::Result<()> {
    for (flag, n) in seeds {
        ensure!(*n != Some(0), "{flag} must be at least 1");
    }
    ensure!(jobs != Some(0), "--jobs must be at least 1");
    Ok(())
}

/// Prints a grid's commands (`print_commands`), or trains its unfinished runs `jobs` at
/// a time (default: the number of cores).
fn run_grid(
    plan: &perch_trainer::lab::experiment::Plan,
    print_commands: bool,
    jobs: Option<usize>,
) -> anyhow::Result<()> {
    use perch_trainer::lab::experiment;
    let exe = std::env::current_exe().context("cannot find the perch binary itself")?;
    if print_commands {
        let mut out = io::stdout().lock();
        for command in plan.commands(&exe) {
            if let Err(e) = writeln!(out, "{command}") {
                if e.kind() == io::ErrorKind::BrokenPipe {
                    return Ok(());
                }
                return Err(e.into());
            }
        }
        return Ok(());
    }
    let jobs = jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, std::num::NonZero::get));
    ensure!(jobs > 0, "--jobs must be at least 1");
    experiment::stop_on_signals().map_err(|e| anyhow::anyhow!("cannot handle signals: {e}"))?;
    let outcome = experiment::execute(plan, &exe, jobs, &mut io::stdout())?;
    // Like the progress lines, the last line never fails the experiment (stdout may be
    // a closed pipe by now).
    let _ = writeln!(
        io::stdout(),
        "{} of {} runs finished ({} trained now){}; next: perch report {}",
        outcome.already_finished + outcome.trained,
        plan.runs.len(),
        outcome.trained,
        if outcome.busy > 0 {
            format!(", {} busy in another process", outcome.busy)
        } else {
            String::new()
        },
        plan.out.display()
    );
    Ok(())
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain()
        .filter_map(|cause| cause.downcast_ref::<io::Error>())
        .any(|io| io.kind() == io::ErrorKind::BrokenPipe)
}

/// The first line of `perch rollout` output: the start observation (`t` is null).
#[derive(Serialize)]
struct ResetRecord<'a> {
    t: Option<usize>,
    obs: &'a [f64],
}

/// A step line of `perch rollout` output.
#[derive(Serialize)]
struct StepRecord<'a> {
    t: usize,
    obs: &'a [f64],
    reward: f64,
    terminated: bool,
    truncated: bool,
}

/// Episodes of actions an action file has room for (module doc): a rollout uses at most
/// one, so this is only a bound against endless input, far above any real file.
pub const ACTION_FILE_EPISODES: u64 = 2000;

/// Bytes allowed per action entry in an action file: a shortest-representation `f64` is at
/// most 24 characters (`-2.2250738585072014e-308`), plus a separator, brackets, spaces.
pub const ACTION_LINE_BYTES: u64 = 40;

/// The bound on an action file: [`ACTION_FILE_EPISODES`] episodes of `time_limit` steps
/// of `action_dim` entries of [`ACTION_LINE_BYTES`] each (80 MB for the pendulum).
pub fn max_actions_len(time_limit: u64, action_dim: usize) -> u64 {
    ACTION_FILE_EPISODES
        .saturating_mul(time_limit)
        .saturating_mul(ACTION_LINE_BYTES)
        .saturating_mul(u64::try_from(action_dim.max(1)).unwrap_or(u64::MAX))
}

/// `[l, h]` per action entry, `×`-joined (just `[l, h]` for one entry or equal bounds).
fn bounds_text(bounds: &perch_tasks::ActionBounds) -> String {
    let pairs: Vec<(f64, f64)> = bounds
        .low
        .iter()
        .copied()
        .zip(bounds.high.iter().copied())
        .collect();
    match pairs.split_first() {
        Some((first, rest)) if rest.iter().all(|p| p == first) => {
            format!("[{}, {}]", first.0, first.1)
        }
        _ => pairs
            .iter()
            .map(|(l, h)| format!("[{l}, {h}]"))
            .collect::<Vec<_>>()
            .join(" × "),
    }
}

/// Whether some entry of `action` lies outside `bounds`.
fn out_of_bounds(action: &[f64], bounds: &perch_tasks::ActionBounds) -> bool {
    action
        .iter()
        .zip(bounds.low.iter().zip(&bounds.high))
        .any(|(a, (l, h))| a < l || a > h)
}

/// `perch rollout`: writes the start observation, then one JSON line per step, to `out`.
fn rollout(args: &RolloutArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let task = perch_tasks::Task::from_name(&args.task)?;
    let mut env = task.make(args.seed.unwrap_or(0))?;
    let start = match (&args.qpos, &args.qvel) {
        (Some(qpos), Some(qvel)) => {
            env.reset(Some(0));
            env.set_state(qpos, qvel).context("invalid --qpos/--qvel")?;
            env.observation()
        }
        _ => env.reset(args.seed),
    };

    let actions = match &args.actions {
        None => None,
        Some(path) => {
            let source = if path.as_os_str() == "-" {
                perch_tasks::blob::STDIN_NAME.to_owned()
            } else {
                path.display().to_string()
            };
            let limit = max_actions_len(task.time_limit(), env.action_dim());
            let bytes = perch_tasks::blob::read_input(path, limit, "perch rollout action file")
                .context("cannot read actions file")?;
            let text = String::from_utf8(bytes)
                .map_err(|e| anyhow::anyhow!("{source}: not UTF-8 text ({e})"))?;
            Some(parse_actions(&text, env.action_dim()).with_context(|| format!("in {source}"))?)
        }
    };

    serde_json::to_writer(
        &mut *out,
        &ResetRecord {
            t: None,
            obs: &start,
        },
    )?;
    out.write_all(b"\n")?;

    let bounds = env.action_bounds();
    let mut noted_clamp = false;
    let zero = vec![0.0; env.action_dim()];
    let mut t = 0;
    loop {
        let action = match &actions {
            None => &zero,
            Some(actions) => match actions.get(t) {
                Some(action) => action,
                None => break,
            },
        };
        if !noted_clamp && out_of_bounds(action, &bounds) {
            noted_clamp = true;
            tell!(
                "perch: note: action entries outside {} were clamped by the simulator",
                bounds_text(&bounds)
            );
        }
        // The simulator's error counts steps from 1 itself; say which action line it was.
        let step = env.step(action).with_context(|| match &args.actions {
            Some(path) if path.as_os_str() == "-" => format!("action {} of stdin", t + 1),
            Some(path) => format!("action {} of {}", t + 1, path.display()),
            None => "the zero action".to_string(),
        })?;
        let record = StepRecord {
            t,
            obs: &step.obs,
            reward: step.reward,
            terminated: step.terminated,
            truncated: step.truncated,
        };
        serde_json::to_writer(&mut *out, &record)?;
        out.write_all(b"\n")?;
        t += 1;
        if step.done() {
            break;
        }
    }
    out.flush()?;
    Ok(())
}

/// Parses one action per line: a bare number (single-actuator tasks) or a JSON array of
/// `action_dim` numbers. Every entry must be finite; blank lines are rejected, and so is
/// a text of no line at all.
fn parse_actions(text: &str, action_dim: usize) -> anyhow::Result<Vec<Vec<f64>>> {
    ensure!(
        !text.is_empty(),
        "no actions (the file is empty); give one action per line, or leave --actions out \
         for the zero action"
    );
    text.lines()
        .enumerate()
        .map(|(i, line)| {
            let line_no = i + 1;
            parse_action(line.trim(), action_dim).with_context(|| format!("line {line_no}"))
        })
        .collect()
}

fn parse_action(line: &str, action_dim: usize) -> anyhow::Result<Vec<f64>> {
    ensure!(!line.is_empty(), "blank line; expected one action per line");
    let action: Vec<f64> = if line.starts_with('[') {
        serde_json::from_str(line)
            .with_context(|| format!("`{line}` is not a JSON array of numbers"))?
    } else {
        ensure!(
            action_dim == 1,
            "`{line}`: this task has {action_dim} actuators; write the action as a JSON array"
        );
        let value = line
            .parse::<f64>()
            .with_context(|| format!("`{line}` is not a number"))?;
        vec![value]
    };
    if action.len() != action_dim {
        bail!(
            "`{line}` has {} entries; the task takes {action_dim}",
            action.len()
        );
    }
    if let Some(bad) = action.iter().find(|a| !a.is_finite()) {
        bail!("`{line}`: action entry {bad} is not finite");
    }
    Ok(action)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bare_numbers_and_arrays_parse() {
        let parsed = parse_actions("0.5\n-3\n[1e-3]\n  2.5  \n", 1).unwrap();
        assert_eq!(parsed, vec![vec![0.5], vec![-3.0], vec![1e-3], vec![2.5]]);
        let two = parse_actions("[1, -2.5]\n[0,0]\n", 2).unwrap();
        assert_eq!(two, vec![vec![1.0, -2.5], vec![0.0, 0.0]]);
    }

    #[test]
    fn shortest_repr_round_trips_exactly() {
        let x = 0.1_f64 + 0.2;
        let parsed = parse_actions(&format!("{x}\n[{x}]\n"), 1).unwrap();
        assert_eq!(parsed[0][0].to_bits(), x.to_bits());
        assert_eq!(parsed[1][0].to_bits(), x.to_bits());
    }

    #[test]
    fn the_action_file_bound_is_the_one_the_help_states() {
        // `--actions` help: 2000 episodes at 40 bytes per entry, 80 MB for the pendulum.
        let pendulum = perch_tasks::Task::InvertedPendulum;
        assert_eq!(max_actions_len(pendulum.time_limit(), 1), 80_000_000);
        assert_eq!(max_actions_len(1000, 3), 240_000_000);
        assert!(error_of("", 1).starts_with("no actions"));
    }

    fn error_of(text: &str, dim: usize) -> String {
        format!("{:#}", parse_actions(text, dim).unwrap_err())
    }

    #[test]
    fn bad_lines_name_the_line_and_the_problem() {
        assert_eq!(
            error_of("1\n\n2\n", 1),
            "line 2: blank line; expected one action per line"
        );
        assert!(error_of("1\nabc\n", 1).starts_with("line 2: `abc` is not a number"));
        assert_eq!(
            error_of("NaN\n", 1),
            "line 1: `NaN`: action entry NaN is not finite"
        );
        assert_eq!(error_of("[1, inf]\n", 2).split(':').next(), Some("line 1"));
        assert!(error_of("[1, 2]\n", 1).contains("has 2 entries; the task takes 1"));
        assert!(error_of("1\n", 2).contains("write the action as a JSON array"));
        assert!(error_of("[1,\n", 1).contains("not a JSON array"));
    }
}
