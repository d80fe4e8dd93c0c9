//! Training throughput: environment steps per second of the trainer's own step
//! (`perch_trainer::train::Stepper`: act, MuJoCo step, store, sample, one DDPG update,
//! new priorities, periodic rebalance) on the inverted pendulum with 400-300 networks and
//! a full replay of 10^6 transitions, one thread, at minibatch 32 and 64, for rank-based
//! and uniform replay.
//!
//! Criterion reports each configuration's steps/s ("elements"). Beside it the benchmark
//! prints the cost of prioritization as a ratio measured in one run: rounds of
//! `RATIO_ROUND` steps alternate between a rank-based and a uniform stepper and the median
//! of the rounds' time ratios is printed, so a load that drifts over the run affects both
//! sides alike. A round spans whole rebalance periods (`--rebalance-every` 1,000), so the
//! heap's exact sorts are in the ratio.
//!
//! `--threads 2` (`train_step/.../threads_2`, rank-based) runs on a thread of its own
//! that joins a pool of two, while the one-thread stepper runs on another plain thread;
//! the bench alternates rounds of `RATIO_ROUND` steps between the two and prints the
//! median of the rounds' speed ratios, the measure of what the second thread gives.
//!
//! `cargo bench -p perch-trainer --bench train`

use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use perch_core::replay::ReplayKind;
use perch_trainer::config::TrainConfig;
use perch_trainer::train::Stepper;

/// Replay capacity (and fill) of every configuration.
const REPLAY: usize = 1_000_000;
/// Steps per round of the PER/uniform ratio.
const RATIO_ROUND: u32 = 1_000;
/// Rounds of the PER/uniform ratio.
const RATIO_ROUNDS: usize = 9;

/// A stepper of the default configuration with `replay` and `batch`, its replay filled
/// to capacity with the run's own (uniform random) exploration and its first update made.
fn filled(replay: ReplayKind, batch: usize) -> Stepper<4, 1> {
    filled_on(replay, batch, 1)
}

/// [`filled`] with `threads` (the calling thread joins their pool for good).
fn filled_on(replay: ReplayKind, batch: usize, threads: usize) -> Stepper<4, 1> {
    let config = TrainConfig {
        threads,
        replay,
        batch_size: batch,
        buffer_size: REPLAY,
        learning_starts: REPLAY as u64,
        max_steps: Some(u64::MAX / 2),
        ..TrainConfig::default()
    };
    let mut stepper = Stepper::<4, 1>::new(config).expect("valid configuration");
    while !stepper.step().expect("step") {}
    assert_eq!(stepper.replay_len(), REPLAY);
    stepper
}

fn run_steps(stepper: &mut Stepper<4, 1>, steps: u32) -> Duration {
    let t = Instant::now();
    for _ in 0..steps {
        let updated = stepper.step().expect("step");
        debug_assert!(updated);
    }
    t.elapsed()
}

fn bench_steps(c: &mut Criterion) {
    for batch in [32, 64] {
        let mut group = c.benchmark_group(format!("train_step/400-300/replay_1e6/batch_{batch}"));
        group.throughput(Throughput::Elements(1));
        group.sample_size(20);
        for (name, kind) in [("rank", ReplayKind::Rank), ("uniform", ReplayKind::Uniform)] {
            let mut stepper = filled(kind, batch);
            group.bench_function(name, |b| {
                b.iter_custom(|iters| run_steps(&mut stepper, iters as u32))
            });
        }
        group.finish();
    }
}

fn bench_ratio(_: &mut Criterion) {
    for batch in [32, 64] {
        let mut rank = filled(ReplayKind::Rank, batch);
        let mut uniform = filled(ReplayKind::Uniform, batch);
        let mut ratios: Vec<f64> = (0..RATIO_ROUNDS)
            .map(|_| {
                let r = run_steps(&mut rank, RATIO_ROUND).as_secs_f64();
                let u = run_steps(&mut uniform, RATIO_ROUND).as_secs_f64();
                r / u
            })
            .collect();
        ratios.sort_by(f64::total_cmp);
        let median = ratios[ratios.len() / 2];
        println!(
            "train_step/400-300/replay_1e6/batch_{batch}: rank/uniform time per step = {median:.4} \
             (median of {RATIO_ROUNDS} alternating rounds of {RATIO_ROUND} steps; \
             min {:.4}, max {:.4})",
            ratios[0],
            ratios[ratios.len() - 1]
        );
    }
}

/// A stepper of `threads` on a thread of its own, stepping on request: send a step
/// count, receive the time those steps took.
struct Remote {
    go: std::sync::mpsc::Sender<u32>,
    took: std::sync::mpsc::Receiver<Duration>,
}

impl Remote {
    fn new(threads: usize) -> Self {
        let (go, steps) = std::sync::mpsc::channel::<u32>();
        let (done, took) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut stepper = filled_on(ReplayKind::Rank, 32, threads);
            let _ = done.send(Duration::ZERO);
            while let Ok(n) = steps.recv() {
                if done.send(run_steps(&mut stepper, n)).is_err() {
                    break;
                }
            }
        });
        let remote = Self { go, took };
        remote.took.recv().expect("the stepper thread started");
        remote
    }

    fn steps(&self, n: u32) -> Duration {
        self.go.send(n).expect("stepper thread alive");
        self.took.recv().expect("stepper thread alive")
    }
}

fn bench_threads(c: &mut Criterion) {
    let one = Remote::new(1);
    let two = Remote::new(2);
    let mut group = c.benchmark_group("train_step/400-300/replay_1e6/batch_32");
    group.throughput(Throughput::Elements(1));
    group.sample_size(20);
    group.bench_function("rank_threads_2", |b| {
        b.iter_custom(|iters| two.steps(iters as u32))
    });
    group.finish();
    let mut ratios: Vec<f64> = (0..RATIO_ROUNDS)
        .map(|_| {
            let t1 = one.steps(RATIO_ROUND).as_secs_f64();
            let t2 = two.steps(RATIO_ROUND).as_secs_f64();
            t1 / t2
        })
        .collect();
    ratios.sort_by(f64::total_cmp);
    println!(
        "train_step/400-300/replay_1e6/batch_32: rank, steps/s with --threads 2 over \
         --threads 1 = {:.3} (median of {RATIO_ROUNDS} alternating rounds of {RATIO_ROUND} \
         steps; min {:.3}, max {:.3})",
        ratios[ratios.len() / 2],
        ratios[0],
        ratios[ratios.len() - 1]
    );
}

criterion_group!(benches, bench_steps, bench_ratio, bench_threads);
criterion_main!(benches);
