//! Prioritized experience replay: ring storage plus an indexed max-heap over
//! priorities, sampled by rank (Schaul et al. 2016, rank-based variant; as used for
//! DDPG by Hou et al. 2017), in proportion to the priorities (Schaul's proportional
//! variant, through a sum tree) or uniformly (the DDPG baseline).
//!
//! # Structure
//!
//! - **Ring** ([`ReplayBuffer::push`]): `N` transition slots written in order; once full,
//!   a push overwrites the oldest slot. The capacity `N` is a const generic, and the
//!   arrays live in a [`Storage`]: [`Inline`] (`[T; N]`, `const fn new`, fits a
//!   `static`) or `Boxed` (feature `alloc`; host trainers at 10^6 slots).
//! - **Heap** (`heap`): an indexed binary max-heap of [`HeapEntry`] `(priority, slot)`
//!   with a position map `pos`, invariant `pos[heap[k].slot] == k` for `k < len` (and
//!   so `heap[pos[s]].slot == s`), plus heap order `heap[parent(k)].priority >=
//!   heap[k].priority`. [`ReplayBuffer::update_priority`] is `O(log N)`.
//! - **Rank sampler** (`rank`): rank `i` = heap position `i - 1`; `P(i) = i^-alpha /
//!   sum_{k<=n} k^-alpha` over the fill `n`, drawn exactly (inverse CDF on an `f64`
//!   prefix table, `K` stratified draws `u_k = (k + U_k) / K`) for every `n >= 1`,
//!   including `n < K`. [`ReplayBuffer::rebalance`] sorts the heap so ranks are exact.
//! - **Proportional sampler** (`sumtree`): `P(j) = p_j^alpha / sum_k p_k^alpha` over the
//!   filled slots, drawn exactly through a sum tree indexed by slot (with a min tree
//!   beside it for [`WeightNorm::Buffer`]), the same `K` stratified draws; every push
//!   and priority update rewrites one leaf and its path to the root, `O(log N)`. The
//!   heap is kept as for the other kinds (the maximum priority, the ranks reported, the
//!   checkpoint state), and the tree is rebuilt from it on restore. The tree's leaves
//!   reuse the rank sampler's prefix array; its internal nodes (a sum and a minimum)
//!   are one more array, `16 N` bytes, which [`Inline`] storage holds for every kind (a const
//!   generic array cannot depend on a run-time kind) and `Boxed` only for this one.
//! - **Uniform sampler** (`uniform`): the same call and [`Sample`] shape, IS weights 1.
//!
//! # Priorities
//!
//! A new transition enters with the current maximum priority (the heap root; `1.0` when
//! the buffer is empty) and, on a tie, is moved above the equal entries, so it takes
//! rank 1 and is likely replayed soon (Schaul et al. §3.3);
//! [`ReplayBuffer::push_with_priority`] gives it a priority of the caller's instead. Priorities given to
//! [`ReplayBuffer::update_priority`] are meant to be `|td_error|` (plus the trainer's
//! epsilon, if any). They must be finite and non-negative: `0` and subnormals are kept
//! as they are (ranks only need an order, and rank `n` still has positive probability;
//! the proportional sampler weighs them as [`f32::MIN_POSITIVE`], so they keep a
//! positive probability there too),
//! `-0.0` is stored as `+0.0`, and negative, NaN or infinite values return
//! [`Error::ReplayBadPriority`] and change nothing.
//!
//! # Importance-sampling weights
//!
//! `w_j = (n * P(j))^-beta`, divided by the largest weight of the batch
//! ([`WeightNorm::Batch`], Schaul's choice) or of the whole buffer
//! ([`WeightNorm::Buffer`], the weight of rank `n`, or of the smallest priority for the
//! proportional sampler), with `P(j)` the probability the sampler realised. `beta` is passed per call (the trainer anneals it).
//!
//! # Determinism, failures, checkpoints
//!
//! The RNG is passed in; the same buffer contents and the same RNG state give the same
//! samples, bit for bit. Nothing panics on any input: an empty buffer, a bad batch
//! size, slot, priority, alpha or beta return an [`Error`]. The full state is
//! [`ReplayBuffer::pushes`], [`ReplayBuffer::transitions`] and
//! [`ReplayBuffer::heap_entries`] (all serde-able), and [`ReplayBuffer::restore`] puts
//! it back after validating it; the ring head, the fill and every age follow from
//! `pushes`.

