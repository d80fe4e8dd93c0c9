//! perch-tasks' one error type (host builds).
//!
//! Invariant: an error returned by an environment method leaves the environment unchanged
//! (inputs are validated before anything is written into MuJoCo's state), except
//! [`Error::Unstable`], which ends the episode.

use core::fmt;
use std::path::PathBuf;

/// Everything that can go wrong in `perch-tasks`.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// A task name that the registry does not know.
    UnknownTask {
        /// The name that was asked for.
        name: String,
        /// The names the registry does know, in registry order.
        known: &'static [&'static str],
    },
    /// MuJoCo refused to compile a task's embedded model (a bug in the asset or a MuJoCo
    /// version mismatch; never caused by user input).
    ModelLoad {
        /// The task whose model failed.
        task: &'static str,
        /// MuJoCo's message.
        message: String,
    },
    /// A state vector passed to `set_state` has the wrong number of entries.
    WrongStateLength {
        /// Which vector: `"qpos"` or `"qvel"`.
        part: &'static str,
        /// The model's dimension (`nq` or `nv`).
        expected: usize,
        /// The length that was given.
        found: usize,
    },
    /// A state entry passed to `set_state` is NaN or infinite.
    NonFiniteState {
        /// Which vector: `"qpos"` or `"qvel"`.
        part: &'static str,
        /// Index of the first offending entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// An action has the wrong number of entries for the task's actuators.
    WrongActionLength {
        /// The task's action dimension.
        expected: usize,
        /// The length that was given.
        found: usize,
    },
    /// An action entry is NaN or infinite. Rejected before it reaches MuJoCo, so the
    /// simulation is never poisoned.
    NonFiniteAction {
        /// Index of the first offending entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// MuJoCo's warning counters show that a step made the simulation unstable (a
    /// non-finite or huge position, velocity or acceleration). MuJoCo then resets its
    /// state by itself, so the step's observation would be a silent restart: the episode
    /// ends here instead.
    Unstable {
        /// MuJoCo's warning, e.g. `"bad qacc"`.
        warning: &'static str,
        /// The degree of freedom MuJoCo names.
        dof: i32,
        /// The environment step (from 1 since the reset) that became unstable.
        step: usize,
    },
    /// A file could not be read, or is larger than what it can be.
    Io {
        /// The file (or `stdin`).
        path: PathBuf,
        /// The operating system's message, or what is wrong.
        message: String,
    },
    /// The task to run a blob on could not be chosen, or does not fit the blob's actor
    /// (the message names both); shown as a `--task` error.
    BlobTask {
        /// What is wrong.
        why: String,
    },
}

impl Error {
    /// `map_err` adapter: an I/O error on `path` as [`Error::Io`].
    pub(crate) fn io(path: &std::path::Path) -> impl Fn(std::io::Error) -> Error + '_ {
        move |e| Error::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::UnknownTask { name, known } => {
                write!(
                    f,
                    "unknown task `{name}`; known tasks: {}",
                    known.join(", ")
                )
            }
            Self::ModelLoad { task, message } => {
                write!(
                    f,
                    "MuJoCo could not compile the model of task `{task}`: {message}"
                )
            }
            Self::WrongStateLength {
                part,
                expected,
                found,
            } => write!(f, "{part} must have {expected} entries, got {found}"),
            Self::NonFiniteState { part, index, value } => {
                write!(
                    f,
                    "{part}[{index}] is {value}; state entries must be finite"
                )
            }
            Self::WrongActionLength { expected, found } => {
                write!(f, "the action must have {expected} entries, got {found}")
            }
            Self::NonFiniteAction { index, value } => {
                write!(f, "action[{index}] is {value}; actions must be finite")
            }
            Self::Unstable { warning, dof, step } => write!(
                f,
                "the simulation became unstable at step {step} (MuJoCo: {warning} at DOF {dof}) \
                 and MuJoCo reset it; the episode ends there"
            ),
            Self::Io { path, message } => write!(f, "{}: {message}", path.display()),
            Self::BlobTask { why } => write!(f, "--task: {why}"),
        }
    }
}

impl core::error::Error for Error {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_task_lists_the_known_ones() {
        let e = Error::UnknownTask {
            name: "walker2d".into(),
            known: &["a", "b"],
        };
        assert_eq!(e.to_string(), "unknown task `walker2d`; known tasks: a, b");
    }

    #[test]
    fn messages_name_the_offending_part() {
        let e = Error::WrongStateLength {
            part: "qvel",
            expected: 2,
            found: 3,
        };
        assert_eq!(e.to_string(), "qvel must have 2 entries, got 3");
        let e = Error::NonFiniteAction {
            index: 0,
            value: f64::NAN,
        };
        assert_eq!(e.to_string(), "action[0] is NaN; actions must be finite");
    }
}
