use super::*;
use crate::blob::{Meta, int8};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::boxed::Box;
use std::vec;

/// The documented two-step rounding in i128: `h = ⌊(acc · m + 2^31) / 2^32⌋`,
/// `⌊(h + ⌊2^k / 2⌋) / 2^k⌋`.
fn reference(acc: i32, r: Requant) -> i128 {
    let h = (i128::from(acc) * i128::from(r.mult) + (1i128 << 31)) >> 32;
    (h + ((1i128 << r.shift) >> 1)) >> r.shift
}

#[test]
fn requant_is_the_documented_rounding_of_the_f32_factor() {
    let mut rng = Pcg64::seed_from_u64(5);
    for _ in 0..if cfg!(miri) { 200 } else { 4000 } {
        // Factors over the whole admitted range [2^-33, 2^-1).
        let factor = f32::from_bits(rng.random_range((94u32 << 23)..(126u32 << 23)));
        let r = Requant::from_f32(factor).unwrap();
        // mult · 2^-(32 + shift) is the factor exactly.
        assert_eq!(
            r.mult as f64 * (-(32.0 + r.shift as f64)).exp2(),
            factor as f64
        );
        assert!((1 << 30..1i64 << 31).contains(&i64::from(r.mult)));
        let acc: i32 = match rng.random_range(0..3) {
            0 => rng.random(),
            1 => rng.random_range(-100_000..100_000),
            _ => [i32::MIN, i32::MAX, 0, -1][rng.random_range(0..4)],
        };
        let want = reference(acc, r).clamp(-127, 127) as i8;
        assert_eq!(r.apply(acc, -127), want, "{factor} {acc}");
        assert_eq!(r.apply(acc, 0), want.max(0));
        // Within one step of the exact product.
        let exact = acc as f64 * factor as f64;
        if exact.abs() < 120.0 {
            assert!((f64::from(want) - exact).abs() <= 1.0, "{factor} {acc}");
        }
    }
    // Half-way cases round up: 0.25 · {2, −2, −6} = 0.5, −0.5, −1.5 → 1, 0, −1.
    let quarter = Requant::from_f32(0.25).unwrap();
    assert_eq!(quarter, Requant::QUARTER);
    assert_eq!(
        [
            quarter.apply(2, -127),
            quarter.apply(-2, -127),
            quarter.apply(-6, -127)
        ],
        [1, 0, -1]
    );
    // The largest shift (31) and a factor just under 2^-1.
    let tiny = Requant::from_f32(REQUANT_MIN).unwrap();
    assert_eq!((tiny.shift, tiny.apply(i32::MAX, -127)), (31, 0));
    let big = Requant::from_f32(0.499_999_97).unwrap();
    assert_eq!((big.shift, big.apply(200, -127)), (0, 100));
}

#[test]
fn requant_rejects_factors_it_cannot_represent() {
    for f in [
        0.0,
        -0.0,
        -0.25,
        f32::NAN,
        f32::INFINITY,
        f32::MIN_POSITIVE / 2.0,
        0.5,
        15.875,
        REQUANT_MIN / 2.0,
    ] {
        assert_eq!(Requant::from_f32(f), None, "{f}");
    }
    assert!(Requant::from_f32(0.499_999_97).is_some());
    assert!(Requant::from_f32(REQUANT_MIN).is_some());
}

#[test]
fn input_quantisation_rounds_half_away_and_saturates() {
    let cases = [
        (0.5f32, 1.0f32, 1i8),
        (-0.5, 1.0, -1),
        (0.49999997, 1.0, 0),
        (2.5, 1.0, 3),
        (1000.0, 1.0, 127),
        (-1000.0, 1.0, -127),
        (f32::NAN, 1.0, 0),
        (f32::INFINITY, 1.0, 127),
        (f32::NEG_INFINITY, 3.0, -127),
        (0.25, 127.0, 32),
    ];
    for (x, m, want) in cases {
        assert_eq!(quantize_input(x, m), want, "{x} · {m}");
    }
}

fn random_float_actor<const O: usize, const H1: usize, const H2: usize>(
    rng: &mut Pcg64,
    normalised: bool,
) -> Box<Actor<O, H1, H2, 1>> {
    let mut a = Box::new(Actor::<O, H1, H2, 1>::zeroed());
    let mut fill = |s: &mut [f32], scale: f32| {
        for v in s {
            *v = rng.random_range(-scale..scale);
        }
    };
    fill(a.layer1.weights.as_flattened_mut(), 1.0);
    fill(&mut a.layer1.bias, 0.2);
    fill(
        a.layer2.weights.as_flattened_mut(),
        2.0 / (H1 as f32).sqrt(),
    );
    fill(&mut a.layer2.bias, 0.2);
    fill(
        a.layer3.weights.as_flattened_mut(),
        2.0 / (H2 as f32).sqrt(),
    );
    fill(&mut a.layer3.bias, 0.1);
    a.action_scale = [3.0];
    a.action_offset = [0.0];
    if normalised {
        let mut n = Normalisation::identity();
        fill(&mut n.mean, 0.5);
        for s in &mut n.std {
            *s = rng.random_range(0.5..2.0);
        }
        a.normalisation = Some(n);
    }
    a
}

