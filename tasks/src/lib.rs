//! perch's control tasks: the [`Task`] registry, one [`TaskSpec`] per task, and with the
//! `mujoco` feature each task's MuJoCo environment behind the [`Env`] trait.
//!
//! A task is one definition (its module's `SPEC`): sizes, limits, the solve threshold,
//! training defaults and the bounds a deployed control loop guards. Everything else in
//! perch reads tasks from here: the trainer (training, evaluation, checkpoints, reports),
//! the deploy simulator and the firmware. [`with_task_dims!`] is the one dispatch from a
//! [`Task`] to code monomorphised over the task's fixed sizes.
//!
//! Layers, each a superset of the one before:
//! - no features: `#![no_std]`, no allocation; the definitions only (what firmware needs);
//! - `std`: [`Error`], [`Task::from_name`], and [`blob`]'s bounded blob-file reads and
//!   task/shape checks (what any host tool running a blob needs);
//! - `mujoco`: the environments ([`env`], [`InvertedPendulum`],
//!   [`InvertedDoublePendulum`], [`Hopper`]), each identical to its Gymnasium environment.
//!
//! Adding a task is described in `docs/tasks.md`: its model file, its module with its
//! `SPEC`, and its line in the registry below (variant, [`Task::ALL`], [`Task::spec`],
//! [`Task::make`] and [`with_task_dims!`]).

#![cfg_attr(not(feature = "std"), no_std)]

#[cfg(feature = "std")]
pub mod blob;
#[cfg(feature = "mujoco")]
pub mod env;
#[cfg(feature = "std")]
mod error;
pub mod hopper;
pub mod inverted_double_pendulum;
pub mod inverted_pendulum;
mod spec;

#[cfg(feature = "mujoco")]
pub use env::{ActionBounds, Env, Step};
#[cfg(feature = "std")]
pub use error::Error;
#[cfg(feature = "mujoco")]
pub use hopper::Hopper;
#[cfg(feature = "mujoco")]
pub use inverted_double_pendulum::InvertedDoublePendulum;
#[cfg(feature = "mujoco")]
pub use inverted_pendulum::InvertedPendulum;
pub use spec::{Guard, TaskSpec};

/// The registry of tasks perch knows. Adding a task: its module (model file, `SPEC` and
/// environment), a variant here with its line in [`Task::ALL`], [`Task::spec`] and
/// [`Task::make`], and its arm in [`with_task_dims!`].
///
/// Not `#[non_exhaustive]`: [`with_task_dims!`] matches every variant, in other crates too.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Task {
    /// Cart-pole balancing, Gymnasium's `InvertedPendulum-v5` (see [`inverted_pendulum`]).
    InvertedPendulum,
    /// A double pendulum on a cart, Gymnasium's `InvertedDoublePendulum-v5` (see
    /// [`inverted_double_pendulum`]).
    InvertedDoublePendulum,
    /// A one-legged planar hopper, Gymnasium's `Hopper-v5` (see [`hopper`]).
    Hopper,
}

/// Runs `$body` with `$obs` and `$act` bound as `const`s to `$task`'s observation and
/// action dimensions: the one dispatch from a [`Task`] to code monomorphised over a
/// task's fixed sizes (the replay, perch-core's actor, checkpoints, the control loop).
#[macro_export]
macro_rules! with_task_dims {
    ($task:expr, |$obs:ident, $act:ident| $body:expr) => {
        match $task {
            $crate::Task::InvertedPendulum => {
                const $obs: usize = $crate::inverted_pendulum::SPEC.obs_dim;
                const $act: usize = $crate::inverted_pendulum::SPEC.action_dim;
                $body
            }
            $crate::Task::InvertedDoublePendulum => {
                const $obs: usize = $crate::inverted_double_pendulum::SPEC.obs_dim;
                const $act: usize = $crate::inverted_double_pendulum::SPEC.action_dim;
                $body
            }
            $crate::Task::Hopper => {
                const $obs: usize = $crate::hopper::SPEC.obs_dim;
                const $act: usize = $crate::hopper::SPEC.action_dim;
                $body
            }
        }
    };
}

