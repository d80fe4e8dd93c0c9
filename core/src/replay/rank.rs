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
//! The search is exact and cheap at 10^6 slots: an analytic guess of the answer (the
//! midpoint-rule approximation `prefix[i - 1] ~ ((i + 1/2)^(1-alpha)) / (1 - alpha) + Z`,
//! or `ln(i + 1/2) + Z` at `alpha = 1`, with `Z` fitted at `i = n`; off by about one
//! rank) is refined by galloping outwards and binary search in the table, so a draw
//! touches one or two cache lines of the table instead of `log2 n` scattered ones. The
//! table alone decides the result; a poor guess only costs time (`O(log n)` at worst).
//! Below [`GUESS_MIN_FILL`] slots a plain binary search is used.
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
#[allow(
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    reason = "callers grow the table in order, `i < prefix.len() <= u32::MAX`: `i - 1` only \
              for `i >= 1`, `i + 1` cannot overflow"
)]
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
#[allow(
    clippy::indexing_slicing,
    reason = "callers pass `r < prefix.len()`; `r - 1` is the checked `below`"
)]
#[inline]
fn mass(prefix: &[f64], r: usize) -> f64 {
    match r.checked_sub(1) {
        None => prefix[0],
        Some(below) => prefix[r] - prefix[below],
    }
}

/// Fill from which draws start from the analytic guess (below it the table is small
/// enough to stay in cache and a plain binary search is as fast).
pub(crate) const GUESS_MIN_FILL: usize = 2048;

/// The analytic inverse of the prefix table for one fill `n` (see the module doc).
#[derive(Debug, Clone, Copy)]
pub(crate) enum Guess {
    /// `alpha < 1`: `prefix[i - 1] ~ (i + 1/2)^e / e + z` with `e = 1 - alpha`.
    Power {
        /// `e = 1 - alpha > 0`.
        e: f64,
        /// The fitted constant `z`.
        z: f64,
    },
    /// `alpha = 1`: `prefix[i - 1] ~ ln(i + 1/2) + z`.
    Log {
        /// The fitted constant `z`.
        z: f64,
    },
}

impl Guess {
    /// The guess for fill `n = prefix.len() >= 1`, fitted to `prefix[n - 1]`.
    #[allow(
        clippy::indexing_slicing,
        clippy::arithmetic_side_effects,
        reason = "callers pass a non-empty table (the sampler a fill `n >= GUESS_MIN_FILL`), \
                  so `n - 1` is in range"
    )]
    pub(crate) fn new(prefix: &[f64], alpha: f64) -> Self {
        let n = prefix.len();
        let total = prefix[n - 1];
        let x = n as f64 + 0.5;
        let e = 1.0 - alpha;
        if e > 0.0 {
            Guess::Power {
                e,
                z: total - libm::pow(x, e) / e,
            }
        } else {
            Guess::Log {
                z: total - libm::log(x),
            }
        }
    }

    /// Guessed index (0-based rank) of the first prefix entry above `target`, in
    /// `0..n`.
    #[inline]
    pub(crate) fn index(self, target: f64, n: usize) -> usize {
        let x = match self {
            // The exponent 1/e amplifies rounding in the base by 1/e: f32 (`powf`, about
            // 4x cheaper) is precise enough to a fraction of a rank at 10^6 for
            // e >= 1/16; smaller e (alpha > 0.9375) takes the f64 route.
            Guess::Power { e, z } if e >= 0.0625 => {
                let base = ((target - z) * e).max(0.0) as f32;
                f64::from(libm::powf(base, (1.0 / e) as f32))
            }
            Guess::Power { e, z } => libm::pow(((target - z) * e).max(0.0), 1.0 / e),
            Guess::Log { z } => libm::exp(target - z),
        };
        // `as` saturates: negative and NaN give 0, huge values usize::MAX.
        ((x - 0.5) as usize).min(n.saturating_sub(1))
    }
}