#[test]
fn the_int8_actor_tracks_the_float_actor_on_its_calibration_distribution() {
    let mut rng = Pcg64::seed_from_u64(9);
    // Under Miri one case on 40 observations (the same code; Miri is ~1000x slower).
    let (cases, n_obs) = if cfg!(miri) { (1, 40) } else { (4, 500) };
    for case in 0..cases {
        let a = random_float_actor::<4, 64, 64>(&mut rng, case % 2 == 0);
        let obs: std::vec::Vec<[f32; 4]> = (0..n_obs)
            .map(|_| core::array::from_fn(|_| rng.random_range(-1.0f32..1.0)))
            .collect();
        let mut cal = Calibration::new();
        for o in &obs {
            cal.observe(&a, o);
        }
        assert_eq!(cal.count, n_obs as u64);
        let mut q = Box::new(QActor::<4, 64, 64, 1>::zeroed());
        quantize(&a, &cal, &mut q).unwrap();
        let (mut worst, mut sum) = (0.0f32, 0.0f32);
        for o in &obs {
            let (f, i) = (a.forward(o)[0], q.forward(o)[0]);
            worst = worst.max((f - i).abs());
            sum += (f - i).abs();
            assert_eq!(q.forward_portable(o), q.forward(o));
        }
        // Action range ±3: the int8 actor stays within 0.7% of it on average and 3% on
        // every observation.
        let mean = sum / obs.len() as f32;
        std::eprintln!("case {case}: |Δa| mean {mean}, worst {worst}");
        assert!(mean < 0.02, "case {case}: mean |Δa| = {mean}");
        assert!(worst < 0.09, "case {case}: worst |Δa| = {worst}");
        assert!(worst > 0.0, "case {case}: quantisation changed nothing?");

        // Encode, decode: the same actor and bits.
        let meta = Meta::new("t", 1, 2).unwrap();
        let mut buf = vec![0u8; int8::max_encoded_len(QActor::<4, 64, 64, 1>::SHAPE)];
        let n = int8::encode_actor(&q, &meta, &mut buf).unwrap();
        let mut back = Box::new(QActor::<4, 64, 64, 1>::zeroed());
        int8::decode_into(&buf[..n], &mut back).unwrap();
        assert!(*back == *q);
        let mut again = vec![0u8; n];
        assert_eq!(int8::encode_actor(&back, &meta, &mut again), Ok(n));
        assert_eq!(again, buf[..n]);
        // Weights: 4·64 + 64·64 + 64 bytes, plus 4-byte values per row and input.
        assert!(n < 4416 + 4 * (4 * 3 + 64 * 6 + 3) + 64, "{n}");
    }
}

#[test]
fn dead_units_take_their_layers_range_and_an_empty_calibration_is_an_error() {
    let mut rng = Pcg64::seed_from_u64(2);
    let mut a = random_float_actor::<4, 8, 8>(&mut rng, false);
    // Unit 3 of layer 1 never fires: weights 0, bias −1.
    a.layer1.weights[3] = [0.0; 4];
    a.layer1.bias[3] = -1.0;
    let mut cal = Calibration::new();
    for k in 0..50 {
        let o = [k as f32 / 50.0, -0.5, 0.25, 0.0];
        cal.observe(&a, &o);
    }
    assert_eq!(cal.h1[3], 0.0);
    assert_eq!(cal.input[3], 0.0, "a constant observation entry");
    let mut q = QActor::<4, 8, 8, 1>::zeroed();
    quantize(&a, &cal, &mut q).unwrap();
    let widest = cal.h1.iter().fold(0.0f32, |m, r| m.max(*r));
    assert_eq!(q.hidden1.range[3], widest);
    assert_eq!(q.input_range[3], 1.0 - 1.0 / 50.0);

    let empty = Calibration::<4, 8, 8>::new();
    let mut q2 = QActor::<4, 8, 8, 1>::zeroed();
    assert_eq!(
        quantize(&a, &empty, &mut q2),
        Err(Error::BlobZeroRange {
            field: Field::Range(0),
            index: 0
        })
    );
    assert_eq!(q2, QActor::zeroed());
    let mut tanh = a.clone();
    tanh.activations[1] = Activation::Tanh;
    assert_eq!(
        quantize(&tanh, &cal, &mut q2),
        Err(Error::BlobUnsupportedActivation {
            layer: 2,
            activation: Activation::Tanh
        })
    );
}

