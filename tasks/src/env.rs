//! The [`Env`] trait every task's MuJoCo environment implements, and the helpers they
//! share (stepping with instability checks, state writes, input checks, MuJoCo's log).
//!
//! Each environment reproduces a Gymnasium MuJoCo environment (same compiled model, same
//! step, reward, termination, truncation and reset rules) so that returns are comparable
//! with published results; perch-trainer's `tests/gym_parity.rs` holds every task to
//! Gymnasium's recorded trajectories.
//!
//! Invariants every implementation keeps:
//! - state is MuJoCo's own `f64` `qpos`/`qvel`; observations are `f64` and the caller decides
//!   when to narrow them;
//! - a method that returns an [`Error`] has changed nothing (inputs are validated first), and
//!   non-finite actions or states never reach MuJoCo — except [`Error::Unstable`]: a step
//!   whose simulation MuJoCo found unstable (its warning counters for bad positions,
//!   velocities or accelerations rose) is reported as that error, never as a silent
//!   restart, and leaves MuJoCo's own reset state behind, so the caller ends the episode;
//! - MuJoCo's messages never reach stdout or a log file (`MUJOCO_LOG.TXT` is not
//!   written): warnings surface as typed errors, and a fatal MuJoCo error is printed on
//!   stderr before MuJoCo ends the process;
//! - the environment's randomness comes only from its own RNG, seeded at construction and
//!   re-seeded by `reset(Some(seed))`, so a seed fixes the whole trajectory.

use crate::Error;
use mujoco_rs::prelude::{MjData, MjLogMessage, MjModel, MjtLogLevel, MjtWarning};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::io::Write as _;

/// What every task's environment keeps: MuJoCo's data, the reset RNG and the steps since
/// the last reset, with the operations all tasks share; a task adds its rules (reset
/// noise, observation, reward, termination).
pub(crate) struct Sim {
    pub(crate) data: MjData<Box<MjModel>>,
    pub(crate) rng: Pcg64,
    pub(crate) elapsed_steps: usize,
}

impl Sim {
    /// Compiles task `task`'s model `mjcf` (after [`quiet_mujoco`]), computes what follows
    /// from the rest state (`mj_forward`) and seeds the reset RNG with `seed`.
    pub(crate) fn new(task: &'static str, mjcf: &str, seed: u64) -> Result<Self, Error> {
        quiet_mujoco();
        let model = MjModel::from_xml_string(mjcf).map_err(|e| Error::ModelLoad {
            task,
            message: e.to_string(),
        })?;
        let mut data = MjData::new(Box::new(model));
        data.forward();
        Ok(Self {
            data,
            rng: Pcg64::seed_from_u64(seed),
            elapsed_steps: 0,
        })
    }

    /// Gymnasium's reset: re-seeds the RNG if `seed` is given (`reset(seed=...)`),
    /// `mj_resetData`, the step count to 0; then `qpos = qpos0 + U[-scale, scale)` entry by
    /// entry and, after all of them (Gymnasium's draw order), each velocity from
    /// `velocity_noise`; then `mj_forward`.
    pub(crate) fn reset(
        &mut self,
        seed: Option<u64>,
        scale: f64,
        mut velocity_noise: impl FnMut(&mut Pcg64) -> f64,
    ) {
        use rand::Rng;
        if let Some(seed) = seed {
            self.rng = Pcg64::seed_from_u64(seed);
        }
        self.data.reset();
        self.elapsed_steps = 0;
        let rng = &mut self.rng;
        let qpos: Vec<f64> = (self.data.model().qpos0().iter())
            .map(|q0| q0 + rng.random_range(-scale..scale))
            .collect();
        let qvel: Vec<f64> = (0..self.data.qvel().len())
            .map(|_| velocity_noise(rng))
            .collect();
        write_state(&mut self.data, &qpos, &qvel);
    }

    /// One environment step: checks `action` (length `nu`, finite), counts the step and
    /// runs `frame_skip` physics steps with the instability checks ([`advance`]).
    pub(crate) fn step(
        &mut self,
        action: &[f64],
        nu: usize,
        frame_skip: usize,
    ) -> Result<(), Error> {
        check_action(action, nu)?;
        self.elapsed_steps += 1;
        advance(&mut self.data, action, frame_skip, self.elapsed_steps)
    }

