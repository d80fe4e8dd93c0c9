//! The host simulator: a [`ControlLoop`] driving a MuJoCo task from perch-tasks.
//!
//! - [`MujocoPlant`] is the plant: it narrows MuJoCo's `f64` observation to `f32` on
//!   read and widens the loop's `f32` action to `f64` on write; each write advances the
//!   simulation by the task's control period (0.04 s for the inverted pendulum). A
//!   terminated step is a *fall*: the runner counts it and resets the task with the next
//!   seed (`seed + falls`), and the run goes on. Gymnasium's time-limit truncation is a
//!   training artefact and is ignored: a deployed controller runs until it is stopped.
//! - Time: the loop's [`Clock`] is a monotonic clock in nanoseconds ([`WallClock`] in the
//!   binary), so compute times are real. By default ([`Pacing::Fast`]) the simulation
//!   runs as fast as possible: before each tick the schedule is re-anchored at "now",
//!   so no tick is ever late and overruns still mean a compute time over the period.
//!   With [`Pacing::Realtime`] the runner sleeps until each release, and late ticks and
//!   missed slots are real. The simulated time of tick `k` is `k · period`, independent
//!   of the wall clock. Tests drive the same runner with a virtual clock (any [`Pace`]).
//! - The CSV log has one row per tick, written whatever happened (guarded faults
//!   included), with no wall-clock column: the same blob and seed give the same bytes
//!   (with the wall clock, the `late` and `overrun` columns stay 0 unless a tick really
//!   overran the 40 ms period).
//!
//! - An environment step error (a MuJoCo simulation gone unstable, or any other error of
//!   `Env::step`) is not a plant fault the loop can ride out: the simulated world is no
//!   longer valid. [`MujocoPlant`] keeps the error and [`run`] stops at that tick with
//!   [`RunError::Env`] naming it (the tick is still logged).
//!
//! Invariant: [`run`] writes exactly one log row per tick it runs and its report's counters
//! are the loop's [`Stats`]; nothing here panics (I/O and environment errors are returned).

use crate::control::{ControlLoop, Fault, TickRecord};
use crate::plant::{Clock, Plant, PlantFailure, Policy};
use crate::stats::Stats;
use perch_tasks::Env;
use std::boxed::Box;
use std::io::{self, Write};
use std::string::{String, ToString};
use std::time::{Duration, Instant};
use std::vec::Vec;

/// A task the runner can restart after a fall.
pub trait Episodic {
    /// Whether the last write ended the episode by termination (a fall).
    fn fell(&self) -> bool;
    /// Starts the next episode (the next seed), clearing [`Episodic::fell`].
    fn restart(&mut self);
    /// Episodes started so far, minus one (0 during the first).
    fn episode(&self) -> u64;
    /// The error that broke the simulation, if a write failed for a reason the run cannot
    /// go on from (taken: a second call returns `None`). Plants without one never break.
    fn take_error(&mut self) -> Option<perch_tasks::Error> {
        None
    }
}

/// A MuJoCo environment as a plant (module doc). `OBS`/`ACT` must match the task's.
pub struct MujocoPlant<const OBS: usize, const ACT: usize> {
    env: Box<dyn Env>,
    obs: Vec<f64>,
    seed: u64,
    episode: u64,
    fell: bool,
    error: Option<perch_tasks::Error>,
}

impl<const OBS: usize, const ACT: usize> MujocoPlant<OBS, ACT> {
    /// Builds task `task` (e.g. `"inverted-pendulum"`) and resets it with `seed`.
    ///
    /// # Errors
    /// perch-trainer's error for an unknown task or a model that fails to load, or a
    /// message if the task's dimensions are not `OBS` and `ACT`.
    pub fn new(task: &str, seed: u64) -> Result<Self, String> {
        let env = perch_tasks::make_env(task, seed).map_err(|e| e.to_string())?;
        Self::from_env(env, seed).map_err(|e| std::format!("task {task} {e}"))
    }

    /// Wraps an environment already built, resetting it with `seed`.
    ///
    /// # Errors
    /// A message if the environment's dimensions are not `OBS` and `ACT`.
    pub fn from_env(mut env: Box<dyn Env>, seed: u64) -> Result<Self, String> {
        if env.obs_dim() != OBS || env.action_dim() != ACT {
            return Err(std::format!(
                "has {} observations and {} actions, this build runs {OBS} and {ACT}",
                env.obs_dim(),
                env.action_dim()
            ));
        }
        let obs = env.reset(Some(seed));
        Ok(Self {
            env,
            obs,
            seed,
            episode: 0,
            fell: false,
            error: None,
        })
    }

    /// The task's control period in nanoseconds (rounded).
    pub fn period_ns(&self) -> u64 {
        (self.env.control_dt() * 1e9).round() as u64
    }

