//! The trainer crate's one error type.
//!
//! Every fallible library function of `perch-trainer` returns [`Error`]. Variants are grouped
//! by the module that raises them; the tasks' and perch-core's errors are wrapped whole
//! ([`Error::Task`], [`Error::Core`]) and display as themselves. The enum is
//! `#[non_exhaustive]`: match with a wildcard arm.

use core::fmt;

/// Everything that can go wrong in `perch-trainer`.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// A task's error: an unknown task, a bad state or action, an unstable simulation, a
    /// blob file too large or a blob on the wrong task (perch-tasks' [`perch_tasks::Error`]).
    Task(perch_tasks::Error),
    // ---- training (config, train, export, eval) ----
    /// A `perch train` setting is out of its range; raised before any work starts.
    InvalidConfig {
        /// The flag at fault, e.g. `--tau`.
        flag: &'static str,
        /// What is wrong with its value.
        why: String,
    },
    /// A file of the run folder could not be read or written.
    Io {
        /// The file or folder.
        path: std::path::PathBuf,
        /// The operating system's message.
        message: String,
        /// Its kind: [`Error::is_environmental`] reads it.
        kind: std::io::ErrorKind,
    },
    /// A checkpoint could not be encoded, decoded or restored.
    Checkpoint {
        /// The checkpoint file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// Another trainer holds the run folder's lock.
    FolderBusy {
        /// The run folder.
        dir: std::path::PathBuf,
    },
    /// `PERCH_ISA` names an instruction set perch does not know, or one this CPU lacks;
    /// raised before any work starts.
    Isa {
        /// The value of `PERCH_ISA`.
        requested: String,
        /// What is wrong with it.
        why: String,
    },
    /// Training was interrupted (SIGINT, SIGTERM or SIGHUP) and stopped at an episode's
    /// end, with its logs, blobs and checkpoint written.
    Interrupted {
        /// The run folder, to resume.
        dir: std::path::PathBuf,
        /// Flags besides `--resume` that the continuing command repeats (they act
        /// beside the configuration, e.g. `--quantize int8`, `--threads 2`).
        flags: Vec<String>,
    },
    /// An update produced a non-finite loss or parameter; training stopped before
    /// writing anything, so the last checkpoint and blobs are intact.
    NonFinite {
        /// The update (from 1) that produced it.
        update: u64,
        /// Whether the run folder holds a checkpoint (false: the run stopped before its
        /// first, and the folder has nothing to resume from).
        checkpoint: bool,
    },
    /// perch-core rejected something (a blob, a replay operation, noise parameters).
    Core(perch_core::Error),
    // ---- experiments, reports and figures (experiment, report, plot) ----
    /// A run folder holds a run of another configuration than the experiment asks for
    /// (its name matched, its `config.json` did not); nothing was started there.
    ConfigMismatch {
        /// The run folder.
        dir: std::path::PathBuf,
        /// The first `config.json` key that differs.
        key: String,
    },
    /// Some runs of an experiment failed; the others ran to the end, unless a run stopped
    /// for its environment, after which no further run was started.
    RunsFailed {
        /// The failed runs' folders.
        dirs: Vec<std::path::PathBuf>,
        /// The folder of the runs' logs (`{run}.log`).
        logs: std::path::PathBuf,
        /// Runs not started because a run stopped for its environment (exit status
        /// [`EXIT_ENVIRONMENT`]: the disk full, say), which would stop them too.
        not_started: usize,
    },
    /// `perch experiment` got a signal: it started no further run, passed the signal on
    /// to the runs training, and waited until they had stopped (each saved at an episode's
    /// end, or at its last checkpoint after a second signal).
    GridInterrupted {
        /// The grid's folder.
        out: std::path::PathBuf,
        /// The runs that were training when the signal came.
        stopped: usize,
    },
    /// A file of a run folder could not be parsed.
    RunFile {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// A figure could not be drawn or written.
    Plot {
        /// The figure's file.
        path: std::path::PathBuf,
        /// What went wrong.
        why: String,
    },
    /// An output of `perch report` (the page, or its `figures/` folder) would lie at or
    /// below a run folder, where it could replace the run's files; nothing was written.
    OutputInRun {
        /// The output.
        out: std::path::PathBuf,
        /// The run folder it would be inside.
        run: std::path::PathBuf,
    },
    /// None of the runs `perch plot` was given could be drawn; nothing was written.
    NoUsableRuns {
        /// Each run folder, with why it was skipped.
        skipped: Vec<(std::path::PathBuf, String)>,
    },
    /// `perch report` found no run it could read under its folder (none at all, or only
    /// broken ones); nothing was written.
    NoRuns {
        /// The folder searched.
        dir: std::path::PathBuf,
        /// Each run folder found, with why it was skipped.
        skipped: Vec<(std::path::PathBuf, String)>,
    },
    /// An output file (`perch report --out`) names an existing folder; nothing was
    /// written.
    OutputIsFolder(std::path::PathBuf),
}

/// Writes `; dir (why)` for each skipped run folder (no `;` before the first).
fn write_skipped(
    f: &mut core::fmt::Formatter<'_>,
    skipped: &[(std::path::PathBuf, String)],
) -> core::fmt::Result {
    for (i, (dir, why)) in skipped.iter().enumerate() {
        let sep = if i == 0 { "" } else { ";" };
        write!(f, "{sep} {} ({why})", dir.display())?;
    }
    Ok(())
}

impl From<perch_tasks::Error> for Error {
    fn from(e: perch_tasks::Error) -> Self {
        Error::Task(e)
    }
}

impl From<perch_core::Error> for Error {
    fn from(e: perch_core::Error) -> Self {
        Error::Core(e)
    }
}

impl Error {
    /// `map_err` adapter: an I/O error on `path` as [`Error::Io`].
    pub(crate) fn io(path: &std::path::Path) -> impl Fn(std::io::Error) -> Error + '_ {
        move |e| Error::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
            kind: e.kind(),
        }
    }

    /// Whether this is a failure of the machine rather than of the run: an I/O error
    /// of a kind [`environmental`] names. `perch` exits with [`EXIT_ENVIRONMENT`] for it.
    pub fn is_environmental(&self) -> bool {
        matches!(self, Self::Io { kind, .. } if environmental(*kind))
    }
}

