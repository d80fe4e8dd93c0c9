//! `perch-deploy`: the host side of deployment.
//!
//! - `perch-deploy sim BLOB [--task T] [--seconds T] [--seed N] [--realtime]
//!   [--log FILE.csv] [--obs-out FILE] [--force]` runs the blob's actor in perch-deploy's control loop
//!   with MuJoCo as the plant (see `perch_deploy::sim`) and prints the time upright (not
//!   terminated), falls, faults, overruns and compute-time percentiles. A float blob runs
//!   through perch-core's float actor, an int8 blob (`perch export --quantize int8`)
//!   through its int8 actor; the first output line names the data type.
//! - `perch-deploy demo-blob OUT [--hidden H1,H2] [--seed N] [--noise X] [--force]` writes
//!   the hand-made stabilising demo actor (see `perch_deploy::demo`) as a blob.
//!
//! Contracts (the same as `perch eval`'s, through perch-tasks' `blob` helpers):
//! - the blob is read up to `perch_tasks::blob::max_blob_len()` bytes, never further;
//! - the task is the blob's own; `--task`, if given, must name the same one;
//! - an output path that is a folder, the blob itself, or the other output is refused in
//!   words before anything is written; no command replaces an existing file (it may be a
//!   trained policy or another run's log) unless `--force`;
//! - an environment step error (e.g. an unstable simulation) stops the run with a non-zero
//!   exit status and the error on stderr;
//! - an error is one line on stderr, `perch-deploy: error: ` and its chain of causes
//!   (never a backtrace), and the exit status 1.
//!
//! anyhow is used only here, at the edge; the library returns typed errors.

use anyhow::{Context, Result, bail};

