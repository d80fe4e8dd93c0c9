//! Tests of the replay buffer: heap invariants under random operation sequences
//! (proptest), exactness of the rank and uniform samplers (chi-square, fixed seeds), IS
//! weights, ages, overwrite, errors, determinism and checkpoint restore.

use super::*;
use proptest::prelude::*;
use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;
use std::vec;
use std::vec::Vec;

type Small = ReplayBuffer<1, 1, 16>;

fn tr(i: u64) -> Transition<1, 1> {
    Transition {
        obs: [i as f32],
        action: [0.5],
        reward: i as f32,
        next_obs: [i as f32 + 1.0],
        terminated: i.is_multiple_of(7),
    }
}

fn params(kind: ReplayKind, alpha: f32, weight_norm: WeightNorm) -> ReplayParams {
    ReplayParams {
        kind,
        alpha,
        weight_norm,
    }
}

/// Full invariant check against the internals.
fn assert_invariants<const O: usize, const A: usize, const N: usize, S: Storage>(
    b: &ReplayBuffer<O, A, N, S>,
) {
    let len = b.len();
    assert_eq!(len as u64, b.pushes().min(N as u64));
    assert_eq!(b.next as u64, b.pushes() % N as u64);
    let heap = b.heap_entries();
    let pos = &b.pos.as_ref()[..len];
    assert_eq!(
        heap::first_violation(heap, pos),
        None,
        "heap {heap:?} pos {pos:?}"
    );
    // Both ways: every slot is named once, and heap[pos[s]].slot == s.
    for s in 0..len {
        assert_eq!(heap[pos[s] as usize].slot as usize, s);
    }
    for (k, e) in heap.iter().enumerate() {
        assert_eq!(pos[e.slot as usize] as usize, k);
        assert!(e.priority.is_finite() && e.priority >= 0.0);
        assert!(e.priority.is_sign_positive());
    }
}

/// Reference probabilities of ranks `1..=n` by the formula, in f64.
fn rank_probs(n: usize, alpha: f64) -> Vec<f64> {
    let terms: Vec<f64> = (1..=n).map(|i| (i as f64).powf(-alpha)).collect();
    let total: f64 = terms.iter().sum();
    terms.into_iter().map(|t| t / total).collect()
}

/// Chi-square statistic of `counts` against `probs`.
fn chi_square(counts: &[u64], probs: &[f64]) -> f64 {
    let total: u64 = counts.iter().sum();
    counts
        .iter()
        .zip(probs)
        .map(|(&o, &p)| {
            let e = total as f64 * p;
            (o as f64 - e).powi(2) / e
        })
        .sum()
}

/// Upper critical value of chi-square with `df` degrees of freedom at p = 1e-4
/// (Wilson–Hilferty; z = 3.719). Accurate to a few percent for df >= 3, and
/// conservative (too large) for df = 1, 2.
fn chi_square_crit(df: usize) -> f64 {
    let df = df as f64;
    let z = 3.719;
    let c = 2.0 / (9.0 * df);
    df * (1.0 - c + z * c.sqrt()).powi(3)
}

/// A buffer of capacity 256 filled with `n` pushes and scrambled priorities.
fn filled(n: usize, p: ReplayParams, seed: u64) -> ReplayBuffer<1, 1, 256> {
    filled_n::<256>(n, p, seed)
}

/// A buffer of capacity `N` filled with `n` pushes and scrambled priorities.
fn filled_n<const N: usize>(n: usize, p: ReplayParams, seed: u64) -> ReplayBuffer<1, 1, N> {
    let mut b = ReplayBuffer::<1, 1, N>::new(p).unwrap();
    let mut rng = Pcg64::seed_from_u64(seed);
    for i in 0..n as u64 {
        b.push(tr(i));
        let slot = (rng.next_u64() % b.len() as u64) as usize;
        b.update_priority(slot, (rng.next_u32() % 1000) as f32 / 100.0)
            .unwrap();
    }
    b
}

/// Rank counts over `batches` batches of 32.
fn rank_counts<const N: usize>(b: &ReplayBuffer<1, 1, N>, batches: usize, seed: u64) -> Vec<u64> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut counts = vec![0u64; b.len()];
    let mut out = [Sample::EMPTY; 32];
    for _ in 0..batches {
        b.sample(&mut rng, 0.4, &mut out).unwrap();
        for s in &out {
            counts[s.rank - 1] += 1;
        }
    }
    counts
}