    /// Gymnasium's `set_state`, after checking both vectors against the model's sizes.
    pub(crate) fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), Error> {
        check_state("qpos", qpos, self.data.qpos().len())?;
        check_state("qvel", qvel, self.data.qvel().len())?;
        write_state(&mut self.data, qpos, qvel);
        Ok(())
    }

    /// A `Debug` rendering under the task type's `name`.
    pub(crate) fn debug(&self, name: &str, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct(name)
            .field("qpos", &self.data.qpos())
            .field("qvel", &self.data.qvel())
            .field("elapsed_steps", &self.elapsed_steps)
            .finish_non_exhaustive()
    }
}

/// MuJoCo's warnings that mean the simulation became unstable, with the names
/// [`Error::Unstable`] gives them.
const INSTABILITY_WARNINGS: [(MjtWarning, &str); 3] = [
    (MjtWarning::mjWARN_BADQPOS, "bad qpos"),
    (MjtWarning::mjWARN_BADQVEL, "bad qvel"),
    (MjtWarning::mjWARN_BADQACC, "bad qacc"),
];

/// The counts of MuJoCo's [`INSTABILITY_WARNINGS`] in `data`, to compare before and after
/// a step with [`check_stable`].
pub(crate) fn instability_counts(data: &MjData<Box<MjModel>>) -> [i32; 3] {
    let stats = data.warning();
    INSTABILITY_WARNINGS.map(|(w, _)| stats[w as usize].number)
}

/// `Err(Error::Unstable)` if any instability warning of `data` rose since `before`
/// (taken with [`instability_counts`]); `step` is the environment step just taken.
pub(crate) fn check_stable(
    data: &MjData<Box<MjModel>>,
    before: &[i32; 3],
    step: usize,
) -> Result<(), Error> {
    let stats = data.warning();
    for ((w, name), was) in INSTABILITY_WARNINGS.iter().zip(before) {
        let stat = &stats[*w as usize];
        if stat.number != *was {
            return Err(Error::Unstable {
                warning: name,
                dof: stat.lastinfo,
                step,
            });
        }
    }
    Ok(())
}

/// Checks that `action` has `expected` entries, all finite ([`Error::WrongActionLength`],
/// [`Error::NonFiniteAction`]), before it goes near MuJoCo.
pub(crate) fn check_action(action: &[f64], expected: usize) -> Result<(), Error> {
    if action.len() != expected {
        return Err(Error::WrongActionLength {
            expected,
            found: action.len(),
        });
    }
    match action.iter().position(|a| !a.is_finite()) {
        Some(index) => Err(Error::NonFiniteAction {
            index,
            value: action[index],
        }),
        None => Ok(()),
    }
}

/// Writes a checked `action` into `ctrl` unclamped (MuJoCo applies the actuators' ctrl
/// limits, as under Gymnasium) and runs `frame_skip` physics steps, checking after each
/// that the simulation stayed stable; `step` is the environment step being taken.
pub(crate) fn advance(
    data: &mut MjData<Box<MjModel>>,
    action: &[f64],
    frame_skip: usize,
    step: usize,
) -> Result<(), Error> {
    data.ctrl_mut().copy_from_slice(action);
    let before = instability_counts(data);
    for _ in 0..frame_skip {
        data.step();
        check_stable(data, &before, step)?;
    }
    Ok(())
}

/// The actuators' control ranges as the action space's bounds.
pub(crate) fn ctrl_bounds(data: &MjData<Box<MjModel>>) -> ActionBounds {
    let ranges = data.model().actuator_ctrlrange();
    ActionBounds {
        low: ranges.iter().map(|r| r[0]).collect(),
        high: ranges.iter().map(|r| r[1]).collect(),
    }
}

/// Writes `qpos` and `qvel` into `data` and recomputes what follows from them
/// (`mj_forward`), as Gymnasium's `set_state` does.
pub(crate) fn write_state(data: &mut MjData<Box<MjModel>>, qpos: &[f64], qvel: &[f64]) {
    data.qpos_mut().copy_from_slice(qpos);
    data.qvel_mut().copy_from_slice(qvel);
    data.forward();
}

