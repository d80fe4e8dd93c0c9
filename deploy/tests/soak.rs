//! Soak test of the control loop: a long run of ticks with randomly injected faults
//! (NaN, ±inf and out-of-range observations, failed reads and writes, non-finite policy
//! outputs, late starts, skipped slots, overruns) against a model of what the loop must
//! do, checked on every tick.
//!
//! Every tick: the record's fault, late and overrun flags and compute time are the
//! injected ones; the action written is the one the plant received, finite, inside the
//! bounds and bit for bit the model's (the clamped policy output, or the safe action);
//! the next release follows the schedule; and the whole [`Stats`] equals the model's
//! counters (so every counter equals its injected count, exactly, at every tick). The
//! test builds with overflow checks, so no counter or sum overflows on the way.
//!
//! The quick version (10^5 ticks for each safe action) runs in the suite; the long one is
//! `#[ignore]`d:
//!
//! ```sh
//! PERCH_SOAK_TICKS=10000000 cargo test -p perch-deploy --test soak -- --ignored --nocapture
//! ```

use perch_core::mlp::Actor;
use perch_deploy::plant::PlantFailure;
use perch_deploy::{Clock, ControlLoop, Fault, LoopConfig, Plant, Policy, SafeAction, Stats};
use proptest::prelude::Rng;
use proptest::test_runner::{RngAlgorithm, TestRng};

/// The inverted pendulum's loop parameters, from its definition in perch-tasks.
mod pendulum {
    use perch_deploy::LoopConfig;
    use perch_tasks::inverted_pendulum::SPEC;

    pub const OBS: usize = SPEC.obs_dim;
    pub const ACT: usize = SPEC.action_dim;
    pub const OBS_LOW: &[f32] = SPEC.guard.obs_low;
    pub const OBS_HIGH: &[f32] = SPEC.guard.obs_high;
    pub const CONTROL_PERIOD_US: u64 = SPEC.control_period_us;

    pub fn loop_config(period_ticks: u64) -> LoopConfig<OBS, ACT> {
        perch_deploy::loop_config(perch_tasks::Task::InvertedPendulum, period_ticks).unwrap()
    }
}

type Obs = [f32; pendulum::OBS];
type Act = [f32; pendulum::ACT];

/// Observation entry 3 (θ̇) equal to this makes [`Faulty`] return a non-finite action; no
/// good observation of the generator below has it.
const TRIGGER: f32 = 29.5;

/// A 4-16-16-1 actor with pseudo-random weights, returning NaN, +inf or -inf (chosen by
/// entry 2) when the observation carries [`TRIGGER`].
struct Faulty {
    actor: Box<Actor<4, 16, 16, 1>>,
}

impl Faulty {
    fn bad(obs: &Obs) -> Option<f32> {
        (obs[3] == TRIGGER).then(|| [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][obs[2] as usize])
    }
}

impl Policy<4, 1> for Faulty {
    fn act(&self, obs: &Obs) -> Act {
        match Self::bad(obs) {
            Some(v) => [v],
            None => self.actor.forward(obs),
        }
    }
}

/// Serves the observation the driver set for this tick and records the write.
#[derive(Default)]
struct SoakPlant {
    read: Option<Obs>,
    fail_write: bool,
    written: Option<Act>,
}

impl Plant<4, 1> for SoakPlant {
    fn read(&mut self) -> Result<Obs, PlantFailure> {
        self.read.take().ok_or(PlantFailure)
    }
    fn write(&mut self, action: &Act) -> Result<(), PlantFailure> {
        assert!(
            self.written.replace(*action).is_none(),
            "two writes in a tick"
        );
        if self.fail_write {
            Err(PlantFailure)
        } else {
            Ok(())
        }
    }
}

/// Answers the loop's two clock reads of a tick (start, end of the write) with the
/// times the driver chose.
struct SoakClock {
    reads: [u64; 2],
    next: usize,
}

impl Clock for SoakClock {
    fn now(&mut self) -> u64 {
        let t = self.reads[self.next.min(1)];
        self.next += 1;
        t
    }
}