#[test]
#[cfg_attr(
    miri,
    ignore = "statistical: hundreds of thousands of draws, hours under Miri"
)]
fn rank_sampling_matches_the_distribution_at_every_fill() {
    // (fill, alpha): N = 1, N < K = 32, N = K, N > K, N = capacity (256), several alpha.
    // 4000 batches of 32 = 128 000 draws; the smallest expected count is ~80.
    // Threshold: chi-square critical value at p = 1e-4 (fixed seeds, so the verdict is
    // reproducible). Stratification only lowers the statistic.
    for &(n, alpha) in &[
        (1, 0.7),
        (2, 0.7),
        (5, 0.7),
        (31, 0.7),
        (32, 0.5),
        (100, 0.7),
        (256, 0.7),
        (256, 1.0),
        (256, 0.0),
        (77, 0.3),
    ] {
        let b = filled(
            n,
            params(ReplayKind::Rank, alpha, WeightNorm::Batch),
            n as u64,
        );
        assert_eq!(b.len(), n);
        let counts = rank_counts(&b, 4000, 99 + n as u64);
        let probs = rank_probs(n, f64::from(alpha));
        if n == 1 {
            assert_eq!(counts, vec![128_000]);
            continue;
        }
        let stat = chi_square(&counts, &probs);
        let crit = chi_square_crit(n - 1);
        assert!(stat < crit, "n={n} alpha={alpha}: chi2 {stat} >= {crit}");
    }
}

#[test]
#[cfg_attr(
    miri,
    ignore = "statistical: hundreds of thousands of draws, hours under Miri"
)]
fn rank_sampling_is_exact_on_the_guessed_search_path() {
    // Fills at and above rank::GUESS_MIN_FILL take the analytic-guess + gallop search.
    // 10 000 batches of 32 = 320 000 draws; smallest expected count ~14 (n = 6000,
    // alpha = 1). Same p = 1e-4 threshold.
    const { assert!(rank::GUESS_MIN_FILL <= 2100) };
    for &(n, alpha) in &[(2100, 0.7), (6000, 1.0), (4096, 0.0), (3000, 0.999)] {
        let b = filled_n::<6000>(n, params(ReplayKind::Rank, alpha, WeightNorm::Batch), 3);
        let counts = rank_counts(&b, 10_000, 17);
        let probs = rank_probs(n, f64::from(alpha));
        let stat = chi_square(&counts, &probs);
        let crit = chi_square_crit(n - 1);
        assert!(stat < crit, "n={n} alpha={alpha}: chi2 {stat} >= {crit}");
    }
}

/// proptest's default configuration natively; four cases without failure persistence under
/// Miri.
fn miri_or_default() -> ProptestConfig {
    if cfg!(miri) {
        ProptestConfig {
            cases: 4,
            failure_persistence: None,
            ..ProptestConfig::default()
        }
    } else {
        ProptestConfig::default()
    }
}

fn prefix_table(n: usize, alpha: f32) -> Vec<f64> {
    let mut prefix = vec![0.0; n];
    rank::rebuild(&mut prefix, n, f64::from(alpha));
    prefix
}

proptest! {
    // Under Miri: a handful of cases (each is thousands of interpreted operations), and no
    // failure file (Miri's isolation forbids the file system).
    #![proptest_config(miri_or_default())]
    #[test]
    fn guessed_search_equals_binary_search(
        n in 1usize..if cfg!(miri) { 2500 } else { 30_000 },
        alpha in prop_oneof![Just(0.0f32), Just(0.7f32), Just(1.0f32), Just(0.99999994f32), 0.0f32..=1.0],
        u in 0.0f64..1.0,
        any_guess in any::<usize>(),
    ) {
        let prefix = prefix_table(n, alpha);
        let target = u * prefix[n - 1];
        let exact = rank::locate(&prefix, target);
        let guess = rank::Guess::new(&prefix, f64::from(alpha));
        prop_assert_eq!(rank::locate_from(&prefix, target, guess.index(target, n)), exact);
        // Any starting point gives the same answer.
        prop_assert_eq!(rank::locate_from(&prefix, target, any_guess % n), exact);
        // Exact table hits and the ends.
        for t in [0.0, prefix[exact], prefix[n - 1], prefix[n / 2]] {
            prop_assert_eq!(rank::locate_from(&prefix, t, guess.index(t, n)), rank::locate(&prefix, t));
        }
    }
}

