//! One DDPG update as the trainer runs it (`perch_trainer::ddpg::Agent::update`: gather,
//! targets, critic and actor steps, soft updates; Lillicrap et al. 2015, 400-300 networks,
//! InvertedPendulum's 4-d observation and 1-d action) at minibatch 32 and 64, beside the
//! bare single-thread sgemm calls the same update makes, so the two throughputs compare
//! directly.
//!
//! Throughput is reported as criterion "elements" = floating-point operations: each
//! matrix product `m×k · k×n` counts `2·m·n·k`; element-wise work (bias, activations,
//! Adam, soft updates) is not counted, so the update's figure is the GEMM FLOPs it
//! achieves including that overhead.
//!
//! `bare_perch` runs the same products through perch's own kernels
//! (`perch_trainer::nn::product`), `bare_sgemm` through gemm's single-thread sgemm, the
//! reference of the project's earlier measurements; `fma_peak` is the core's FMA
//! throughput on registers only, the ceiling for both.
//!
//! `cargo bench -p perch-trainer --bench nn -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use perch_core::replay::{Sample, Transition};
use perch_trainer::ddpg::{Agent, DdpgParams};
use perch_trainer::nn::{
    AdamConfig, CriticWorkspace, HiddenSizes, Optimizer, TdBatch, soft_update,
};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

const OBS: usize = 4;
const ACT: usize = 1;

/// How a product reads its operands, mirroring the layers' calls (see
/// [`Bare::strides`]).
#[derive(Clone, Copy)]
enum Kind {
    /// `Y (m×n) = X (m×k) · Wᵀ`, `W` row-major `n×k`.
    Forward,
    /// `dW (m×n) = dYᵀ · X`, `dY` `k×m`, `X` `k×n`.
    WeightGrad,
    /// `dX (m×n) = dY (m×k) · W[:, cols]`, `W` row-major `k×ld`.
    InputGrad { ld: usize },
}

#[derive(Clone, Copy)]
struct Product {
    m: usize,
    n: usize,
    k: usize,
    kind: Kind,
}

impl Product {
    fn flops(&self) -> u64 {
        2 * (self.m * self.n * self.k) as u64
    }
}

/// The products of one update, in the order the update makes them.
fn update_products(batch: usize, h: HiddenSizes) -> Vec<Product> {
    use Kind::*;
    let HiddenSizes { h1, h2 } = h;
    let p = |m, n, k, kind| Product { m, n, k, kind };
    let actor_fwd = [
        p(batch, h1, OBS, Forward),
        p(batch, h2, h1, Forward),
        p(batch, ACT, h2, Forward),
    ];
    let critic_fwd = [
        p(batch, h1, OBS, Forward),
        p(batch, h2, h1 + ACT, Forward),
        p(batch, 1, h2, Forward),
    ];
    let mut v = Vec::new();
    // Targets on s'.
    v.extend(actor_fwd);
    v.extend(critic_fwd);
    // Critic: forward, then dW/dX for layer 3, dW and the H1 part of dX for layer 2, dW
    // for layer 1.
    v.extend(critic_fwd);
    v.extend([
        p(1, h2, batch, WeightGrad),
        p(batch, h2, 1, InputGrad { ld: h2 }),
        p(h2, h1 + ACT, batch, WeightGrad),
        p(batch, h1, h2, InputGrad { ld: h1 + ACT }),
        p(h1, OBS, batch, WeightGrad),
    ]);
    // Actor: forward, critic forward, dQ/da (layer 3 dX, layer 2 action-column dX), then
    // the actor's backward.
    v.extend(actor_fwd);
    v.extend(critic_fwd);
    v.extend([
        p(batch, h2, 1, InputGrad { ld: h2 }),
        p(batch, ACT, h2, InputGrad { ld: h1 + ACT }),
        p(ACT, h2, batch, WeightGrad),
        p(batch, h2, ACT, InputGrad { ld: h2 }),
        p(h2, h1, batch, WeightGrad),
        p(batch, h1, h2, InputGrad { ld: h1 }),
        p(h1, OBS, batch, WeightGrad),
    ]);
    v
}

/// Buffers for one bare product.
struct Bare {
    p: Product,
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
}

impl Bare {
    fn new(p: Product, rng: &mut impl Rng) -> Self {
        let (a_len, b_len) = match p.kind {
            Kind::Forward => (p.m * p.k, p.n * p.k),
            Kind::WeightGrad => (p.k * p.m, p.k * p.n),
            Kind::InputGrad { ld } => (p.m * p.k, p.k * ld),
        };
        let mut fill = |n| {
            (0..n)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect::<Vec<_>>()
        };
        Self {
            p,
            a: fill(a_len),
            b: fill(b_len),
            c: vec![0.0; p.m * p.n],
        }
    }