#[cfg(feature = "clap")]
mod cli;
mod heap;
mod rank;
pub(crate) mod serde_array;
mod storage;
mod sumtree;
mod uniform;

pub use heap::HeapEntry;
#[cfg(feature = "alloc")]
pub use storage::Boxed;
pub use storage::{Inline, Storage};

use crate::Error;
use rand_core::RngCore;
use serde::{Deserialize, Serialize};

/// One environment step `(s, a, r, s', terminated)`.
///
/// Only `terminated` masks the bootstrap; a time-limit truncation is stored with
/// `terminated == false`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transition<const OBS: usize, const ACT: usize> {
    /// Observation `s` before the action.
    #[serde(with = "serde_array")]
    pub obs: [f32; OBS],
    /// Action `a` taken (including exploration noise).
    #[serde(with = "serde_array")]
    pub action: [f32; ACT],
    /// Reward `r` received.
    pub reward: f32,
    /// Observation `s'` after the action.
    #[serde(with = "serde_array")]
    pub next_obs: [f32; OBS],
    /// Whether `s'` is terminal (the episode ended by the task, not by a time limit).
    pub terminated: bool,
}

impl<const OBS: usize, const ACT: usize> Transition<OBS, ACT> {
    /// All zeros, not terminated; fills unused slots.
    pub const ZERO: Self = Self {
        obs: [0.0; OBS],
        action: [0.0; ACT],
        reward: 0.0,
        next_obs: [0.0; OBS],
        terminated: false,
    };
}

impl<const OBS: usize, const ACT: usize> Default for Transition<OBS, ACT> {
    fn default() -> Self {
        Self::ZERO
    }
}

/// How [`ReplayBuffer::sample`] chooses transitions.
///
/// Named `rank`, `uniform` and `proportional` ([`ReplayKind::name`],
/// [`core::str::FromStr`], serde; with the `clap` feature also as a command-line value).
/// Postcard encodes the variant index, so the names do not reach the checkpoint or blob
/// bytes (and a new kind is added last, so the existing indices stay).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReplayKind {
    /// Rank-based prioritized replay (Schaul et al. 2016; Hou et al. 2017).
    #[default]
    Rank,
    /// Uniform replay (DDPG baseline); IS weights are all `1`.
    Uniform,
    /// Proportional prioritized replay (Schaul et al. 2016): `P(j) ∝ p_j^alpha`, with
    /// the trainer's priorities `p_j = |delta_j| + epsilon`.
    Proportional,
}

/// What the importance-sampling weights are divided by.
///
/// Named `batch` and `buffer`, as [`ReplayKind`] is named.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WeightNorm {
    /// The largest weight in the batch (Schaul et al. 2016).
    #[default]
    Batch,
    /// The largest weight over the whole buffer (that of rank `n`).
    Buffer,
}

impl ReplayKind {
    /// The kinds the experiment grids compare: PER (rank-based, the paper's method)
    /// and its uniform baseline. [`ReplayKind::Proportional`] is not among them: it is
    /// selectable by name and in [`ReplayKind::EVERY`], and a grid runs it only where it
    /// names it.
    pub const ALL: [Self; 2] = [Self::Rank, Self::Uniform];

    /// Every kind, in declaration order (what names and command-line values resolve
    /// over).
    pub const EVERY: [Self; 3] = [Self::Rank, Self::Uniform, Self::Proportional];

    /// The kind's name: `rank`, `uniform` or `proportional`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Rank => "rank",
            Self::Uniform => "uniform",
            Self::Proportional => "proportional",
        }
    }
}

impl WeightNorm {
    /// Every normaliser, in declaration order.
    pub const ALL: [Self; 2] = [Self::Batch, Self::Buffer];

    /// The normaliser's name: `batch` or `buffer`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Batch => "batch",
            Self::Buffer => "buffer",
        }
    }
}

/// A name that is none of an enum's [`ReplayKind::name`] or [`WeightNorm::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownName;

impl core::fmt::Display for UnknownName {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("unknown name")
    }
}

impl core::str::FromStr for ReplayKind {
    type Err = UnknownName;

    /// The kind [`ReplayKind::name`] names.
    fn from_str(s: &str) -> Result<Self, UnknownName> {
        Self::EVERY
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or(UnknownName)
    }
}

impl core::str::FromStr for WeightNorm {
    type Err = UnknownName;

    /// The normaliser [`WeightNorm::name`] names.
    fn from_str(s: &str) -> Result<Self, UnknownName> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or(UnknownName)
    }
}

