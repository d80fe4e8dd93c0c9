//! The cart-pole's MuJoCo environment (host only): the rules in the parent module's doc,
//! on the embedded model [`MJCF`].

use super::*;
use crate::Error;
use crate::env::{ActionBounds, Env, Sim, Step};
use core::fmt;
use rand::Rng;

/// The cart-pole environment (Gymnasium `InvertedPendulum-v5`). See the module docs.
pub struct InvertedPendulum {
    sim: Sim,
}

impl InvertedPendulum {
    /// Compiles the embedded model and seeds the reset RNG with `seed`.
    ///
    /// The simulator starts at the model's rest state `qpos = qvel = 0`; call
    /// [`Env::reset`] to start a (noisy) episode.
    ///
    /// # Errors
    /// [`Error::ModelLoad`] if MuJoCo rejects the embedded model.
    pub fn new(seed: u64) -> Result<Self, Error> {
        Ok(Self {
            sim: Sim::new("inverted-pendulum", MJCF, seed)?,
        })
    }

    /// Current generalised positions `[x, theta]`.
    pub fn qpos(&self) -> &[f64] {
        self.sim.data.qpos()
    }

    /// Current generalised velocities `[x_dot, theta_dot]`.
    pub fn qvel(&self) -> &[f64] {
        self.sim.data.qvel()
    }

    /// Steps taken since the last reset (or since construction).
    pub fn elapsed_steps(&self) -> usize {
        self.sim.elapsed_steps
    }

    /// Simulated time in seconds since the last reset.
    pub fn time(&self) -> f64 {
        self.sim.data.time()
    }

    fn current_observation(&self) -> Vec<f64> {
        let mut obs = Vec::with_capacity(NQ + NV);
        obs.extend_from_slice(self.sim.data.qpos());
        obs.extend_from_slice(self.sim.data.qvel());
        obs
    }
}

impl fmt::Debug for InvertedPendulum {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.sim.debug("InvertedPendulum", f)
    }
}

/// The termination rule on an observation `[x, theta, x_dot, theta_dot]`: some entry is
/// non-finite, or `|theta|` is strictly greater than [`ANGLE_LIMIT`].
fn is_terminated(obs: &[f64]) -> bool {
    obs.iter().any(|v| !v.is_finite()) || obs[1].abs() > ANGLE_LIMIT
}

impl Env for InvertedPendulum {
    fn obs_dim(&self) -> usize {
        NQ + NV
    }

    fn action_dim(&self) -> usize {
        NU
    }

    fn action_bounds(&self) -> ActionBounds {
        crate::env::ctrl_bounds(&self.sim.data)
    }

    fn max_episode_steps(&self) -> usize {
        MAX_EPISODE_STEPS
    }