    /// `(c_rs, c_cs), (a_rs, a_cs), (b_rs, b_cs)`: the layouts the layers use
    /// (activations and their gradients column-major, weights row-major `[out][in]`).
    fn strides(&self) -> [(usize, usize); 3] {
        let Product { m, n, k, kind } = self.p;
        match kind {
            // Y (col-major) = X (col-major) · Wᵀ.
            Kind::Forward => [(1, m), (1, m), (1, k)],
            // dW (row-major) = dYᵀ · X, dY and X column-major.
            Kind::WeightGrad => [(n, 1), (k, 1), (1, k)],
            // dX (col-major) = dY (col-major) · W[:, cols].
            Kind::InputGrad { ld } => [(1, m), (1, m), (ld, 1)],
        }
    }

    /// The product through perch's own kernels (`perch_trainer::nn::product`).
    fn run_perch(&mut self) {
        let Product { m, n, k, .. } = self.p;
        let [c, a, b] = self.strides();
        perch_trainer::nn::product((m, n, k), &mut self.c, c, &self.a, a, &self.b, b);
    }

    /// The product through gemm's single-thread sgemm, same layouts.
    fn run(&mut self) {
        let Product { m, n, k, .. } = self.p;
        let [(c_rs, c_cs), (a_rs, a_cs), (b_rs, b_cs)] = self.strides();
        // SAFETY: the buffers were sized in `Bare::new` for exactly these strides.
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                self.c.as_mut_ptr(),
                c_cs as isize,
                c_rs as isize,
                false,
                self.a.as_ptr(),
                a_cs as isize,
                a_rs as isize,
                self.b.as_ptr(),
                b_cs as isize,
                b_rs as isize,
                1.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
    }
}

/// A random minibatch as the replay hands it out.
fn minibatch(k: usize, rng: &mut impl Rng) -> Vec<Sample<OBS, ACT>> {
    (0..k)
        .map(|j| {
            let transition = Transition {
                obs: std::array::from_fn(|_| rng.random_range(-1.0..1.0)),
                action: [rng.random_range(-3.0..3.0)],
                reward: rng.random_range(-1.0..1.0),
                next_obs: std::array::from_fn(|_| rng.random_range(-1.0..1.0)),
                terminated: j % 17 == 0,
            };
            Sample {
                is_weight: rng.random_range(0.5..1.0),
                transition,
                ..Sample::EMPTY
            }
        })
        .collect()
}

/// The agent the trainer runs, with Lillicrap et al.'s optimiser settings.
fn agent(hidden: HiddenSizes, rng: &mut impl Rng) -> Agent {
    let params = DdpgParams {
        gamma: 0.99,
        tau: 1e-3,
        target_range: None,
        actor_opt: AdamConfig {
            lr: 1e-4,
            ..AdamConfig::default()
        },
        critic_opt: AdamConfig {
            lr: 1e-3,
            weight_decay: 1e-2,
            ..AdamConfig::default()
        },
        td3: None,
        batch_norm: false,
    };
    Agent::new(OBS, &[-3.0], &[3.0], hidden, params, rng)
}

fn bench_update(c: &mut Criterion) {
    // As in training (see perch_trainer::fpu): subnormals flushed.
    perch_trainer::fpu::flush_subnormals();
    for (label, hidden) in [
        ("400-300", HiddenSizes::PAPER),
        ("64-64", HiddenSizes::SMALL),
    ] {
        for batch in [32usize, 64] {
            if label == "64-64" && batch == 64 {
                continue;
            }
            let mut rng = Pcg64Mcg::seed_from_u64(1);
            let products = update_products(batch, hidden);
            let flops: u64 = products.iter().map(Product::flops).sum();
            let mut group = c.benchmark_group(format!("ddpg_update/{label}/batch{batch}"));
            group.throughput(Throughput::Elements(flops));

            let mut agent = agent(hidden, &mut rng);
            let samples = minibatch(batch, &mut rng);
            group.bench_function("networks", |bench| {
                bench.iter(|| black_box(agent.update(&samples, true, true, &mut rng).outcome))
            });
            assert!(agent.is_finite());

            let mut bare: Vec<Bare> = products.iter().map(|p| Bare::new(*p, &mut rng)).collect();
            group.bench_function("bare_perch", |bench| {
                bench.iter(|| {
                    for p in &mut bare {
                        p.run_perch();
                    }
                    black_box(&bare[0].c);
                })
            });
            group.bench_function("bare_sgemm", |bench| {
                bench.iter(|| {
                    for p in &mut bare {
                        p.run();
                    }
                    black_box(&bare[0].c);
                })
            });

            // Where the time goes outside the products: one Adam step and one soft
            // update of the critic (the actor's cost the same).
            let nets = agent.networks().clone();
            let mut critic = nets.critic.clone();
            let mut grad = critic.zero_grad();
            let mut ws = CriticWorkspace::new();
            let obs: Vec<f32> = samples.iter().flat_map(|s| s.transition.obs).collect();
            let action: Vec<f32> = samples.iter().flat_map(|s| s.transition.action).collect();
            let target_q: Vec<f32> = samples.iter().map(|s| s.transition.reward).collect();
            let td = TdBatch {
                obs: &obs,
                action: &action,
                target_q: &target_q,
                is_weights: None,
            };
            critic.td_loss_backward(&td, &mut ws, &mut grad);
            let mut opt = nets.critic_opt.clone();
            group.bench_function("adam_step_critic", |bench| {
                bench.iter(|| opt.step(&mut critic, &grad))
            });
            let mut target = nets.critic_target.clone();
            group.bench_function("soft_update_critic", |bench| {
                bench.iter(|| soft_update(&mut target, black_box(&critic), 1e-3))
            });
            group.finish();
        }
    }
}