/// Replay hyperparameters fixed at construction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReplayParams {
    /// Rank-based, uniform or proportional sampling.
    pub kind: ReplayKind,
    /// Exponent `alpha` in `[0, 1]` of the ranks or of the priorities (proportional);
    /// `0` is uniform. Default `0.7` (Schaul et al., rank-based; their proportional
    /// variant used `0.6`).
    pub alpha: f32,
    /// Normalisation of the importance-sampling weights. Default [`WeightNorm::Batch`].
    pub weight_norm: WeightNorm,
}

impl ReplayParams {
    /// Rank-based, `alpha = 0.7`, batch-normalised weights.
    pub const DEFAULT: Self = Self {
        kind: ReplayKind::Rank,
        alpha: 0.7,
        weight_norm: WeightNorm::Batch,
    };

    /// Checks `alpha` is finite and in `[0, 1]` (the bound keeps every rank's mass
    /// resolvable in the `f64` prefix table up to `2^32` slots).
    pub const fn validate(&self) -> Result<(), Error> {
        if self.alpha.is_finite() && self.alpha >= 0.0 && self.alpha <= 1.0 {
            Ok(())
        } else {
            Err(Error::ReplayBadAlpha)
        }
    }
}

impl Default for ReplayParams {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// One sampled transition and what the trainer needs to know about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample<const OBS: usize, const ACT: usize> {
    /// Ring slot; pass it back to [`ReplayBuffer::update_priorities`].
    pub slot: usize,
    /// Rank at sampling time, `1..=len` (heap position plus one).
    pub rank: usize,
    /// Probability with which this rank was drawn.
    pub probability: f64,
    /// Normalised importance-sampling weight in `(0, 1]` (proportional: in `[0, 1]`, `0`
    /// only when the probabilities differ by more than `f32`'s range, priorities some
    /// 38 decades apart).
    pub is_weight: f32,
    /// Pushes since this transition was inserted (`0` for the newest).
    pub age: usize,
    /// A copy of the transition.
    pub transition: Transition<OBS, ACT>,
}

impl<const OBS: usize, const ACT: usize> Sample<OBS, ACT> {
    /// Placeholder to initialise output arrays (`[Sample::EMPTY; K]`).
    pub const EMPTY: Self = Self {
        slot: 0,
        rank: 0,
        probability: 0.0,
        is_weight: 0.0,
        age: 0,
        transition: Transition::ZERO,
    };
}

impl<const OBS: usize, const ACT: usize> Default for Sample<OBS, ACT> {
    fn default() -> Self {
        Self::EMPTY
    }
}

/// A replay buffer of capacity `N` over [`Transition<OBS, ACT>`], arrays in `S`.
///
/// Invariants (see the module doc): slots `0..len` are filled; `heap[..len]` is a
/// max-heap naming each filled slot once, with `pos[heap[k].slot] == k`; for the rank
/// and uniform kinds `prefix[i] = sum_{k<=i+1} k^-alpha` for `i < len`, for the
/// proportional kind `prefix` and `nodes` are the sum tree over the slots (its leaves, and
/// its internal nodes' sums and minima, `sumtree`) with `prefix[s]` the mass of
/// `heap[pos[s]]`'s priority; `next == pushes mod N` is the slot the next push writes, which once full is
/// the oldest; `1 <= cap <= u32::MAX`, `len <= cap`, `next < cap`, and every `Buf` holds
/// at least `cap` elements (the [`Storage`] invariant), except that `Boxed` storage
/// leaves `nodes` empty for the kinds that do not use it.
pub struct ReplayBuffer<const OBS: usize, const ACT: usize, const N: usize, S: Storage = Inline> {
    params: ReplayParams,
    transitions: S::Buf<Transition<OBS, ACT>, N>,
    heap: S::Buf<HeapEntry, N>,
    pos: S::Buf<u32, N>,
    prefix: S::Buf<f64, N>,
    nodes: S::Buf<[f64; 2], N>,
    cap: usize,
    len: usize,
    next: usize,
    pushes: u64,
}

/// A heap-backed buffer for host trainers (feature `alloc`).
#[cfg(feature = "alloc")]
pub type BoxedReplay<const OBS: usize, const ACT: usize, const N: usize> =
    ReplayBuffer<OBS, ACT, N, Boxed>;

/// The largest capacity any buffer can have (slots are indexed by `u32`).
pub const MAX_CAPACITY: usize = u32::MAX as usize;

