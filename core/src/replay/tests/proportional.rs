//! Tests of the proportional sampler: the sum and min trees against a reference rebuilt
//! from the priorities (proptest, and bit for bit after many updates), exactness of the
//! sampled frequencies at every fill (chi-square), IS weights, insertion at the maximum
//! priority, refused priorities, determinism and checkpoint restore.

use super::*;

fn prop(alpha: f32, weight_norm: WeightNorm) -> ReplayParams {
    params(ReplayKind::Proportional, alpha, weight_norm)
}

/// The reference mass of a priority, by the formula in f64.
fn ref_mass(p: f32, alpha: f32) -> f64 {
    f64::from(p.max(f32::MIN_POSITIVE)).powf(f64::from(alpha))
}

/// Reference probabilities of slots `0..len` by the formula.
fn slot_probs<const N: usize, S: Storage>(b: &ReplayBuffer<1, 1, N, S>) -> Vec<f64> {
    let alpha = b.params().alpha;
    let masses: Vec<f64> = (0..b.len())
        .map(|s| ref_mass(b.priority(s).unwrap(), alpha))
        .collect();
    let total: f64 = masses.iter().sum();
    masses.into_iter().map(|m| m / total).collect()
}

/// The sum and min trees hold the masses of the heap's priorities, and every internal
/// node equals its recomputation from its children, bit for bit (what a rebuild gives).
fn assert_tree<const O: usize, const A: usize, const N: usize, S: Storage>(
    b: &ReplayBuffer<O, A, N, S>,
) {
    assert_invariants(b);
    let cap = b.capacity();
    let alpha = f64::from(b.params().alpha);
    let leaves = &b.prefix.as_ref()[..cap];
    let nodes = &b.nodes.as_ref()[..cap];
    let sums: Vec<f64> = nodes.iter().map(|n| n[0]).collect();
    let mins: Vec<f64> = nodes.iter().map(|n| n[1]).collect();
    for (s, &m) in leaves.iter().enumerate() {
        if s < b.len() {
            assert_eq!(m, sumtree::mass(b.priority(s).unwrap(), alpha), "leaf {s}");
            assert!(m > 0.0);
        } else {
            assert_eq!(m.to_bits(), 0, "unfilled leaf {s}");
        }
    }
    let sum = |i: usize| if i >= cap { leaves[i - cap] } else { sums[i] };
    let min = |i: usize| {
        if i >= cap {
            if leaves[i - cap] > 0.0 {
                leaves[i - cap]
            } else {
                f64::INFINITY
            }
        } else {
            mins[i]
        }
    };
    for i in 1..cap {
        assert_eq!(sums[i].to_bits(), (sum(2 * i) + sum(2 * i + 1)).to_bits());
        assert_eq!(mins[i].to_bits(), min(2 * i).min(min(2 * i + 1)).to_bits());
    }
    let filled = &leaves[..b.len()];
    let exact_min = filled.iter().copied().fold(f64::INFINITY, f64::min);
    assert_eq!(min(1), exact_min);
    let total: f64 = filled.iter().sum();
    assert!(
        (sum(1) - total).abs() <= 1e-12 * total,
        "{} vs {total}",
        sum(1)
    );
}

/// Slot counts over `batches` batches of 32.
fn slot_counts<const N: usize>(b: &ReplayBuffer<1, 1, N>, batches: usize, seed: u64) -> Vec<u64> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut counts = vec![0u64; b.len()];
    let mut out = [Sample::EMPTY; 32];
    for _ in 0..batches {
        b.sample(&mut rng, 0.4, &mut out).unwrap();
        for s in &out {
            counts[s.slot] += 1;
        }
    }
    counts
}

