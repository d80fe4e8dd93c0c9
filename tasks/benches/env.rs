//! Environment steps per second, per task: 1,000 `Env::step` calls with a fixed smooth
//! action pattern inside the action bounds (each actuator a sinusoid of its own phase),
//! resetting when an episode ends, as training does. No learning: MuJoCo and the task's
//! own observation, reward and termination work only.
//!
//! Run: `cargo bench -p perch-tasks --features mujoco --bench env`
//! (`scripts/gym_env_speed.py` measures Gymnasium's environments the same way).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use perch_tasks::{Env, Task};
use std::hint::black_box;

const STEPS: u64 = 1_000;

/// The pattern's action at step `t`: actuator `i` at `0.8 · sin(2π t / 25 + i)` of its
/// half-range around the range's centre.
fn action(env: &dyn Env, t: u64, out: &mut Vec<f64>) {
    let b = env.action_bounds();
    out.clear();
    for (i, (lo, hi)) in b.low.iter().zip(&b.high).enumerate() {
        let phase = std::f64::consts::TAU * t as f64 / 25.0 + i as f64;
        out.push(0.5 * (lo + hi) + 0.4 * (hi - lo) * phase.sin());
    }
}

fn steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_step");
    group.throughput(Throughput::Elements(STEPS));
    for task in Task::ALL {
        let mut env = task.make(0).unwrap();
        let mut seed = 0;
        env.reset(Some(seed));
        let mut a = Vec::new();
        let mut t = 0u64;
        group.bench_function(task.name(), |bench| {
            bench.iter(|| {
                for _ in 0..STEPS {
                    action(&*env, t, &mut a);
                    let step = env.step(&a).unwrap();
                    t += 1;
                    if step.done() {
                        seed += 1;
                        env.reset(Some(seed));
                    }
                    black_box(step.reward);
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