/// A uniform integer in `0..n`.
fn below(rng: &mut TestRng, n: u64) -> u64 {
    ((u128::from(rng.next_u64()) * u128::from(n)) >> 64) as u64
}

/// A uniform `f32` in `[lo, hi)`.
fn uniform(rng: &mut TestRng, lo: f32, hi: f32) -> f32 {
    let unit = (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
    lo + (hi - lo) * unit
}

/// What the driver injects into one tick's observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Injected {
    Good,
    NonFinite,
    OutOfRange,
    ReadFail,
    BadAction,
}

/// What a soak injected and what the loop counted, for the report.
#[derive(Debug)]
struct Report {
    /// Ticks by injected observation kind, indexed by [`Injected`].
    by_kind: [u64; 5],
    /// The model's statistics: the injected faults, lateness and overruns.
    injected: Stats,
    /// The loop's own statistics at the end.
    counted: Stats,
}

fn actor(rng: &mut TestRng) -> Box<Actor<4, 16, 16, 1>> {
    let mut a = Box::new(Actor::<4, 16, 16, 1>::zeroed());
    for w in a.layer1.weights.as_flattened_mut() {
        *w = uniform(rng, -0.8, 0.8);
    }
    for w in a.layer2.weights.as_flattened_mut() {
        *w = uniform(rng, -0.4, 0.4);
    }
    for w in a.layer3.weights.as_flattened_mut() {
        *w = uniform(rng, -0.6, 0.6);
    }
    // Outputs in [-4, 4] (tanh times 4): some clamping to the [-3, 3] bounds.
    a.action_scale = [4.0];
    a
}

/// A good observation: inside the bounds, never carrying [`TRIGGER`].
fn good_obs(rng: &mut TestRng) -> Obs {
    let mut obs = [0.0; 4];
    for (i, o) in obs.iter_mut().enumerate() {
        // Mostly well inside; one draw in 16 exactly on a bound (which is allowed).
        *o = match below(rng, 16) {
            0 => pendulum::OBS_LOW[i],
            1 => pendulum::OBS_HIGH[i],
            _ => uniform(rng, pendulum::OBS_LOW[i], pendulum::OBS_HIGH[i]),
        };
    }
    if obs[3] == TRIGGER {
        obs[3] = 0.0;
    }
    obs
}

/// A finite value outside `[lo, hi]`: just outside, far outside or at `±f32::MAX`.
fn outside(rng: &mut TestRng, lo: f32, hi: f32) -> f32 {
    let above = below(rng, 2) == 0;
    match (below(rng, 3), above) {
        (0, true) => hi.next_up(),
        (0, false) => lo.next_down(),
        (1, true) => uniform(rng, hi.next_up(), 1e6),
        (1, false) => uniform(rng, -1e6, lo.next_down()),
        (_, true) => f32::MAX,
        (_, false) => f32::MIN,
    }
}