#[test]
#[cfg_attr(miri, ignore = "a 10^6-entry prefix table per alpha, hours under Miri")]
fn analytic_guess_is_close() {
    // The guess is what makes a draw cheap at 10^6 slots: within 2 ranks of the answer
    // for every target tried, at several alpha.
    for alpha in [0.0f32, 0.3, 0.7, 0.9, 0.9375, 0.95, 0.99999994, 1.0] {
        let n = 1_000_000;
        let prefix = prefix_table(n, alpha);
        let guess = rank::Guess::new(&prefix, f64::from(alpha));
        let mut worst = 0;
        for j in 0..20_000 {
            let target = (j as f64 + 0.5) / 20_000.0 * prefix[n - 1];
            let exact = rank::locate(&prefix, target);
            worst = worst.max(exact.abs_diff(guess.index(target, n)));
        }
        assert!(worst <= 2, "alpha {alpha}: off by {worst}");
    }
}

#[test]
#[cfg_attr(
    miri,
    ignore = "statistical: hundreds of thousands of draws, hours under Miri"
)]
fn chi_square_test_has_power() {
    // The same draws tested against a neighbouring alpha must be rejected, so the test
    // above can fail.
    let b = filled(256, params(ReplayKind::Rank, 0.7, WeightNorm::Batch), 1);
    let counts = rank_counts(&b, 4000, 2);
    let wrong = rank_probs(256, 0.6);
    assert!(chi_square(&counts, &wrong) > 3.0 * chi_square_crit(255));
    let b = filled(5, params(ReplayKind::Rank, 0.7, WeightNorm::Batch), 1);
    let counts = rank_counts(&b, 4000, 2);
    assert!(chi_square(&counts, &rank_probs(5, 0.5)) > chi_square_crit(4));
}

#[test]
fn samples_are_stratified_and_consistent() {
    let alpha = f64::from(0.7f32);
    for n in [1usize, 3, 31, 200] {
        let b = filled(
            n,
            params(ReplayKind::Rank, alpha as f32, WeightNorm::Batch),
            5,
        );
        let probs = rank_probs(n, alpha);
        let mut cum = vec![0.0; n + 1];
        for i in 0..n {
            cum[i + 1] = cum[i] + probs[i];
        }
        let mut rng = Pcg64::seed_from_u64(8);
        let mut out = [Sample::EMPTY; 32];
        // Every sample is checked exactly, so a few batches suffice under Miri.
        for _ in 0..if cfg!(miri) { 4 } else { 200 } {
            b.sample(&mut rng, 0.5, &mut out).unwrap();
            for (k, s) in out.iter().enumerate() {
                // Sample k falls in the k-th equal-mass segment [k/K, (k+1)/K).
                let lo = k as f64 / 32.0;
                let hi = (k + 1) as f64 / 32.0;
                assert!(cum[s.rank] >= lo - 1e-12 && cum[s.rank - 1] <= hi + 1e-12);
                assert_eq!(b.heap_entries()[s.rank - 1].slot as usize, s.slot);
                assert_eq!(b.rank(s.slot).unwrap(), s.rank);
                assert_eq!(b.get(s.slot).unwrap(), &s.transition);
                let p = probs[s.rank - 1];
                assert!(
                    (s.probability - p).abs() <= 1e-9 * p,
                    "{} vs {p}",
                    s.probability
                );
            }
        }
    }
}

#[test]
fn is_weights_follow_the_formula() {
    for norm in [WeightNorm::Batch, WeightNorm::Buffer] {
        for &(n, alpha, beta) in &[(200usize, 0.7f32, 0.4f32), (7, 0.5, 1.0), (150, 1.0, 0.0)] {
            let b = filled(n, params(ReplayKind::Rank, alpha, norm), 3);
            let probs = rank_probs(n, f64::from(alpha));
            let raw = |rank: usize| (n as f64 * probs[rank - 1]).powf(-f64::from(beta));
            let mut rng = Pcg64::seed_from_u64(4);
            let mut out = [Sample::EMPTY; 32];
            for _ in 0..if cfg!(miri) { 4 } else { 50 } {
                b.sample(&mut rng, beta, &mut out).unwrap();
                let max = match norm {
                    WeightNorm::Batch => out.iter().map(|s| raw(s.rank)).fold(0.0, f64::max),
                    WeightNorm::Buffer => raw(n),
                };
                for s in &out {
                    let w = raw(s.rank) / max;
                    assert!(s.is_weight > 0.0 && s.is_weight <= 1.0);
                    assert!(
                        (f64::from(s.is_weight) - w).abs() <= 1e-6 * w,
                        "{norm:?} n={n}: {} vs {w}",
                        s.is_weight
                    );
                }
                if norm == WeightNorm::Batch {
                    assert!(out.iter().any(|s| s.is_weight == 1.0));
                }
                if beta == 0.0 {
                    assert!(out.iter().all(|s| s.is_weight == 1.0));
                }
            }
        }
    }
}