/// At every fill `1..=N` (with `N = 37`, not a power of two; fills below and above the
/// batch size 32), the slots' frequencies match `P(j)` by chi-square at p = 1e-4, and
/// every reported probability is the formula's.
fn frequencies_match_at_every_fill(alpha: f32) {
    let batches = if cfg!(miri) { 4 } else { 1500 };
    let fills: Vec<usize> = if cfg!(miri) {
        vec![1, 2, 5, 37]
    } else {
        (1..=37).collect()
    };
    for n in fills {
        let b = filled_n::<37>(n, prop(alpha, WeightNorm::Batch), n as u64);
        assert_tree(&b);
        let probs = slot_probs(&b);
        let counts = slot_counts(&b, batches, 100 + n as u64);
        if !cfg!(miri) && n > 1 {
            let chi = chi_square(&counts, &probs);
            assert!(chi < chi_square_crit(n - 1), "n={n} chi={chi}");
        }
        let mut rng = Pcg64::seed_from_u64(n as u64);
        let mut out = [Sample::EMPTY; 32];
        b.sample(&mut rng, 0.4, &mut out).unwrap();
        for s in &out {
            assert!(s.slot < n);
            let p = probs[s.slot];
            assert!(
                (s.probability - p).abs() <= 1e-12 * p,
                "{} vs {p}",
                s.probability
            );
            assert_eq!(s.rank, b.rank(s.slot).unwrap());
        }
    }
}

#[test]
fn proportional_sampling_matches_the_distribution_at_every_fill() {
    frequencies_match_at_every_fill(0.6);
    frequencies_match_at_every_fill(1.0);
    frequencies_match_at_every_fill(0.0);
}

#[test]
fn the_frequency_test_has_power() {
    // The same counts against uniform probabilities (a different distribution over the
    // same slots) fail it: the test above can fail.
    let b = filled_n::<37>(37, prop(1.0, WeightNorm::Batch), 37);
    let counts = slot_counts(&b, if cfg!(miri) { 4 } else { 1500 }, 5);
    let uniform = vec![1.0 / 37.0; 37];
    if !cfg!(miri) {
        assert!(chi_square(&counts, &uniform) > chi_square_crit(36));
    }
}

#[test]
fn the_batch_is_stratified_over_the_total() {
    // Equal priorities: the tree's leaves are equal, so each stratum `[k/K, (k+1)/K)`
    // of a batch of `K = n` holds exactly one slot: a batch names every slot once.
    let mut b = ReplayBuffer::<1, 1, 32>::new(prop(0.6, WeightNorm::Batch)).unwrap();
    for i in 0..32 {
        b.push(tr(i));
    }
    let mut rng = Pcg64::seed_from_u64(2);
    let mut out = [Sample::EMPTY; 32];
    for _ in 0..20 {
        b.sample(&mut rng, 0.4, &mut out).unwrap();
        let mut slots: Vec<usize> = out.iter().map(|s| s.slot).collect();
        slots.sort_unstable();
        assert_eq!(slots, (0..32).collect::<Vec<_>>());
    }
}

#[test]
fn proportional_is_weights_follow_the_formula() {
    for norm in WeightNorm::ALL {
        let b = filled_n::<64>(40, prop(0.6, norm), 4);
        let probs = slot_probs(&b);
        let mut rng = Pcg64::seed_from_u64(8);
        let mut out = [Sample::EMPTY; 16];
        for beta in [0.0f32, 0.4, 1.0] {
            b.sample(&mut rng, beta, &mut out).unwrap();
            let p_min = match norm {
                WeightNorm::Batch => out.iter().map(|s| probs[s.slot]).fold(1.0, f64::min),
                WeightNorm::Buffer => probs.iter().copied().fold(1.0, f64::min),
            };
            let mut max_w = 0.0f32;
            for s in &out {
                let w = (40.0 * probs[s.slot]).powf(-f64::from(beta))
                    / (40.0 * p_min).powf(-f64::from(beta));
                assert!(
                    (f64::from(s.is_weight) - w).abs() <= 1e-6 * w,
                    "{norm:?} beta={beta}: {} vs {w}",
                    s.is_weight
                );
                max_w = max_w.max(s.is_weight);
            }
            if norm == WeightNorm::Batch || beta == 0.0 {
                assert_eq!(max_w, 1.0);
            }
        }
    }
}

#[test]
fn a_new_transition_enters_at_the_maximum_priority() {
    let mut b = filled_n::<16>(16, prop(0.6, WeightNorm::Batch), 6);
    b.update_priority(3, 50.0).unwrap();
    assert_eq!(b.max_priority(), 50.0);
    let slot = b.push(tr(99));
    assert_eq!(b.priority(slot).unwrap(), 50.0);
    assert_eq!(b.rank(slot).unwrap(), 1);
    assert_tree(&b);
    // While filling too, and `1.0` into an empty buffer.
    let mut e = ReplayBuffer::<1, 1, 8>::new(prop(0.6, WeightNorm::Batch)).unwrap();
    e.push(tr(0));
    assert_eq!(e.priority(0).unwrap(), 1.0);
    e.update_priority(0, 4.0).unwrap();
    e.push(tr(1));
    assert_eq!(e.priority(1).unwrap(), 4.0);
    assert_tree(&e);
}

