//! Rank-based sampling (Schaul et al. 2016, §3.3), exact at every fill level.
//!
//! `P(rank i) = i^-alpha / sum_{k<=n} k^-alpha` over the current fill `n`, where the
//! rank of an entry is its heap position plus one (the heap approximates sorted order,
//! as in Schaul et al.; `rebalance` makes it exact).
//!
//! Instead of Schaul's precomputed equal-mass segments (which break down for small
//! buffers: the top rank alone can hold more than `1/K` of the mass) we keep a prefix
//! table `prefix[i] = sum_{k<=i+1} k^-alpha` in `f64`, grown by one term per push while
//! the buffer fills (no partition cache), and invert the CDF: with `K` samples, sample
//! `k` draws `u_k = (k + U_k) / K`, `U_k ~ U[0, 1)`, and takes the first rank whose
//! prefix exceeds `u_k * prefix[n - 1]`. The `K` draws together are stratified, and a
//! sample picked at random from the batch has exactly the distribution above, for any
//! `n >= 1` and any `K >= 1` (including `K > n`). Nothing loops or fails.
//!
//! The probability reported (and used for the IS weight) is the one the search
//! realises: `(prefix[r] - prefix[r - 1]) / prefix[n - 1]`, which equals the formula up
//! to `f64` rounding (relative error below about `1e-9` for `n <= 10^7`).

use super::heap::HeapEntry;
use super::{Sample, WeightNorm};
use rand_core::RngCore;

/// A uniform `f64` in `[0, 1)` with 53 random bits.
#[inline]
pub(crate) fn unit_f64(rng: &mut impl RngCore) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
}

/// The rank term `rank^-alpha`.
#[inline]
fn term(rank: usize, alpha: f64) -> f64 {
    libm::pow(rank as f64, -alpha)
}

/// Writes `prefix[i]` for the fill growing from `i` to `i + 1` (needs `prefix[..i]`).
#[inline]
pub(crate) fn grow(prefix: &mut [f64], i: usize, alpha: f64) {
    let before = if i == 0 { 0.0 } else { prefix[i - 1] };
    prefix[i] = before + term(i + 1, alpha);
}

/// Recomputes `prefix[..n]` from scratch (after a state restore).
pub(crate) fn rebuild(prefix: &mut [f64], n: usize, alpha: f64) {
    for i in 0..n {
        grow(prefix, i, alpha);
    }
}

/// Mass of rank `r + 1` in the table (`prefix[r] - prefix[r - 1]`).
#[inline]
fn mass(prefix: &[f64], r: usize) -> f64 {
    match r.checked_sub(1) {
        None => prefix[0],
        Some(below) => prefix[r] - prefix[below],
    }
}

/// Fills `slot`, `rank`, `probability` and `is_weight` of every sample in `out`.
///
/// `prefix` and `heap` are cut to the fill `n >= 1`; `out` is non-empty.
pub(crate) fn sample<const OBS: usize, const ACT: usize>(
    prefix: &[f64],
    heap: &[HeapEntry],
    rng: &mut impl RngCore,
    beta: f64,
    norm: WeightNorm,
    out: &mut [Sample<OBS, ACT>],
) {
    let n = heap.len();
    debug_assert!(n >= 1 && prefix.len() == n && !out.is_empty());
    let total = prefix[n - 1];
    let k_count = out.len() as f64;
    // w_j / w_max = (n P_j)^-beta / (n P_min)^-beta = (P_min / P_j)^beta, with P_min the
    // smallest probability of the batch or of the buffer (that of rank n).
    let mut p_min = match norm {
        WeightNorm::Buffer => mass(prefix, n - 1) / total,
        WeightNorm::Batch => f64::INFINITY,
    };
    for (k, s) in out.iter_mut().enumerate() {
        let u = (k as f64 + unit_f64(rng)) / k_count;
        let target = u * total;
        // First index whose cumulative mass exceeds the target; `min` covers a target
        // rounded up to `total`.
        let r = prefix.partition_point(|&c| c <= target).min(n - 1);
        let probability = mass(prefix, r) / total;
        p_min = p_min.min(probability);
        s.slot = heap[r].slot as usize;
        s.rank = r + 1;
        s.probability = probability;
    }
    for s in out.iter_mut() {
        s.is_weight = libm::pow(p_min / s.probability, beta) as f32;
    }
}
