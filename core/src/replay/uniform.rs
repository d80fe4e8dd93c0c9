//! Uniform sampling: the baseline DDPG replay of Hou et al. (2017) and Lillicrap et al.
//! (2016). Each sample picks a filled slot uniformly and independently (with
//! replacement); IS weights are all `1`, and the rank reported is the slot's current
//! heap position plus one, so recency and rank analyses run on one code path.
//!
//! The slot is `floor(x * n / 2^64)` for a 64-bit random `x` (Lemire's multiply-shift,
//! without the rejection step, so it never loops): its bias is below `n / 2^64`, under
//! `2^-40` for any `n <= 2^24`.

use super::Sample;
use super::heap::HeapEntry;
use rand_core::RngCore;

/// Fills `slot`, `rank`, `probability` and `is_weight` of every sample in `out`.
///
/// `heap` and `pos` are cut to the fill `n >= 1`.
#[allow(
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    reason = "a u64 times n <= u64::MAX fits in u128, and `>> 64` of it is < n = pos.len(); \
              a position is < n, so `+ 1` cannot overflow"
)]
pub(crate) fn sample<const OBS: usize, const ACT: usize>(
    heap: &[HeapEntry],
    pos: &[u32],
    rng: &mut impl RngCore,
    out: &mut [Sample<OBS, ACT>],
) {
    let n = heap.len();
    debug_assert!(n >= 1 && pos.len() == n);
    let probability = 1.0 / n as f64;
    for s in out.iter_mut() {
        let slot = ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize;
        s.slot = slot;
        // `slot < n == pos.len()` by construction.
        s.rank = pos[slot] as usize + 1;
        s.probability = probability;
        s.is_weight = 1.0;
    }
}