#[test]
fn zero_priorities_keep_a_positive_probability_and_unfilled_slots_none() {
    let mut b = ReplayBuffer::<1, 1, 16>::new(prop(1.0, WeightNorm::Buffer)).unwrap();
    for i in 0..5 {
        b.push(tr(i));
    }
    b.update_priorities(&[0, 1, 2, 3], &[0.0, -0.0, f32::from_bits(1), 1e30])
        .unwrap();
    assert_tree(&b);
    let mut rng = Pcg64::seed_from_u64(0);
    let mut out = [Sample::EMPTY; 16];
    for _ in 0..200 {
        b.sample(&mut rng, 1.0, &mut out).unwrap();
        for s in &out {
            assert!(s.slot < 5 && s.probability > 0.0);
            assert!((0.0..=1.0).contains(&s.is_weight));
        }
    }
}

#[test]
fn bad_priorities_are_refused_and_change_nothing() {
    let mut b = filled_n::<16>(12, prop(0.6, WeightNorm::Buffer), 3);
    let bits = |b: &ReplayBuffer<1, 1, 16>| {
        let leaves = b.prefix.map(f64::to_bits);
        (leaves, b.nodes.map(|n| n.map(f64::to_bits)), b.heap, b.pos)
    };
    let before = bits(&b);
    for bad in [f32::NAN, -1.0, f32::INFINITY, f32::NEG_INFINITY] {
        assert_eq!(
            b.update_priority(2, bad),
            Err(Error::ReplayBadPriority { index: 0 })
        );
        assert_eq!(
            b.update_priorities(&[1, 2, 3], &[0.5, 0.5, bad]),
            Err(Error::ReplayBadPriority { index: 2 })
        );
    }
    assert_eq!(
        b.update_priorities(&[1, 12], &[0.5, 0.5]),
        Err(Error::ReplaySlotOutOfRange { slot: 12, len: 12 })
    );
    assert_eq!(
        b.update_priorities(&[1], &[0.5, 0.5]),
        Err(Error::ReplayLengthMismatch {
            slots: 1,
            priorities: 2
        })
    );
    assert_eq!(before, bits(&b));
}

#[test]
fn many_updates_leave_the_tree_equal_to_a_rebuild() {
    // Path recomputation, not deltas: after 10^5 updates of wildly different sizes the
    // tree is exactly what rebuilding from its leaves gives.
    let mut b = ReplayBuffer::<1, 1, 100>::new(prop(0.6, WeightNorm::Buffer)).unwrap();
    for i in 0..100 {
        b.push(tr(i));
    }
    let mut rng = Pcg64::seed_from_u64(11);
    let updates = if cfg!(miri) { 300 } else { 100_000 };
    for _ in 0..updates {
        let slot = (rng.next_u32() % 100) as usize;
        let p = f32::from_bits(rng.next_u32() % 0x7f00_0000);
        b.update_priority(slot, p).unwrap();
    }
    assert_tree(&b);
    let mut fresh = ReplayBuffer::<1, 1, 100>::new(prop(0.6, WeightNorm::Buffer)).unwrap();
    fresh
        .restore(b.pushes(), b.transitions(), b.heap_entries())
        .unwrap();
    let bits = |b: &ReplayBuffer<1, 1, 100>| b.nodes.map(|n| n.map(f64::to_bits));
    assert_eq!(bits(&b), bits(&fresh));
}

