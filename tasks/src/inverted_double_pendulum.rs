//! A double pendulum on a cart on MuJoCo: perch's reproduction of Gymnasium's
//! `InvertedDoublePendulum-v5`.
//!
//! The model (`tasks/assets/inverted_double_pendulum.xml`, embedded in the binary)
//! compiles to the arrays of Gymnasium's model but for names. The environment rules, from
//! `gymnasium/envs/mujoco/inverted_double_pendulum_v5.py` (gymnasium 1.4.0) and its
//! `TimeLimit` wrapper:
//!
//! - **action** `[u]`: written unchanged into `ctrl`; MuJoCo clamps it to `[-1, 1]` (the
//!   motor is ctrl-limited, gear 500). Non-finite actions are rejected with
//!   [`Error::NonFiniteAction`] instead.
//! - **step**: [`FRAME_SKIP`] = 5 MuJoCo steps of 0.01 s, so [`CONTROL_DT`] = 0.05 s.
//! - **observation**, 9 entries: cart `x`; `sin` of both hinge angles; `cos` of both;
//!   the three velocities clipped to `[-10, 10]`; the slider's constraint force
//!   (`qfrc_constraint[0]`) clipped to `[-10, 10]`.
//! - **terminated** iff the height (world z) of the site `tip` at the end of the second
//!   pole is at most [`TIP_HEIGHT_LIMIT`] = 1 m.
//! - **reward** `10·[not terminated] − (0.01·x_tip² + (z_tip − 2)²) − (1e-3·ω₁² + 5e-3·ω₂²)`,
//!   with the tip's world x and z and the hinges' unclipped angular velocities.
//! - **truncated** once [`MAX_EPISODE_STEPS`] = 1000 steps have been taken since the
//!   last reset, whatever `terminated` says.
//! - **reset**: `mj_resetData`; `qpos = qpos0 + U[-0.1, 0.1)^3`, then
//!   `qvel = 0.1 · N(0, 1)^3` (positions drawn first); `mj_forward`. The draws come from a
//!   [`Pcg64`] seeded with [`SeedableRng::seed_from_u64`]: Gymnasium's distributions and
//!   order, not numpy's exact stream.
//!
//! **Guard**: what the observation can be at all, so a reading outside it can only be a
//! fault.
//!
//! | entry | bound | why |
//! | ----- | ----- | --- |
//! | x | ±1.1 m | the slider's joint range is ±1 m (limit margin 0.01 m); MuJoCo's limits are soft, +0.1 m margin |
//! | sines, cosines | ±1 | they are sines and cosines |
//! | ẋ, ω₁, ω₂, f | ±10 | the observation clips them to ±10 |
//!
//! Actions are clamped to the motor's control range `[-1, 1]`.

/// The task's MJCF model, embedded so that the binary runs from anywhere.
pub const MJCF: &str = include_str!("../assets/inverted_double_pendulum.xml");

/// MuJoCo steps per environment step.
pub const FRAME_SKIP: usize = 5;

/// Simulated seconds per environment step (`FRAME_SKIP` times the 0.01 s model timestep).
pub const CONTROL_DT: f64 = 0.05;

/// Steps after which an episode is truncated.
pub const MAX_EPISODE_STEPS: usize = 1000;

/// The episode terminates once the tip's height is at most this, in metres (upright: 1.2).
pub const TIP_HEIGHT_LIMIT: f64 = 1.0;

/// The reward of every step that does not terminate, before the penalties.
pub const HEALTHY_REWARD: f64 = 10.0;

/// Half-width of the uniform position noise, and standard deviation of the Gaussian
/// velocity noise, of a reset.
pub const RESET_NOISE_SCALE: f64 = 0.1;

/// Velocities and the constraint force enter the observation clipped to `±OBS_CLIP`.
pub const OBS_CLIP: f64 = 10.0;

/// The task's definition in the registry.
pub const SPEC: crate::TaskSpec = crate::TaskSpec {
    name: "inverted-double-pendulum",
    gymnasium_id: "InvertedDoublePendulum-v5",
    obs_dim: OBS,
    action_dim: NU,
    // The bonus less penalties that are never negative; no lower bound (the velocity
    // penalty grows without one).
    reward_range: (f64::NEG_INFINITY, HEALTHY_REWARD),
    time_limit: MAX_EPISODE_STEPS as u64,
    solve_threshold: 9100.0,
    default_max_steps: 300_000,
    default_max_episodes: 1_000_000,
    default_beta_steps: 300_000,
    reset_noise_scale: RESET_NOISE_SCALE,
    control_period_us: 50_000,
    guard: crate::Guard {
        obs_low: &[-1.1, -1.0, -1.0, -1.0, -1.0, -10.0, -10.0, -10.0, -10.0],
        obs_high: &[1.1, 1.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 10.0],
        action_low: &[-1.0],
        action_high: &[1.0],
    },
};

pub(crate) const NU: usize = 1;
/// Observation entries: `x`, two sines, two cosines, three velocities, one force.
pub(crate) const OBS: usize = 9;

#[cfg(feature = "mujoco")]
mod sim;
#[cfg(feature = "mujoco")]
pub use sim::InvertedDoublePendulum;
