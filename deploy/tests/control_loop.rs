//! Behaviour of the control loop's guards, schedule and statistics, with scripted
//! plants, clocks and policies.

use perch_deploy::plant::PlantFailure;
use perch_deploy::{Clock, ControlLoop, Error, Fault, LoopConfig, Plant, Policy, SafeAction};
use proptest::prelude::*;
use std::collections::VecDeque;

/// Returns `gain * obs[0] + obs[1]` as its single action.
struct Linear {
    gain: f32,
}

impl Policy<2, 1> for Linear {
    fn act(&self, obs: &[f32; 2]) -> [f32; 1] {
        [self.gain * obs[0] + obs[1]]
    }
}

/// Plays back scripted observations (`None` = read failure) and records writes.
#[derive(Default)]
struct Script {
    reads: VecDeque<Option<[f32; 2]>>,
    fail_writes: VecDeque<bool>,
    written: Vec<[f32; 1]>,
}

impl Plant<2, 1> for Script {
    fn read(&mut self) -> Result<[f32; 2], PlantFailure> {
        self.reads.pop_front().flatten().ok_or(PlantFailure)
    }
    fn write(&mut self, action: &[f32; 1]) -> Result<(), PlantFailure> {
        self.written.push(*action);
        if self.fail_writes.pop_front().unwrap_or(false) {
            Err(PlantFailure)
        } else {
            Ok(())
        }
    }
}

/// A clock that returns scripted times, then keeps returning the last one.
struct ScriptClock {
    times: VecDeque<u64>,
    last: u64,
}

impl ScriptClock {
    fn new(times: &[u64]) -> Self {
        Self {
            times: times.iter().copied().collect(),
            last: 0,
        }
    }
}

impl Clock for ScriptClock {
    fn now(&mut self) -> u64 {
        if let Some(t) = self.times.pop_front() {
            self.last = t;
        }
        self.last
    }
}

fn config() -> LoopConfig<2, 1> {
    let mut c = LoopConfig::new(100, [-3.0], [3.0]);
    c.obs_low = [-1.0, -10.0];
    c.obs_high = [1.0, 10.0];
    c
}

fn plant(reads: &[Option<[f32; 2]>]) -> Script {
    Script {
        reads: reads.iter().copied().collect(),
        ..Script::default()
    }
}

/// A clock that steps backwards during a tick (a SysTick wrap missed by one read, as seen
/// under QEMU) gives that tick a compute time of zero, not one of ~2^64 ticks: no
/// overrun is counted and the statistics keep their meaning.
#[test]
fn a_clock_that_steps_back_within_a_tick_counts_no_overrun() {
    let mut control = ControlLoop::new(Linear { gain: 2.0 }, config()).unwrap();
    let mut p = plant(&[Some([0.5, 0.25]), Some([0.5, 0.25])]);
    let mut clock = ScriptClock::new(&[1_000, 400, 1_100, 1_110]);
    let r0 = control.tick(&mut p, &mut clock);
    assert_eq!((r0.overrun, r0.compute), (false, 0));
    let r1 = control.tick(&mut p, &mut clock);
    assert_eq!((r1.overrun, r1.compute), (false, 10));
    let s = control.stats();
    assert_eq!((s.overruns, s.compute_max), (0, 10));
}

#[test]
fn a_clean_tick_writes_the_clamped_policy_action() {
    let mut control = ControlLoop::new(Linear { gain: 2.0 }, config()).unwrap();
    let mut p = plant(&[Some([0.5, 0.25]), Some([0.9, 5.0])]);
    let mut clock = ScriptClock::new(&[0, 7, 100, 130]);
    let r0 = control.tick(&mut p, &mut clock);
    assert_eq!(r0.action, [1.25]);
    assert_eq!(
        (r0.fault, r0.late, r0.overrun, r0.compute),
        (None, false, false, 7)
    );
    let r1 = control.tick(&mut p, &mut clock);
    assert_eq!(
        r1.action,
        [3.0],
        "2*0.9+5 = 6.8 is clamped to the upper bound"
    );
    assert_eq!(r1.tick, 1);
    assert_eq!(p.written, vec![[1.25], [3.0]]);
    let s = control.stats();
    assert_eq!((s.ticks, s.faults, s.overruns, s.late), (2, 0, 0, 0));
    assert_eq!(
        (s.compute_min, s.compute_max, s.compute_mean()),
        (7, 30, 18)
    );
}