    fn control_dt(&self) -> f64 {
        CONTROL_DT
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        let s = RESET_NOISE_SCALE;
        self.sim.reset(seed, s, |rng| rng.random_range(-s..s));
        self.current_observation()
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, Error> {
        self.sim.step(action, NU, FRAME_SKIP)?;
        let obs = self.current_observation();
        let terminated = is_terminated(&obs);
        Ok(Step {
            reward: if terminated { 0.0 } else { 1.0 },
            terminated,
            truncated: self.sim.elapsed_steps >= MAX_EPISODE_STEPS,
            obs,
        })
    }

    fn observation(&self) -> Vec<f64> {
        self.current_observation()
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), Error> {
        self.sim.set_state(qpos, qvel)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env() -> InvertedPendulum {
        InvertedPendulum::new(7).unwrap()
    }

    /// Steps with zero action from an exact state and returns the first step.
    fn step_from(qpos: [f64; 2], qvel: [f64; 2], action: f64) -> Step {
        let mut env = env();
        env.reset(Some(0));
        env.set_state(&qpos, &qvel).unwrap();
        env.step(&[action]).unwrap()
    }

    #[test]
    fn compiled_model_matches_gymnasium() {
        let env = env();
        let m = env.sim.data.model();
        // Reference: compiled masses of Gymnasium's InvertedPendulum-v5 model under MuJoCo
        // 3.17.0 (world, cart, pole). Exact: both are computed from the same geoms.
        assert_eq!(m.body_mass(), &[0.0, 10.47197551196598, 5.018591641363306]);
        assert_eq!(m.opt().timestep, 0.02);
        assert_eq!(m.opt().gravity, [0.0, 0.0, -9.81]);
        assert_eq!(m.dof_damping(), &[1.0, 1.0]);
        assert_eq!(m.jnt_range()[0], [-1.0, 1.0]);
        assert_eq!(
            m.jnt_range()[1],
            [-core::f64::consts::FRAC_PI_2, core::f64::consts::FRAC_PI_2]
        );
        assert_eq!(m.actuator_ctrlrange(), &[[-3.0, 3.0]]);
        assert_eq!(m.actuator_gear()[0][0], 100.0);
        // Pole capsule: radius, half-length of the 0.6 m segment leaning 1 mm towards +x.
        let half = (0.6_f64 * 0.6 + 0.001 * 0.001).sqrt() / 2.0;
        assert!((m.geom_size()[2][1] - half).abs() < 1e-15);
        assert_eq!(m.geom_size()[2][0], 0.049);
    }

    #[test]
    fn dimensions_bounds_and_timing() {
        let env = env();
        assert_eq!((env.obs_dim(), env.action_dim()), (4, 1));
        assert_eq!(
            env.action_bounds(),
            ActionBounds {
                low: vec![-3.0],
                high: vec![3.0]
            }
        );
        assert_eq!(env.control_dt(), 0.04);
        assert_eq!(env.max_episode_steps(), 1000);
    }

    #[test]
    fn a_step_advances_time_by_control_dt() {
        let mut env = env();
        env.reset(Some(1));
        env.step(&[0.0]).unwrap();
        env.step(&[0.0]).unwrap();
        assert!((env.time() - 2.0 * CONTROL_DT).abs() < 1e-12);
        assert_eq!(env.elapsed_steps(), 2);
    }

    #[test]
    fn termination_rule_is_strict_at_the_angle_limit() {
        assert!(!is_terminated(&[0.0, 0.2, 0.0, 0.0]));
        assert!(!is_terminated(&[0.0, -0.2, 0.0, 0.0]));
        assert!(is_terminated(&[0.0, 0.2_f64.next_up(), 0.0, 0.0]));
        assert!(is_terminated(&[0.0, (-0.2_f64).next_down(), 0.0, 0.0]));
        // Any non-finite entry terminates, whatever the angle.
        assert!(is_terminated(&[f64::NAN, 0.0, 0.0, 0.0]));
        assert!(is_terminated(&[0.0, 0.0, 0.0, f64::INFINITY]));
        // The cart position has no limit of its own.
        assert!(!is_terminated(&[0.99, 0.0, 5.0, 0.0]));
    }

    #[test]
    fn terminates_just_above_the_angle_limit() {
        // At rest and leaning out, the pole only falls further: terminal, with reward 0.
        let out = step_from([0.0, 0.2 + 1e-9], [0.0, 0.0], 0.0);
        assert!(
            out.obs[1] > 0.2 && out.terminated && out.reward == 0.0,
            "{out:?}"
        );
        let out = step_from([0.0, -0.2 - 1e-9], [0.0, 0.0], 0.0);
        assert!(
            out.obs[1] < -0.2 && out.terminated && out.reward == 0.0,
            "{out:?}"
        );
        // Starting at exactly 0.2 but swinging back stays healthy, with reward 1.
        let inside = step_from([0.0, 0.2], [0.0, -0.5], 0.0);
        assert!(inside.obs[1] <= 0.2 && !inside.terminated && inside.reward == 1.0);
        assert!(!inside.truncated);
    }

    #[test]
    fn the_step_applies_the_limit_at_its_boundary() {
        // Bisect on the starting angle (at rest) for the boundary between starts whose
        // next angle is at most 0.2 and starts whose next angle exceeds it. The two ends
        // become adjacent floats, so the next angles straddle 0.2 as tightly as the
        // dynamics allow, and the step must classify each by the strict rule.
        let (mut lo, mut hi) = (0.19_f64, 0.21_f64);
        while lo.next_up() < hi {
            let mid = 0.5 * (lo + hi);
            if step_from([0.0, mid], [0.0, 0.0], 0.0).obs[1] > 0.2 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let at = step_from([0.0, lo], [0.0, 0.0], 0.0);
        let above = step_from([0.0, hi], [0.0, 0.0], 0.0);
        assert!(
            at.obs[1] <= 0.2 && !at.terminated && at.reward == 1.0,
            "{at:?}"
        );
        assert!(
            above.obs[1] > 0.2 && above.terminated && above.reward == 0.0,
            "{above:?}"
        );
        assert!(
            above.obs[1] - 0.2 < 1e-15 && 0.2 - at.obs[1] < 1e-15,
            "{at:?} {above:?}"
        );
    }

    #[test]
    fn out_of_range_actions_are_clamped_like_mujoco_does() {
        let start = ([0.1, 0.05], [0.2, -0.1]);
        let at_limit = step_from(start.0, start.1, 3.0);
        assert_eq!(step_from(start.0, start.1, 5.0), at_limit);
        assert_eq!(step_from(start.0, start.1, 1e300), at_limit);
        let at_low = step_from(start.0, start.1, -3.0);
        assert_eq!(step_from(start.0, start.1, -5.0), at_low);
        // ...while inside the range the action matters.
        assert_ne!(step_from(start.0, start.1, 2.9), at_limit);
        assert_ne!(at_low, at_limit);
    }

    #[test]
    fn bad_actions_are_rejected_and_change_nothing() {
        let mut env = env();
        env.reset(Some(3));
        let before = (env.qpos().to_vec(), env.qvel().to_vec(), env.time());
        assert!(matches!(
            env.step(&[f64::NAN]),
            Err(Error::NonFiniteAction { index: 0, .. })
        ));
        assert!(matches!(
            env.step(&[f64::NEG_INFINITY]),
            Err(Error::NonFiniteAction { index: 0, value }) if value == f64::NEG_INFINITY
        ));
        assert_eq!(
            env.step(&[0.0, 0.0]).unwrap_err(),
            Error::WrongActionLength {
                expected: 1,
                found: 2
            }
        );
        assert_eq!(
            env.step(&[]).unwrap_err(),
            Error::WrongActionLength {
                expected: 1,
                found: 0
            }
        );
        assert_eq!(
            (env.qpos().to_vec(), env.qvel().to_vec(), env.time()),
            before
        );
        assert_eq!(env.elapsed_steps(), 0);
    }

    #[test]
    fn bad_states_are_rejected_and_change_nothing() {
        let mut env = env();
        env.reset(Some(3));
        let before = (env.qpos().to_vec(), env.qvel().to_vec());
        assert_eq!(
            env.set_state(&[0.0], &[0.0, 0.0]).unwrap_err(),
            Error::WrongStateLength {
                part: "qpos",
                expected: 2,
                found: 1
            }
        );
        assert_eq!(
            env.set_state(&[0.0, 0.0], &[0.0, 0.0, 0.0]).unwrap_err(),
            Error::WrongStateLength {
                part: "qvel",
                expected: 2,
                found: 3
            }
        );
        assert!(matches!(
            env.set_state(&[0.0, f64::NAN], &[0.0, 0.0]),
            Err(Error::NonFiniteState {
                part: "qpos",
                index: 1,
                ..
            })
        ));
        assert_eq!(
            env.set_state(&[0.0, 0.0], &[f64::INFINITY, 0.0])
                .unwrap_err(),
            Error::NonFiniteState {
                part: "qvel",
                index: 0,
                value: f64::INFINITY
            }
        );
        assert_eq!((env.qpos().to_vec(), env.qvel().to_vec()), before);
    }

    /// From an extreme state MuJoCo finds the simulation unstable and resets it; the step
    /// says so instead of returning the restart as the next observation, and MuJoCo
    /// writes no log file into the working directory.
    #[test]
    fn an_unstable_step_is_an_error_not_a_silent_reset() {
        let log = std::path::Path::new("MUJOCO_LOG.TXT");
        let _ = std::fs::remove_file(log);
        for (qpos, qvel) in [([1e308, 0.0], [0.0, 0.0]), ([0.0, 0.0], [1e8, 0.0])] {
            let mut env = env();
            env.reset(Some(0));
            env.set_state(&qpos, &qvel).unwrap();
            match env.step(&[0.0]) {
                Err(Error::Unstable { step: 1, .. }) => {}
                other => panic!("{qpos:?} {qvel:?}: expected an instability, got {other:?}"),
            }
            // After a reset the environment steps as ever.
            env.reset(Some(0));
            assert!(env.step(&[0.0]).is_ok());
        }
        assert!(!log.exists(), "MuJoCo wrote {}", log.display());
        // A step from an ordinary state reports nothing.
        let mut env = env();
        env.reset(Some(3));
        for _ in 0..20 {
            env.step(&[3.0]).unwrap();
        }
    }

    #[test]
    fn reset_noise_is_bounded_and_seeded() {
        let mut env = env();
        let first = env.reset(Some(42));
        assert_eq!(first.len(), 4);
        assert!(
            first.iter().all(|v| v.abs() < RESET_NOISE_SCALE),
            "{first:?}"
        );
        assert!(first.iter().all(|v| *v != 0.0));
        // Same seed, same start; also on a fresh environment built with another seed.
        assert_eq!(env.reset(Some(42)), first);
        let mut other = InvertedPendulum::new(1234).unwrap();
        assert_eq!(other.reset(Some(42)), first);
        // Different seed, different start; None continues the stream (no repeat).
        assert_ne!(env.reset(Some(43)), first);
        env.reset(Some(42));
        assert_ne!(env.reset(None), first);
        // The constructor seed fixes the stream that reset(None) draws from.
        let a = InvertedPendulum::new(5).unwrap().reset(None);
        let b = InvertedPendulum::new(5).unwrap().reset(None);
        let c = InvertedPendulum::new(6).unwrap().reset(None);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn reset_noise_covers_its_range() {
        let mut env = env();
        env.reset(Some(0));
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for _ in 0..2000 {
            for v in env.reset(None) {
                assert!((-RESET_NOISE_SCALE..RESET_NOISE_SCALE).contains(&v));
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        assert!(lo < -0.0099 && hi > 0.0099, "noise spans only [{lo}, {hi}]");
    }

    #[test]
    fn reset_restarts_time_and_the_step_counter() {
        let mut env = env();
        env.reset(Some(9));
        for _ in 0..5 {
            env.step(&[1.0]).unwrap();
        }
        env.reset(None);
        assert_eq!(env.elapsed_steps(), 0);
        assert_eq!(env.time(), 0.0);
    }

    #[test]
    fn zero_action_from_rest_falls_after_30_steps() {
        // The tilted pole is not balanced at theta = 0 (reference fact: terminates after 30).
        let mut env = env();
        env.reset(Some(0));
        env.set_state(&[0.0, 0.0], &[0.0, 0.0]).unwrap();
        let mut rewards = 0.0;
        let mut length = 0;
        loop {
            let step = env.step(&[0.0]).unwrap();
            rewards += step.reward;
            length += 1;
            if step.done() {
                assert!(step.terminated && !step.truncated && step.obs[1] > 0.2);
                break;
            }
        }
        assert_eq!(length, 30);
        assert_eq!(rewards, 29.0);
    }

    /// A stabilising state feedback for the linearised cart-pole (gains hand-tuned; it
    /// balances from small starts with actions well inside [-3, 3]).
    fn balance(obs: &[f64]) -> f64 {
        let target = -0.001_666_7;
        1.0 * obs[0] + 20.0 * (obs[1] - target) + 1.0 * obs[2] + 3.0 * obs[3]
    }

    #[test]
    fn truncates_at_1000_steps_without_terminating() {
        let mut env = env();
        let mut obs = env.reset(Some(11));
        env.set_state(&[0.0, -0.001_666_7], &[0.0, 0.0]).unwrap();
        obs.copy_from_slice(&[0.0, -0.001_666_7, 0.0, 0.0]);
        let mut total = 0.0;
        for t in 1..=MAX_EPISODE_STEPS {
            let step = env.step(&[balance(&obs)]).unwrap();
            assert!(!step.terminated, "fell at step {t}: {step:?}");
            assert_eq!(step.truncated, t == MAX_EPISODE_STEPS, "step {t}");
            total += step.reward;
            obs = step.obs;
        }
        assert_eq!(total, 1000.0);
        assert!((obs[1] + 0.001_666_7).abs() < 1e-3, "not balanced: {obs:?}");
        // Stepping on past the limit is allowed and keeps reporting truncation.
        assert!(env.step(&[balance(&obs)]).unwrap().truncated);
    }
}
