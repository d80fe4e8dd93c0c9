//! The fixed-timestep control loop.
//!
//! One [`ControlLoop::tick`] is: read the plant → guard the observation → run the policy
//! → guard and clamp the action → write the plant, timed by the clock. Release times are
//! `t0 + k·period`; a tick that starts more than `jitter` after its release is late, and
//! a tick whose compute time exceeds the period is an overrun. Both are counted, never
//! ignored. When a tick starts a whole period or more late, the skipped slots are counted
//! and the schedule moves to the next slot boundary (the phase is kept).
//!
//! Invariants: every written action is finite and inside `[action_low, action_high]`;
//! every tick returns a [`TickRecord`] (nothing is dropped from a log); the loop holds
//! only fixed-size arrays, so `size_of::<ControlLoop<..>>()` is all the memory it uses.

use crate::error::Error;
use crate::plant::{Clock, Plant, Policy};
use crate::stats::{Stats, bump};

/// What the loop writes when it cannot trust the policy's action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafeAction {
    /// Zero, clamped into the action bounds.
    Zero,
    /// The last action written (zero, clamped, before the first one).
    HoldLast,
}

/// Loop parameters. Times are in clock ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopConfig<const OBS: usize, const ACT: usize> {
    /// Control period (e.g. 0.04 s for the inverted pendulum, in clock ticks).
    pub period: u64,
    /// How late a tick may start before it counts as late.
    pub jitter: u64,
    /// Lower bounds of a plausible observation; below is a fault.
    pub obs_low: [f32; OBS],
    /// Upper bounds of a plausible observation; above is a fault.
    pub obs_high: [f32; OBS],
    /// Lower action bounds; written actions are clamped to them.
    pub action_low: [f32; ACT],
    /// Upper action bounds; written actions are clamped to them.
    pub action_high: [f32; ACT],
    /// What to write on a fault.
    pub safe_action: SafeAction,
}

impl<const OBS: usize, const ACT: usize> LoopConfig<OBS, ACT> {
    /// A configuration with unbounded observations (only non-finite values are faults),
    /// no jitter allowance, and [`SafeAction::Zero`].
    pub const fn new(period: u64, action_low: [f32; ACT], action_high: [f32; ACT]) -> Self {
        Self {
            period,
            jitter: 0,
            obs_low: [f32::NEG_INFINITY; OBS],
            obs_high: [f32::INFINITY; OBS],
            action_low,
            action_high,
            safe_action: SafeAction::Zero,
        }
    }

    // `!(lo <= hi)` is deliberate: it is true for NaN bounds, which must be rejected.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    fn validate(&self) -> Result<(), Error> {
        if self.period == 0 {
            return Err(Error::ConfigZeroPeriod);
        }
        for (index, (lo, hi)) in self.obs_low.iter().zip(&self.obs_high).enumerate() {
            // `!(lo <= hi)` also rejects NaN bounds.
            if !(lo <= hi) {
                return Err(Error::ConfigObservationBounds { index });
            }
        }
        for (index, (lo, hi)) in self.action_low.iter().zip(&self.action_high).enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(Error::ConfigActionBounds { index });
            }
        }
        Ok(())
    }
}

/// The first fault a tick detected, in guard order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The plant could not be read.
    ReadFailed,
    /// Observation entry `index` was NaN or infinite.
    NonFinite {
        /// The offending observation dimension.
        index: usize,
    },
    /// Observation entry `index` was finite but outside its bounds.
    OutOfRange {
        /// The offending observation dimension.
        index: usize,
    },
    /// The policy returned a non-finite value in action entry `index`.
    BadAction {
        /// The offending action dimension.
        index: usize,
    },
}

/// Everything one tick saw and did, for logs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord<const OBS: usize, const ACT: usize> {
    /// Tick index, from 0.
    pub tick: u64,
    /// Clock time at which the tick started.
    pub start: u64,
    /// The observation as read (NaN everywhere if the read failed).
    pub obs: [f32; OBS],
    /// The action written (or attempted, if the write failed).
    pub action: [f32; ACT],
    /// The first guard that fired, if any.
    pub fault: Option<Fault>,
    /// The plant refused the action.
    pub write_failed: bool,
    /// The tick started later than its release time plus jitter.
    pub late: bool,
    /// The compute time exceeded the period.
    pub overrun: bool,
    /// Clock ticks from the start of the read to the end of the write.
    pub compute: u64,
}

/// A policy driving a plant at a fixed period, with guards and statistics.
#[derive(Debug, Clone)]
pub struct ControlLoop<A, const OBS: usize, const ACT: usize> {
    policy: A,
    config: LoopConfig<OBS, ACT>,
    last_action: [f32; ACT],
    next_release: Option<u64>,
    tick: u64,
    stats: Stats,
}

impl<A: Policy<OBS, ACT>, const OBS: usize, const ACT: usize> ControlLoop<A, OBS, ACT> {
    /// A loop around `policy`, after checking `config`.
    pub fn new(policy: A, config: LoopConfig<OBS, ACT>) -> Result<Self, Error> {
        config.validate()?;
        Ok(Self {
            last_action: clamp_zero(&config),
            policy,
            config,
            next_release: None,
            tick: 0,
            stats: Stats::new(),
        })
    }