/// A heap-backed buffer whose capacity is chosen at run time (feature `alloc`): the
/// host trainer's `--buffer-size`. Its arrays hold exactly the capacity asked for.
#[cfg(feature = "alloc")]
pub type HostReplay<const OBS: usize, const ACT: usize> =
    ReplayBuffer<OBS, ACT, MAX_CAPACITY, Boxed>;

/// `Some(p)` with `-0.0` made `+0.0` if `p` is a valid priority (finite, `>= 0`).
#[inline]
const fn valid_priority(p: f32) -> Option<f32> {
    if p.is_finite() && p >= 0.0 {
        Some(if p == 0.0 { 0.0 } else { p })
    } else {
        None
    }
}

impl<const OBS: usize, const ACT: usize, const N: usize> ReplayBuffer<OBS, ACT, N, Inline> {
    /// An empty inline buffer; `const`, so it can initialise a `static`.
    ///
    /// `N` must be in `1..=u32::MAX` (checked at compile time).
    pub const fn new(params: ReplayParams) -> Result<Self, Error> {
        const {
            assert!(
                N >= 1 && N as u64 <= u32::MAX as u64,
                "capacity must be in 1..=u32::MAX"
            )
        };
        if let Err(e) = params.validate() {
            return Err(e);
        }
        Ok(Self {
            params,
            transitions: [Transition::ZERO; N],
            heap: [HeapEntry::ZERO; N],
            pos: [0; N],
            prefix: [0.0; N],
            nodes: [sumtree::EMPTY_NODE; N],
            cap: N,
            len: 0,
            next: 0,
            pushes: 0,
        })
    }
}

impl<const OBS: usize, const ACT: usize, const N: usize, S: Storage> ReplayBuffer<OBS, ACT, N, S> {
    /// An empty buffer of capacity `N` in any storage (for `Boxed`, allocated in place).
    ///
    /// `N` must be in `1..=u32::MAX` (checked at compile time).
    pub fn with_storage(params: ReplayParams) -> Result<Self, Error> {
        Self::with_capacity(params, N)
    }

    /// An empty buffer that uses `capacity` slots, `1 <= capacity <= N`. `Boxed`
    /// storage allocates exactly `capacity` slots (so `N` may be [`MAX_CAPACITY`] and the
    /// capacity a run-time choice); [`Inline`] storage keeps its `N` and uses the first
    /// `capacity`.
    ///
    /// Errors: [`Error::ReplayBadCapacity`], [`Error::ReplayBadAlpha`].
    pub fn with_capacity(params: ReplayParams, capacity: usize) -> Result<Self, Error> {
        const {
            assert!(
                N >= 1 && N as u64 <= u32::MAX as u64,
                "capacity must be in 1..=u32::MAX"
            )
        };
        if capacity == 0 || capacity > N {
            return Err(Error::ReplayBadCapacity {
                requested: capacity,
                max: N,
            });
        }
        params.validate()?;
        let tree_len = if params.kind == ReplayKind::Proportional {
            capacity
        } else {
            0
        };
        Ok(Self {
            params,
            transitions: S::filled(Transition::ZERO, capacity),
            heap: S::filled(HeapEntry::ZERO, capacity),
            pos: S::filled(0, capacity),
            prefix: S::filled(0.0, capacity),
            nodes: S::filled(sumtree::EMPTY_NODE, tree_len),
            cap: capacity,
            len: 0,
            next: 0,
            pushes: 0,
        })
    }

    /// The parameters given at construction.
    pub fn params(&self) -> &ReplayParams {
        &self.params
    }