/// Runs `ticks` ticks with injected faults, checking everything on every tick.
fn soak(ticks: u64, seed: u64, safe_action: SafeAction) -> Report {
    let mut seed_bytes = [0u8; 32];
    seed_bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let mut rng = TestRng::from_seed(RngAlgorithm::ChaCha, &seed_bytes);
    // Microsecond clock: the pendulum's 40 ms period, 1 ms jitter allowance.
    let period = pendulum::CONTROL_PERIOD_US;
    let mut config: LoopConfig<4, 1> = pendulum::loop_config(period);
    config.safe_action = safe_action;
    let jitter = config.jitter;
    let policy = Faulty {
        actor: actor(&mut rng),
    };
    let mut control = ControlLoop::new(&policy, config).unwrap();
    let t0 = 1_000_000;
    control.start(t0);

    let mut want = Stats::new();
    let mut by_kind = [0u64; 5];
    let mut last_action: Act = [0.0];
    let mut release = t0;
    let mut plant = SoakPlant::default();
    for tick in 0..ticks {
        // The observation.
        let kind = match below(&mut rng, 20) {
            0 => Injected::NonFinite,
            1 => Injected::OutOfRange,
            2 => Injected::ReadFail,
            3 => Injected::BadAction,
            _ => Injected::Good,
        };
        let mut obs = good_obs(&mut rng);
        let index = below(&mut rng, 4) as usize;
        let fault = match kind {
            Injected::Good => None,
            Injected::NonFinite => {
                obs[index] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -f32::NAN]
                    [below(&mut rng, 4) as usize];
                Some(Fault::NonFinite { index })
            }
            Injected::OutOfRange => {
                obs[index] = outside(
                    &mut rng,
                    pendulum::OBS_LOW[index],
                    pendulum::OBS_HIGH[index],
                );
                Some(Fault::OutOfRange { index })
            }
            Injected::ReadFail => Some(Fault::ReadFailed),
            Injected::BadAction => {
                obs[2] = below(&mut rng, 3) as f32;
                obs[3] = TRIGGER;
                Some(Fault::BadAction { index: 0 })
            }
        };
        plant.read = (kind != Injected::ReadFail).then_some(obs);
        plant.fail_write = below(&mut rng, 50) == 0;

        // The timing: start relative to the release, and the compute time.
        let lateness = match below(&mut rng, 40) {
            0 => jitter + 1 + below(&mut rng, period), // late, in this slot
            1 => period + below(&mut rng, 4 * period), // late, slots skipped
            2 => jitter,                               // on the allowance: not late
            3 => jitter + 1,                           // just late
            _ => below(&mut rng, jitter + 1),
        };
        let compute = match below(&mut rng, 40) {
            0 => period + 1 + below(&mut rng, 2 * period), // overrun
            1 => period,                                   // on the period: no overrun
            2 => period + 1,
            _ => 50 + below(&mut rng, 400),
        };
        let start = release + lateness;
        let mut clock = SoakClock {
            reads: [start, start + compute],
            next: 0,
        };
        let r = control.tick(&mut plant, &mut clock);
        assert_eq!(clock.next, 2, "the loop reads the clock twice per tick");

        // The model.
        let late = lateness > jitter;
        let missed = lateness / period;
        let overrun = compute > period;
        let action = match fault {
            Some(_) => match safe_action {
                SafeAction::Zero => [0.0],
                SafeAction::HoldLast => last_action,
            },
            None => [policy.act(&obs)[0].clamp(-3.0, 3.0)],
        };
        want.ticks += 1;
        match fault {
            Some(Fault::NonFinite { .. }) => want.nonfinite += 1,
            Some(Fault::OutOfRange { .. }) => want.out_of_range += 1,
            Some(Fault::ReadFailed) => want.read_failures += 1,
            Some(Fault::BadAction { .. }) => want.bad_actions += 1,
            None => {}
        }
        want.write_failures += u64::from(plant.fail_write);
        want.faults += u64::from(fault.is_some() || plant.fail_write);
        want.late += u64::from(late);
        if late {
            want.missed_slots += missed;
        }
        want.overruns += u64::from(overrun);
        want.compute_min = want.compute_min.min(compute);
        want.compute_max = want.compute_max.max(compute);
        want.compute_sum += compute;
        release += period * (missed + 1);

        // The checks.
        assert_eq!((r.tick, r.start, r.compute), (tick, start, compute));
        assert_eq!(r.fault, fault, "tick {tick}");
        assert_eq!(
            (r.late, r.overrun, r.write_failed),
            (late, overrun, plant.fail_write)
        );
        let a = r.action[0];
        assert!(
            a.is_finite() && (-3.0..=3.0).contains(&a),
            "tick {tick}: {a}"
        );
        assert_eq!(a.to_bits(), action[0].to_bits(), "tick {tick}");
        assert_eq!(plant.written.take(), Some(r.action));
        assert_eq!(control.next_release(), Some(release));
        assert_eq!(*control.stats(), want, "tick {tick}");
        last_action = r.action;

        by_kind[kind as usize] += 1;
    }
    let s = *control.stats();
    assert_eq!(s.compute_mean(), want.compute_sum / ticks.max(1));
    // The model's guard counters are the driver's own tally of what it injected.
    assert_eq!(
        [
            want.nonfinite,
            want.out_of_range,
            want.read_failures,
            want.bad_actions
        ],
        by_kind[1..]
    );
    if ticks >= 1000 {
        // Every kind was injected, so every counter was exercised.
        assert!(by_kind.iter().all(|&n| n > 0), "{by_kind:?}");
        assert!(s.write_failures > 0 && s.late > 0 && s.missed_slots > 0 && s.overruns > 0);
    }
    Report {
        by_kind,
        injected: want,
        counted: s,
    }
}

