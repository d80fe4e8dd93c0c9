//! Deterministic loop tests of the host simulator (`perch_deploy::sim`): MuJoCo as the
//! plant, the demo blob as the policy, virtual clocks for exact timing.
//!
//! - the same blob and seed give a byte-identical log on two runs (falls and resets
//!   included);
//! - injected NaN, infinite, out-of-range observations and read failures each trip their
//!   guard, with one log row per tick and counters equal to what was injected;
//! - a clock that wakes late and ticks that compute too long are counted as late ticks,
//!   missed slots and overruns, exactly.
//!
//! Note for later: once the trainer's `perch eval` exists, a test should check that the
//! loop's actions equal `perch eval`'s for the same exported blob and seed.

use perch_core::shipped::{ShippedActor, decode_boxed};
use perch_deploy::plant::PlantFailure;
use perch_deploy::sim::{self, Episodic, MujocoPlant, Outputs, Pace, Pacing, RunConfig};
use perch_deploy::{Clock, ControlLoop, Plant, demo};
use std::collections::BTreeMap;

const PERIOD_NS: u64 = 40_000_000;

type Loop = ControlLoop<Box<dyn ShippedActor<4, 1>>, 4, 1>;

fn demo_loop(gains: [f32; 4]) -> Loop {
    let mut a = perch_core::shipped::boxed_zeroed::<4, 64, 64, 1>();
    demo::pendulum_actor(&mut a, gains, 1e-3, 1);
    let blob = demo::encode(&*a, 1).unwrap();
    let actor = decode_boxed::<4, 1>(&blob).unwrap();
    ControlLoop::new(actor, pendulum_loop(PERIOD_NS)).unwrap()
}

fn plant(seed: u64) -> MujocoPlant<4, 1> {
    let p = MujocoPlant::new("inverted-pendulum", seed).unwrap();
    assert_eq!(p.period_ns(), PERIOD_NS);
    p
}

/// A virtual nanosecond clock: `sleep_until` jumps (plus a scripted oversleep for the
/// k-th sleep), and the first reading after a sleep is followed by that tick's compute
/// cost (scripted, else `base_cost`), so a tick's compute time is exactly its cost.
#[derive(Default)]
struct VirtualClock {
    t: u64,
    sleeps: u64,
    pending: u64,
    base_cost: u64,
    oversleep: BTreeMap<u64, u64>,
    cost: BTreeMap<u64, u64>,
}

impl Clock for VirtualClock {
    fn now(&mut self) -> u64 {
        let r = self.t;
        self.t += std::mem::take(&mut self.pending);
        r
    }
}

impl Pace for VirtualClock {
    fn sleep_until(&mut self, t: u64) {
        let k = self.sleeps;
        self.t = self.t.max(t) + self.oversleep.get(&k).copied().unwrap_or(0);
        self.pending = self.cost.get(&k).copied().unwrap_or(self.base_cost);
        self.sleeps += 1;
    }
}

fn virtual_clock() -> VirtualClock {
    VirtualClock {
        base_cost: 30_000,
        ..VirtualClock::default()
    }
}

fn config(ticks: u64, pacing: Pacing) -> RunConfig {
    RunConfig {
        ticks,
        dt: 0.04,
        pacing,
    }
}

fn run_logged<P: Plant<4, 1> + Episodic>(
    control: &mut Loop,
    p: &mut P,
    clock: &mut VirtualClock,
    cfg: RunConfig,
) -> (sim::Report, String) {
    let mut log = Vec::new();
    let outputs = Outputs {
        log: Some(&mut log),
        observations: None,
    };
    let r = sim::run(control, p, clock, cfg, outputs).unwrap();
    (r, String::from_utf8(log).unwrap())
}

#[test]
fn the_demo_actor_balances_from_several_seeds() {
    for seed in 0..4 {
        let mut control = demo_loop(demo::PENDULUM_GAINS);
        let mut p = plant(seed);
        let (r, _) = run_logged(
            &mut control,
            &mut p,
            &mut virtual_clock(),
            config(1500, Pacing::Fast),
        );
        assert_eq!(r.falls, 0, "seed {seed}");
        assert_eq!(r.balanced_seconds, 60.0);
        assert_eq!(r.stats.faults, 0);
    }
}

#[test]
fn same_blob_and_seed_give_a_byte_identical_log_across_falls() {
    // Wrong-signed angle gain: the pole falls again and again, so resets are exercised.
    let falling = [0.0, -2.0, 0.0, 0.0];
    let once = || {
        let mut control = demo_loop(falling);
        let mut p = plant(7);
        run_logged(
            &mut control,
            &mut p,
            &mut virtual_clock(),
            config(400, Pacing::Realtime),
        )
    };
    let (r1, log1) = once();
    let (r2, log2) = once();
    assert_eq!(log1, log2);
    assert_eq!(r1, r2);
    assert!(r1.falls >= 3, "{} falls", r1.falls);
    assert_eq!(log1.lines().count(), 401, "header + one row per tick");
    let last_episode: u64 = log1
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    assert!(last_episode == r1.falls || last_episode + 1 == r1.falls);
    // A different seed gives a different trajectory.
    let mut control = demo_loop(falling);
    let (_, other) = run_logged(
        &mut control,
        &mut plant(8),
        &mut virtual_clock(),
        config(400, Pacing::Realtime),
    );
    assert_ne!(other, log1);
    // The wall-clock fast mode gives the same rows apart from the timing flags.
    let mut control = demo_loop(falling);
    let mut log = Vec::new();
    let outputs = Outputs {
        log: Some(&mut log),
        observations: None,
    };
    sim::run(
        &mut control,
        &mut plant(7),
        &mut sim::WallClock::new(),
        config(400, Pacing::Fast),
        outputs,
    )
    .unwrap();
    let strip = |s: &str| -> Vec<String> {
        s.lines()
            .map(|l| l.rsplitn(3, ',').nth(2).unwrap().to_string())
            .collect()
    };
    assert_eq!(strip(&String::from_utf8(log).unwrap()), strip(&log1));
}