#[test]
fn bad_observations_give_the_safe_action_and_are_counted_by_kind() {
    let mut control = ControlLoop::new(Linear { gain: 1.0 }, config()).unwrap();
    let reads = [
        Some([f32::NAN, 0.0]),
        Some([0.0, f32::INFINITY]),
        Some([1.5, 0.0]),
        None,
        Some([0.0, -10.5]),
        Some([0.5, 0.5]),
    ];
    let mut p = plant(&reads);
    let mut clock = ScriptClock::new(&[]);
    let faults: Vec<_> = (0..reads.len())
        .map(|_| control.tick(&mut p, &mut clock).fault)
        .collect();
    assert_eq!(
        faults,
        vec![
            Some(Fault::NonFinite { index: 0 }),
            Some(Fault::NonFinite { index: 1 }),
            Some(Fault::OutOfRange { index: 0 }),
            Some(Fault::ReadFailed),
            Some(Fault::OutOfRange { index: 1 }),
            None,
        ]
    );
    assert_eq!(p.written, vec![[0.0], [0.0], [0.0], [0.0], [0.0], [1.0]]);
    let s = control.stats();
    assert_eq!(
        (s.faults, s.nonfinite, s.out_of_range, s.read_failures),
        (5, 2, 2, 1)
    );
}

#[test]
fn hold_last_repeats_the_previous_action_on_a_fault() {
    let mut c = config();
    c.safe_action = SafeAction::HoldLast;
    let mut control = ControlLoop::new(Linear { gain: 1.0 }, c).unwrap();
    let mut p = plant(&[
        Some([0.5, 1.0]),
        Some([f32::NAN, 0.0]),
        None,
        Some([0.0, 0.25]),
    ]);
    let mut clock = ScriptClock::new(&[]);
    for _ in 0..4 {
        control.tick(&mut p, &mut clock);
    }
    assert_eq!(p.written, vec![[1.5], [1.5], [1.5], [0.25]]);
    control.reset_action();
    let mut p2 = plant(&[None]);
    control.tick(&mut p2, &mut clock);
    assert_eq!(
        p2.written,
        vec![[0.0]],
        "after reset_action the held action is zero"
    );
}

#[test]
fn zero_safe_action_is_clamped_into_bounds_that_exclude_zero() {
    let c = LoopConfig::new(10, [0.5], [2.0]);
    let mut control = ControlLoop::new(Linear { gain: 1.0 }, c).unwrap();
    let mut p = plant(&[None]);
    let r = control.tick(&mut p, &mut ScriptClock::new(&[]));
    assert_eq!(r.action, [0.5]);
}

#[test]
fn a_non_finite_policy_output_is_a_fault_and_never_written() {
    let mut control = ControlLoop::new(
        Linear {
            gain: f32::INFINITY,
        },
        config(),
    )
    .unwrap();
    let mut p = plant(&[Some([0.0, 1.0]), Some([0.5, 1.0])]);
    let mut clock = ScriptClock::new(&[]);
    let r0 = control.tick(&mut p, &mut clock); // inf * 0 = NaN
    let r1 = control.tick(&mut p, &mut clock); // inf
    assert_eq!(r0.fault, Some(Fault::BadAction { index: 0 }));
    assert_eq!(r1.fault, Some(Fault::BadAction { index: 0 }));
    assert_eq!(p.written, vec![[0.0], [0.0]]);
    assert_eq!(control.stats().bad_actions, 2);
}

#[test]
fn a_failed_write_is_counted_and_reported() {
    let mut control = ControlLoop::new(Linear { gain: 1.0 }, config()).unwrap();
    let mut p = plant(&[Some([0.0, 1.0]), Some([f32::NAN, 0.0])]);
    p.fail_writes = [true, true].into_iter().collect();
    let mut clock = ScriptClock::new(&[]);
    assert!(control.tick(&mut p, &mut clock).write_failed);
    assert!(control.tick(&mut p, &mut clock).write_failed);
    let s = control.stats();
    assert_eq!((s.faults, s.write_failures, s.nonfinite), (2, 2, 1));
}

