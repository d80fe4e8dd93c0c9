//! The replay's terminal transitions (falls), for the two ablations that act on them:
//! the cap of their priorities at the buffer's median (`--cap-terminal-priority
//! median`, [`lower_median`], [`cap_terminals`]) and uniform replay that draws them `F`
//! times as often (`--terminal-oversample F`, [`TerminalIndex`], [`sample_oversampled`]).
//!
//! Invariants:
//! - Nothing here holds state of its own that a checkpoint would have to carry: the
//!   median is computed from the stored priorities when it is needed, and the index is a
//!   function of the stored transitions ([`TerminalIndex::rebuild`] after a restore gives
//!   the index the run had), so a resumed run samples as one that never stopped.
//! - The over-sampled draw is a function of the buffer's contents and the RNG only: the
//!   `m`-th terminal (or other) transition is counted in slot order, whatever order the
//!   slots were written in.

use crate::error::Error;
use perch_core::replay::{HostReplay, Sample};
use rand::RngCore;

/// The lower median of `priorities` (the `⌈n/2⌉`-th smallest of the `n`), `None` for
/// none; `scratch` is reused for the selection (`O(n)` expected).
pub(crate) fn lower_median(
    priorities: impl Iterator<Item = f32>,
    scratch: &mut Vec<f32>,
) -> Option<f32> {
    scratch.clear();
    scratch.extend(priorities);
    let n = scratch.len();
    if n == 0 {
        return None;
    }
    let (_, median, _) = scratch.select_nth_unstable_by((n - 1) / 2, f32::total_cmp);
    Some(*median)
}

/// Caps `priorities[i]` at `cap` where `terminal[i]` (the minibatch's falls).
pub(crate) fn cap_terminals(
    priorities: &mut [f32],
    terminal: impl Iterator<Item = bool>,
    cap: f32,
) {
    for (p, t) in priorities.iter_mut().zip(terminal) {
        if t {
            *p = p.min(cap);
        }
    }
}

/// Which filled slots hold terminal transitions, with a Fenwick tree of their counts so
/// that the `m`-th terminal (or non-terminal) slot is found in `O(log N)`.
#[derive(Debug, Clone, Default)]
pub(crate) struct TerminalIndex {
    terminal: Vec<bool>,
    /// `tree[i]` (1-based) counts the terminal slots in `(i − lowbit(i), i]`.
    tree: Vec<u32>,
    count: usize,
}

impl TerminalIndex {
    /// An index for `capacity` slots, none terminal.
    pub(crate) fn new(capacity: usize) -> Self {
        Self {
            terminal: vec![false; capacity],
            tree: vec![0; capacity + 1],
            count: 0,
        }
    }

    /// Terminal slots.
    pub(crate) fn count(&self) -> usize {
        self.count
    }

    /// Records whether `slot` now holds a terminal transition.
    pub(crate) fn set(&mut self, slot: usize, terminal: bool) {
        let Some(old) = self.terminal.get_mut(slot) else {
            return;
        };
        if *old == terminal {
            return;
        }
        *old = terminal;
        if terminal {
            self.count += 1;
        } else {
            self.count -= 1;
        }
        let mut i = slot + 1;
        while i < self.tree.len() {
            if terminal {
                self.tree[i] += 1;
            } else {
                self.tree[i] -= 1;
            }
            i += i & i.wrapping_neg();
        }
    }

    /// The index of the transitions in `replay`, by slot.
    pub(crate) fn rebuild<const OBS: usize, const ACT: usize>(
        &mut self,
        replay: &HostReplay<OBS, ACT>,
    ) {
        *self = Self::new(self.terminal.len());
        for (slot, t) in replay.transitions().iter().enumerate() {
            self.set(slot, t.terminated);
        }
    }

    /// The slot of the `m`-th (from 0) terminal transition (`terminal`) or other slot,
    /// in slot order; the caller keeps `m` below their count.
    fn nth(&self, m: usize, terminal: bool) -> usize {
        let n = self.terminal.len();
        let mut pos = 0;
        let mut left = m;
        let mut step = if n == 0 { 0 } else { 1 << n.ilog2() };
        while step > 0 {
            let next = pos + step;
            if next <= n {
                let ones = self.tree[next] as usize;
                let here = if terminal { ones } else { step - ones };
                if here <= left {
                    pos = next;
                    left -= here;
                }
            }
            step >>= 1;
        }
        pos
    }
}