/// Independent FMA chains of [`fma_peak`]: enough to cover the FMA latency times the
/// FMA ports of current x86-64 cores (4-5 cycles × 2).
const PEAK_CHAINS: usize = 12;

/// `iters` rounds of [`PEAK_CHAINS`] independent 8-lane FMAs on registers only (no
/// memory operand): the core's FMA throughput, `iters · 12 · 8 · 2` FLOPs.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_peak(iters: u64, x: f32) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm256_set1_ps(x), _mm256_set1_ps(1.0 - x));
    let mut acc = [_mm256_setzero_ps(); PEAK_CHAINS];
    for (i, v) in acc.iter_mut().enumerate() {
        *v = _mm256_set1_ps(i as f32);
    }
    for _ in 0..iters {
        for v in acc.iter_mut() {
            *v = _mm256_fmadd_ps(*v, a, b);
        }
    }
    let mut out = [0.0f32; 8];
    let mut sum = _mm256_setzero_ps();
    for v in acc {
        sum = _mm256_add_ps(sum, v);
    }
    // SAFETY: `out` holds 8 floats.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum) };
    out.iter().sum()
}

/// The core's measured FMA peak, in FLOPs per second ("elements"), for the update's
/// figures to be read against.
fn bench_peak(c: &mut Criterion) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        const ITERS: u64 = 100_000;
        let mut group = c.benchmark_group("fma_peak");
        group.throughput(Throughput::Elements(ITERS * PEAK_CHAINS as u64 * 8 * 2));
        group.bench_function("avx2_registers", |bench| {
            // SAFETY: AVX2 and FMA were detected above.
            bench.iter(|| unsafe { fma_peak(black_box(ITERS), black_box(0.5)) })
        });
        group.finish();
    }
}

/// The update with `--threads 2` (the bench thread joins a pool of two, as
/// `perch train --threads 2` does), and what one fork-join of that pool costs: back to
/// back (`join_hot`), and after 50 µs of the calling thread's own work, about an
/// environment step, when the other thread may have gone to sleep (`join_after_50us`).
fn bench_threads(c: &mut Criterion) {
    // The bench thread joins the pool for the rest of the process: this group runs last.
    let _threads = perch_trainer::nn::pool::Threads::start(2).expect("two threads");
    perch_trainer::fpu::flush_subnormals();
    let mut group = c.benchmark_group("pool_2");
    group.bench_function("join_hot", |bench| {
        bench.iter(|| rayon::join(|| black_box(1), || black_box(2)))
    });
    group.bench_function("join_after_50us", |bench| {
        bench.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                let idle = std::time::Instant::now();
                while idle.elapsed() < std::time::Duration::from_micros(50) {
                    std::hint::spin_loop();
                }
                let t = std::time::Instant::now();
                rayon::join(|| black_box(1), || black_box(2));
                total += t.elapsed();
            }
            total
        })
    });
    group.finish();
    for batch in [32usize, 64] {
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let flops: u64 = update_products(batch, HiddenSizes::PAPER)
            .iter()
            .map(Product::flops)
            .sum();
        let mut group = c.benchmark_group(format!("ddpg_update/400-300/batch{batch}"));
        group.throughput(Throughput::Elements(flops));
        let mut agent = agent(HiddenSizes::PAPER, &mut rng);
        let samples = minibatch(batch, &mut rng);
        group.bench_function("networks_threads_2", |bench| {
            bench.iter(|| black_box(agent.update(&samples, true, true, &mut rng).outcome))
        });
        group.finish();
    }
}

/// Each distinct product of the 400-300 update at minibatch 32 alone, through perch's
/// kernels and gemm's sgemm at the same layouts (`product/{kind}_{m}x{n}x{k}`).
fn bench_products(c: &mut Criterion) {
    let mut rng = Pcg64Mcg::seed_from_u64(3);
    let mut seen: Vec<(usize, usize, usize)> = Vec::new();
    for p in update_products(32, HiddenSizes::PAPER) {
        if seen.contains(&(p.m, p.n, p.k)) {
            continue;
        }
        seen.push((p.m, p.n, p.k));
        let kind = match p.kind {
            Kind::Forward => "forward",
            Kind::WeightGrad => "dW",
            Kind::InputGrad { .. } => "dX",
        };
        let mut group = c.benchmark_group(format!("product/{kind}_{}x{}x{}", p.m, p.n, p.k));
        group.throughput(Throughput::Elements(p.flops()));
        let mut bare = Bare::new(p, &mut rng);
        group.bench_function("perch", |bench| bench.iter(|| bare.run_perch()));
        group.bench_function("sgemm", |bench| bench.iter(|| bare.run()));
        group.finish();
    }
}

criterion_group!(
    benches,
    bench_peak,
    bench_update,
    bench_products,
    bench_threads
);
criterion_main!(benches);
