//! A one-legged planar hopper on MuJoCo: perch's reproduction of Gymnasium's `Hopper-v5`,
//! the first task with contacts and several actuators.
//!
//! The model (`tasks/assets/hopper.xml`, embedded in the binary) compiles to the arrays of
//! Gymnasium's model but for its visual material. The environment rules, from
//! `gymnasium/envs/mujoco/hopper_v5.py` (gymnasium 1.4.0) with its defaults, and its
//! `TimeLimit` wrapper:
//!
//! - **state** `qpos = [x, z, θ, θ_thigh, θ_leg, θ_foot]` (root slides, root hinge, the
//!   three actuated hinges), `qvel` their velocities; at rest `qpos0 = (0, 1.25, 0, 0, 0, 0)`.
//! - **action** `[u_thigh, u_leg, u_foot]`: written unchanged into `ctrl`; MuJoCo clamps
//!   each to `[-1, 1]` (motors of gear 200). Non-finite actions are rejected with an error
//!   instead.
//! - **step**: [`FRAME_SKIP`] = 4 MuJoCo steps of 0.002 s (`dt` = 0.008 s).
//! - **observation**, 11 entries: `qpos` without `x` (5), then `qvel` clipped to
//!   `[-`[`OBS_CLIP`]`, `[`OBS_CLIP`]`]` (6).
//! - **healthy** iff every entry of `qpos[2..]` and of the (unclipped) `qvel` lies in the
//!   open interval `(-100, 100)`, the torso height `z` in `(0.7, ∞)` and its angle `θ` in
//!   `(-0.2, 0.2)`; NaN is unhealthy. **terminated** iff not healthy after the step.
//! - **reward** `(x_after − x_before) / dt + [healthy] − 1e-3 · Σ u²`, the control cost
//!   on the action as given (before MuJoCo's clamp), as Gymnasium computes it.
//! - **truncated** once [`MAX_EPISODE_STEPS`] = 1000 steps have been taken since the last
//!   reset, whatever `terminated` says.
//! - **reset**: `mj_resetData`; `qpos = qpos0 + U[-0.005, 0.005)^6`, then
//!   `qvel = U[-0.005, 0.005)^6` (positions drawn first); `mj_forward`. The draws come
//!   from a `Pcg64` seeded with `seed_from_u64`: Gymnasium's distributions and order, not
//!   numpy's exact stream.
//!
//! **Guard** (what a deployed loop treats as a sensor fault), observation
//! `[z, θ, θ_thigh, θ_leg, θ_foot, ẋ, ż, θ̇, θ̇_thigh, θ̇_leg, θ̇_foot]`:
//!
//! | entry | bound | why |
//! | ----- | ----- | --- |
//! | z | [-0.5, 5] m | the floor is at 0 and the torso's centre stays above it, standing it is at 1.25 m; wide margins either way |
//! | θ | ±2π rad | the root hinge is unlimited: a fallen hopper may lie at any angle, but not turned more than once over |
//! | θ_thigh, θ_leg | [-150°, 0] + 0.2 rad | the joints' ranges; MuJoCo's limits are soft |
//! | θ_foot | ±45° + 0.2 rad | the joint's range; soft limit |
//! | velocities | ±10 | the observation clips them to ±10 |
//!
//! Actions are clamped to the motors' control range `[-1, 1]`.

/// The task's MJCF model, embedded so that the binary runs from anywhere.
pub const MJCF: &str = include_str!("../assets/hopper.xml");

/// MuJoCo steps per environment step.
pub const FRAME_SKIP: usize = 4;

/// Steps after which an episode is truncated.
pub const MAX_EPISODE_STEPS: usize = 1000;

/// Half-width of the uniform noise added to each `qpos` and `qvel` entry on reset.
pub const RESET_NOISE_SCALE: f64 = 5e-3;

/// Velocities enter the observation clipped to `±OBS_CLIP`.
pub const OBS_CLIP: f64 = 10.0;

/// The healthy range of `qpos[2..]` and `qvel`: the open interval `(-HEALTHY_STATE,
/// HEALTHY_STATE)`.
pub const HEALTHY_STATE: f64 = 100.0;

/// The torso is healthy above this height (open bound), in metres.
pub const HEALTHY_Z: f64 = 0.7;

/// The torso is healthy within this angle either way (open bound), in radians.
pub const HEALTHY_ANGLE: f64 = 0.2;

/// The reward of every step that leaves the hopper healthy.
pub const HEALTHY_REWARD: f64 = 1.0;

/// The weight of the control cost `Σ u²`.
pub const CTRL_COST_WEIGHT: f64 = 1e-3;

pub(crate) const NU: usize = 3;
/// Observation entries: `qpos` without `x` (5) and `qvel` (6).
pub(crate) const OBS: usize = 11;

const DEG150: f32 = 150.0 * core::f32::consts::PI / 180.0;
const DEG45: f32 = core::f32::consts::FRAC_PI_4;
const TAU: f32 = core::f32::consts::TAU;

/// The task's definition in the registry.
pub const SPEC: crate::TaskSpec = crate::TaskSpec {
    name: "hopper",
    gymnasium_id: "Hopper-v5",
    obs_dim: OBS,
    action_dim: NU,
    // The forward velocity is unbounded either way, and so is the control cost of an
    // action outside the control range.
    reward_range: (f64::NEG_INFINITY, f64::INFINITY),
    time_limit: MAX_EPISODE_STEPS as u64,
    solve_threshold: 3800.0,
    // The budget MuJoCo locomotion results are reported at (TD3's paper, Tianshou, CleanRL).
    default_max_steps: 1_000_000,
    default_max_episodes: 1_000_000,
    default_beta_steps: 1_000_000,
    reset_noise_scale: RESET_NOISE_SCALE,
    control_period_us: 8_000,
    guard: crate::Guard {
        obs_low: &[
            -0.5,
            -TAU,
            -DEG150 - 0.2,
            -DEG150 - 0.2,
            -DEG45 - 0.2,
            -10.0,
            -10.0,
            -10.0,
            -10.0,
            -10.0,
            -10.0,
        ],
        obs_high: &[
            5.0,
            TAU,
            0.2,
            0.2,
            DEG45 + 0.2,
            10.0,
            10.0,
            10.0,
            10.0,
            10.0,
            10.0,
        ],
        action_low: &[-1.0, -1.0, -1.0],
        action_high: &[1.0, 1.0, 1.0],
    },
};

#[cfg(feature = "mujoco")]
mod sim;
#[cfg(feature = "mujoco")]
pub use sim::Hopper;
