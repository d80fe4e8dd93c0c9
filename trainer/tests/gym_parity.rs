//! Parity with Gymnasium: replays the trajectories recorded from Gymnasium's
//! `InvertedPendulum-v5`, `InvertedDoublePendulum-v5` and `Hopper-v5` (gymnasium 1.4.0,
//! mujoco 3.17.0) by `scripts/gym_reference.py` through perch's environments.
//!
//! For every recorded episode: the same initial state (via `set_state`), the same actions
//! (many outside the control range), then every observation must agree to [`OBS_TOLERANCE`]
//! and reward, terminated and truncated must agree exactly. The data covers termination by
//! angle, truncation at 1000 steps, clamped actions up to 1e6 and the slider's joint limit.
//!
//! Two checks:
//! - **open loop**: the whole action sequence from the initial state. The long episodes were
//!   recorded under feedback control, but replayed open loop the upright pendulum amplifies
//!   any difference by roughly e^(5 t), so this agrees only because the arithmetic is
//!   identical (same MuJoCo 3.17.0 binary as the Python wheel, which `scripts/setup.sh`
//!   provisions, and exact float parsing: serde_json's `float_roundtrip`). Measured: bit-identical.
//! - **one step**: before each step the state is re-synchronised to Gymnasium's previous
//!   observation, so each step is compared on its own; this holds for any faithful build.

use std::path::PathBuf;

use perch_tasks::{Env, InvertedPendulum};
use serde::Deserialize;

/// Largest allowed absolute difference of any observation entry.
const OBS_TOLERANCE: f64 = 1e-9;

/// One recorded episode; `A` is one step's action: `f64` for the one-actuator tasks,
/// `Vec<f64>` for the hopper.
#[derive(Debug, Deserialize)]
struct Episode<A = f64> {
    name: String,
    seed: u64,
    qpos0: Vec<f64>,
    qvel0: Vec<f64>,
    actions: Vec<A>,
    obs: Vec<Vec<f64>>,
    reward: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    /// The reset observation (recorded for tasks whose observation is not their state).
    #[serde(default)]
    obs0: Option<Vec<f64>>,
}

fn data_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/gym_inverted_pendulum_v5.jsonl")
}

fn load() -> Vec<Episode> {
    let text = std::fs::read_to_string(data_path()).expect("reference data readable");
    let mut lines = text.lines();
    let header: serde_json::Value = serde_json::from_str(lines.next().expect("header")).unwrap();
    assert_eq!(header["kind"], "header");
    assert_eq!(header["env"], "InvertedPendulum-v5");
    assert_eq!(header["mujoco"], "3.17.0");
    lines
        .map(|line| serde_json::from_str(line).expect("episode line parses"))
        .collect()
}

/// Replays every episode, re-synchronising the state to Gymnasium's before each step if
/// `resync`; returns the largest observation difference, after asserting all agreements.
fn replay(episodes: &[Episode], resync: bool) -> f64 {
    let mode = if resync { "one step" } else { "open loop" };
    let mut env = InvertedPendulum::new(0).unwrap();
    let mut max_abs_diff = 0.0_f64;
    let mut steps = 0;
    let mut bit_identical = 0;
    for ep in episodes {
        let n = ep.actions.len();
        assert!(
            [
                ep.obs.len(),
                ep.reward.len(),
                ep.terminated.len(),
                ep.truncated.len()
            ]
            .iter()
            .all(|&len| len == n),
            "{}: ragged record",
            ep.name
        );
        env.reset(Some(ep.seed));
        env.set_state(&ep.qpos0, &ep.qvel0).unwrap();
        for (t, action) in ep.actions.iter().enumerate() {
            if resync && t > 0 {
                let previous = &ep.obs[t - 1];
                env.set_state(&previous[..2], &previous[2..]).unwrap();
            }
            let step = env.step(&[*action]).unwrap();
            let context = format!(
                "{mode}: {} seed {} step {t} action {action}",
                ep.name, ep.seed
            );
            for (ours, theirs) in step.obs.iter().zip(&ep.obs[t]) {
                let diff = (ours - theirs).abs();
                max_abs_diff = max_abs_diff.max(diff);
                assert!(
                    diff <= OBS_TOLERANCE,
                    "{context}: obs {:?} vs {:?}",
                    step.obs,
                    ep.obs[t]
                );
            }
            if step.obs == ep.obs[t] {
                bit_identical += 1;
            }
            assert_eq!(step.obs.len(), 4, "{context}");
            assert_eq!(step.reward, ep.reward[t], "{context}: reward");
            assert_eq!(step.terminated, ep.terminated[t], "{context}: terminated");
            assert_eq!(step.truncated, ep.truncated[t], "{context}: truncated");
            steps += 1;
        }
        let last = n - 1;
        assert!(
            ep.terminated[last] || ep.truncated[last],
            "{}: episode did not end",
            ep.name
        );
    }
    eprintln!(
        "gym parity ({mode}): {} episodes, {steps} steps, max |obs difference| = \
         {max_abs_diff:e}, {bit_identical} steps bit-identical",
        episodes.len()
    );
    max_abs_diff
}

