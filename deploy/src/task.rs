//! A task's control loop configuration, from its one definition in perch-tasks.
//!
//! [`loop_config`] takes the guard's observation and action bounds and the control period
//! from the task's [`TaskSpec`], and adds what deploy decides for every task: a start
//! jitter allowance of 1/40 of the period, and [`SafeAction::Zero`] on a fault (no force
//! or torque, so the plant coasts instead of repeating a command computed from a state
//! that is no longer known). The host simulator and the firmware both configure their
//! loops here, so they guard and clamp exactly alike.

use crate::control::{LoopConfig, SafeAction};
use crate::error::Error;
use perch_tasks::{Guard, Task, TaskSpec};

/// The loop configuration of `task` for a clock running at `period_ticks` ticks per
/// control period (for a microsecond clock, the task's `control_period_us`).
///
/// # Errors
/// [`Error::TaskShape`] if `OBS` and `ACT` are not the task's observation and action
/// sizes (the guard's bounds could not fill the loop's arrays).
pub fn loop_config<const OBS: usize, const ACT: usize>(
    task: Task,
    period_ticks: u64,
) -> Result<LoopConfig<OBS, ACT>, Error> {
    let spec: &TaskSpec = task.spec();
    let g: &Guard = &spec.guard;
    let (Some(obs_low), Some(obs_high), Some(action_low), Some(action_high)) = (
        fill::<OBS>(g.obs_low),
        fill::<OBS>(g.obs_high),
        fill::<ACT>(g.action_low),
        fill::<ACT>(g.action_high),
    ) else {
        return Err(Error::TaskShape {
            task: spec.name,
            obs: spec.obs_dim,
            act: spec.action_dim,
        });
    };
    let mut c = LoopConfig::new(period_ticks, action_low, action_high);
    c.obs_low = obs_low;
    c.obs_high = obs_high;
    c.jitter = period_ticks / 40;
    c.safe_action = SafeAction::Zero;
    Ok(c)
}

/// `bounds` as an array of `N`, or `None` if its length is not `N`.
fn fill<const N: usize>(bounds: &[f32]) -> Option<[f32; N]> {
    bounds.try_into().ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use perch_core::mlp::Actor;

    #[test]
    fn every_task_configures_a_valid_loop() {
        for task in Task::ALL {
            let spec = task.spec();
            perch_tasks::with_task_dims!(*task, |O, A| {
                let c = loop_config::<O, A>(*task, spec.control_period_us * 1_000).unwrap();
                assert_eq!(c.jitter, spec.control_period_us * 25, "{task}");
                assert_eq!(c.safe_action, SafeAction::Zero);
                assert!(crate::ControlLoop::new(Actor::<O, 2, 2, A>::zeroed(), c).is_ok());
            });
        }
    }

    #[test]
    fn the_pendulum_loop_is_as_documented() {
        let c = loop_config::<4, 1>(Task::InvertedPendulum, 40_000_000).unwrap();
        assert_eq!(c.jitter, 1_000_000);
        assert_eq!(c.obs_high, [1.1, core::f32::consts::FRAC_PI_2, 15.0, 30.0]);
        assert_eq!((c.action_low, c.action_high), ([-3.0], [3.0]));
    }

    #[test]
    fn a_loop_of_other_sizes_than_the_task_is_refused() {
        let e = loop_config::<9, 1>(Task::InvertedPendulum, 40).unwrap_err();
        assert_eq!(
            e,
            Error::TaskShape {
                task: "inverted-pendulum",
                obs: 4,
                act: 1
            }
        );
        assert!(loop_config::<4, 2>(Task::InvertedPendulum, 40).is_err());
    }
}