#[test]
fn forward_never_panics_on_extreme_observations() {
    let mut rng = Pcg64::seed_from_u64(3);
    let a = random_float_actor::<4, 16, 16>(&mut rng, true);
    let mut cal = Calibration::new();
    cal.observe(&a, &[0.5, -0.5, 0.25, 1.0]);
    let mut q = QActor::<4, 16, 16, 1>::zeroed();
    quantize(&a, &cal, &mut q).unwrap();
    for x in [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MAX,
        -f32::MAX,
        0.0,
    ] {
        let y = q.forward(&[x; 4])[0];
        assert!(y.abs() <= 3.0, "{x}: {y}");
    }
}

#[test]
fn the_widest_accumulator_does_not_wrap() {
    // Every weight −128, every input −127, the largest admitted bias: exactly i32::MAX.
    let mut l = QDense::<64, 2>::zeroed();
    l.weights = [[-128; 64]; 2];
    l.bias = [i32::MAX - 64 * 128 * 127, -(i32::MAX - 64 * 128 * 127)];
    let mut acc = [0; 2];
    l.accumulate(&[-127; 64], &mut acc);
    assert_eq!(acc[0], i32::MAX);
    l.accumulate(&[127; 64], &mut acc);
    assert_eq!(acc[1], -i32::MAX);
}

/// A quantized actor with arbitrary integers: weights over the whole int8 range (−128
/// included), biases up to the decoder's bound, requantisation factors over the whole
/// admitted range, ReLU or identity hidden layers.
fn random_qactor<const O: usize, const H1: usize, const H2: usize, const A: usize>(
    rng: &mut Pcg64,
) -> Box<QActor<O, H1, H2, A>> {
    let mut q = Box::new(QActor::<O, H1, H2, A>::zeroed());
    fn layer<const I: usize, const N: usize>(rng: &mut Pcg64, l: &mut QDense<I, N>) {
        for w in l.weights.as_flattened_mut() {
            *w = rng.random();
        }
        let bound = i32::MAX - (I as i32) * 128 * 127;
        for b in &mut l.bias {
            *b = match rng.random_range(0..4) {
                0 => rng.random_range(-bound..=bound),
                1 => [bound, -bound][rng.random_range(0..2)],
                _ => rng.random_range(-20_000..20_000),
            };
        }
        for s in &mut l.scale {
            *s = rng.random_range(1e-4f32..1e-2);
        }
    }
    fn requant(rng: &mut Pcg64, r: &mut [Requant]) {
        for r in r {
            // Mostly factors that keep outputs in range, some anywhere in [2^-33, 2^-1).
            let factor = if rng.random_range(0..4) == 0 {
                f32::from_bits(rng.random_range((94u32 << 23)..(126u32 << 23)))
            } else {
                rng.random_range(1e-4f32..2e-2)
            };
            *r = Requant::from_f32(factor).unwrap();
        }
    }
    layer(rng, &mut q.layer1);
    layer(rng, &mut q.layer2);
    layer(rng, &mut q.layer3);
    requant(rng, &mut q.hidden1.requant);
    requant(rng, &mut q.hidden2.requant);
    for m in &mut q.input_mult {
        *m = rng.random_range(10.0f32..200.0);
    }
    let hidden = [Activation::Relu, Activation::Identity];
    q.activations = [
        hidden[usize::from(rng.random_range(0..4) == 0)],
        hidden[usize::from(rng.random_range(0..4) == 0)],
        Activation::Tanh,
    ];
    q.action_scale = core::array::from_fn(|i| 1.0 + i as f32);
    q
}

/// The packed path's layout (emulated instructions) against the portable path, bit for
/// bit, on `cases` random actors of this shape and random observations.
fn packed_matches_portable<const O: usize, const H1: usize, const H2: usize, const A: usize>(
    seed: u64,
    cases: usize,
) {
    let mut rng = Pcg64::seed_from_u64(seed);
    for case in 0..cases {
        let q = random_qactor::<O, H1, H2, A>(&mut rng);
        for _ in 0..8 {
            let obs: [f32; O] = core::array::from_fn(|_| match rng.random_range(0..8) {
                0 => [f32::NAN, f32::INFINITY, -1e30, 0.0][rng.random_range(0..4)],
                _ => rng.random_range(-2.0f32..2.0),
            });
            let want = q.forward_portable(&obs).map(f32::to_bits);
            assert_eq!(
                q.forward_emulated(&obs).map(f32::to_bits),
                want,
                "{O}-{H1}-{H2}-{A} case {case} {:?}",
                q.activations
            );
            assert_eq!(q.forward(&obs).map(f32::to_bits), want);
        }
    }
}