#[test]
fn proportional_restore_roundtrips_and_validates() {
    let p = prop(0.6, WeightNorm::Buffer);
    let mut a = filled_n::<64>(64, p, 9);
    for i in 0..30 {
        a.push(tr(1000 + i));
    }
    let (transitions, heap) = (a.transitions().to_vec(), a.heap_entries().to_vec());
    let mut b = ReplayBuffer::<1, 1, 64>::new(p).unwrap();
    b.restore(a.pushes(), &transitions, &heap).unwrap();
    assert_tree(&b);
    let (mut ra, mut rb) = (Pcg64::seed_from_u64(3), Pcg64::seed_from_u64(3));
    let (mut oa, mut ob) = ([Sample::EMPTY; 32], [Sample::EMPTY; 32]);
    for i in 0..5 {
        a.sample(&mut ra, 0.5, &mut oa).unwrap();
        b.sample(&mut rb, 0.5, &mut ob).unwrap();
        assert_eq!(oa, ob);
        assert_eq!(a.push(tr(i)), b.push(tr(i)));
        a.update_priority(i as usize, 0.25).unwrap();
        b.update_priority(i as usize, 0.25).unwrap();
    }
    // A partial fill restores with mass only on its slots.
    let c = filled_n::<64>(10, p, 1);
    b.restore(c.pushes(), c.transitions(), c.heap_entries())
        .unwrap();
    assert_tree(&b);
    assert_eq!(b.len(), 10);
    // Wrong lengths change nothing; a bad heap leaves the buffer empty, tree included.
    let before = b.nodes.map(|n| n.map(f64::to_bits));
    assert!(matches!(
        b.restore(5, &transitions[..4], &heap[..5]),
        Err(Error::ReplayStateLength { .. })
    ));
    assert_eq!(b.nodes.map(|n| n.map(f64::to_bits)), before);
    assert_tree(&b);
    let corruptions: [fn(&mut Vec<HeapEntry>); 5] = [
        |h: &mut Vec<HeapEntry>| h[5].slot = h[4].slot,
        |h: &mut Vec<HeapEntry>| h[3].slot = 64,
        |h: &mut Vec<HeapEntry>| h[7].priority = f32::NAN,
        |h: &mut Vec<HeapEntry>| h[9].priority = -2.0,
        |h: &mut Vec<HeapEntry>| h[0].priority = 0.0,
    ];
    for corrupt in corruptions {
        let mut h = heap.clone();
        corrupt(&mut h);
        assert!(matches!(
            b.restore(a.pushes(), &transitions, &h),
            Err(Error::ReplayStateHeap { .. })
        ));
        assert!(b.is_empty());
        assert_tree(&b);
        let mut out = [Sample::EMPTY; 4];
        assert_eq!(
            b.sample(&mut Pcg64::seed_from_u64(0), 0.5, &mut out),
            Err(Error::ReplayEmpty)
        );
    }
}

#[test]
fn clear_empties_the_tree() {
    let mut b = filled_n::<16>(16, prop(0.6, WeightNorm::Buffer), 2);
    b.clear();
    assert_tree(&b);
    b.push(tr(0));
    let mut out = [Sample::EMPTY; 8];
    b.sample(&mut Pcg64::seed_from_u64(1), 0.5, &mut out)
        .unwrap();
    assert!(
        out.iter()
            .all(|s| s.slot == 0 && s.probability == 1.0 && s.is_weight == 1.0)
    );
}

#[test]
fn proportional_same_seed_same_samples_bit_for_bit() {
    let b = filled_n::<64>(50, prop(0.6, WeightNorm::Batch), 12);
    let (mut r1, mut r2) = (Pcg64::seed_from_u64(4), Pcg64::seed_from_u64(4));
    let (mut o1, mut o2) = ([Sample::EMPTY; 32], [Sample::EMPTY; 32]);
    b.sample(&mut r1, 0.3, &mut o1).unwrap();
    b.sample(&mut r2, 0.3, &mut o2).unwrap();
    assert_eq!(o1, o2);
}

#[test]
fn boxed_proportional_keeps_its_tree_and_the_other_kinds_none() {
    let mut b = BoxedReplay::<1, 1, 1000>::with_storage(prop(0.6, WeightNorm::Buffer)).unwrap();
    for i in 0..1500 {
        b.push(tr(i));
        b.update_priority((i % 1000) as usize, (i % 13) as f32)
            .unwrap();
    }
    assert_tree(&b);
    let r = HostReplay::<1, 1>::with_capacity(ReplayParams::DEFAULT, 1000).unwrap();
    assert!(r.nodes.is_empty());
    let c = ReplayBuffer::<1, 1, 5>::new(prop(0.6, WeightNorm::Batch)).unwrap();
    assert_tree(&c);
    // A static proportional buffer, as the rank one.
    static STATIC: ReplayBuffer<3, 1, 8> = match ReplayBuffer::new(ReplayParams {
        kind: ReplayKind::Proportional,
        alpha: 0.6,
        weight_norm: WeightNorm::Batch,
    }) {
        Ok(b) => b,
        Err(_) => panic!("bad params"),
    };
    assert!(STATIC.is_empty());
}