    /// The sum tree, for the proportional kind (`None` for the others).
    fn tree_mut(&mut self) -> Option<sumtree::Tree<'_>> {
        sumtree::Tree::of(
            self.params.kind,
            self.cap,
            self.prefix.as_mut(),
            self.nodes.as_mut(),
        )
    }

    /// The sum tree, read-only (`None` for the kinds without one).
    fn tree(&self) -> Option<sumtree::TreeRef<'_>> {
        if self.params.kind != ReplayKind::Proportional {
            return None;
        }
        let cap = self.cap;
        Some(sumtree::TreeRef {
            leaves: self.prefix.as_ref().get(..cap)?,
            nodes: self.nodes.as_ref().get(..cap)?,
        })
    }

    /// Gives `slot` the mass of `priority` in the sum tree, if the kind has one.
    #[inline]
    fn set_mass(&mut self, slot: usize, priority: f32) {
        let alpha = f64::from(self.params.alpha);
        if let Some(mut tree) = self.tree_mut() {
            tree.set(slot, sumtree::mass(priority, alpha));
        }
    }

    /// The capacity (`N`, unless chosen smaller by [`Self::with_capacity`]).
    pub const fn capacity(&self) -> usize {
        self.cap
    }

    /// Number of filled slots, `min(pushes, capacity)`.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing has been pushed since construction or [`clear`](Self::clear).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Total pushes since construction or [`clear`](Self::clear).
    pub fn pushes(&self) -> u64 {
        self.pushes
    }

    /// The current maximum priority (the heap root), `1.0` when empty; the priority a
    /// push assigns. Log it as `per/max_priority`.
    pub fn max_priority(&self) -> f32 {
        match self.heap.as_ref().get(..self.len).and_then(|h| h.first()) {
            Some(root) => root.priority,
            None => 1.0,
        }
    }

    /// Stores `transition` with the current maximum priority, overwriting the oldest
    /// slot once full; returns the slot written. `O(log N)` (and for the proportional
    /// kind one leaf-to-root path of the sum tree).
    pub fn push(&mut self, transition: Transition<OBS, ACT>) -> usize {
        self.insert(transition, self.max_priority())
    }

    /// Stores `transition` with `priority` instead of the maximum (e.g. its own
    /// `|td_error|`), overwriting the oldest slot once full; returns the slot written.
    /// On a tie the new entry is moved above the equal entries it meets on its way up,
    /// as [`push`](Self::push) does, so `push_with_priority(t, max_priority())` is
    /// [`push`](Self::push). `O(log N)`.
    ///
    /// Errors: [`Error::ReplayBadPriority`] (negative, NaN, infinite); nothing changes.
    pub fn push_with_priority(
        &mut self,
        transition: Transition<OBS, ACT>,
        priority: f32,
    ) -> Result<usize, Error> {
        let p = valid_priority(priority).ok_or(Error::ReplayBadPriority { index: 0 })?;
        Ok(self.insert(transition, p))
    }

    /// [`push`](Self::push) with a valid `priority`.
    #[allow(
        clippy::indexing_slicing,
        clippy::arithmetic_side_effects,
        reason = "ring invariant: `slot = next < cap` and `len < cap` while filling, every \
                  `Buf` has length >= cap, and `cap <= u32::MAX` so `+ 1` cannot overflow"
    )]
    fn insert(&mut self, transition: Transition<OBS, ACT>, priority: f32) -> usize {
        let slot = self.next;
        let entry = HeapEntry {
            priority,
            slot: slot as u32,
        };
        // `slot = next < N` (ring invariant), and every Buf has length N.
        self.transitions.as_mut()[slot] = transition;
        let heap = self.heap.as_mut();
        let pos = self.pos.as_mut();
        if self.len < self.cap {
            // Filling: slots are written in order, so the new slot is `len`.
            debug_assert_eq!(slot, self.len);
            let k = self.len;
            if self.params.kind != ReplayKind::Proportional {
                rank::grow(self.prefix.as_mut(), k, f64::from(self.params.alpha));
            }
            self.len += 1;
            heap::sift_up(&mut heap[..k + 1], &mut pos[..k + 1], k, entry, true);
        } else {
            // Full: replace the oldest slot's heap entry in place. A priority not below
            // the old one (always, for the maximum) can only move up; a lower one only
            // down.
            let k = pos[slot] as usize;
            if priority >= heap[k].priority {
                heap::sift_up(heap, pos, k, entry, true);
            } else {
                heap::sift_down(heap, pos, k, entry);
            }
        }
        self.set_mass(slot, entry.priority);
        self.next = if slot + 1 == self.cap { 0 } else { slot + 1 };
        self.pushes = self.pushes.saturating_add(1);
        slot
    }

    fn check_slot(&self, slot: usize) -> Result<(), Error> {
        if slot < self.len {
            Ok(())
        } else {
            Err(self.out_of_range(slot))
        }
    }

    fn out_of_range(&self, slot: usize) -> Error {
        Error::ReplaySlotOutOfRange {
            slot,
            len: self.len,
        }
    }

    /// The heap position of a filled `slot`.
    fn position(&self, slot: usize) -> Result<usize, Error> {
        self.check_slot(slot)?;
        let k = self.pos.as_ref().get(slot).ok_or(self.out_of_range(slot))?;
        Ok(*k as usize)
    }

    /// Pushes since `slot` was written, for `slot < len`.
    #[allow(
        clippy::arithmetic_side_effects,
        reason = "`slot < next` in the first branch; in the second `next <= slot < cap`"
    )]
    fn age_of(&self, slot: usize) -> usize {
        if slot < self.next {
            self.next - 1 - slot
        } else {
            // Only when full: the slots from `next` on are the older half of the ring.
            self.cap - 1 - slot + self.next
        }
    }

    /// The transition in `slot`.
    pub fn get(&self, slot: usize) -> Result<&Transition<OBS, ACT>, Error> {
        self.check_slot(slot)?;
        self.transitions
            .as_ref()
            .get(slot)
            .ok_or(self.out_of_range(slot))
    }

    /// The priority of `slot`.
    pub fn priority(&self, slot: usize) -> Result<f32, Error> {
        let k = self.position(slot)?;
        let entry = self.heap.as_ref().get(k).ok_or(self.out_of_range(slot))?;
        Ok(entry.priority)
    }

    /// The current rank of `slot` (heap position plus one).
    pub fn rank(&self, slot: usize) -> Result<usize, Error> {
        // A position is < cap <= u32::MAX: the saturation never happens.
        Ok(self.position(slot)?.saturating_add(1))
    }

    /// Pushes since `slot` was written (`0` for the newest).
    pub fn age(&self, slot: usize) -> Result<usize, Error> {
        self.check_slot(slot)?;
        Ok(self.age_of(slot))
    }

    /// Sets the priority of `slot` (normally `|td_error|`). `O(log N)`.
    ///
    /// Errors: [`Error::ReplaySlotOutOfRange`], [`Error::ReplayBadPriority`] (negative,
    /// NaN, infinite); on error nothing changes.
    #[allow(
        clippy::indexing_slicing,
        reason = "`len <= cap <= ` every `Buf`'s length, and the slots are validated `< len`"
    )]
    pub fn update_priority(&mut self, slot: usize, priority: f32) -> Result<(), Error> {
        let k = self.position(slot)?;
        let p = valid_priority(priority).ok_or(Error::ReplayBadPriority { index: 0 })?;
        let len = self.len;
        heap::set_priority_at(
            &mut self.heap.as_mut()[..len],
            &mut self.pos.as_mut()[..len],
            k,
            p,
        );
        self.set_mass(slot, p);
        Ok(())
    }

    /// Sets `priorities[i]` for `slots[i]`, in order (a slot listed twice keeps the
    /// last). Everything is validated first: on error nothing changes.
    #[allow(
        clippy::indexing_slicing,
        reason = "`len <= cap <= ` every `Buf`'s length, and the slots are validated `< len`"
    )]
    pub fn update_priorities(&mut self, slots: &[usize], priorities: &[f32]) -> Result<(), Error> {
        if slots.len() != priorities.len() {
            return Err(Error::ReplayLengthMismatch {
                slots: slots.len(),
                priorities: priorities.len(),
            });
        }
        for (index, (&slot, &p)) in slots.iter().zip(priorities).enumerate() {
            self.check_slot(slot)?;
            if valid_priority(p).is_none() {
                return Err(Error::ReplayBadPriority { index });
            }
        }
        let len = self.len;
        for (&slot, &p) in slots.iter().zip(priorities) {
            // Validated above: `slot < len`, `p` valid.
            let p = if p == 0.0 { 0.0 } else { p };
            let pos = &mut self.pos.as_mut()[..len];
            let k = pos[slot] as usize;
            heap::set_priority_at(&mut self.heap.as_mut()[..len], pos, k, p);
            self.set_mass(slot, p);
        }
        Ok(())
    }

    /// Sorts the heap by priority, descending (a sorted array is a valid heap), so
    /// that ranks are exact; ties put the newer transition first. `O(n log n)`; the
    /// trainer calls it every `M` updates (Schaul et al.).
    #[allow(
        clippy::indexing_slicing,
        clippy::arithmetic_side_effects,
        reason = "`len <= cap <= ` every `Buf`'s length; heap slots are `< len` (position \
                  map); `slot < next <= cap` in the first recency branch, `next <= slot` in \
                  the second"
    )]
    pub fn rebalance(&mut self) {
        let len = self.len;
        let next = self.next;
        let cap = self.cap;
        // Sort key: priority bits (priorities are finite and `>= +0.0`, so their bit
        // patterns order like the values), then recency `N - 1 - age`; descending.
        let key = |e: &HeapEntry| {
            let slot = e.slot as usize;
            let recency = if slot < next {
                cap - next + slot
            } else {
                slot - next
            };
            core::cmp::Reverse((u64::from(e.priority.to_bits()) << 32) | recency as u64)
        };
        let heap = &mut self.heap.as_mut()[..len];
        heap.sort_unstable_by_key(key);
        let pos = self.pos.as_mut();
        for (k, entry) in heap.iter().enumerate() {
            pos[entry.slot as usize] = k as u32;
        }
        debug_assert_eq!(heap::first_violation(heap, &pos[..len]), None);
    }

    /// Draws `out.len()` samples (the batch size `K`) by the buffer's [`ReplayKind`],
    /// with importance-sampling exponent `beta`.
    ///
    /// Errors: [`Error::ReplayBadBeta`] (`beta` not finite in `[0, 1]`),
    /// [`Error::ReplayBatchSize`] (`K == 0` or `K > N`), [`Error::ReplayEmpty`] (also,
    /// unreachably, for a proportional buffer whose tree arrays are missing).
    /// `K` may exceed the fill: samples are drawn with replacement.
    #[allow(
        clippy::indexing_slicing,
        reason = "`n = len <= cap <= ` every `Buf`'s length, and the samplers return slots `< n`"
    )]
    pub fn sample(
        &self,
        rng: &mut impl RngCore,
        beta: f32,
        out: &mut [Sample<OBS, ACT>],
    ) -> Result<(), Error> {
        if !(beta.is_finite() && (0.0..=1.0).contains(&beta)) {
            return Err(Error::ReplayBadBeta);
        }
        if out.is_empty() || out.len() > self.cap {
            return Err(Error::ReplayBatchSize {
                requested: out.len(),
                capacity: self.cap,
            });
        }
        let n = self.len;
        if n == 0 {
            return Err(Error::ReplayEmpty);
        }
        let heap = &self.heap.as_ref()[..n];
        match self.params.kind {
            ReplayKind::Rank => rank::sample(
                &self.prefix.as_ref()[..n],
                heap,
                rng,
                f64::from(self.params.alpha),
                beta,
                self.params.weight_norm,
                out,
            ),
            ReplayKind::Uniform => uniform::sample(heap, &self.pos.as_ref()[..n], rng, out),
            ReplayKind::Proportional => {
                let tree = self.tree().ok_or(Error::ReplayEmpty)?;
                sumtree::sample(
                    tree,
                    &self.pos.as_ref()[..n],
                    rng,
                    beta,
                    self.params.weight_norm,
                    out,
                );
            }
        }
        let transitions = self.transitions.as_ref();
        for s in out.iter_mut() {
            // The samplers return slots `< n`.
            s.transition = transitions[s.slot];
            s.age = self.age_of(s.slot);
        }
        Ok(())
    }

    /// Empties the buffer (the counters restart at zero; storage is kept). `O(1)`, or
    /// `O(N)` for the proportional kind (its sum tree is zeroed).
    pub fn clear(&mut self) {
        self.len = 0;
        self.next = 0;
        self.pushes = 0;
        if let Some(mut tree) = self.tree_mut() {
            tree.reset();
        }
    }

    /// The filled slots `0..len`, by slot (checkpoint state).
    #[allow(
        clippy::indexing_slicing,
        reason = "`len <= cap <= ` every `Buf`'s length"
    )]
    pub fn transitions(&self) -> &[Transition<OBS, ACT>] {
        &self.transitions.as_ref()[..self.len]
    }

    /// The heap `0..len` in heap order: `(priority, slot)` (checkpoint state).
    #[allow(
        clippy::indexing_slicing,
        reason = "`len <= cap <= ` every `Buf`'s length"
    )]
    pub fn heap_entries(&self) -> &[HeapEntry] {
        &self.heap.as_ref()[..self.len]
    }

    /// Restores a state read by [`pushes`](Self::pushes),
    /// [`transitions`](Self::transitions) and [`heap_entries`](Self::heap_entries)
    /// (with the same `N`; parameters are this buffer's). The fill is `min(pushes, N)`;
    /// `heap` must name each slot once, with valid priorities in heap order.
    ///
    /// Errors: [`Error::ReplayStateLength`] (nothing changed), [`Error::ReplayStateHeap`]
    /// (the buffer is left empty). `O(n)`, including the prefix table (`O(N)` for the
    /// proportional kind, whose sum tree is rebuilt from the heap's priorities).
    #[allow(
        clippy::indexing_slicing,
        reason = "`n = min(pushes, cap) <= ` every `Buf`'s length"
    )]
    pub fn restore(
        &mut self,
        pushes: u64,
        transitions: &[Transition<OBS, ACT>],
        heap: &[HeapEntry],
    ) -> Result<(), Error> {
        let n = if pushes >= self.cap as u64 {
            self.cap
        } else {
            pushes as usize
        };
        for found in [transitions.len(), heap.len()] {
            if found != n {
                return Err(Error::ReplayStateLength { expected: n, found });
            }
        }
        self.clear();
        let own_heap = &mut self.heap.as_mut()[..n];
        let pos = &mut self.pos.as_mut()[..n];
        pos.fill(u32::MAX);
        for (k, (dst, src)) in own_heap.iter_mut().zip(heap).enumerate() {
            let slot = src.slot as usize;
            let priority = valid_priority(src.priority);
            match (pos.get_mut(slot), priority) {
                (Some(p), Some(priority)) if *p == u32::MAX => {
                    *p = k as u32;
                    *dst = HeapEntry {
                        priority,
                        slot: src.slot,
                    };
                }
                _ => return Err(Error::ReplayStateHeap { index: k }),
            }
        }
        if let Some(index) = heap::first_violation(own_heap, pos) {
            return Err(Error::ReplayStateHeap { index });
        }
        self.transitions.as_mut()[..n].copy_from_slice(transitions);
        let alpha = f64::from(self.params.alpha);
        let tree = sumtree::Tree::of(
            self.params.kind,
            self.cap,
            self.prefix.as_mut(),
            self.nodes.as_mut(),
        );
        if let Some(mut tree) = tree {
            // `clear` above zeroed the tree; the entries are validated, slots `< n`.
            for e in &self.heap.as_ref()[..n] {
                tree.leaves[e.slot as usize] = sumtree::mass(e.priority, alpha);
            }
            tree.rebuild();
        } else {
            rank::rebuild(self.prefix.as_mut(), n, alpha);
        }
        self.len = n;
        self.pushes = pushes;
        // `cap >= 1` (checked at construction), so the remainder exists; `None` is
        // unreachable and keeps `next` at 0.
        self.next = pushes
            .checked_rem(self.cap as u64)
            .map_or(0, |r| r as usize);
        Ok(())
    }
}