/// Draws `out.len()` samples from `replay` (filled slots `0..n`, `n >= 1`) with terminal
/// transitions `factor` times as likely as the others: `P(j) = w_j / Σ w`, `w_j =
/// factor` for a terminal slot and `1` otherwise, each draw independent, one 53-bit
/// uniform `u` each (`u · Σw` below `factor · T` picks terminal number `⌊u · Σw /
/// factor⌋`, else other number `⌊u · Σw − factor · T⌋`, both in slot order). IS weights
/// are 1, the probability reported is `w_j / Σw`, ranks and ages are the replay's.
pub(crate) fn sample_oversampled<const OBS: usize, const ACT: usize>(
    replay: &HostReplay<OBS, ACT>,
    index: &TerminalIndex,
    factor: f64,
    rng: &mut impl RngCore,
    out: &mut [Sample<OBS, ACT>],
) -> Result<(), Error> {
    let n = replay.len();
    let terminals = index.count().min(n);
    let others = n - terminals;
    let heavy = factor * terminals as f64;
    let mass = heavy + others as f64;
    if n == 0 || mass <= 0.0 {
        return Err(perch_core::Error::ReplayEmpty.into());
    }
    for s in out.iter_mut() {
        let u = (rng.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0) * mass;
        let (slot, weight) = if u < heavy || others == 0 {
            let m = ((u / factor) as usize).min(terminals - 1);
            (index.nth(m, true), factor)
        } else {
            let m = ((u - heavy) as usize).min(others - 1);
            (index.nth(m, false), 1.0)
        };
        *s = Sample {
            slot,
            rank: replay.rank(slot)?,
            probability: weight / mass,
            is_weight: 1.0,
            age: replay.age(slot)?,
            transition: *replay.get(slot)?,
        };
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use perch_core::replay::{ReplayKind, ReplayParams, Transition};
    use rand::SeedableRng;

    fn replay(n: usize, terminal_every: usize) -> (HostReplay<1, 1>, TerminalIndex) {
        let params = ReplayParams {
            kind: ReplayKind::Uniform,
            ..ReplayParams::DEFAULT
        };
        let mut replay = HostReplay::<1, 1>::with_capacity(params, n).unwrap();
        let mut index = TerminalIndex::new(n);
        for i in 0..n {
            let t = Transition {
                obs: [i as f32],
                terminated: i % terminal_every == 0,
                ..Transition::ZERO
            };
            let slot = replay.push(t);
            index.set(slot, t.terminated);
        }
        (replay, index)
    }

    #[test]
    fn the_lower_median_is_the_middle_or_the_lower_middle() {
        let mut scratch = Vec::new();
        let median = |v: &[f32], s: &mut Vec<f32>| lower_median(v.iter().copied(), s);
        assert_eq!(median(&[3.0, 1.0, 2.0], &mut scratch), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0], &mut scratch), Some(2.0));
        assert_eq!(median(&[5.0], &mut scratch), Some(5.0));
        assert_eq!(median(&[], &mut scratch), None);
        let mut p = [3.0, 0.5, 9.0];
        cap_terminals(&mut p, [true, true, false].into_iter(), 1.0);
        assert_eq!(p, [1.0, 0.5, 9.0]);
    }

    #[test]
    fn the_index_finds_the_mth_slot_of_each_kind_in_slot_order() {
        let (_, mut index) = replay(10, 3); // terminal: 0, 3, 6, 9
        assert_eq!(index.count(), 4);
        let t: Vec<usize> = (0..4).map(|m| index.nth(m, true)).collect();
        assert_eq!(t, [0, 3, 6, 9]);
        let o: Vec<usize> = (0..6).map(|m| index.nth(m, false)).collect();
        assert_eq!(o, [1, 2, 4, 5, 7, 8]);
        index.set(3, false);
        index.set(4, true);
        assert_eq!(index.count(), 4);
        assert_eq!(index.nth(1, true), 4);
        assert_eq!(index.nth(2, false), 3);
    }

    /// The share of terminal transitions drawn is `F·T / (F·T + n − T)`, and with `F = 1`
    /// it is their share of the buffer.
    #[test]
    fn over_sampling_draws_falls_at_the_defined_rate() {
        let (replay, index) = replay(1000, 20); // 50 terminal of 1000
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let mut out = vec![Sample::EMPTY; 32];
        for (factor, want) in [(1.0, 0.05), (14.0, 700.0 / 1650.0)] {
            let mut hits = 0usize;
            let draws = 2000;
            for _ in 0..draws {
                sample_oversampled(&replay, &index, factor, &mut rng, &mut out).unwrap();
                for s in &out {
                    assert_eq!(s.transition.terminated, s.slot % 20 == 0);
                    assert_eq!(s.is_weight, 1.0);
                    let w = if s.transition.terminated { factor } else { 1.0 };
                    assert!((s.probability - w / (50.0 * factor + 950.0)).abs() < 1e-12);
                }
                hits += out.iter().filter(|s| s.transition.terminated).count();
            }
            let share = hits as f64 / (draws * 32) as f64;
            let se = (want * (1.0 - want) / (draws * 32) as f64).sqrt();
            assert!(
                (share - want).abs() < 5.0 * se,
                "F {factor}: {share} vs {want}"
            );
        }
    }

    #[test]
    fn a_rebuilt_index_is_the_index() {
        let (replay, index) = replay(37, 4);
        let mut again = TerminalIndex::new(37);
        again.rebuild(&replay);
        assert_eq!(again.count(), index.count());
        assert_eq!(again.tree, index.tree);
    }
}