    /// The current observation as MuJoCo has it (`f64`).
    pub fn observation(&self) -> &[f64] {
        &self.obs
    }
}

impl<const OBS: usize, const ACT: usize> Plant<OBS, ACT> for MujocoPlant<OBS, ACT> {
    fn read(&mut self) -> Result<[f32; OBS], PlantFailure> {
        if self.obs.len() != OBS {
            return Err(PlantFailure);
        }
        let mut out = [0.0f32; OBS];
        for (o, x) in out.iter_mut().zip(&self.obs) {
            *o = *x as f32; // round to nearest: the sensor's f32 reading
        }
        Ok(out)
    }

    fn write(&mut self, action: &[f32; ACT]) -> Result<(), PlantFailure> {
        let wide = action.map(f64::from);
        let step = self.env.step(&wide).map_err(|e| {
            self.error = Some(e);
            PlantFailure
        })?;
        self.obs = step.obs;
        self.fell = step.terminated;
        Ok(())
    }
}

impl<const OBS: usize, const ACT: usize> Episodic for MujocoPlant<OBS, ACT> {
    fn fell(&self) -> bool {
        self.fell
    }
    fn restart(&mut self) {
        self.episode = self.episode.saturating_add(1);
        self.obs = self.env.reset(Some(self.seed.wrapping_add(self.episode)));
        self.fell = false;
    }
    fn episode(&self) -> u64 {
        self.episode
    }
    fn take_error(&mut self) -> Option<perch_tasks::Error> {
        self.error.take()
    }
}

/// A clock the runner can wait on.
pub trait Pace: Clock {
    /// Returns once `now() >= t` (a real clock sleeps; a virtual one jumps).
    fn sleep_until(&mut self, t: u64);
}

/// Monotonic wall-clock time in nanoseconds since construction ([`Instant`]).
#[derive(Debug, Clone, Copy)]
pub struct WallClock {
    origin: Instant,
}

impl WallClock {
    /// A clock reading 0 now.
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for WallClock {
    fn now(&mut self) -> u64 {
        u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

impl Pace for WallClock {
    fn sleep_until(&mut self, t: u64) {
        if let Some(wait) = t.checked_sub(self.now()).filter(|&w| w > 0) {
            std::thread::sleep(Duration::from_nanos(wait));
        }
    }
}

/// How ticks are released.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// Back to back, the schedule re-anchored before each tick (never late).
    Fast,
    /// At `t0 + k·period` on the clock, sleeping in between.
    Realtime,
}

/// What to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunConfig {
    /// Ticks to run (`seconds / period`).
    pub ticks: u64,
    /// Simulated seconds per tick (the task's control period), for the log and report.
    pub dt: f64,
    /// How ticks are released.
    pub pacing: Pacing,
}

/// Nearest-rank percentiles of the compute times, in clock ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Percentiles {
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// Maximum.
    pub max: u64,
}