/// Prints each figure as `injected/counted`.
fn print(report: &Report, seconds: f64) {
    let (i, c) = (&report.injected, &report.counted);
    println!(
        "soak: {} ticks in {seconds:.1} s ({} good); injected/counted: non-finite {}/{}, \
         out of range {}/{}, read failures {}/{}, bad actions {}/{}, write failures {}/{}, \
         faulty ticks {}/{}, late {}/{} ({}/{} slots skipped), overruns {}/{}; \
         compute min/mean/max {}/{}/{}",
        c.ticks,
        report.by_kind[Injected::Good as usize],
        i.nonfinite,
        c.nonfinite,
        i.out_of_range,
        c.out_of_range,
        i.read_failures,
        c.read_failures,
        i.bad_actions,
        c.bad_actions,
        i.write_failures,
        c.write_failures,
        i.faults,
        c.faults,
        i.late,
        c.late,
        i.missed_slots,
        c.missed_slots,
        i.overruns,
        c.overruns,
        c.compute_min,
        c.compute_mean(),
        c.compute_max,
    );
}

#[test]
fn a_hundred_thousand_faulty_ticks_count_exactly_and_stay_in_bounds() {
    for (seed, safe) in [(1, SafeAction::Zero), (2, SafeAction::HoldLast)] {
        let report = soak(100_000, seed, safe);
        assert_eq!(report.counted.ticks, 100_000);
        assert_eq!(report.counted, report.injected);
    }
}

#[test]
#[ignore = "long soak (10^7 ticks by default; PERCH_SOAK_TICKS sets it), run by hand"]
fn long_soak() {
    let ticks = std::env::var("PERCH_SOAK_TICKS")
        .map(|v| v.parse().expect("PERCH_SOAK_TICKS is a number"))
        .unwrap_or(10_000_000);
    for (seed, safe) in [(3, SafeAction::Zero), (4, SafeAction::HoldLast)] {
        let started = std::time::Instant::now();
        let report = soak(ticks, seed, safe);
        print(&report, started.elapsed().as_secs_f64());
        println!("  safe action {safe:?}");
    }
}

#[test]
fn statistics_saturate_instead_of_overflowing() {
    // Compute times near u64::MAX (a clock that jumps forward by almost all of its
    // range): the sum saturates, nothing wraps or panics, and the counters go on. (A
    // clock read back to front gives a compute time of 0: control_loop.rs's
    // a_clock_that_steps_back_within_a_tick_counts_no_overrun.)
    let mut rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let policy = Faulty {
        actor: actor(&mut rng),
    };
    let mut control = ControlLoop::new(&policy, pendulum::loop_config(40)).unwrap();
    let mut plant = SoakPlant::default();
    for k in 0..4u64 {
        plant.read = Some([0.0; 4]);
        let mut clock = SoakClock {
            reads: [k, u64::MAX],
            next: 0,
        };
        let r = control.tick(&mut plant, &mut clock);
        plant.written = None;
        assert!(r.overrun && r.compute == u64::MAX - k);
    }
    let s = control.stats();
    assert_eq!((s.ticks, s.overruns), (4, 4));
    assert_eq!((s.compute_sum, s.compute_max), (u64::MAX, u64::MAX));
}