impl Task {
    /// Every task, in registry order.
    pub const ALL: &'static [Task] = &[
        Task::InvertedPendulum,
        Task::InvertedDoublePendulum,
        Task::Hopper,
    ];

    /// The command-line names of [`Task::ALL`], in the same order.
    pub const NAMES: &'static [&'static str] = &[
        inverted_pendulum::SPEC.name,
        inverted_double_pendulum::SPEC.name,
        hopper::SPEC.name,
    ];

    /// The task's definition.
    pub const fn spec(self) -> &'static TaskSpec {
        match self {
            Task::InvertedPendulum => &inverted_pendulum::SPEC,
            Task::InvertedDoublePendulum => &inverted_double_pendulum::SPEC,
            Task::Hopper => &hopper::SPEC,
        }
    }

    /// The task's command-line name, e.g. `"inverted-pendulum"`.
    pub const fn name(self) -> &'static str {
        self.spec().name
    }

    /// The Gymnasium environment id this task reproduces.
    pub const fn gymnasium_id(self) -> &'static str {
        self.spec().gymnasium_id
    }

    /// See [`TaskSpec::reward_range`].
    pub const fn reward_range(self) -> (f64, f64) {
        self.spec().reward_range
    }

    /// The time limit: an episode is truncated after this many steps.
    pub const fn time_limit(self) -> u64 {
        self.spec().time_limit
    }

    /// The task registered under `name`, if any.
    pub fn find(name: &str) -> Option<Task> {
        Task::ALL.iter().copied().find(|task| task.name() == name)
    }

    /// Whether an episode of `steps` steps that returned `episode_return` ended by
    /// termination, for run records written before `episodes.csv` had its `terminated`
    /// column. The pendulum pays 1 for every step after which it is still healthy and 0
    /// for the terminating one, so a terminated episode returns `steps − 1` and any other
    /// `steps`; for other tasks an episode shorter than the time limit counts as
    /// terminated (wrong only for the last episode of a run cut off by its step limit).
    pub fn ended_by_termination(self, steps: u64, episode_return: f64) -> bool {
        match self {
            Task::InvertedPendulum => steps > 0 && episode_return < steps as f64 - 0.5,
            _ => steps > 0 && steps < self.time_limit(),
        }
    }
}

#[cfg(feature = "std")]
impl Task {
    /// Looks a task up by its command-line name.
    ///
    /// # Errors
    /// [`Error::UnknownTask`], listing the known names.
    pub fn from_name(name: &str) -> Result<Task, Error> {
        Task::find(name).ok_or_else(|| Error::UnknownTask {
            name: name.to_owned(),
            known: Task::NAMES,
        })
    }
}

#[cfg(feature = "mujoco")]
impl Task {
    /// Builds the task's environment with its reset RNG seeded from `seed`.
    ///
    /// # Errors
    /// [`Error::ModelLoad`] if MuJoCo rejects the embedded model.
    pub fn make(self, seed: u64) -> Result<Box<dyn Env>, Error> {
        Ok(match self {
            Task::InvertedPendulum => Box::new(InvertedPendulum::new(seed)?),
            Task::InvertedDoublePendulum => Box::new(InvertedDoublePendulum::new(seed)?),
            Task::Hopper => Box::new(Hopper::new(seed)?),
        })
    }
}

impl core::fmt::Display for Task {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(feature = "std")]
impl core::str::FromStr for Task {
    type Err = Error;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Task::from_name(name)
    }
}