/// The first index `r` with `prefix[r] > target`, clamped to `n - 1`, searching
/// outwards from `guess < n`. Exact whatever the guess.
#[allow(
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    reason = "probes stay in `0..n` by the loop tests (`h >= step` before `h - step`, `probe < \
              n` before indexing), `lo <= hi <= n`, `step` at most doubles past `n` once, and \
              `n >= 1` (caller); `n` f64s fit in the address space, so `l + step` cannot \
              overflow"
)]
#[inline]
pub(crate) fn locate_from(prefix: &[f64], target: f64, guess: usize) -> usize {
    let n = prefix.len();
    // Invariant: every index < lo has prefix <= target; every index >= hi has
    // prefix > target (or hi == n). All probes are < n.
    let (lo, hi);
    let mut step = 1;
    if prefix[guess] > target {
        let mut h = guess;
        loop {
            if h < step {
                lo = 0;
                break;
            }
            let probe = h - step;
            if prefix[probe] <= target {
                lo = probe + 1;
                break;
            }
            h = probe;
            step *= 2;
        }
        hi = h;
    } else {
        let mut l = guess + 1;
        loop {
            let probe = l + step - 1;
            if probe >= n {
                hi = n;
                break;
            }
            if prefix[probe] > target {
                hi = probe;
                break;
            }
            l = probe + 1;
            step *= 2;
        }
        lo = l;
    }
    (lo + prefix[lo..hi].partition_point(|&c| c <= target)).min(n - 1)
}

/// The first index `r` with `prefix[r] > target`, clamped to `n - 1` (plain binary
/// search; the reference for [`locate_from`]).
#[inline]
pub(crate) fn locate(prefix: &[f64], target: f64) -> usize {
    prefix
        .partition_point(|&c| c <= target)
        .min(prefix.len().saturating_sub(1))
}

/// Fills `slot`, `rank`, `probability` and `is_weight` of every sample in `out`.
///
/// `prefix` and `heap` are cut to the fill `n >= 1`; `out` is non-empty.
#[allow(
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    reason = "the fill `n = prefix.len() = heap.len() >= 1` (caller), and the search returns \
              `r < n`"
)]
pub(crate) fn sample<const OBS: usize, const ACT: usize>(
    prefix: &[f64],
    heap: &[HeapEntry],
    rng: &mut impl RngCore,
    alpha: f64,
    beta: f32,
    norm: WeightNorm,
    out: &mut [Sample<OBS, ACT>],
) {
    let n = heap.len();
    debug_assert!(n >= 1 && prefix.len() == n && !out.is_empty());
    let total = prefix[n - 1];
    let k_count = out.len() as f64;
    let guess = (n >= GUESS_MIN_FILL).then(|| Guess::new(prefix, alpha));
    // w_j / w_max = (n P_j)^-beta / (n P_min)^-beta = (P_min / P_j)^beta, with P_min the
    // smallest probability of the batch or of the buffer (that of rank n).
    let mut p_min = match norm {
        WeightNorm::Buffer => mass(prefix, n - 1) / total,
        WeightNorm::Batch => f64::INFINITY,
    };
    for (k, s) in out.iter_mut().enumerate() {
        let u = (k as f64 + unit_f64(rng)) / k_count;
        let target = u * total;
        // First index whose cumulative mass exceeds the target; the clamp covers a
        // target rounded up to `total`.
        let r = match guess {
            Some(g) => locate_from(prefix, target, g.index(target, n)),
            None => locate(prefix, target),
        };
        let probability = mass(prefix, r) / total;
        p_min = p_min.min(probability);
        s.slot = heap[r].slot as usize;
        s.rank = r + 1;
        s.probability = probability;
    }
    for s in out.iter_mut() {
        // In f32: the weight is stored as f32 anyway (`powf` error about 1 ulp).
        s.is_weight = libm::powf((p_min / s.probability) as f32, beta).min(1.0);
    }
}