#[test]
#[cfg_attr(
    miri,
    ignore = "statistical: hundreds of thousands of draws, hours under Miri"
)]
fn uniform_sampling_is_uniform_with_unit_weights() {
    for n in [1usize, 5, 256] {
        let b = filled(n, params(ReplayKind::Uniform, 0.7, WeightNorm::Batch), 6);
        let mut rng = Pcg64::seed_from_u64(10);
        let mut counts = vec![0u64; n];
        let mut out = [Sample::EMPTY; 32];
        for _ in 0..4000 {
            b.sample(&mut rng, 0.4, &mut out).unwrap();
            for s in &out {
                counts[s.slot] += 1;
                assert_eq!(s.is_weight, 1.0);
                assert_eq!(s.rank, b.rank(s.slot).unwrap());
                assert_eq!(&s.transition, b.get(s.slot).unwrap());
                assert_eq!(s.probability, 1.0 / n as f64);
            }
        }
        if n > 1 {
            let stat = chi_square(&counts, &vec![1.0 / n as f64; n]);
            assert!(stat < chi_square_crit(n - 1), "n={n}: {stat}");
        }
    }
}

#[test]
fn ages_count_pushes_since_insertion() {
    // Capacity 16, 53 pushes: wrapped three times. reward = push index.
    let mut b = Small::new(ReplayParams::DEFAULT).unwrap();
    for i in 0..53 {
        b.push(tr(i));
    }
    let mut rng = Pcg64::seed_from_u64(1);
    let mut out = [Sample::EMPTY; 16];
    for kind in [ReplayKind::Rank, ReplayKind::Uniform] {
        b.params.kind = kind;
        for _ in 0..20 {
            b.sample(&mut rng, 0.5, &mut out).unwrap();
            for s in &out {
                assert_eq!(s.age as u64, 52 - s.transition.reward as u64);
            }
        }
    }
    for slot in 0..16 {
        let age = b.age(slot).unwrap() as u64;
        assert_eq!(age, 52 - b.get(slot).unwrap().reward as u64);
    }
}

#[test]
fn push_overwrites_the_oldest_with_max_priority() {
    let mut b = ReplayBuffer::<1, 1, 4>::new(ReplayParams::DEFAULT).unwrap();
    assert_eq!(b.max_priority(), 1.0);
    for i in 0..4 {
        assert_eq!(b.push(tr(i)), i as usize);
        assert_eq!(
            b.rank(i as usize).unwrap(),
            1,
            "newest takes rank 1 on ties"
        );
    }
    b.update_priorities(&[0, 1, 2, 3], &[0.5, 3.0, 0.25, 2.0])
        .unwrap();
    assert_eq!(b.max_priority(), 3.0);
    // Full: the next push goes to slot 0 (the oldest), with the current max 3.0.
    assert_eq!(b.push(tr(4)), 0);
    assert_eq!(b.get(0).unwrap().reward, 4.0);
    assert_eq!(b.priority(0).unwrap(), 3.0);
    assert_eq!(b.rank(0).unwrap(), 1);
    assert_eq!(b.len(), 4);
    assert_invariants(&b);
    // Overwriting the slot that holds the maximum keeps that maximum.
    b.update_priority(0, 0.1).unwrap();
    assert_eq!(b.push(tr(5)), 1);
    assert_eq!(b.priority(1).unwrap(), 3.0);
    assert_invariants(&b);
    let rewards: Vec<f32> = b.transitions().iter().map(|t| t.reward).collect();
    assert_eq!(rewards, [4.0, 5.0, 2.0, 3.0]);
}