/// Builds the environment registered under `name`, its RNG seeded from `seed`.
///
/// # Errors
/// [`Error::UnknownTask`] (listing the known names) or [`Error::ModelLoad`].
#[cfg(feature = "mujoco")]
pub fn make_env(name: &str, seed: u64) -> Result<Box<dyn Env>, Error> {
    Task::from_name(name)?.make(seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_all_agree() {
        assert_eq!(Task::ALL.len(), Task::NAMES.len());
        for (task, name) in Task::ALL.iter().zip(Task::NAMES) {
            assert_eq!(task.name(), *name);
            assert_eq!(Task::find(name), Some(*task));
        }
        assert_eq!(Task::find("InvertedPendulum-v5"), None);
    }

    /// Each definition is consistent with itself and with the dispatch.
    #[test]
    fn every_spec_is_consistent() {
        for task in Task::ALL {
            let spec = task.spec();
            let dims = crate::with_task_dims!(*task, |O, A| (O, A));
            assert_eq!(dims, (spec.obs_dim, spec.action_dim), "{task}");
            let (lo, hi) = spec.reward_range;
            assert!(lo < hi && !hi.is_nan() && !lo.is_nan(), "{task}");
            assert!(spec.solve_threshold.is_finite(), "{task}");
            assert!(spec.control_period_us > 0, "{task}");
            assert!(spec.reset_noise_scale > 0.0, "{task}");
            let g = &spec.guard;
            assert_eq!(g.obs_low.len(), spec.obs_dim, "{task}");
            assert_eq!(g.obs_high.len(), spec.obs_dim, "{task}");
            assert_eq!(g.action_low.len(), spec.action_dim, "{task}");
            assert_eq!(g.action_high.len(), spec.action_dim, "{task}");
            for (lo, hi) in g
                .obs_low
                .iter()
                .zip(g.obs_high)
                .chain(g.action_low.iter().zip(g.action_high))
            {
                assert!(lo < hi, "{task}: guard bound {lo} ≥ {hi}");
            }
        }
    }

    #[cfg(feature = "mujoco")]
    mod host {
        use super::super::*;

        /// Each definition agrees with the environment it builds: sizes, time limit,
        /// period, and the guard's action bounds with the actuators' control ranges.
        #[test]
        fn every_spec_matches_its_environment() {
            for task in Task::ALL {
                let spec = task.spec();
                let env = task.make(0).unwrap();
                assert_eq!(env.obs_dim(), spec.obs_dim, "{task}");
                assert_eq!(env.action_dim(), spec.action_dim, "{task}");
                assert_eq!(env.max_episode_steps() as u64, spec.time_limit, "{task}");
                let period = (env.control_dt() * 1e6).round() as u64;
                assert_eq!(period, spec.control_period_us, "{task}");
                let bounds = env.action_bounds();
                let low: Vec<f32> = bounds.low.iter().map(|&b| b as f32).collect();
                let high: Vec<f32> = bounds.high.iter().map(|&b| b as f32).collect();
                assert_eq!(low, spec.guard.action_low, "{task}");
                assert_eq!(high, spec.guard.action_high, "{task}");
            }
        }

        #[test]
        fn names_parse() {
            for (task, name) in Task::ALL.iter().zip(Task::NAMES) {
                assert_eq!(Task::from_name(name), Ok(*task));
                assert_eq!(name.parse::<Task>(), Ok(*task));
            }
        }

        #[test]
        fn make_env_builds_the_pendulum() {
            let env = make_env("inverted-pendulum", 0).unwrap();
            assert_eq!((env.obs_dim(), env.action_dim()), (4, 1));
            assert_eq!(env.max_episode_steps(), 1000);
        }

        #[test]
        fn unknown_task_is_a_typed_error_listing_known_tasks() {
            let err = make_env("InvertedPendulum-v5", 0).err().expect("must fail");
            assert_eq!(
                err,
                Error::UnknownTask {
                    name: "InvertedPendulum-v5".into(),
                    known: Task::NAMES
                }
            );
            assert!(err.to_string().contains("inverted-pendulum"));
        }
    }
}