/// What to do to the reading of a tick.
#[derive(Debug, Clone, Copy)]
enum Inject {
    Nan(usize),
    Inf(usize),
    Value(usize, f32),
    ReadFail,
}

/// Wraps a plant and corrupts scripted readings (the sensor side of a real plant).
struct Faulty<P> {
    inner: P,
    tick: u64,
    script: BTreeMap<u64, Inject>,
}

impl<P: Plant<4, 1>> Plant<4, 1> for Faulty<P> {
    fn read(&mut self) -> Result<[f32; 4], PlantFailure> {
        let k = self.tick;
        self.tick += 1;
        let mut obs = self.inner.read()?;
        match self.script.get(&k) {
            None => {}
            Some(Inject::Nan(i)) => obs[*i] = f32::NAN,
            Some(Inject::Inf(i)) => obs[*i] = f32::NEG_INFINITY,
            Some(Inject::Value(i, v)) => obs[*i] = *v,
            Some(Inject::ReadFail) => return Err(PlantFailure),
        }
        Ok(obs)
    }
    fn write(&mut self, action: &[f32; 1]) -> Result<(), PlantFailure> {
        self.inner.write(action)
    }
}

impl<P: Episodic> Episodic for Faulty<P> {
    fn fell(&self) -> bool {
        self.inner.fell()
    }
    fn restart(&mut self) {
        self.inner.restart();
    }
    fn episode(&self) -> u64 {
        self.inner.episode()
    }
}

#[test]
fn injected_observation_faults_trip_each_guard_and_are_all_logged() {
    let script: BTreeMap<u64, Inject> = [
        (5, Inject::Nan(1)),
        (6, Inject::Nan(0)),
        (17, Inject::Inf(3)),
        (30, Inject::Value(0, 1.5)),  // beyond the rail
        (31, Inject::Value(1, -2.0)), // beyond the hinge range
        (44, Inject::Value(2, 15.5)), // implausible cart speed
        (45, Inject::Value(3, 30.0)), // exactly at the bound: allowed
        (60, Inject::ReadFail),
        (61, Inject::ReadFail),
        (99, Inject::Value(3, f32::MAX)),
    ]
    .into_iter()
    .collect();
    let mut control = demo_loop(demo::PENDULUM_GAINS);
    let mut p = Faulty {
        inner: plant(3),
        tick: 0,
        script: script.clone(),
    };
    let (r, log) = run_logged(
        &mut control,
        &mut p,
        &mut virtual_clock(),
        config(120, Pacing::Fast),
    );
    let rows: Vec<Vec<&str>> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 120);
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row[0], k.to_string());
        let want = match script.get(&(k as u64)) {
            None | Some(Inject::Value(3, 30.0)) => "ok".to_string(),
            Some(Inject::Nan(i) | Inject::Inf(i)) => format!("nonfinite{i}"),
            Some(Inject::Value(i, _)) => format!("range{i}"),
            Some(Inject::ReadFail) => "read".to_string(),
        };
        assert_eq!(row[8], want, "tick {k}: {row:?}");
        if want != "ok" {
            assert_eq!(row[7], "0", "tick {k}: the safe action is zero force");
        }
    }
    let s = r.stats;
    assert_eq!((s.nonfinite, s.out_of_range, s.read_failures), (3, 4, 2));
    assert_eq!(s.faults, 9);
    assert_eq!(s.ticks, 120);
    assert_eq!(r.falls, 0, "a few zero-force ticks do not drop the pole");
}

#[test]
fn a_late_waking_clock_and_slow_ticks_are_counted_exactly() {
    let mut clock = virtual_clock();
    // Oversleeps: 0.5 ms (within the 1 ms jitter), 5 ms (late), 100 ms (late, 2 slots).
    clock.oversleep = [(10, 500_000), (20, 5_000_000), (30, 100_000_000)].into();
    // Slow ticks: 50 ms compute (overrun; the next tick starts 10 ms late), 39 ms (no).
    clock.cost = [(40, 50_000_000), (50, 39_000_000)].into();
    let mut control = demo_loop(demo::PENDULUM_GAINS);
    let (r, log) = run_logged(
        &mut control,
        &mut plant(0),
        &mut clock,
        config(80, Pacing::Realtime),
    );
    let rows: Vec<Vec<&str>> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 80);
    let flagged = |col: usize| -> Vec<usize> {
        rows.iter()
            .enumerate()
            .filter(|(_, r)| r[col] == "1")
            .map(|(k, _)| k)
            .collect()
    };
    assert_eq!(flagged(10), vec![20, 30, 41], "late ticks");
    assert_eq!(flagged(11), vec![40], "overruns");
    let s = r.stats;
    assert_eq!((s.late, s.missed_slots, s.overruns), (3, 2, 1));
    assert_eq!(r.compute.max, 50_000_000);
    assert_eq!(r.compute.p50, 30_000);
    assert!(rows.iter().all(|r| r[8] == "ok"));
}

/// The inverted pendulum's loop configuration at `period_ticks` ticks per period.
fn pendulum_loop(period_ticks: u64) -> perch_deploy::LoopConfig<4, 1> {
    perch_deploy::loop_config(perch_tasks::Task::InvertedPendulum, period_ticks).unwrap()
}
