//! Training throughput per task: environment steps per second of the trainer's own step
//! (`perch_trainer::train::Stepper`: act, MuJoCo step, store, sample, one DDPG update,
//! new priorities, periodic rebalance) on every registered task, with 400-300 networks,
//! minibatch 32, rank-based replay filled to 10^5 transitions, one thread. (The pendulum
//! at a full 10^6 replay, uniform beside rank-based and `--threads 2` are in the `train`
//! bench.)
//!
//! `cargo bench -p perch-trainer --bench train_tasks`

use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use perch_core::replay::ReplayKind;
use perch_tasks::Task;
use perch_trainer::config::TrainConfig;
use perch_trainer::train::Stepper;

/// Replay capacity (and fill) of every task.
const REPLAY: usize = 100_000;

/// A stepper of `task` at the bench's configuration, its replay filled to capacity with
/// the run's own (uniform random) exploration and its first update made.
fn filled<const OBS: usize, const ACT: usize>(task: Task) -> Stepper<OBS, ACT> {
    let config = TrainConfig {
        task: task.name().into(),
        replay: ReplayKind::Rank,
        batch_size: 32,
        buffer_size: REPLAY,
        learning_starts: REPLAY as u64,
        max_steps: Some(u64::MAX / 2),
        ..TrainConfig::default()
    };
    let mut stepper = Stepper::<OBS, ACT>::new(config).expect("valid configuration");
    while !stepper.step().expect("step") {}
    assert_eq!(stepper.replay_len(), REPLAY);
    stepper
}

fn run_steps<const OBS: usize, const ACT: usize>(
    stepper: &mut Stepper<OBS, ACT>,
    steps: u64,
) -> Duration {
    let t = Instant::now();
    for _ in 0..steps {
        stepper.step().expect("step");
    }
    t.elapsed()
}

fn bench_tasks(c: &mut Criterion) {
    let mut group = c.benchmark_group("train_step/400-300/replay_1e5/batch_32/rank");
    group.throughput(Throughput::Elements(1));
    group.sample_size(20);
    for task in Task::ALL {
        perch_tasks::with_task_dims!(*task, |OBS, ACT| {
            let mut stepper = filled::<OBS, ACT>(*task);
            group.bench_function(task.name(), |b| {
                b.iter_custom(|iters| run_steps(&mut stepper, iters))
            });
        });
    }
    group.finish();
}

criterion_group!(benches, bench_tasks);
criterion_main!(benches);