#[test]
fn late_ticks_and_overruns_are_counted_and_the_schedule_keeps_its_phase() {
    let mut c = config();
    c.jitter = 5;
    let mut control = ControlLoop::new(Linear { gain: 1.0 }, c).unwrap();
    control.start(1000);
    let mut p = plant(&[Some([0.0, 0.0]); 5]);
    // (start, end) per tick; releases are 1000, 1100, 1200, ...
    // tick 1 starts 5 late (within jitter); tick 2 starts 10 late and computes for 140
    // (> period); tick 3 starts 120 late, so the 1400 slot is skipped and tick 4 is due
    // at 1500, keeping the phase.
    let mut clock = ScriptClock::new(&[1000, 1010, 1105, 1110, 1210, 1350, 1420, 1430, 1500, 1510]);
    let r: Vec<_> = (0..5).map(|_| control.tick(&mut p, &mut clock)).collect();
    assert_eq!(
        r.iter().map(|t| t.late).collect::<Vec<_>>(),
        vec![false, false, true, true, false]
    );
    assert_eq!(
        r.iter().map(|t| t.overrun).collect::<Vec<_>>(),
        vec![false, false, true, false, false]
    );
    assert_eq!(r[2].compute, 140);
    let s = control.stats();
    assert_eq!((s.late, s.missed_slots, s.overruns), (2, 1, 1));
    assert_eq!(control.next_release(), Some(1600));
}

#[test]
fn invalid_configurations_are_rejected() {
    let bad_period = LoopConfig::<2, 1>::new(0, [-1.0], [1.0]);
    assert_eq!(
        ControlLoop::new(Linear { gain: 1.0 }, bad_period).err(),
        Some(Error::ConfigZeroPeriod)
    );
    let mut c = config();
    c.obs_low[1] = f32::NAN;
    assert_eq!(
        ControlLoop::new(Linear { gain: 1.0 }, c).err(),
        Some(Error::ConfigObservationBounds { index: 1 })
    );
    let c = LoopConfig::<2, 1>::new(1, [2.0], [1.0]);
    assert_eq!(
        ControlLoop::new(Linear { gain: 1.0 }, c).err(),
        Some(Error::ConfigActionBounds { index: 0 })
    );
    let c = LoopConfig::<2, 1>::new(1, [f32::NEG_INFINITY], [1.0]);
    assert_eq!(
        ControlLoop::new(Linear { gain: 1.0 }, c).err(),
        Some(Error::ConfigActionBounds { index: 0 })
    );
}

/// One scripted observation: what the test injects and what the loop must count.
#[derive(Debug, Clone, Copy)]
enum Injected {
    Good(f32, f32),
    NonFinite(usize, f32),
    OutOfRange(f32),
    ReadFail,
}

fn injected() -> impl Strategy<Value = Injected> {
    prop_oneof![
        4 => (-1.0f32..=1.0, -10.0f32..=10.0).prop_map(|(a, b)| Injected::Good(a, b)),
        1 => (0usize..2, prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)])
            .prop_map(|(i, v)| Injected::NonFinite(i, v)),
        1 => prop_oneof![1.0001f32..1e30, -1e30f32..-1.0001].prop_map(Injected::OutOfRange),
        1 => Just(Injected::ReadFail),
    ]
}

proptest! {
    #[test]
    fn counters_match_injected_faults_and_actions_stay_in_bounds(
        script in proptest::collection::vec(injected(), 1..300),
        gain in -1e6f32..1e6,
    ) {
        let mut control = ControlLoop::new(Linear { gain }, config()).unwrap();
        let reads: Vec<_> = script.iter().map(|inj| match *inj {
            Injected::Good(a, b) => Some([a, b]),
            Injected::NonFinite(0, v) => Some([v, 0.0]),
            Injected::NonFinite(_, v) => Some([0.0, v]),
            Injected::OutOfRange(v) => Some([v, 0.0]),
            Injected::ReadFail => None,
        }).collect();
        let mut p = plant(&reads);
        let mut clock = ScriptClock::new(&[]);
        for _ in &script {
            let r = control.tick(&mut p, &mut clock);
            prop_assert!(r.action[0].is_finite() && (-3.0..=3.0).contains(&r.action[0]));
        }
        let count = |f: fn(&Injected) -> bool| script.iter().filter(|i| f(i)).count() as u64;
        let s = *control.stats();
        prop_assert_eq!(s.ticks, script.len() as u64);
        prop_assert_eq!(s.nonfinite, count(|i| matches!(i, Injected::NonFinite(..))));
        prop_assert_eq!(s.out_of_range, count(|i| matches!(i, Injected::OutOfRange(_))));
        prop_assert_eq!(s.read_failures, count(|i| matches!(i, Injected::ReadFail)));
        prop_assert_eq!(s.faults, s.nonfinite + s.out_of_range + s.read_failures);
        prop_assert_eq!(p.written.len(), script.len());
    }
}
