//! The hopper's MuJoCo environment (host only): the rules in the parent module's doc, on
//! the embedded model [`MJCF`].

use super::*;
use crate::Error;
use crate::env::{ActionBounds, Env, Sim, Step};
use core::fmt;
use rand::Rng;

/// The hopper environment (Gymnasium `Hopper-v5`). See the module docs.
pub struct Hopper {
    sim: Sim,
    /// `FRAME_SKIP` times the model's timestep, computed as Gymnasium computes its `dt`.
    dt: f64,
}

impl Hopper {
    /// Compiles the embedded model and seeds the reset RNG with `seed`; the simulator
    /// starts at the rest state `qpos0`, the foot a few centimetres above the floor.
    ///
    /// # Errors
    /// [`Error::ModelLoad`] if MuJoCo rejects the embedded model.
    pub fn new(seed: u64) -> Result<Self, Error> {
        let sim = Sim::new("hopper", MJCF, seed)?;
        let dt = sim.data.model().opt().timestep * FRAME_SKIP as f64;
        Ok(Self { sim, dt })
    }

    /// Current generalised positions `[x, z, θ, θ_thigh, θ_leg, θ_foot]`.
    pub fn qpos(&self) -> &[f64] {
        self.sim.data.qpos()
    }

    /// Current generalised velocities.
    pub fn qvel(&self) -> &[f64] {
        self.sim.data.qvel()
    }

    fn current_observation(&self) -> Vec<f64> {
        let mut obs = Vec::with_capacity(OBS);
        obs.extend_from_slice(&self.sim.data.qpos()[1..]);
        obs.extend(
            self.sim
                .data
                .qvel()
                .iter()
                .map(|v| v.clamp(-OBS_CLIP, OBS_CLIP)),
        );
        obs
    }

    /// Gymnasium's `is_healthy` on the current state (comparisons are false for NaN, so
    /// a non-finite state is unhealthy).
    fn is_healthy(&self) -> bool {
        let (q, v) = (self.sim.data.qpos(), self.sim.data.qvel());
        let in_range = |s: &f64| -HEALTHY_STATE < *s && *s < HEALTHY_STATE;
        let state_ok = q[2..].iter().chain(v).all(in_range);
        let (z, angle) = (q[1], q[2]);
        state_ok && HEALTHY_Z < z && -HEALTHY_ANGLE < angle && angle < HEALTHY_ANGLE
    }
}

impl fmt::Debug for Hopper {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.sim.debug("Hopper", f)
    }
}

impl Env for Hopper {
    fn obs_dim(&self) -> usize {
        OBS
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
        self.dt
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        let s = RESET_NOISE_SCALE;
        self.sim.reset(seed, s, |rng| rng.random_range(-s..s));
        self.current_observation()
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, Error> {
        let x_before = self.sim.data.qpos()[0];
        self.sim.step(action, NU, FRAME_SKIP)?;
        let forward = (self.sim.data.qpos()[0] - x_before) / self.dt;
        let healthy = self.is_healthy();
        let alive = if healthy { HEALTHY_REWARD } else { 0.0 };
        // numpy's sum of three squares runs left to right.
        let ctrl_cost = CTRL_COST_WEIGHT * action.iter().fold(0.0, |sum, u| sum + u * u);
        Ok(Step {
            reward: (forward + alive) - ctrl_cost,
            terminated: !healthy,
            truncated: self.sim.elapsed_steps >= MAX_EPISODE_STEPS,
            obs: self.current_observation(),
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

    #[test]
    fn compiled_model_matches_gymnasium() {
        let env = Hopper::new(0).unwrap();
        let m = env.sim.data.model();
        // Gymnasium's Hopper-v5 under MuJoCo 3.17.0 (world, torso, thigh, leg, foot).
        let masses = [0.0, 3.66519143, 4.05789051, 2.7813567, 5.31557477];
        for (got, want) in m.body_mass().iter().zip(masses) {
            assert!((got - want).abs() < 1e-8, "{got} vs {want}");
        }
        assert_eq!(m.opt().timestep, 0.002);
        assert_eq!(m.qpos0(), &[0.0, 1.25, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(m.actuator_gear()[0][0], 200.0);
        assert_eq!(env.control_dt(), 0.002 * 4.0);
    }

    #[test]
    fn reset_is_seeded_and_within_the_noise() {
        let mut a = Hopper::new(1).unwrap();
        let mut b = Hopper::new(99).unwrap();
        let oa = a.reset(Some(5));
        assert_eq!(oa, b.reset(Some(5)));
        assert_ne!(oa, a.reset(Some(6)));
        assert!((oa[0] - 1.25).abs() <= RESET_NOISE_SCALE);
        for (q, q0) in a.qpos().iter().zip([0.0, 1.25, 0.0, 0.0, 0.0, 0.0]) {
            assert!((q - q0).abs() <= RESET_NOISE_SCALE);
        }
        assert!(a.qvel().iter().all(|v| v.abs() <= RESET_NOISE_SCALE));
    }

    /// Standing still and healthy pays about 1 a step less the control cost; a torso tilted
    /// past 0.2 rad terminates with no healthy reward.
    #[test]
    fn reward_and_termination_follow_the_rules() {
        let mut env = Hopper::new(0).unwrap();
        env.reset(Some(0));
        env.set_state(&[0.0, 1.25, 0.0, 0.0, 0.0, 0.0], &[0.0; 6])
            .unwrap();
        let s = env.step(&[0.5, 0.0, 0.0]).unwrap();
        assert!(!s.terminated && !s.truncated);
        assert!((s.reward - (1.0 - 1e-3 * 0.25)).abs() < 0.2, "{}", s.reward);
        env.set_state(&[0.0, 1.25, 0.3, 0.0, 0.0, 0.0], &[0.0; 6])
            .unwrap();
        let s = env.step(&[0.0; 3]).unwrap();
        assert!(s.terminated);
        assert!(s.reward.abs() < 0.5, "{}", s.reward);
        assert_eq!(s.obs.len(), 11);
    }

    #[test]
    fn the_control_cost_uses_the_action_as_given() {
        let mut a = Hopper::new(0).unwrap();
        let mut b = Hopper::new(0).unwrap();
        a.reset(Some(3));
        b.reset(Some(3));
        let (ra, rb) = (a.step(&[1.0; 3]).unwrap(), b.step(&[3.0; 3]).unwrap());
        // Same physics (MuJoCo clamps to 1), different cost: 1e-3 (27 - 3).
        assert_eq!(ra.obs, rb.obs);
        assert!((ra.reward - rb.reward - 0.024).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_refused_and_change_nothing() {
        let mut env = Hopper::new(0).unwrap();
        let obs = env.reset(Some(0));
        assert!(matches!(
            env.step(&[0.0; 2]),
            Err(Error::WrongActionLength {
                expected: 3,
                found: 2
            })
        ));
        assert!(matches!(
            env.step(&[0.0, f64::NAN, 0.0]),
            Err(Error::NonFiniteAction { index: 1, .. })
        ));
        assert!(env.set_state(&[0.0; 5], &[0.0; 6]).is_err());
        assert!(env.set_state(&[0.0; 6], &[f64::INFINITY; 6]).is_err());
        assert_eq!(env.observation(), obs);
    }
}
