//! The double pendulum's MuJoCo environment (host only): the rules in the parent module's
//! doc, on the embedded model [`MJCF`].

use super::*;
use crate::Error;
use crate::env::{ActionBounds, Env, Sim, Step};
use core::fmt;
use rand::Rng;
use rand_distr::StandardNormal;

/// The double-pendulum environment (Gymnasium `InvertedDoublePendulum-v5`). See the
/// module docs.
pub struct InvertedDoublePendulum {
    sim: Sim,
}

impl InvertedDoublePendulum {
    /// Compiles the embedded model and seeds the reset RNG with `seed`; the simulator
    /// starts at rest, upright.
    ///
    /// # Errors
    /// [`Error::ModelLoad`] if MuJoCo rejects the embedded model.
    pub fn new(seed: u64) -> Result<Self, Error> {
        Ok(Self {
            sim: Sim::new("inverted-double-pendulum", MJCF, seed)?,
        })
    }

    /// Current generalised positions `[x, theta1, theta2]`.
    pub fn qpos(&self) -> &[f64] {
        self.sim.data.qpos()
    }

    /// Current generalised velocities `[x_dot, omega1, omega2]`.
    pub fn qvel(&self) -> &[f64] {
        self.sim.data.qvel()
    }

    /// The tip's world position `(x, y, z)`.
    fn tip(&self) -> [f64; 3] {
        self.sim
            .data
            .site_xpos()
            .first()
            .copied()
            .unwrap_or([f64::NAN; 3])
    }

    fn current_observation(&self) -> Vec<f64> {
        let (q, v) = (self.sim.data.qpos(), self.sim.data.qvel());
        let force = self
            .sim
            .data
            .qfrc_constraint()
            .first()
            .copied()
            .unwrap_or(f64::NAN);
        let mut obs = Vec::with_capacity(OBS);
        obs.push(q[0]);
        obs.extend(q[1..].iter().map(|a| a.sin()));
        obs.extend(q[1..].iter().map(|a| a.cos()));
        obs.extend(v.iter().map(|w| w.clamp(-OBS_CLIP, OBS_CLIP)));
        obs.push(force.clamp(-OBS_CLIP, OBS_CLIP));
        obs
    }
}

impl fmt::Debug for InvertedDoublePendulum {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.sim.debug("InvertedDoublePendulum", f)
    }
}

impl Env for InvertedDoublePendulum {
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
        CONTROL_DT
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        let s = RESET_NOISE_SCALE;
        self.sim
            .reset(seed, s, |rng| rng.sample::<f64, _>(StandardNormal) * s);
        self.current_observation()
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, Error> {
        self.sim.step(action, NU, FRAME_SKIP)?;
        let [x, _, z] = self.tip();
        let terminated = z <= TIP_HEIGHT_LIMIT;
        let (w1, w2) = (self.sim.data.qvel()[1], self.sim.data.qvel()[2]);
        // Gymnasium's order of operations: 0.01 * x**2 + (y - 2)**2, 1e-3 * v1**2 + ...
        let distance_penalty = 0.01 * (x * x) + (z - 2.0) * (z - 2.0);
        let velocity_penalty = 1e-3 * (w1 * w1) + 5e-3 * (w2 * w2);
        let alive = if terminated { 0.0 } else { HEALTHY_REWARD };
        Ok(Step {
            reward: alive - distance_penalty - velocity_penalty,
            terminated,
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
    fn dimensions_bounds_and_timing() {
        let env = InvertedDoublePendulum::new(0).unwrap();
        assert_eq!((env.obs_dim(), env.action_dim()), (9, 1));
        assert_eq!(
            env.action_bounds(),
            ActionBounds {
                low: vec![-1.0],
                high: vec![1.0]
            }
        );
        assert_eq!(env.max_episode_steps(), 1000);
        assert_eq!(
            env.sim.data.model().opt().timestep * FRAME_SKIP as f64,
            CONTROL_DT
        );
    }

    /// Upright at rest the tip stands at 1.2 m: the reward is the healthy bonus less
    /// the distance penalty (1.2 − 2)² = 0.64 and the episode goes on.
    #[test]
    fn upright_at_rest_pays_the_bonus_less_the_height_penalty() {
        let mut env = InvertedDoublePendulum::new(0).unwrap();
        env.reset(Some(0));
        env.set_state(&[0.0; 3], &[0.0; 3]).unwrap();
        let step = env.step(&[0.0]).unwrap();
        assert!(!step.terminated && !step.truncated);
        assert!(
            (step.reward - (10.0 - 0.64)).abs() < 1e-3,
            "{}",
            step.reward
        );
        assert_eq!(&step.obs[3..5], &[1.0, 1.0], "cosines of upright poles");
    }

    #[test]
    fn a_fallen_pole_terminates_and_earns_no_bonus() {
        let mut env = InvertedDoublePendulum::new(0).unwrap();
        env.reset(Some(0));
        // The first pole horizontal: the tip is at height 0.
        env.set_state(&[0.0, std::f64::consts::FRAC_PI_2, 0.0], &[0.0; 3])
            .unwrap();
        let step = env.step(&[0.0]).unwrap();
        assert!(step.terminated);
        assert!(step.reward < 0.0, "{}", step.reward);
    }

    #[test]
    fn velocities_and_the_force_are_clipped_in_the_observation() {
        let mut env = InvertedDoublePendulum::new(0).unwrap();
        env.reset(Some(0));
        env.set_state(&[0.0; 3], &[50.0, -50.0, 50.0]).unwrap();
        let step = env.step(&[1.0]).unwrap();
        assert!(
            step.obs[5..].iter().all(|v| v.abs() <= OBS_CLIP),
            "{:?}",
            step.obs
        );
        assert!(
            env.qvel().iter().any(|w| w.abs() > OBS_CLIP),
            "the state itself is not clipped: {:?}",
            env.qvel()
        );
    }

    #[test]
    fn reset_noise_is_seeded_uniform_positions_and_gaussian_velocities() {
        let mut env = InvertedDoublePendulum::new(0).unwrap();
        let first = env.reset(Some(42));
        let (q, v) = (env.qpos().to_vec(), env.qvel().to_vec());
        assert!(q.iter().all(|x| x.abs() < RESET_NOISE_SCALE), "{q:?}");
        assert_eq!(env.reset(Some(42)), first);
        assert_ne!(env.reset(Some(43)), first);
        // Over many resets the velocity noise has the Gaussian's spread (std 0.1) and
        // exceeds the uniform range sometimes.
        let (mut sum_sq, mut beyond, n) = (0.0, 0, 3000);
        for _ in 0..n {
            env.reset(None);
            for w in env.qvel() {
                sum_sq += w * w;
                beyond += usize::from(w.abs() > RESET_NOISE_SCALE);
            }
        }
        let std = (sum_sq / (3 * n) as f64).sqrt();
        assert!((std - 0.1).abs() < 0.005, "velocity noise std {std}");
        assert!(beyond > 0, "no velocity beyond one standard deviation");
        assert_eq!(v.len(), 3);
    }
}