/// The exit status of `perch` when it stopped for its environment rather than for its
/// input (sysexits' `EX_TEMPFAIL`: the same command may succeed once the cause is gone).
/// `perch experiment` starts no further run after a run exits with it.
pub const EXIT_ENVIRONMENT: u8 = 75;

/// Whether an I/O error of this kind comes from the machine (a full disk, a quota, a
/// read-only file system, no memory): every run on the machine would meet it, and the
/// run that met it is saved up to its last checkpoint.
pub fn environmental(kind: std::io::ErrorKind) -> bool {
    use std::io::ErrorKind as K;
    matches!(
        kind,
        K::StorageFull | K::QuotaExceeded | K::ReadOnlyFilesystem | K::OutOfMemory
    )
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            // Transparent, as `Core` (see `source`).
            Self::Task(e) => write!(f, "{e}"),
            Self::InvalidConfig { flag, why } => write!(f, "{flag}: {why}"),
            Self::FolderBusy { dir } => write!(
                f,
                "{} is in use: another perch is training there",
                dir.display()
            ),
            Self::Interrupted { dir, flags } => {
                write!(
                    f,
                    "interrupted; the run is saved; continue it with `perch train --resume {}",
                    dir.display()
                )?;
                for flag in flags {
                    write!(f, " {flag}")?;
                }
                f.write_str("`")
            }
            Self::Isa { requested, why } => write!(f, "PERCH_ISA={requested}: {why}"),
            Self::Io { path, message, .. } => write!(f, "{}: {message}", path.display()),
            Self::Checkpoint { path, why } => {
                write!(f, "checkpoint {}: {why}", path.display())
            }
            Self::NonFinite {
                update,
                checkpoint: true,
            } => write!(
                f,
                "update {update} produced a non-finite loss or weight; stopped, keeping the last checkpoint and blobs"
            ),
            Self::NonFinite {
                update,
                checkpoint: false,
            } => write!(
                f,
                "update {update} produced a non-finite loss or weight; stopped before the run's first \
                 checkpoint, so its folder holds no checkpoint or blob to resume from: remove the \
                 folder (or give another --out) to train again"
            ),
            // Transparent (see `source`).
            Self::Core(e) => write!(f, "{e}"),
            Self::ConfigMismatch { dir, key } => write!(
                f,
                "{} holds a run whose config.json differs from the experiment's at `{key}`; \
                 move it away or use another --out",
                dir.display()
            ),
            Self::GridInterrupted { out, stopped } => write!(
                f,
                "interrupted; the {stopped} run(s) training were stopped and saved; run the same \
                 command again to continue the grid in {}",
                out.display()
            ),
            Self::RunsFailed {
                dirs,
                logs,
                not_started,
            } => {
                write!(f, "{} run(s) failed:", dirs.len())?;
                for d in dirs {
                    write!(f, " {}", d.display())?;
                }
                write!(f, " (logs in {})", logs.display())?;
                if *not_started > 0 {
                    write!(
                        f,
                        "; {not_started} run(s) not started, since a run stopped for its \
                         environment (a full disk, a quota, a read-only file system or no \
                         memory: its log says which); fix that and run the same command \
                         again, which resumes the stopped runs"
                    )?;
                }
                Ok(())
            }
            Self::RunFile { path, why } => write!(f, "{}: {why}", path.display()),
            Self::Plot { path, why } => write!(f, "figure {}: {why}", path.display()),
            Self::OutputInRun { out, run } => write!(
                f,
                "{} would be inside the run folder {}, where it could replace the run's \
                 files; nothing was written: choose an --out outside every run folder",
                out.display(),
                run.display()
            ),
            Self::NoUsableRuns { skipped } => {
                write!(f, "no run to draw:")?;
                write_skipped(f, skipped)
            }
            Self::NoRuns { dir, skipped } if skipped.is_empty() => write!(
                f,
                "no run folder under {}; nothing was written",
                dir.display()
            ),
            Self::NoRuns { dir, skipped } => {
                write!(
                    f,
                    "no run under {} could be read; nothing was written:",
                    dir.display()
                )?;
                write_skipped(f, skipped)
            }
            Self::OutputIsFolder(out) => write!(
                f,
                "{} is a folder; --out names the page's file (e.g. {}); nothing was written",
                out.display(),
                out.join("results.md").display()
            ),
        }
    }
}

impl core::error::Error for Error {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            // Transparent: `Core` displays perch-core's message as its own, so its source
            // is that error's source (none), not the error itself, which a chain printer
            // (`{:#}`) would print a second time.
            Self::Core(e) => core::error::Error::source(e),
            Self::Task(e) => core::error::Error::source(e),
            _ => None,
        }
    }
}
