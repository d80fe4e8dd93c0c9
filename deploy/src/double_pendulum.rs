//! The double pendulum's deployment parameters (Gymnasium's `InvertedDoublePendulum-v5`),
//! for the host simulator: what the loop guards and clamps.
//!
//! Observation `[x, sin θ₁, sin θ₂, cos θ₁, cos θ₂, ẋ, ω₁, ω₂, f]` (m, unitless, m/s,
//! rad/s, N), action `[u]` in `[-1, 1]` (the motor's control range; force `500·u` N).
//! The plausibility bounds are what the task's observation can be at all, so a reading
//! outside them can only be a fault:
//!
//! | entry | bound | why |
//! | ----- | ----- | --- |
//! | x | ±1.1 m | the slider's joint range is ±1 m (limit margin 0.01 m); MuJoCo's limits are soft, +0.1 m margin |
//! | sines, cosines | ±1 | they are sines and cosines |
//! | ẋ, ω₁, ω₂, f | ±10 | the observation clips them to ±10 |
//!
//! The episode itself ends when the tip falls to 1 m or below (upright: 1.2 m). On a
//! fault the loop writes [`SafeAction::Zero`], as for the pendulum.

use crate::control::{LoopConfig, SafeAction};

/// Observation entries.
pub const OBS: usize = 9;
/// Action entries.
pub const ACT: usize = 1;
/// The control period in microseconds (Gymnasium's 5 × 0.01 s frame skip).
pub const CONTROL_PERIOD_US: u64 = 50_000;
/// Lower plausibility bounds of the observation.
pub const OBS_LOW: [f32; OBS] = [-1.1, -1.0, -1.0, -1.0, -1.0, -10.0, -10.0, -10.0, -10.0];
/// Upper plausibility bounds of the observation.
pub const OBS_HIGH: [f32; OBS] = [1.1, 1.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 10.0];
/// Lower action bound (the motor's control range).
pub const ACTION_LOW: [f32; ACT] = [-1.0];
/// Upper action bound.
pub const ACTION_HIGH: [f32; ACT] = [1.0];

/// The loop configuration for a clock running at `period_ticks` ticks per control period:
/// the bounds above, [`SafeAction::Zero`], and a start jitter allowance of 1/40 of the
/// period.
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
    fn the_config_is_valid_and_symmetric() {
        let c = loop_config(50_000_000);
        assert_eq!(c.jitter, 1_250_000);
        assert!(crate::ControlLoop::new(perch_core::mlp::Actor::<9, 2, 2, 1>::zeroed(), c).is_ok());
        for (lo, hi) in c.obs_low.iter().zip(&c.obs_high) {
            assert_eq!(*lo, -*hi);
        }
    }
}
