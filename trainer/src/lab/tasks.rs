//! The task grid (`perch experiment tasks`), as data: PER and uniform replay on each
//! task beyond the paper's pendulum, with that task's settings.
//!
//! Nothing here computes. [`crate::lab::experiment::tasks_grid`] runs [`TASK_GRIDS`] (each
//! variant with both replays, seeds `0..seeds`), and `perch report` writes a section per task of the runs it
//! finds. Invariants, checked by tests of the experiment:
//! - every [`TaskGrid::flags`] entry is a `perch train` flag with its value, and a
//!   [`TaskGrid::quick`] entry replaces the value of the same flag, or adds one;
//! - a [`Variant`]'s flags are flags no grid sets, and the first variant is `main`, with
//!   none;
//! - no grid sets `--replay`, `--seed`, `--out` or `--resume` (the runner does), and each
//!   runs to its step budget (`--stop-at-solve false`) with periodic evaluation, since a
//!   task's result is its evaluation returns over the whole budget.
//!
//! Why these settings (docs/experiments.md has the measured compute):
//! - Both use the Lillicrap preset (actor 1e-4, critic 1e-3, critic L2 1e-2), the
//!   hopper by its flag, the double pendulum as its default (`perch train`'s, with the
//!   actor at 1e-5, `Preset::task_actor_lr`): the paper's preset learns the double
//!   pendulum far more slowly (docs/tasks.md has the command and its figures).
//! - Double pendulum: 64-64 networks, measured to reach evaluation ≥ 9,100 by 20-25k
//!   steps (seeds 0-2), and the size the Cortex-M4F firmware runs; 400-300 is unmeasured
//!   there and has about 26× the weights. The replay stays at the default
//!   10^4, as in the measured runs.
//! - Hopper: the 400-300 networks, minibatch 64 and replay 10^6 of Lillicrap et al.'s
//!   low-dimensional tasks (the settings of the published DDPG figures for these tasks,
//!   give or take the minibatch), where 64-64 stays near 200-250 for 50k steps.
//! - The double pendulum also runs DDPG with the preset's actor rate, 10^-4
//!   (`lillicrap-actor`): there the evaluations of most runs reach the ceiling and then
//!   fall away from it again and again, where at the task's 10^-5 every PER run holds it
//!   (docs/results-tasks.md); that is why 10^-5 is the task's default.
//! - Each task also runs TD3 (`--algo td3`, Fujimoto et al.'s defaults for its own three
//!   settings) on the same flags, beside the paper's DDPG, so that a DDPG result that
//!   falls short can be read against TD3 with the same replay, networks and budget; on
//!   the double pendulum at the actor rate of 10^-4, beside `lillicrap-actor`, to see
//!   whether TD3's changes alone stop the falling away.

/// One algorithm (or other setting) the task's grid runs with both replays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Variant {
    /// The grid-point name in run folder names.
    pub name: &'static str,
    /// `perch train` flags and values added to the task's.
    pub flags: &'static [(&'static str, &'static str)],
}

/// The paper's DDPG with the task's flags.
pub const DDPG: Variant = Variant {
    name: "main",
    flags: &[],
};

/// DDPG with the Lillicrap preset's actor learning rate where the task's default is
/// another (the double pendulum's).
pub const LILLICRAP_ACTOR: Variant = Variant {
    name: "lillicrap-actor",
    flags: &[("--actor-lr", "1e-4")],
};

/// TD3 with the task's flags.
pub const TD3: Variant = Variant {
    name: "td3",
    flags: &[("--algo", "td3")],
};

/// TD3 with the task's flags at the Lillicrap preset's actor learning rate, beside
/// [`LILLICRAP_ACTOR`]: whether TD3's changes alone stop what that rate does.
pub const TD3_LILLICRAP_ACTOR: Variant = Variant {
    name: "td3",
    flags: &[("--algo", "td3"), ("--actor-lr", "1e-4")],
};

/// One task's grid: PER and uniform with the same flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TaskGrid {
    /// The task (`perch tasks` lists them).
    pub task: &'static str,
    /// Seeds `0..seeds` per replay, unless `--seeds` says otherwise.
    pub seeds: u64,
    /// `perch train` flags and values of every run, `--task` first.
    pub flags: &'static [(&'static str, &'static str)],
    /// The variants, each run with both replays: [`DDPG`] first.
    pub variants: &'static [Variant],
    /// What `--quick` changes: tiny networks and budgets, so the grid takes seconds.
    pub quick: &'static [(&'static str, &'static str)],
}

/// `--quick`'s changes, the same for every task: 16-16 networks, 3,000 steps, an
/// evaluation of 2 episodes every 1,000 steps, a small replay and few checkpoints.
const QUICK: &[(&str, &str)] = &[
    ("--hidden", "16,16"),
    ("--max-steps", "3000"),
    ("--buffer-size", "10000"),
    ("--learning-starts", "300"),
    ("--eval-every", "1000"),
    ("--eval-episodes", "2"),
    ("--checkpoint-every", "1000"),
    ("--log-every", "1000"),
];

/// The task grid, in the order it runs and the report lists it.
pub const TASK_GRIDS: [TaskGrid; 2] = [
    TaskGrid {
        task: "inverted-double-pendulum",
        seeds: 5,
        flags: &[
            ("--task", "inverted-double-pendulum"),
            ("--hidden", "64,64"),
            ("--max-steps", "300000"),
            ("--eval-every", "5000"),
            ("--eval-episodes", "10"),
            ("--stop-at-solve", "false"),
        ],
        variants: &[DDPG, LILLICRAP_ACTOR, TD3_LILLICRAP_ACTOR],
        quick: QUICK,
    },
    TaskGrid {
        task: "hopper",
        seeds: 3,
        flags: &[
            ("--task", "hopper"),
            ("--preset", "lillicrap"),
            ("--hidden", "400,300"),
            ("--batch-size", "64"),
            ("--buffer-size", "1000000"),
            ("--max-steps", "1000000"),
            ("--eval-every", "20000"),
            ("--eval-episodes", "10"),
            ("--stop-at-solve", "false"),
        ],
        variants: &[DDPG, TD3],
        quick: QUICK,
    },
];

/// The grid of `task`, if the task grid has one.
pub fn task_grid(task: &str) -> Option<&'static TaskGrid> {
    TASK_GRIDS.iter().find(|g| g.task == task)
}

/// The names of the tasks the grid has, comma-separated (for error messages).
pub fn known_tasks() -> String {
    TASK_GRIDS
        .iter()
        .map(|g| g.task)
        .collect::<Vec<_>>()
        .join(", ")
}