proptest! {
    #![proptest_config(miri_or_default())]
    #[test]
    fn the_tree_holds_under_random_operations(
        ops in proptest::collection::vec(op_strategy(), 1..if cfg!(miri) { 40 } else { 120 }),
        norm in prop_oneof![Just(WeightNorm::Batch), Just(WeightNorm::Buffer)],
        alpha in prop_oneof![Just(0.0f32), Just(0.6), Just(1.0), 0.0f32..=1.0],
    ) {
        // Capacity 13: not a power of two, wrapped by the longer sequences.
        let mut b = ReplayBuffer::<1, 1, 13>::new(prop(alpha, norm)).unwrap();
        for op in ops {
            match op {
                Op::Push => {
                    let max = b.max_priority();
                    let slot = b.push(tr(b.pushes()));
                    prop_assert_eq!(b.priority(slot).unwrap(), max);
                }
                Op::PushWith(p) => {
                    let ok = p.is_finite() && p >= 0.0;
                    let r = b.push_with_priority(tr(b.pushes()), p);
                    prop_assert_eq!(r.is_ok(), ok);
                    if let Ok(slot) = r {
                        prop_assert_eq!(b.priority(slot).unwrap(), if p == 0.0 { 0.0 } else { p });
                    }
                }
                Op::Update(slot, p) => {
                    let ok = slot < b.len() && p.is_finite() && p >= 0.0;
                    prop_assert_eq!(b.update_priority(slot, p).is_ok(), ok);
                }
                Op::UpdateBatch(pairs) => {
                    let (slots, ps): (Vec<usize>, Vec<f32>) = pairs.into_iter().unzip();
                    let ok = slots.iter().zip(&ps).all(|(&s, &p)| s < b.len() && p.is_finite() && p >= 0.0);
                    prop_assert_eq!(b.update_priorities(&slots, &ps).is_ok(), ok);
                }
                Op::Rebalance => {
                    // Sorting the heap leaves the tree (indexed by slot) as it was.
                    b.rebalance();
                    if b.pushes() % 5 == 4 { b.clear(); }
                }
                Op::Sample(seed) => {
                    let mut rng = Pcg64::seed_from_u64(seed);
                    let mut out = [Sample::EMPTY; 8];
                    let r = b.sample(&mut rng, 0.5, &mut out);
                    prop_assert_eq!(r.is_ok(), !b.is_empty());
                    if r.is_ok() {
                        let probs = slot_probs(&b);
                        for s in &out {
                            prop_assert!(s.slot < b.len());
                            let p = probs[s.slot];
                            prop_assert!((s.probability - p).abs() <= 1e-12 * p);
                            prop_assert!((0.0..=1.0).contains(&s.is_weight));
                        }
                    }
                }
            }
            assert_tree(&b);
        }
    }
}

#[test]
fn a_target_at_or_past_the_total_still_finds_a_filled_slot() {
    // Rounding can put `u * total` at the total itself (or a subtracted target past its
    // subtree's sum); the descent never enters an empty subtree, so the slot is filled.
    for cap_fill in [(16usize, 5usize), (16, 1), (16, 16), (13, 7)] {
        let (cap, n) = cap_fill;
        let mut b = HostReplay::<1, 1>::with_capacity(prop(0.6, WeightNorm::Batch), cap).unwrap();
        for i in 0..n {
            b.push(tr(i as u64));
            b.update_priority(i, 1.0 + i as f32).unwrap();
        }
        let tree = b.tree().unwrap();
        let total = tree.total();
        for target in [0.0, total * 0.5, total, total * (1.0 + 1e-15), total * 2.0] {
            let slot = tree.find(target);
            assert!(
                slot < n,
                "cap {cap}, fill {n}: target {target} of {total} -> {slot}"
            );
        }
    }
}
