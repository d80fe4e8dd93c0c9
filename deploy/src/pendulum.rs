//! The inverted pendulum's deployment parameters, shared by the host simulator and the
//! firmware so both guard and clamp exactly alike.
//!
//! Observation `[x, θ, ẋ, θ̇]` (m, rad, m/s, rad/s), action `[u]` in `[-3, 3]` (the motor's
//! control range; force `100·u` N). The guard's plausibility bounds are the plant's
//! physical limits plus a margin, so that a reading outside them can only be a sensor
//! fault, never a legitimate (if failing) state:
//!
//! | entry | bound | why |
//! | ----- | ----- | --- |
//! | x  | ±1.1 m    | the slider's joint range is ±1 m; MuJoCo's limits are soft, +0.1 m margin |
//! | θ  | ±π/2 rad  | the hinge's joint range is ±90° |
//! | ẋ  | ±15 m/s   | full force (300 N on ≈15.5 kg) over the whole 2 m rail reaches ≈ 8.8 m/s |
//! | θ̇ | ±30 rad/s | a 0.6 m pole falling to the horizontal reaches ≈ 7 rad/s; cart pushes add some |
//!
//! The episode itself ends (a "fall") far inside these bounds, at `|θ| > 0.2`. On a fault
//! the loop writes [`SafeAction::Zero`]: no force, so the cart coasts instead of
//! repeating a command computed from a state that is no longer known.

use crate::control::{LoopConfig, SafeAction};

/// Observation entries.
pub const OBS: usize = 4;
/// Action entries.
pub const ACT: usize = 1;
/// The control period in microseconds (Gymnasium's 2 × 0.02 s frame skip).
pub const CONTROL_PERIOD_US: u64 = 40_000;
/// Lower plausibility bounds of `[x, θ, ẋ, θ̇]`.
pub const OBS_LOW: [f32; OBS] = [-1.1, -core::f32::consts::FRAC_PI_2, -15.0, -30.0];
/// Upper plausibility bounds of `[x, θ, ẋ, θ̇]`.
pub const OBS_HIGH: [f32; OBS] = [1.1, core::f32::consts::FRAC_PI_2, 15.0, 30.0];
/// Lower action bound (the motor's control range).
pub const ACTION_LOW: [f32; ACT] = [-3.0];
/// Upper action bound.
pub const ACTION_HIGH: [f32; ACT] = [3.0];

/// The loop configuration for a clock running at `period_ticks` ticks per control period:
/// the bounds above, [`SafeAction::Zero`], and a start jitter allowance of 1/40 of the
/// period (1 ms at 40 ms).
pub const fn loop_config(period_ticks: u64) -> LoopConfig<OBS, ACT> {
    let mut c = LoopConfig::new(period_ticks, ACTION_LOW, ACTION_HIGH);
    c.obs_low = OBS_LOW;
    c.obs_high = OBS_HIGH;
    c.jitter = period_ticks / 40;
    c.safe_action = SafeAction::Zero;
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_config_is_valid_and_as_documented() {
        let c = loop_config(40_000_000);
        assert_eq!(c.jitter, 1_000_000);
        assert!(crate::ControlLoop::new(perch_core::mlp::Actor::<4, 2, 2, 1>::zeroed(), c).is_ok());
        for (lo, hi) in OBS_LOW.iter().zip(&OBS_HIGH) {
            assert_eq!(*lo, -*hi);
        }
    }
}