    /// The statistics so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// The configuration in force.
    pub fn config(&self) -> &LoopConfig<OBS, ACT> {
        &self.config
    }

    /// The policy being run.
    pub fn policy(&self) -> &A {
        &self.policy
    }

    /// Anchors the schedule: the next tick is released at `now`.
    pub fn start(&mut self, now: u64) {
        self.next_release = Some(now);
    }

    /// When the next tick is due, once the schedule is anchored (by [`Self::start`] or
    /// the first tick). A driver waits until then before calling [`Self::tick`].
    pub fn next_release(&self) -> Option<u64> {
        self.next_release
    }

    /// Forgets the last action (for [`SafeAction::HoldLast`]), e.g. after the plant was
    /// reset. Statistics and the schedule go on.
    pub fn reset_action(&mut self) {
        self.last_action = clamp_zero(&self.config);
    }

    /// Runs one control step against `plant`, timed by `clock`.
    pub fn tick<P: Plant<OBS, ACT>, C: Clock>(
        &mut self,
        plant: &mut P,
        clock: &mut C,
    ) -> TickRecord<OBS, ACT> {
        let start = clock.now();
        let release = *self.next_release.get_or_insert(start);
        let late = self.schedule(start, release);

        let (obs, fault) = match plant.read() {
            Ok(obs) => {
                let fault = self.guard_observation(&obs);
                (obs, fault)
            }
            Err(_) => ([f32::NAN; OBS], Some(Fault::ReadFailed)),
        };
        let (action, fault) = match fault {
            Some(f) => (self.safe_action(), Some(f)),
            None => self.guard_action(self.policy.act(&obs)),
        };
        let write_failed = plant.write(&action).is_err();
        self.last_action = action;
        // A clock that reads earlier than the tick's start (a missed wrap of a hardware
        // counter) makes the compute time zero, not a wrapped ~2^64.
        let compute = clock.now().saturating_sub(start);

        let overrun = compute > self.config.period;
        self.count(fault, write_failed, overrun, compute);
        let record = TickRecord {
            tick: self.tick,
            start,
            obs,
            action,
            fault,
            write_failed,
            late,
            overrun,
            compute,
        };
        self.tick = self.tick.saturating_add(1);
        record
    }

    /// Advances the release schedule past a tick that started at `start`; returns
    /// whether the tick was late.
    fn schedule(&mut self, start: u64, release: u64) -> bool {
        let period = self.config.period;
        let lateness = start.saturating_sub(release);
        let late = lateness > self.config.jitter;
        // Slots wholly skipped by a late start; `period` is non-zero (validated).
        let missed = lateness.checked_div(period).unwrap_or(0);
        if late {
            bump(&mut self.stats.late);
            self.stats.missed_slots = self.stats.missed_slots.saturating_add(missed);
        }
        let advance = period.saturating_mul(missed.saturating_add(1));
        self.next_release = Some(release.saturating_add(advance));
        late
    }

    fn guard_observation(&self, obs: &[f32; OBS]) -> Option<Fault> {
        let bounds = self.config.obs_low.iter().zip(&self.config.obs_high);
        for (index, (x, (lo, hi))) in obs.iter().zip(bounds).enumerate() {
            if !x.is_finite() {
                return Some(Fault::NonFinite { index });
            }
            if x < lo || x > hi {
                return Some(Fault::OutOfRange { index });
            }
        }
        None
    }

    fn guard_action(&self, raw: [f32; ACT]) -> ([f32; ACT], Option<Fault>) {
        if let Some(index) = raw.iter().position(|a| !a.is_finite()) {
            return (self.safe_action(), Some(Fault::BadAction { index }));
        }
        (clamp(raw, &self.config), None)
    }

    fn safe_action(&self) -> [f32; ACT] {
        match self.config.safe_action {
            SafeAction::Zero => clamp_zero(&self.config),
            SafeAction::HoldLast => self.last_action,
        }
    }

    fn count(&mut self, fault: Option<Fault>, write_failed: bool, overrun: bool, compute: u64) {
        let s = &mut self.stats;
        bump(&mut s.ticks);
        match fault {
            Some(Fault::ReadFailed) => bump(&mut s.read_failures),
            Some(Fault::NonFinite { .. }) => bump(&mut s.nonfinite),
            Some(Fault::OutOfRange { .. }) => bump(&mut s.out_of_range),
            Some(Fault::BadAction { .. }) => bump(&mut s.bad_actions),
            None => {}
        }
        if write_failed {
            bump(&mut s.write_failures);
        }
        if fault.is_some() || write_failed {
            bump(&mut s.faults);
        }
        if overrun {
            bump(&mut s.overruns);
        }
        s.record_compute(compute);
    }
}

/// `action` clamped into the action bounds, entry by entry (entries must not be NaN).
fn clamp<const OBS: usize, const ACT: usize>(
    mut action: [f32; ACT],
    config: &LoopConfig<OBS, ACT>,
) -> [f32; ACT] {
    for (a, (lo, hi)) in action
        .iter_mut()
        .zip(config.action_low.iter().zip(&config.action_high))
    {
        *a = a.max(*lo).min(*hi);
    }
    action
}

/// Zero clamped into the action bounds.
fn clamp_zero<const OBS: usize, const ACT: usize>(config: &LoopConfig<OBS, ACT>) -> [f32; ACT] {
    clamp([0.0; ACT], config)
}
