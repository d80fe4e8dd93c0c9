//! Actor inference benchmarks: the microcontroller-sized 4-64-64-1 actor, the paper's
//! 4-400-300-1 actor, and a weight-streaming bound for the latter (the same rows and the
//! same 8-lane accumulator structure as `mlp::dot`, adding the weights instead of
//! multiply-adding them with an input: the memory traffic without the arithmetic on `x`).
//!
//! Run: `cargo bench -p perch-core --bench mlp -- --warm-up-time 1 --measurement-time 3`

use criterion::{Criterion, criterion_group, criterion_main};
use perch_core::mlp::{Actor, Dense, LANES, Normalisation};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::hint::black_box;

type Mcu = Actor<4, 64, 64, 1>;
type Paper = Actor<4, 400, 300, 1>;

fn fill(rng: &mut Pcg64, s: &mut [f32], scale: f32) {
    for v in s {
        *v = rng.random_range(-scale..scale);
    }
}

fn randomise_dense<const IN: usize, const OUT: usize>(rng: &mut Pcg64, d: &mut Dense<IN, OUT>) {
    let scale = 1.0 / (IN as f32).sqrt();
    fill(rng, d.weights.as_flattened_mut(), scale);
    fill(rng, &mut d.bias, scale);
}

fn randomise<const O: usize, const H1: usize, const H2: usize, const A: usize>(
    a: &mut Actor<O, H1, H2, A>,
    seed: u64,
) {
    let mut rng = Pcg64::seed_from_u64(seed);
    randomise_dense(&mut rng, &mut a.layer1);
    randomise_dense(&mut rng, &mut a.layer2);
    randomise_dense(&mut rng, &mut a.layer3);
    let mut n = Normalisation::identity();
    fill(&mut rng, &mut n.mean, 1.0);
    for s in &mut n.std {
        *s = rng.random_range(0.5..2.0);
    }
    a.normalisation = Some(n);
    a.action_scale = [3.0; A];
}

/// Sum of one row with `mlp::dot`'s lane structure (`LANES` accumulators from −0.0, then
/// a left-to-right sum of the lanes).
#[inline(always)]
fn row_sum<const N: usize>(w: &[f32; N]) -> f32 {
    let mut acc = [-0.0f32; LANES];
    let (chunks, tail) = w.as_chunks::<LANES>();
    for c in chunks {
        for (a, wi) in acc.iter_mut().zip(c) {
            *a += *wi;
        }
    }
    for (a, wi) in acc.iter_mut().zip(tail) {
        *a += *wi;
    }
    let [first, rest @ ..] = acc;
    rest.iter().fold(first, |s, a| s + *a)
}

fn layer_sum<const IN: usize, const OUT: usize>(d: &Dense<IN, OUT>) -> f32 {
    d.weights.iter().map(row_sum).fold(0.0, |s, r| s + r)
}

/// Streams every weight of the actor once, as `forward` does.
fn stream_weights<const O: usize, const H1: usize, const H2: usize, const A: usize>(
    a: &Actor<O, H1, H2, A>,
) -> f32 {
    layer_sum(&a.layer1) + layer_sum(&a.layer2) + layer_sum(&a.layer3)
}

fn benches(c: &mut Criterion) {
    println!(
        "size_of::<Actor<4,400,300,1>>() = {} bytes; size_of::<Actor<4,64,64,1>>() = {} bytes",
        core::mem::size_of::<Paper>(),
        core::mem::size_of::<Mcu>()
    );
    let obs = [0.1f32, -0.2, 0.05, 0.3];

    let mut mcu: Box<Mcu> = Box::default();
    randomise(&mut *mcu, 1);
    c.bench_function("actor_forward/4-64-64-1", |b| {
        b.iter(|| black_box(&*mcu).forward(black_box(&obs)))
    });

    let mut paper: Box<Paper> = Box::default();
    randomise(&mut *paper, 2);
    c.bench_function("actor_forward/4-400-300-1", |b| {
        b.iter(|| black_box(&*paper).forward(black_box(&obs)))
    });
    c.bench_function("stream_weights/4-400-300-1", |b| {
        b.iter(|| stream_weights(black_box(&*paper)))
    });
    c.bench_function("stream_weights/4-64-64-1", |b| {
        b.iter(|| stream_weights(black_box(&*mcu)))
    });
}

criterion_group!(mlp, benches);
criterion_main!(mlp);