#[test]
fn a_push_with_its_own_priority_keeps_it_and_the_heap() {
    let mut b = ReplayBuffer::<1, 1, 4>::new(ReplayParams::DEFAULT).unwrap();
    let mut twin = ReplayBuffer::<1, 1, 4>::new(ReplayParams::DEFAULT).unwrap();
    for (i, p) in [4.0f32, 2.0, 1.0, 0.5].into_iter().enumerate() {
        assert_eq!(b.push_with_priority(tr(i as u64), p), Ok(i));
        assert_eq!(b.priority(i).unwrap(), p);
        assert_invariants(&b);
    }
    // Full: slot 0, the root, is overwritten with the lowest priority, which must move
    // down to the last position (past 2.0, then 0.5).
    assert_eq!(b.push_with_priority(tr(4), 0.1), Ok(0));
    assert_eq!(b.priority(0).unwrap(), 0.1);
    assert_eq!(b.rank(0).unwrap(), 4);
    assert_eq!(b.max_priority(), 2.0);
    assert_invariants(&b);
    // Refused priorities change nothing.
    for bad in [f32::NAN, -1.0, f32::INFINITY] {
        assert_eq!(
            b.push_with_priority(tr(9), bad),
            Err(Error::ReplayBadPriority { index: 0 })
        );
    }
    assert_eq!(b.pushes(), 5);
    // At the current maximum it is `push`, bit for bit.
    for i in 0..6 {
        let max = twin.max_priority();
        let mut plain = ReplayBuffer::<1, 1, 4>::new(ReplayParams::DEFAULT).unwrap();
        plain
            .restore(twin.pushes(), twin.transitions(), twin.heap_entries())
            .unwrap();
        assert_eq!(twin.push_with_priority(tr(i), max), Ok(plain.push(tr(i))));
        assert_eq!(twin.heap_entries(), plain.heap_entries());
        if i == 2 {
            twin.update_priorities(&[0, 1, 2], &[0.5, 3.0, 0.25])
                .unwrap();
        }
    }
}

#[test]
fn rebalance_sorts_descending_newest_first_on_ties() {
    let mut b = Small::new(ReplayParams::DEFAULT).unwrap();
    for i in 0..20 {
        b.push(tr(i));
    }
    let ps = [
        5.0, 1.0, 1.0, 0.0, 7.5, 1.0, 2.0, 3.0, 0.0, 9.0, 1.0, 4.0, 1.0, 6.0, 2.0, 8.0,
    ];
    for (slot, &p) in ps.iter().enumerate() {
        b.update_priority(slot, p).unwrap();
    }
    b.rebalance();
    assert_invariants(&b);
    let h = b.heap_entries();
    for w in h.windows(2) {
        assert!(w[0].priority >= w[1].priority);
        if w[0].priority == w[1].priority {
            let (a0, a1) = (
                b.age(w[0].slot as usize).unwrap(),
                b.age(w[1].slot as usize).unwrap(),
            );
            assert!(a0 < a1);
        }
    }
}

#[test]
fn priority_edge_cases() {
    let mut b = Small::new(ReplayParams::DEFAULT).unwrap();
    for i in 0..10 {
        b.push(tr(i));
    }
    b.update_priorities(&[0, 1, 2], &[0.5, 0.25, 2.0]).unwrap();
    let heap_before: Vec<HeapEntry> = b.heap_entries().to_vec();
    for (index, bad) in [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        -1.0,
        -f32::MIN_POSITIVE,
    ]
    .into_iter()
    .enumerate()
    {
        assert_eq!(
            b.update_priority(3, bad),
            Err(Error::ReplayBadPriority { index: 0 })
        );
        // A batch with one bad value changes nothing, and names it.
        assert_eq!(
            b.update_priorities(&[4, 5], &[0.75, bad]),
            Err(Error::ReplayBadPriority { index: 1 }),
            "case {index}"
        );
        assert_eq!(b.heap_entries(), &heap_before[..]);
    }
    assert_eq!(
        b.update_priorities(&[4, 10], &[0.75, 1.0]),
        Err(Error::ReplaySlotOutOfRange { slot: 10, len: 10 })
    );
    assert_eq!(
        b.update_priorities(&[4], &[0.75, 1.0]),
        Err(Error::ReplayLengthMismatch {
            slots: 1,
            priorities: 2
        })
    );
    assert_eq!(b.heap_entries(), &heap_before[..]);
    assert_eq!(
        b.update_priority(10, 1.0),
        Err(Error::ReplaySlotOutOfRange { slot: 10, len: 10 })
    );
    assert_eq!(
        b.priority(10),
        Err(Error::ReplaySlotOutOfRange { slot: 10, len: 10 })
    );
    assert!(b.get(usize::MAX).is_err() && b.age(16).is_err() && b.rank(11).is_err());
    // 0, -0 (stored as +0) and subnormals are accepted.
    b.update_priority(3, -0.0).unwrap();
    assert_eq!(b.priority(3).unwrap().to_bits(), 0.0f32.to_bits());
    b.update_priority(4, f32::from_bits(1)).unwrap();
    assert_eq!(b.priority(4).unwrap().to_bits(), 1);
    b.update_priority(5, 0.0).unwrap();
    assert_invariants(&b);
    // Duplicate slots in one batch: the last value wins.
    b.update_priorities(&[6, 6], &[9.0, 0.125]).unwrap();
    assert_eq!(b.priority(6).unwrap(), 0.125);
}

