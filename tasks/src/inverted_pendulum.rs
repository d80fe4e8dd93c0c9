//! Cart-pole balancing on MuJoCo: perch's reproduction of Gymnasium's `InvertedPendulum-v5`.
//!
//! The model (`tasks/assets/inverted_pendulum.xml`, embedded in the binary) compiles to
//! numbers identical to Gymnasium's. The environment rules, from
//! `gymnasium/envs/mujoco/inverted_pendulum_v5.py` (gymnasium 1.4.0) and its `TimeLimit`
//! wrapper:
//!
//! - **action** `[u]`: written unchanged into `ctrl`; MuJoCo clamps it to `[-3, 3]` because the
//!   motor is ctrl-limited (force on the cart `100 * clamp(u, -3, 3)` N). Non-finite actions
//!   are rejected with [`Error::NonFiniteAction`] instead (Gymnasium would pass them on).
//! - **step**: [`FRAME_SKIP`] = 2 MuJoCo steps of 0.02 s, so [`CONTROL_DT`] = 0.04 s.
//!   (Gymnasium then calls `mj_rnePostConstraint`, which only fills force diagnostics; we
//!   skip it, nothing here reads them.)
//! - **observation** `[x, theta, x_dot, theta_dot]` = `qpos ++ qvel`, `f64`, unclipped.
//! - **terminated** iff some observation entry is non-finite or `|theta| > 0.2` (strictly).
//! - **reward** 1 if the step did not terminate, else 0 (the v5 rule).
//! - **truncated** once [`MAX_EPISODE_STEPS`] = 1000 steps have been taken since the last
//!   reset, whatever `terminated` says (as `TimeLimit` does).
//! - **reset**: `mj_resetData`; `qpos = qpos0 + U[-0.01, 0.01)^2`, then
//!   `qvel = U[-0.01, 0.01)^2` (position noise drawn first); `mj_forward`. The draws come from
//!   a [`Pcg64`] seeded with [`SeedableRng::seed_from_u64`]: same bounds, order and
//!   determinism as Gymnasium, not numpy's exact stream.
//!
//! The pole capsule leans 1 mm towards +x at its top, so `(0, 0)` is not an equilibrium; the
//! pole balances at about `theta = -0.0016667` rad.
//!
//! **Guard** (what a deployed loop treats as a sensor fault): the plant's physical limits
//! plus a margin, so that a reading outside them is never a legitimate (if failing) state.
//!
//! | entry | bound | why |
//! | ----- | ----- | --- |
//! | x  | ±1.1 m    | the slider's joint range is ±1 m; MuJoCo's limits are soft, +0.1 m margin |
//! | θ  | ±π/2 rad  | the hinge's joint range is ±90° |
//! | ẋ  | ±15 m/s   | full force (300 N on ≈15.5 kg) over the whole 2 m rail reaches ≈ 8.8 m/s |
//! | θ̇ | ±30 rad/s | a 0.6 m pole falling to the horizontal reaches ≈ 7 rad/s; cart pushes add some |
//!
//! The episode itself ends (a "fall") far inside these bounds, at `|θ| > 0.2`. Actions
//! are clamped to the motor's control range `[-3, 3]`.

/// The task's MJCF model, embedded so that the binary runs from anywhere.
pub const MJCF: &str = include_str!("../assets/inverted_pendulum.xml");

/// MuJoCo steps per environment step.
pub const FRAME_SKIP: usize = 2;

/// Simulated seconds per environment step (`FRAME_SKIP` times the 0.02 s model timestep).
pub const CONTROL_DT: f64 = 0.04;

/// Steps after which an episode is truncated.
pub const MAX_EPISODE_STEPS: usize = 1000;

/// The episode terminates once `|theta|` exceeds this angle, in radians.
pub const ANGLE_LIMIT: f64 = 0.2;

/// The task's definition in the registry.
pub const SPEC: crate::TaskSpec = crate::TaskSpec {
    name: "inverted-pendulum",
    gymnasium_id: "InvertedPendulum-v5",
    obs_dim: NQ + NV,
    action_dim: NU,
    // 1 for a step that leaves the pole up, 0 for the one that terminates.
    reward_range: (0.0, 1.0),
    time_limit: MAX_EPISODE_STEPS as u64,
    solve_threshold: 950.0,
    default_max_steps: 1_500_000,
    default_max_episodes: 3_000,
    default_beta_steps: 400_000,
    reset_noise_scale: RESET_NOISE_SCALE,
    control_period_us: 40_000,
    guard: crate::Guard {
        obs_low: &[-1.1, -core::f32::consts::FRAC_PI_2, -15.0, -30.0],
        obs_high: &[1.1, core::f32::consts::FRAC_PI_2, 15.0, 30.0],
        action_low: &[-3.0],
        action_high: &[3.0],
    },
};

/// Half-width of the uniform noise added to each `qpos` and `qvel` entry on reset.
pub const RESET_NOISE_SCALE: f64 = 0.01;

pub(crate) const NQ: usize = 2;
pub(crate) const NV: usize = 2;
pub(crate) const NU: usize = 1;

#[cfg(feature = "mujoco")]
mod sim;
#[cfg(feature = "mujoco")]
pub use sim::InvertedPendulum;