#[test]
fn the_packed_path_is_the_portable_path_bit_for_bit() {
    let n = if cfg!(miri) { 1 } else { 12 };
    // The shipped pendulum and double-pendulum shapes (the double pendulum's 9 inputs
    // take the unpacked first layer), IN % 8 == 4 tails, a four-input layer, and shapes
    // that are not packable at all (the unpacked path throughout).
    packed_matches_portable::<4, 64, 64, 1>(1, n);
    packed_matches_portable::<9, 64, 64, 1>(2, n);
    packed_matches_portable::<11, 16, 16, 3>(3, n);
    packed_matches_portable::<4, 12, 20, 2>(4, n);
    packed_matches_portable::<8, 4, 8, 1>(5, n);
    packed_matches_portable::<12, 28, 8, 3>(6, n);
    packed_matches_portable::<3, 13, 7, 2>(7, n);
    packed_matches_portable::<4, 8, 6, 1>(8, n);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(if cfg!(miri) { 2 } else { 64 }))]

    /// One packed hidden layer and one packed row on arbitrary integers: exactly the
    /// portable sums, requantised and stored at their slots.
    #[test]
    fn packed_kernels_equal_the_portable_sums(
        w in proptest::collection::vec(proptest::num::i8::ANY, 24 * 12),
        x in proptest::collection::vec(-127i8..=127, 24),
        bias in proptest::collection::vec(-1_000_000i32..1_000_000, 12),
        factor in 1e-6f32..0.4,
    ) {
        use packed::{Emulated, Kernels, Pairs};
        let mut rows = [[0i8; 24]; 12];
        for (r, c) in rows.iter_mut().zip(w.chunks(24)) {
            r.copy_from_slice(c);
        }
        let x: [i8; 24] = x.try_into().unwrap();
        let b: [i32; 12] = bias.try_into().unwrap();
        let r = [Requant::from_f32(factor).unwrap(); 12];
        let mut out = Pairs::<12>::ZERO;
        let p = Pairs::pack(&x);
        Emulated::hidden_relu(&rows, &b, &r, &p, &mut out);
        let got = out.unpack();
        for j in 0..12 {
            let acc = dot_i8(&rows[j], &x, b[j]);
            proptest::prop_assert_eq!(Emulated::row(&rows[j], &p, b[j]), acc);
            proptest::prop_assert_eq!(got[j], r[j].apply(acc, 0));
        }
        proptest::prop_assert_eq!(Pairs::pack(&got).unpack(), got);
    }
}

#[test]
fn pairs_put_every_input_at_its_slot() {
    let x: [i8; 8] = core::array::from_fn(|i| i as i8 + 1);
    assert_eq!(packed::Pairs::pack(&x).0, [1, 3, 2, 4, 5, 7, 6, 8]);
    assert_eq!(packed::Pairs::pack(&x).unpack(), x);
    // A permutation within each group of four.
    let slots: std::vec::Vec<usize> = (0..8).map(packed::slot).collect();
    assert_eq!(slots, [0, 2, 1, 3, 4, 6, 5, 7]);
    assert!(packed::packable(4, 64) && packed::packable(400, 300));
    assert!(!packed::packable(9, 64) && !packed::packable(64, 1) && !packed::packable(0, 0));
}

/// The documented formula, `sat(roundf(x · m))` with NaN giving 0.
fn quantize_input_reference(x: f32, m: f32) -> i8 {
    let t = libm::roundf(x * m);
    if t >= 127.0 {
        127
    } else if t <= -127.0 {
        -127
    } else {
        t as i8
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(if cfg!(miri) { 16 } else { 20_000 }))]

    /// Any f32 bits (NaN, infinities, subnormals, half-way values near every integer).
    #[test]
    fn input_quantisation_is_saturated_roundf(xb in proptest::num::u32::ANY, m in 0.01f32..400.0, k in -130i32..130) {
        let x = f32::from_bits(xb);
        proptest::prop_assert_eq!(quantize_input(x, m), quantize_input_reference(x, m));
        // Exact half-way points and their neighbours.
        for t in [k as f32 + 0.5, k as f32 - 0.5, k as f32] {
            for v in [t, f32::from_bits(t.to_bits().wrapping_add(1)), f32::from_bits(t.to_bits().wrapping_sub(1))] {
                proptest::prop_assert_eq!(quantize_input(v, 1.0), quantize_input_reference(v, 1.0), "{}", v);
            }
        }
    }
}