/// `println!` that hands a failed write to standard output (a full disk, a closed pipe)
/// back as an error instead of panicking.
macro_rules! say {
    ($($arg:tt)*) => {
        std::io::Write::write_fmt(&mut std::io::stdout().lock(), format_args!("{}\n", format_args!($($arg)*)))
            .context("writing to standard output")
    };
}
use clap::{Parser, Subcommand};
use perch_deploy::ControlLoop;
use perch_deploy::sim::{self, MujocoPlant, Outputs, Pacing, RunConfig, WallClock};
use perch_tasks::Task;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(
    name = "perch-deploy",
    version,
    about = "Run exported perch policies on the host"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a blob's actor in the control loop against the MuJoCo simulator.
    Sim {
        /// The weight blob (a shipped shape, e.g. 4-64-64-1), float or int8.
        blob: PathBuf,
        /// The task to run the plant for; must be the blob's own [default: the blob's task].
        #[arg(long)]
        task: Option<String>,
        /// Simulated seconds to run.
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
        /// Seed of the first episode (episode k after k falls uses seed + k).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Pace ticks by the wall clock (one per control period: 40 ms for the pendulum, 50 ms
        /// for the double pendulum) instead of as fast as possible.
        #[arg(long)]
        realtime: bool,
        /// Write a CSV row per tick (t, observation, action, fault flags) to this file
        /// (not overwritten unless --force).
        #[arg(long)]
        log: Option<PathBuf>,
        /// Write the observations as read (raw little-endian f32) to this file (not
        /// overwritten unless --force).
        #[arg(long)]
        obs_out: Option<PathBuf>,
        /// Replace the --log and --obs-out files if they exist.
        #[arg(long)]
        force: bool,
    },
    /// Write the hand-made stabilising demo actor as a blob.
    DemoBlob {
        /// Output file (not overwritten unless --force).
        out: PathBuf,
        /// Hidden sizes, one of the shipped ones.
        #[arg(long, default_value = "64,64")]
        hidden: String,
        /// Seed of the extra units' weights.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Scale of the extra units' weights into the output.
        #[arg(long, default_value_t = 1e-3)]
        noise: f32,
        /// Replace OUT if it exists.
        #[arg(long)]
        force: bool,
    },
}

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}`: the message and its causes on one line; anyhow's `Debug` form (what
            // returning the error from `main` prints) adds a backtrace when
            // RUST_BACKTRACE is set, which is noise for a user's mistake.
            eprintln!("perch-deploy: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Sim {
            blob,
            task,
            seconds,
            seed,
            realtime,
            log,
            obs_out,
            force,
        } => sim_command(
            &blob,
            task.as_deref(),
            seconds,
            seed,
            realtime,
            OutputFiles {
                log,
                obs_out,
                force,
            },
        ),
        Command::DemoBlob {
            out,
            hidden,
            seed,
            noise,
            force,
        } => {
            if out.is_dir() {
                bail!(
                    "{}: is a folder; give a file name for the blob",
                    out.display()
                );
            }
            if out.exists() && !force {
                bail!(
                    "{}: already exists (it may be a trained policy); remove it, choose \
                     another name, or pass --force to replace it",
                    out.display()
                );
            }
            let (h1, h2) = hidden
                .split_once(',')
                .and_then(|(a, b)| Some((a.trim().parse().ok()?, b.trim().parse().ok()?)))
                .with_context(|| format!("--hidden {hidden:?}: expected H1,H2"))?;
            let bytes = perch_deploy::demo::pendulum_blob(h1, h2, noise, seed)?;
            std::fs::write(&out, &bytes).with_context(|| format!("writing {}", out.display()))?;
            say!(
                "wrote {} ({} bytes, 4-{h1}-{h2}-1)",
                out.display(),
                bytes.len()
            )?;
            Ok(())
        }
    }
}

/// The files `perch-deploy sim` writes, as given.
struct OutputFiles {
    log: Option<PathBuf>,
    obs_out: Option<PathBuf>,
    /// Replace existing files.
    force: bool,
}

/// Refuses output paths that name the blob (it would be overwritten) or each other, a
/// folder, or (without `force`) an existing file; the one check before `create_output`.
fn check_outputs(blob: &Path, outputs: &[(&str, &Path)], force: bool) -> Result<()> {
    // Paths that do not exist yet have no canonical form; those are compared as written.
    let id = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let blob_id = id(blob);
    for (i, (flag, path)) in outputs.iter().enumerate() {
        let path_id = id(path);
        if path_id == blob_id {
            bail!(
                "{flag} {}: is the blob being run; writing there would destroy it, give \
                 another file name",
                path.display()
            );
        }
        if let Some((other, _)) = outputs[..i].iter().find(|(_, o)| id(o) == path_id) {
            bail!(
                "{other} and {flag} name the same file {}; give each its own",
                path.display()
            );
        }
        if path.is_dir() {
            bail!("{flag} {}: is a folder; give a file name", path.display());
        }
        if !force && path.exists() {
            bail!(
                "{flag} {}: already exists (it may be another run's record or a policy); \
                 give another file name, or --force to replace it",
                path.display()
            );
        }
    }
    Ok(())
}

/// Creates an output file for `flag` (its path passed `check_outputs`).
fn create_output(flag: &str, path: &Path) -> Result<BufWriter<File>> {
    let file =
        File::create(path).with_context(|| format!("{flag}: creating {}", path.display()))?;
    Ok(BufWriter::new(file))
}

fn sim_command(
    blob: &Path,
    task: Option<&str>,
    seconds: f64,
    seed: u64,
    realtime: bool,
    files: OutputFiles,
) -> Result<()> {
    if !(seconds.is_finite() && seconds > 0.0) {
        bail!("--seconds {seconds}: must be a positive number");
    }
    let bytes = perch_tasks::blob::read_blob(blob)?;
    // Either data type: a float blob runs through the float actor, an int8 one through
    // the int8 actor; any other data type byte is perch-core's typed error.
    let header = perch_core::blob::decode_any_header(&bytes)
        .with_context(|| format!("decoding {}", blob.display()))?;
    let task = perch_tasks::blob::blob_task(&header, task)
        .with_context(|| format!("{}: choosing the task", blob.display()))?;
    perch_tasks::blob::check_shape(&header, task)
        .with_context(|| format!("{}: checking the actor's shape", blob.display()))?;
    let run = SimRun {
        blob,
        bytes: &bytes,
        header: &header,
        task,
        seconds,
        seed,
        realtime,
        files,
    };
    // Each task with its own guards, clamps and period (its definition in perch-tasks).
    perch_tasks::with_task_dims!(task, |OBS, ACT| simulate::<OBS, ACT>(run))
}

/// One `perch-deploy sim` run, its arguments checked and its blob read.
struct SimRun<'a> {
    blob: &'a Path,
    bytes: &'a [u8],
    header: &'a perch_core::blob::Header,
    task: Task,
    seconds: f64,
    seed: u64,
    realtime: bool,
    files: OutputFiles,
}

/// Runs the blob's actor for `run.task` in the task's loop configuration.
fn simulate<const OBS: usize, const ACT: usize>(run: SimRun<'_>) -> Result<()> {
    let SimRun {
        blob,
        bytes,
        header,
        task,
        seconds,
        seed,
        realtime,
        files,
    } = run;
    let OutputFiles {
        log,
        obs_out,
        force,
    } = files;
    let actor = perch_core::shipped::decode_boxed_any::<OBS, ACT>(bytes)
        .with_context(|| format!("decoding {}", blob.display()))?;
    let mut plant = MujocoPlant::<OBS, ACT>::new(task.name(), seed).map_err(anyhow::Error::msg)?;
    let period = plant.period_ns();
    let mut control = ControlLoop::new(actor, perch_deploy::loop_config(task, period)?)?;
    let ticks = (seconds * 1e9 / period as f64).round() as u64;
    let outputs: Vec<(&str, &Path)> =
        [("--log", log.as_deref()), ("--obs-out", obs_out.as_deref())]
            .into_iter()
            .filter_map(|(flag, p)| Some((flag, p?)))
            .collect();
    check_outputs(blob, &outputs, force)?;
    let mut log_file = log
        .as_deref()
        .map(|p| create_output("--log", p))
        .transpose()?;
    let mut obs_file = obs_out
        .as_deref()
        .map(|p| create_output("--obs-out", p))
        .transpose()?;
    let config = RunConfig {
        ticks,
        dt: period as f64 * 1e-9,
        pacing: if realtime {
            Pacing::Realtime
        } else {
            Pacing::Fast
        },
    };
    let outputs = Outputs {
        log: log_file.as_mut().map(|w| w as &mut dyn std::io::Write),
        observations: obs_file.as_mut().map(|w| w as &mut dyn std::io::Write),
    };
    let r = sim::run(
        &mut control,
        &mut plant,
        &mut WallClock::new(),
        config,
        outputs,
    )?;
    if let Some(mut w) = obs_file {
        std::io::Write::flush(&mut w)?;
    }
    let s = &r.stats;
    say!(
        "actor {} {} (task {}, seed {}, {} training steps), {} mode",
        header.shape,
        header.data_type,
        task,
        header.meta.seed,
        header.meta.training_steps,
        if realtime { "realtime" } else { "fast" }
    )?;
    say!(
        "simulated {:.2} s in {} ticks of {} ms: upright {:.2} s (longest {:.2} s), {} falls",
        r.sim_seconds,
        r.ticks,
        period / 1_000_000,
        r.balanced_seconds,
        r.longest_balanced_seconds,
        r.falls
    )?;
    say!(
        "faults {} (non-finite {}, out of range {}, read {}, bad action {}, write {}), \
         overruns {}, late {} (missed slots {})",
        s.faults,
        s.nonfinite,
        s.out_of_range,
        s.read_failures,
        s.bad_actions,
        s.write_failures,
        s.overruns,
        s.late,
        s.missed_slots
    )?;
    let us = |ns: u64| ns as f64 / 1000.0;
    say!(
        "compute per tick (read + actor + write, incl. MuJoCo step): p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        us(r.compute.p50),
        us(r.compute.p99),
        us(r.compute.max)
    )?;
    Ok(())
}