#[test]
fn sampling_errors_are_typed() {
    let mut b = Small::new(ReplayParams::DEFAULT).unwrap();
    let mut rng = Pcg64::seed_from_u64(0);
    let mut out = [Sample::EMPTY; 32];
    assert_eq!(
        b.sample(&mut rng, 0.5, &mut out[..4]),
        Err(Error::ReplayEmpty)
    );
    b.push(tr(0));
    assert_eq!(
        b.sample(&mut rng, 0.5, &mut out[..0]),
        Err(Error::ReplayBatchSize {
            requested: 0,
            capacity: 16
        })
    );
    assert_eq!(
        b.sample(&mut rng, 0.5, &mut out[..17]),
        Err(Error::ReplayBatchSize {
            requested: 17,
            capacity: 16
        })
    );
    for beta in [f32::NAN, -0.1, 1.5, f32::INFINITY] {
        assert_eq!(
            b.sample(&mut rng, beta, &mut out[..4]),
            Err(Error::ReplayBadBeta)
        );
    }
    assert!(b.sample(&mut rng, 1.0, &mut out[..16]).is_ok());
    assert!(
        out[..16]
            .iter()
            .all(|s| s.slot == 0 && s.rank == 1 && s.is_weight == 1.0)
    );
    for alpha in [f32::NAN, -0.1, 1.01, f32::INFINITY] {
        let p = ReplayParams {
            alpha,
            ..ReplayParams::DEFAULT
        };
        assert!(matches!(Small::new(p), Err(Error::ReplayBadAlpha)));
    }
}

#[test]
fn same_seed_same_samples_bit_for_bit() {
    let run = |seed: u64| {
        let b = filled(200, ReplayParams::DEFAULT, 42);
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut out = [Sample::EMPTY; 32];
        let mut bits = Vec::new();
        for _ in 0..10 {
            b.sample(&mut rng, 0.6, &mut out).unwrap();
            bits.extend(out.iter().map(|s| {
                (
                    s.slot,
                    s.rank,
                    s.is_weight.to_bits(),
                    s.probability.to_bits(),
                )
            }));
        }
        bits
    };
    assert_eq!(run(1), run(1));
    assert_ne!(run(1), run(2));
}

#[test]
fn const_construction_fits_a_static() {
    static BUFFER: ReplayBuffer<3, 1, 8> = match ReplayBuffer::new(ReplayParams::DEFAULT) {
        Ok(b) => b,
        Err(_) => panic!("bad params"),
    };
    assert!(BUFFER.is_empty());
    assert_eq!(BUFFER.capacity(), 8);
    assert_eq!(BUFFER.max_priority(), 1.0);
}

#[test]
#[cfg_attr(
    miri,
    ignore = "fills four 10^6-element arrays: too slow under Miri (smaller tests use Boxed)"
)]
fn boxed_storage_at_a_million_slots() {
    // 10^6 slots of OBS = 4 are ~72 MB: inline they would overflow the test thread's
    // stack; boxed they are allocated in place.
    let mut b = BoxedReplay::<4, 1, 1_000_000>::with_storage(ReplayParams::DEFAULT).unwrap();
    for i in 0..1000u32 {
        b.push(Transition {
            reward: i as f32,
            ..Transition::ZERO
        });
    }
    let mut rng = Pcg64::seed_from_u64(0);
    let mut out = [Sample::EMPTY; 32];
    b.sample(&mut rng, 0.4, &mut out).unwrap();
    assert!(
        out.iter()
            .all(|s| s.slot < 1000 && s.age == 999 - s.transition.reward as usize)
    );
    assert_invariants(&b);
}