#[test]
fn open_loop_replay_matches_gymnasium() {
    let episodes = load();
    assert!(replay(&episodes, false) <= OBS_TOLERANCE);
}

#[test]
fn one_step_replay_matches_gymnasium() {
    let episodes = load();
    assert!(replay(&episodes, true) <= OBS_TOLERANCE);
}

#[test]
fn reference_data_exercises_what_it_claims() {
    let episodes = load();
    assert!(episodes.len() >= 10, "only {} episodes", episodes.len());
    let truncated = episodes
        .iter()
        .filter(|ep| *ep.truncated.last().unwrap())
        .count();
    let terminated = episodes
        .iter()
        .filter(|ep| *ep.terminated.last().unwrap())
        .count();
    assert!(
        truncated >= 1 && terminated >= 5,
        "{truncated} truncated, {terminated} terminated"
    );
    let clamped = episodes
        .iter()
        .flat_map(|ep| &ep.actions)
        .filter(|a| a.abs() > 3.0)
        .count();
    assert!(clamped >= 10, "only {clamped} out-of-range actions");
    let at_wall = episodes
        .iter()
        .flat_map(|ep| &ep.obs)
        .any(|o| o[0].abs() > 1.0);
    assert!(at_wall, "no trajectory reaches the slider limit");
}

/// A recorded step's action as the slice the environment takes.
trait AsAction {
    fn as_action(&self) -> &[f64];
}

impl AsAction for f64 {
    fn as_action(&self) -> &[f64] {
        core::slice::from_ref(self)
    }
}

impl AsAction for Vec<f64> {
    fn as_action(&self) -> &[f64] {
        self
    }
}

/// Reads the episodes of `file` (in `tests/data/`), checking that its header names `env`.
fn load_task<A: serde::de::DeserializeOwned>(file: &str, env: &str) -> Vec<Episode<A>> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/data")
        .join(file);
    let text = std::fs::read_to_string(path).expect("reference data readable");
    let mut lines = text.lines();
    let header: serde_json::Value = serde_json::from_str(lines.next().unwrap()).unwrap();
    assert_eq!(header["env"], env);
    assert_eq!(header["mujoco"], "3.17.0");
    lines.map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// Replays every episode open loop from its recorded reset state: the reset observation
/// and every step's observation to [`OBS_TOLERANCE`], rewards to 1e-9, the flags exactly.
/// For tasks whose observation is not their state (so the one-step re-synchronisation
/// does not apply).
fn open_loop<A: AsAction>(env: &mut dyn Env, episodes: &[Episode<A>], label: &str) {
    let (mut max_obs, mut max_reward, mut steps, mut identical) = (0.0f64, 0.0f64, 0, 0);
    for ep in episodes {
        env.reset(Some(ep.seed));
        env.set_state(&ep.qpos0, &ep.qvel0).unwrap();
        let obs0 = ep.obs0.as_ref().expect("reset observation recorded");
        let diff0 = env
            .observation()
            .iter()
            .zip(obs0)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(diff0 <= OBS_TOLERANCE, "{}: reset observation", ep.name);
        for (t, action) in ep.actions.iter().enumerate() {
            let step = env.step(action.as_action()).unwrap();
            let context = format!("{label}: {} seed {} step {t}", ep.name, ep.seed);
            assert_eq!(step.obs.len(), env.obs_dim(), "{context}");
            for (ours, theirs) in step.obs.iter().zip(&ep.obs[t]) {
                max_obs = max_obs.max((ours - theirs).abs());
            }
            assert!(
                max_obs <= OBS_TOLERANCE,
                "{context}: obs {:?} vs {:?}",
                step.obs,
                ep.obs[t]
            );
            max_reward = max_reward.max((step.reward - ep.reward[t]).abs());
            assert!(
                max_reward <= 1e-9,
                "{context}: reward {} vs {}",
                step.reward,
                ep.reward[t]
            );
            assert_eq!(step.terminated, ep.terminated[t], "{context}: terminated");
            assert_eq!(step.truncated, ep.truncated[t], "{context}: truncated");
            identical += usize::from(step.obs == ep.obs[t] && step.reward == ep.reward[t]);
            steps += 1;
        }
    }
    eprintln!(
        "gym parity ({label}, open loop): {} episodes, {steps} steps, max |obs difference| = \
         {max_obs:e}, max |reward difference| = {max_reward:e}, {identical} steps bit-identical",
        episodes.len()
    );
}

