//! The shape of one task's definition: [`TaskSpec`] and the control loop's [`Guard`].
//!
//! Plain `'static` data, `no_std`: the firmware reads the same definition as the trainer.
//! Invariants each task's `SPEC` keeps (tested for every registered task): the guard's
//! slices have the task's observation and action lengths with every lower bound below its
//! upper one; the guard's action bounds are the model's actuator control ranges; the
//! control period is the environment's step in simulated time.

/// Everything one task is, in one definition (a `SPEC` const in each task's module).
#[derive(Debug, Clone, Copy)]
pub struct TaskSpec {
    /// The command-line name, e.g. `"inverted-pendulum"`.
    pub name: &'static str,
    /// The Gymnasium environment id the task reproduces.
    pub gymnasium_id: &'static str,
    /// Observation entries (the actor's input).
    pub obs_dim: usize,
    /// Action entries (actuators).
    pub action_dim: usize,
    /// The least and greatest reward one step can give, `(r_min, r_max)` (either may be
    /// infinite). Every return then lies in `[r_min, r_max] / (1 − γ)`, the range
    /// `--clip-targets` holds the TD targets to.
    pub reward_range: (f64, f64),
    /// An episode is truncated after this many steps.
    pub time_limit: u64,
    /// Gymnasium's `reward_threshold`: the 100-episode average that counts as solved.
    pub solve_threshold: f64,
    /// The default `--max-steps`.
    pub default_max_steps: u64,
    /// The default `--max-episodes`.
    pub default_max_episodes: u64,
    /// The default `--beta-steps`: the environment steps over which prioritized replay's
    /// IS exponent β goes from β0 to 1. Fixed, not the run's budget, so that a run's
    /// schedule, and so the run up to any step, does not depend on `--max-steps`; it is
    /// the budget the task's measured grid runs at (docs/experiments.md).
    pub default_beta_steps: u64,
    /// Gymnasium's `reset_noise_scale`: the scale of the noise a reset adds to the rest
    /// state (each task's module says which distributions it scales).
    pub reset_noise_scale: f64,
    /// One environment step in simulated time, in microseconds: the period of a deployed
    /// control loop.
    pub control_period_us: u64,
    /// The bounds a deployed control loop guards.
    pub guard: Guard,
}

/// What a deployed control loop checks and clamps (perch-deploy's `LoopConfig`): an
/// observation outside `[obs_low, obs_high]` can only be a sensor fault, never a
/// legitimate (if failing) state; actions are clamped to `[action_low, action_high]`.
#[derive(Debug, Clone, Copy)]
pub struct Guard {
    /// Lower plausibility bound of each observation entry.
    pub obs_low: &'static [f32],
    /// Upper plausibility bound of each observation entry.
    pub obs_high: &'static [f32],
    /// Lower bound of each action entry (the actuator's control range).
    pub action_low: &'static [f32],
    /// Upper bound of each action entry.
    pub action_high: &'static [f32],
}