#[test]
fn restore_roundtrips_and_validates() {
    let mut a = filled(256, ReplayParams::DEFAULT, 9);
    for i in 0..100 {
        a.push(tr(1000 + i));
    }
    // Through postcard, as the trainer would checkpoint it.
    let mut bytes = vec![0u8; 64 * 1024];
    let t = postcard::to_slice(a.transitions(), &mut bytes)
        .unwrap()
        .to_vec();
    let h = postcard::to_slice(a.heap_entries(), &mut bytes)
        .unwrap()
        .to_vec();
    let transitions: Vec<Transition<1, 1>> = postcard::from_bytes(&t).unwrap();
    let heap: Vec<HeapEntry> = postcard::from_bytes(&h).unwrap();

    let mut b = ReplayBuffer::<1, 1, 256>::new(ReplayParams::DEFAULT).unwrap();
    b.restore(a.pushes(), &transitions, &heap).unwrap();
    assert_invariants(&b);
    assert_eq!(b.pushes(), a.pushes());
    let (mut ra, mut rb) = (Pcg64::seed_from_u64(3), Pcg64::seed_from_u64(3));
    let (mut oa, mut ob) = ([Sample::EMPTY; 32], [Sample::EMPTY; 32]);
    for i in 0..5 {
        a.sample(&mut ra, 0.5, &mut oa).unwrap();
        b.sample(&mut rb, 0.5, &mut ob).unwrap();
        assert_eq!(oa, ob);
        assert_eq!(a.push(tr(i)), b.push(tr(i)));
    }

    // Wrong lengths: rejected, nothing changed.
    let before = b.pushes();
    assert_eq!(
        b.restore(10, &transitions[..9], &heap[..10]),
        Err(Error::ReplayStateLength {
            expected: 10,
            found: 9
        })
    );
    assert_eq!(b.pushes(), before);
    // A repeated slot, a slot out of range, a bad priority, broken heap order: rejected.
    let mut dup = heap.clone();
    dup[5].slot = dup[4].slot;
    assert_eq!(
        b.restore(a.pushes(), &transitions, &dup),
        Err(Error::ReplayStateHeap { index: 5 })
    );
    assert!(b.is_empty());
    let mut out_of_range = heap.clone();
    out_of_range[3].slot = 256;
    assert_eq!(
        b.restore(a.pushes(), &transitions, &out_of_range),
        Err(Error::ReplayStateHeap { index: 3 })
    );
    let mut nan = heap.clone();
    nan[7].priority = f32::NAN;
    assert_eq!(
        b.restore(a.pushes(), &transitions, &nan),
        Err(Error::ReplayStateHeap { index: 7 })
    );
    let mut disorder = heap.clone();
    disorder[0].priority = 0.0;
    assert!(matches!(
        b.restore(a.pushes(), &transitions, &disorder),
        Err(Error::ReplayStateHeap { .. })
    ));
}

/// One step of a random operation sequence.
#[derive(Debug, Clone)]
enum Op {
    Push,
    PushWith(f32),
    Update(usize, f32),
    UpdateBatch(Vec<(usize, f32)>),
    Rebalance,
    Sample(u64),
}

fn priority_strategy() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => (0u32..50).prop_map(|x| x as f32 / 4.0),
        1 => Just(0.0f32),
        1 => Just(-0.0f32),
        1 => Just(f32::from_bits(3)),
        1 => Just(f32::NAN),
        1 => Just(-1.0f32),
        1 => Just(f32::INFINITY),
    ]
}

fn op_strategy() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => Just(Op::Push),
        2 => priority_strategy().prop_map(Op::PushWith),
        4 => (0usize..20, priority_strategy()).prop_map(|(s, p)| Op::Update(s, p)),
        1 => proptest::collection::vec((0usize..20, priority_strategy()), 0..6).prop_map(Op::UpdateBatch),
        1 => Just(Op::Rebalance),
        1 => any::<u64>().prop_map(Op::Sample),
    ]
}