/// InvertedDoublePendulum-v5 (`gym_inverted_double_pendulum_v5.jsonl`, made by
/// `scripts/gym_reference.py --task inverted-double-pendulum`), open loop.
mod double_pendulum {
    use super::*;
    use perch_tasks::InvertedDoublePendulum;

    fn load() -> Vec<Episode> {
        load_task(
            "gym_inverted_double_pendulum_v5.jsonl",
            "InvertedDoublePendulum-v5",
        )
    }

    #[test]
    fn open_loop_replay_matches_gymnasium() {
        let mut env = InvertedDoublePendulum::new(0).unwrap();
        open_loop(&mut env, &load(), "double pendulum");
    }

    #[test]
    fn reference_data_exercises_what_it_claims() {
        let episodes = load();
        let ended = |ep: &Episode, truncated: bool| {
            if truncated {
                *ep.truncated.last().unwrap()
            } else {
                *ep.terminated.last().unwrap()
            }
        };
        let long_up = episodes
            .iter()
            .filter(|ep| ep.actions.len() == 1000 && ended(ep, true) && !ended(ep, false))
            .count();
        assert!(long_up >= 2, "{long_up} episodes balanced for 1,000 steps");
        assert!(episodes.iter().filter(|ep| ended(ep, false)).count() >= 9);
        let clamped = episodes
            .iter()
            .flat_map(|ep| &ep.actions)
            .filter(|a| a.abs() > 1.0)
            .count();
        assert!(clamped >= 10, "only {clamped} out-of-range actions");
        let at_wall = episodes
            .iter()
            .flat_map(|ep| &ep.obs)
            .any(|o| o[0].abs() > 0.99);
        assert!(at_wall, "no trajectory reaches the slider's limit");
    }
}

/// Hopper-v5 (`gym_hopper_v5.jsonl`, made by `scripts/gym_reference.py --task hopper`),
/// open loop: contacts with the floor, three actuators, out-of-range actions.
mod hopper {
    use super::*;
    use perch_tasks::Hopper;

    fn load() -> Vec<Episode<Vec<f64>>> {
        load_task("gym_hopper_v5.jsonl", "Hopper-v5")
    }

    #[test]
    fn open_loop_replay_matches_gymnasium() {
        let mut env = Hopper::new(0).unwrap();
        open_loop(&mut env, &load(), "hopper");
    }

    #[test]
    fn reference_data_exercises_what_it_claims() {
        let episodes = load();
        let last = |flags: &[bool]| *flags.last().unwrap();
        let stood = episodes
            .iter()
            .filter(|ep| ep.actions.len() == 1000 && last(&ep.truncated) && !last(&ep.terminated))
            .count();
        assert!(stood >= 2, "{stood} episodes stood for 1,000 steps");
        assert!(episodes.iter().filter(|ep| last(&ep.terminated)).count() >= 9);
        assert!(
            episodes
                .iter()
                .any(|ep| last(&ep.terminated) && ep.actions.len() > 300),
            "no late termination"
        );
        let clamped = episodes
            .iter()
            .flat_map(|ep| &ep.actions)
            .flatten()
            .filter(|a| a.abs() > 1.0)
            .count();
        assert!(clamped >= 10, "only {clamped} out-of-range actions");
        // Falls: the torso tilted out of its healthy range (observation 1 is its angle).
        let fell = episodes
            .iter()
            .filter(|ep| ep.obs.last().is_some_and(|o| o[1].abs() >= 0.2))
            .count();
        assert!(
            fell >= 5,
            "only {fell} episodes end with the torso tilted over"
        );
    }
}