impl Percentiles {
    /// The percentiles of `values` (sorted in place); all zero for no values.
    pub fn of(values: &mut [u64]) -> Self {
        values.sort_unstable();
        let rank = |p: usize| -> u64 {
            // Nearest rank: the smallest value with at least p% of values <= it.
            let n = values.len();
            let k = p.saturating_mul(n).div_ceil(100);
            values.get(k.saturating_sub(1)).copied().unwrap_or(0)
        };
        Self {
            p50: rank(50),
            p99: rank(99),
            max: values.last().copied().unwrap_or(0),
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// Ticks run.
    pub ticks: u64,
    /// Simulated seconds (`ticks · dt`).
    pub sim_seconds: f64,
    /// Simulated seconds of ticks that did not end in a fall.
    pub balanced_seconds: f64,
    /// Longest run of ticks without a fall, in simulated seconds.
    pub longest_balanced_seconds: f64,
    /// Terminations (each followed by a reset with the next seed).
    pub falls: u64,
    /// The loop's statistics (faults by kind, late ticks, overruns, ...).
    pub stats: Stats,
    /// Compute-time percentiles, in clock ticks (nanoseconds for [`WallClock`]).
    pub compute: Percentiles,
}

/// The log's header row for `OBS` observations and `ACT` actions.
pub fn log_header<const OBS: usize, const ACT: usize>() -> String {
    let mut h = String::from("tick,episode,t");
    for i in 0..OBS {
        h.push_str(&std::format!(",obs{i}"));
    }
    for i in 0..ACT {
        h.push_str(&std::format!(",action{i}"));
    }
    h.push_str(",fault,write_failed,late,overrun");
    h
}

/// A tick's fault as a short code: `ok`, `read`, `nonfinite<i>`, `range<i>`,
/// `action<i>` (the firmware prints the same codes).
pub fn fault_code(fault: Option<Fault>) -> String {
    match fault {
        None => "ok".into(),
        Some(Fault::ReadFailed) => "read".into(),
        Some(Fault::NonFinite { index }) => std::format!("nonfinite{index}"),
        Some(Fault::OutOfRange { index }) => std::format!("range{index}"),
        Some(Fault::BadAction { index }) => std::format!("action{index}"),
    }
}

/// Writes one log row. Floats use Rust's shortest round-trip formatting, so the `f32`
/// values read back to the same bits.
fn log_row<const OBS: usize, const ACT: usize>(
    w: &mut dyn Write,
    r: &TickRecord<OBS, ACT>,
    episode: u64,
    dt: f64,
) -> io::Result<()> {
    write!(w, "{},{},{:.3}", r.tick, episode, r.tick as f64 * dt)?;
    for x in &r.obs {
        write!(w, ",{x}")?;
    }
    for a in &r.action {
        write!(w, ",{a}")?;
    }
    writeln!(
        w,
        ",{},{},{},{}",
        fault_code(r.fault),
        u8::from(r.write_failed),
        u8::from(r.late),
        u8::from(r.overrun)
    )
}

/// Where [`run`] writes: the CSV log and the raw observations (little-endian `f32`s as
/// read, one row of `OBS` per tick: the firmware's replay format). Either may be absent.
#[derive(Default)]
pub struct Outputs<'a> {
    /// The CSV log (header first).
    pub log: Option<&'a mut dyn Write>,
    /// The raw observation record.
    pub observations: Option<&'a mut dyn Write>,
}

/// Why [`run`] stopped before its last tick.
#[derive(Debug)]
pub enum RunError {
    /// Writing the log or the observation record failed.
    Io(io::Error),
    /// The environment's step failed (module doc); the run stopped at this tick.
    Env {
        /// The tick whose write failed (from 0).
        tick: u64,
        /// Simulated seconds at that tick.
        seconds: f64,
        /// The environment's error.
        error: perch_tasks::Error,
    },
}

impl core::fmt::Display for RunError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        // Each variant shows its cause here, so `source` returns none (printed once).
        match self {
            RunError::Io(e) => write!(f, "writing the simulator's output: {e}"),
            RunError::Env {
                tick,
                seconds,
                error,
            } => write!(
                f,
                "the simulation failed at tick {tick} ({seconds:.2} s simulated): {error}"
            ),
        }
    }
}

impl core::error::Error for RunError {}

impl From<io::Error> for RunError {
    fn from(e: io::Error) -> Self {
        RunError::Io(e)
    }
}