#[cfg(test)]
mod tests;

#[cfg(all(test, feature = "alloc"))]
mod capacity_tests {
    use super::*;
    use rand_core::SeedableRng;

    fn t(i: usize) -> Transition<1, 1> {
        Transition {
            obs: [i as f32],
            ..Transition::ZERO
        }
    }

    #[test]
    fn a_run_time_capacity_wraps_at_that_capacity() {
        let mut b = HostReplay::<1, 1>::with_capacity(ReplayParams::DEFAULT, 3).unwrap();
        assert_eq!(b.capacity(), 3);
        let slots: std::vec::Vec<usize> = (0..5).map(|i| b.push(t(i))).collect();
        assert_eq!(slots, [0, 1, 2, 0, 1]);
        assert_eq!(b.len(), 3);
        assert_eq!(b.get(0).unwrap().obs, [3.0]);
        assert_eq!(
            b.age(2).unwrap(),
            2,
            "slot 2 holds push 2, the oldest of pushes 2..5"
        );
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let mut out = [Sample::EMPTY; 4];
        assert_eq!(
            b.sample(&mut rng, 0.5, &mut out),
            Err(Error::ReplayBatchSize {
                requested: 4,
                capacity: 3
            })
        );
        assert!(b.sample(&mut rng, 0.5, &mut out[..3]).is_ok());
        assert!(out[..3].iter().all(|s| s.slot < 3));
    }

    #[test]
    fn capacities_outside_one_to_n_are_rejected() {
        let zero = ReplayBuffer::<1, 1, 8, Inline>::with_capacity(ReplayParams::DEFAULT, 0);
        assert_eq!(
            zero.err(),
            Some(Error::ReplayBadCapacity {
                requested: 0,
                max: 8
            })
        );
        let big = ReplayBuffer::<1, 1, 8, Inline>::with_capacity(ReplayParams::DEFAULT, 9);
        assert_eq!(
            big.err(),
            Some(Error::ReplayBadCapacity {
                requested: 9,
                max: 8
            })
        );
        let small =
            ReplayBuffer::<1, 1, 8, Inline>::with_capacity(ReplayParams::DEFAULT, 2).unwrap();
        assert_eq!(small.capacity(), 2);
    }
}