/// Routes MuJoCo's messages away from stdout and `MUJOCO_LOG.TXT` (see the module doc);
/// every task's constructor calls it before it touches MuJoCo, so it runs once, before
/// any thread uses MuJoCo.
pub(crate) fn quiet_mujoco() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // SAFETY: every use of MuJoCo in this crate starts in a task constructor, which
        // calls this first; `call_once` makes any other thread wait here until the
        // handler is set, so no thread uses MuJoCo while it is installed.
        unsafe { mujoco_rs::prelude::set_log_handler(mujoco_message) };
    });
}

/// The MuJoCo message handler: errors (after which MuJoCo ends the process) are printed
/// on stderr; warnings and information are dropped, instabilities being reported by
/// [`check_stable`] instead.
fn mujoco_message(message: &MjLogMessage) {
    if message.level() == MjtLogLevel::mjLOG_ERROR {
        let _ = writeln!(std::io::stderr(), "MuJoCo error: {}", message.subject());
    }
}

/// Checks that `values` has `expected` entries, all finite.
pub(crate) fn check_state(
    part: &'static str,
    values: &[f64],
    expected: usize,
) -> Result<(), Error> {
    if values.len() != expected {
        return Err(Error::WrongStateLength {
            part,
            expected,
            found: values.len(),
        });
    }
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFiniteState {
            part,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// What one environment step returns: the observation after the step and its outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observation after the step, length [`Env::obs_dim`].
    pub obs: Vec<f64>,
    /// Reward earned by this step.
    pub reward: f64,
    /// The task reached a terminal state (the bootstrap must be masked).
    pub terminated: bool,
    /// The episode hit the time limit (the bootstrap must *not* be masked). Set, as
    /// Gymnasium's `TimeLimit` does, whenever the step count reaches
    /// [`Env::max_episode_steps`], independently of `terminated`.
    pub truncated: bool,
}

impl Step {
    /// Whether the episode is over for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Per-dimension bounds of the action space (`low[i] <= high[i]`).
///
/// These are the actuators' control ranges: actions outside them are legal and are clamped
/// by MuJoCo, exactly as in Gymnasium.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionBounds {
    /// Lower bound of each action entry.
    pub low: Vec<f64>,
    /// Upper bound of each action entry.
    pub high: Vec<f64>,
}

/// A simulated control task with Gymnasium's `reset`/`step` semantics.
///
/// An episode starts with [`reset`](Env::reset); [`step`](Env::step) may also be called after
/// the episode has ended (the simulation simply continues and `truncated` stays set), but
/// training code should reset once [`Step::done`] is true.
pub trait Env: Send {
    /// Number of observation entries.
    fn obs_dim(&self) -> usize;

    /// Number of action entries.
    fn action_dim(&self) -> usize;

    /// Bounds of the action space (the actuators' control ranges).
    fn action_bounds(&self) -> ActionBounds;

    /// Length of an episode before it is truncated.
    fn max_episode_steps(&self) -> usize;

    /// Simulated time covered by one [`step`](Env::step), in seconds.
    fn control_dt(&self) -> f64;

    /// Starts a new episode and returns its first observation.
    ///
    /// `Some(seed)` re-seeds the environment's RNG first (like Gymnasium's
    /// `reset(seed=...)`); `None` continues the current RNG stream.
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64>;

    /// Applies `action` for [`control_dt`](Env::control_dt) seconds.
    ///
    /// # Errors
    /// [`Error::WrongActionLength`] or [`Error::NonFiniteAction`]; the state is untouched then.
    /// [`Error::Unstable`] if the simulation became unstable during the step; the state is
    /// then MuJoCo's reset state, and the episode is over.
    fn step(&mut self, action: &[f64]) -> Result<Step, Error>;

    /// The observation of the current state (what [`reset`](Env::reset) and
    /// [`step`](Env::step) return), e.g. after [`set_state`](Env::set_state).
    fn observation(&self) -> Vec<f64>;

    /// Overwrites the simulator's positions and velocities (and recomputes derived
    /// quantities), like Gymnasium's `set_state`. The step counter is left alone.
    ///
    /// # Errors
    /// [`Error::WrongStateLength`] or [`Error::NonFiniteState`]; the state is untouched then.
    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), Error>;
}