/// Runs `control` against `plant` for `config.ticks` ticks, timed by `clock` (module doc).
///
/// # Errors
/// [`RunError::Io`] from one of the outputs, or [`RunError::Env`] when the plant's
/// environment fails ([`Episodic::take_error`]); the run stops there.
pub fn run<A, P, C, const OBS: usize, const ACT: usize>(
    control: &mut ControlLoop<A, OBS, ACT>,
    plant: &mut P,
    clock: &mut C,
    config: RunConfig,
    mut out: Outputs<'_>,
) -> Result<Report, RunError>
where
    A: Policy<OBS, ACT>,
    P: Plant<OBS, ACT> + Episodic,
    C: Pace,
{
    if let Some(log) = out.log.as_deref_mut() {
        writeln!(log, "{}", log_header::<OBS, ACT>())?;
    }
    // At most 2^20 ticks (8 MiB, 11.6 simulated hours of the pendulum) reserved up front:
    // `ticks` comes from the user's `--seconds`, and reserving a huge one would abort. The
    // vector grows by 8 bytes a tick from there.
    const RESERVE_MAX: usize = 1 << 20;
    let mut compute = Vec::with_capacity(
        usize::try_from(config.ticks)
            .unwrap_or(RESERVE_MAX)
            .min(RESERVE_MAX),
    );
    let (mut falls, mut balanced, mut streak, mut longest) = (0u64, 0u64, 0u64, 0u64);
    if config.pacing == Pacing::Realtime {
        control.start(clock.now());
    }
    for _ in 0..config.ticks {
        match config.pacing {
            Pacing::Fast => control.start(clock.now()),
            Pacing::Realtime => {
                if let Some(t) = control.next_release() {
                    clock.sleep_until(t);
                }
            }
        }
        let episode = plant.episode();
        let r = control.tick(plant, clock);
        compute.push(r.compute);
        if let Some(log) = out.log.as_deref_mut() {
            log_row(log, &r, episode, config.dt)?;
        }
        if let Some(o) = out.observations.as_deref_mut() {
            for x in &r.obs {
                o.write_all(&x.to_le_bytes())?;
            }
        }
        if let Some(error) = plant.take_error() {
            if let Some(log) = out.log.as_deref_mut() {
                // The environment's error is the one to report; a failing flush on top of
                // it would hide it, so the flush is best effort here.
                let _ = log.flush();
            }
            return Err(RunError::Env {
                tick: r.tick,
                seconds: r.tick as f64 * config.dt,
                error,
            });
        }
        if plant.fell() {
            falls = falls.saturating_add(1);
            streak = 0;
            plant.restart();
            control.reset_action();
        } else {
            balanced = balanced.saturating_add(1);
            streak = streak.saturating_add(1);
            longest = longest.max(streak);
        }
    }
    if let Some(log) = out.log.as_deref_mut() {
        log.flush()?;
    }
    let seconds = |n: u64| n as f64 * config.dt;
    Ok(Report {
        ticks: config.ticks,
        sim_seconds: seconds(config.ticks),
        balanced_seconds: seconds(balanced),
        longest_balanced_seconds: seconds(longest),
        falls,
        stats: *control.stats(),
        compute: Percentiles::of(&mut compute),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use perch_tasks::{ActionBounds, Step};

    /// A 4-observation, 1-action environment whose step number `fail_at` (from 0) fails.
    struct Breaks {
        steps: u64,
        fail_at: u64,
    }

    impl Env for Breaks {
        fn obs_dim(&self) -> usize {
            4
        }
        fn action_dim(&self) -> usize {
            1
        }
        fn action_bounds(&self) -> ActionBounds {
            ActionBounds {
                low: std::vec![-3.0],
                high: std::vec![3.0],
            }
        }
        fn max_episode_steps(&self) -> usize {
            1000
        }
        fn control_dt(&self) -> f64 {
            0.04
        }
        fn reset(&mut self, _seed: Option<u64>) -> Vec<f64> {
            std::vec![0.0; 4]
        }
        fn observation(&self) -> Vec<f64> {
            std::vec![0.0; 4]
        }
        fn step(&mut self, _action: &[f64]) -> Result<Step, perch_tasks::Error> {
            let k = self.steps;
            self.steps += 1;
            if k == self.fail_at {
                // Stands in for any step error (e.g. MuJoCo reporting an unstable state).
                return Err(perch_tasks::Error::WrongActionLength {
                    expected: 7,
                    found: 1,
                });
            }
            Ok(Step {
                obs: std::vec![0.0; 4],
                reward: 1.0,
                terminated: false,
                truncated: false,
            })
        }
        fn set_state(&mut self, _qpos: &[f64], _qvel: &[f64]) -> Result<(), perch_tasks::Error> {
            Ok(())
        }
    }

    struct Still;

    impl Policy<4, 1> for Still {
        fn act(&self, _obs: &[f32; 4]) -> [f32; 1] {
            [0.0]
        }
    }

    #[test]
    fn a_step_error_ends_the_run_with_that_error() {
        let env = Box::new(Breaks {
            steps: 0,
            fail_at: 5,
        });
        let mut plant = MujocoPlant::<4, 1>::from_env(env, 0).unwrap();
        let mut control = ControlLoop::new(
            Still,
            crate::loop_config::<4, 1>(perch_tasks::Task::InvertedPendulum, 40_000_000).unwrap(),
        )
        .unwrap();
        let mut log = Vec::new();
        let config = RunConfig {
            ticks: 50,
            dt: 0.04,
            pacing: Pacing::Fast,
        };
        let outputs = Outputs {
            log: Some(&mut log),
            observations: None,
        };
        let r = run(
            &mut control,
            &mut plant,
            &mut WallClock::new(),
            config,
            outputs,
        );
        let e = r.expect_err("the run stops with an error");
        let text = e.to_string();
        assert!(text.contains("tick 5"), "{text}");
        assert!(text.contains("must have 7 entries"), "{text}");
        // Ticks 0..=5 ran (the failing one included) and were logged; nothing after.
        assert_eq!(String::from_utf8(log).unwrap().lines().count(), 1 + 6);
    }

    #[test]
    fn percentiles_use_the_nearest_rank() {
        let mut v: Vec<u64> = (1..=200).rev().collect();
        assert_eq!(
            Percentiles::of(&mut v),
            Percentiles {
                p50: 100,
                p99: 198,
                max: 200
            }
        );
        assert_eq!(Percentiles::of(&mut []), Percentiles::default());
        assert_eq!(
            Percentiles::of(&mut [7]),
            Percentiles {
                p50: 7,
                p99: 7,
                max: 7
            }
        );
    }

    #[test]
    fn fault_codes_and_header() {
        assert_eq!(fault_code(None), "ok");
        assert_eq!(fault_code(Some(Fault::OutOfRange { index: 2 })), "range2");
        assert_eq!(
            log_header::<2, 1>(),
            "tick,episode,t,obs0,obs1,action0,fault,write_failed,late,overrun"
        );
    }
}