proptest! {
    // Under Miri: a handful of cases (each is thousands of interpreted operations), and no
    // failure file (Miri's isolation forbids the file system).
    #![proptest_config(miri_or_default())]
    #[test]
    fn heap_invariants_hold_under_random_operations(
        // Shorter sequences under Miri (up to 60 operations, enough to wrap the 16-slot ring).
        ops in proptest::collection::vec(op_strategy(), 1..if cfg!(miri) { 60 } else { 120 }),
    ) {
        let mut b = Small::new(ReplayParams::DEFAULT).unwrap();
        // Reference model: priority and push index per slot.
        let mut model: Vec<(f32, u64)> = Vec::new();
        let mut pushes = 0u64;
        for op in ops {
            match op {
                Op::Push => {
                    let max = model.iter().map(|m| m.0).fold(None, |a: Option<f32>, p| Some(a.map_or(p, |a| a.max(p)))).unwrap_or(1.0);
                    let slot = b.push(tr(pushes));
                    prop_assert_eq!(slot as u64, pushes % 16);
                    if slot == model.len() { model.push((max, pushes)); } else { model[slot] = (max, pushes); }
                    pushes += 1;
                    prop_assert_eq!(b.rank(slot).unwrap(), 1);
                }
                Op::PushWith(p) => {
                    let ok = p.is_finite() && p >= 0.0;
                    match b.push_with_priority(tr(pushes), p) {
                        Ok(slot) => {
                            prop_assert!(ok);
                            prop_assert_eq!(slot as u64, pushes % 16);
                            let p = if p == 0.0 { 0.0 } else { p };
                            if slot == model.len() { model.push((p, pushes)); } else { model[slot] = (p, pushes); }
                            pushes += 1;
                        }
                        Err(e) => {
                            prop_assert!(!ok);
                            prop_assert_eq!(e, Error::ReplayBadPriority { index: 0 });
                        }
                    }
                }
                Op::Update(slot, p) => {
                    let ok = slot < model.len() && p.is_finite() && p >= 0.0;
                    let r = b.update_priority(slot, p);
                    prop_assert_eq!(r.is_ok(), ok);
                    if ok { model[slot].0 = p; }
                }
                Op::UpdateBatch(pairs) => {
                    let (slots, ps): (Vec<usize>, Vec<f32>) = pairs.into_iter().unzip();
                    let ok = slots.iter().zip(&ps).all(|(&s, &p)| s < model.len() && p.is_finite() && p >= 0.0);
                    prop_assert_eq!(b.update_priorities(&slots, &ps).is_ok(), ok);
                    if ok { for (&s, &p) in slots.iter().zip(&ps) { model[s].0 = p; } }
                }
                Op::Rebalance => {
                    b.rebalance();
                    let h = b.heap_entries();
                    prop_assert!(h.windows(2).all(|w| w[0].priority >= w[1].priority));
                }
                Op::Sample(seed) => {
                    let mut rng = Pcg64::seed_from_u64(seed);
                    let mut out = [Sample::EMPTY; 8];
                    let r = b.sample(&mut rng, 0.5, &mut out);
                    prop_assert_eq!(r.is_ok(), !model.is_empty());
                    if r.is_ok() {
                        for s in &out {
                            prop_assert_eq!(s.age as u64, pushes - 1 - model[s.slot].1);
                            prop_assert!(s.is_weight > 0.0 && s.is_weight <= 1.0);
                        }
                    }
                }
            }
            assert_invariants(&b);
            prop_assert_eq!(b.len(), model.len());
            for (slot, &(p, push)) in model.iter().enumerate() {
                prop_assert_eq!(b.priority(slot).unwrap(), p);
                prop_assert_eq!(b.get(slot).unwrap(), &tr(push));
                prop_assert_eq!(b.age(slot).unwrap() as u64, pushes - 1 - push);
            }
        }
    }
}

#[test]
fn kinds_and_normalisers_read_back_their_names() {
    use core::str::FromStr;
    for kind in ReplayKind::EVERY {
        assert_eq!(ReplayKind::from_str(kind.name()), Ok(kind));
    }
    assert_eq!(
        ReplayKind::from_str("proportional"),
        Ok(ReplayKind::Proportional)
    );
    // The grids' pair: PER and its uniform baseline, without the proportional kind.
    assert_eq!(ReplayKind::ALL, [ReplayKind::Rank, ReplayKind::Uniform]);
    for norm in WeightNorm::ALL {
        assert_eq!(WeightNorm::from_str(norm.name()), Ok(norm));
    }
    assert_eq!(ReplayKind::from_str("Rank"), Err(UnknownName));
    assert_eq!(WeightNorm::from_str(""), Err(UnknownName));
}

#[cfg(feature = "alloc")]
mod proportional;
