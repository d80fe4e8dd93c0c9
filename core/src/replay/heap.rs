//! The indexed binary max-heap over priorities.
//!
//! `heap[..len]` holds one [`HeapEntry`] per filled slot; `pos[slot]` is where that slot
//! sits in the heap. Invariants, after every public operation of the buffer:
//!
//! - heap order: `heap[(k - 1) / 2].priority >= heap[k].priority` for `0 < k < len`;
//! - position map, both ways: `pos[heap[k].slot] == k` for every `k < len`, and so
//!   (as `heap[..len]` names each slot `0..len` exactly once) `heap[pos[s]].slot == s`.
//!
//! The helpers here take the two arrays already cut to `len` and restore both invariants
//! in `O(log len)`; each checks the position map at the entries it moves with
//! `debug_assert!`. All indices they compute are `< heap.len()` by the loop conditions,
//! and every `slot` stored in the heap is `< pos.len()` by the invariant, so the plain
//! indexing below cannot fire while the invariants hold (and stays bounds-checked).

use serde::{Deserialize, Serialize};

/// One heap entry: a slot of the ring and its priority (|TD error|, or the maximum
/// priority at insertion).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HeapEntry {
    /// Priority; finite and `>= 0` (never `-0.0`).
    pub priority: f32,
    /// Ring slot this entry stands for.
    pub slot: u32,
}

impl HeapEntry {
    /// Placeholder for unused heap positions.
    pub const ZERO: Self = Self {
        priority: 0.0,
        slot: 0,
    };
}

/// Writes `entry` at heap position `k` and records it in `pos`.
#[allow(
    clippy::indexing_slicing,
    reason = "indices are < heap.len() by the loop conditions and slots < pos.len() by the \
              position-map invariant (module doc)"
)]
#[inline(always)]
fn place(heap: &mut [HeapEntry], pos: &mut [u32], k: usize, entry: HeapEntry) {
    heap[k] = entry;
    pos[entry.slot as usize] = k as u32;
    debug_assert_eq!(pos[heap[k].slot as usize] as usize, k);
}

/// Moves `entry`, destined for position `k`, towards the root while it beats its
/// parent (`>`; with `ties_up` also on `==`, so a new max-priority entry reaches the
/// root). Returns its final position.
#[allow(
    clippy::indexing_slicing,
    reason = "indices are < heap.len() by the loop conditions and slots < pos.len() by the \
              position-map invariant (module doc)"
)]
pub(crate) fn sift_up(
    heap: &mut [HeapEntry],
    pos: &mut [u32],
    mut k: usize,
    entry: HeapEntry,
    ties_up: bool,
) -> usize {
    debug_assert!(k < heap.len());
    while let Some(k_minus_1) = k.checked_sub(1) {
        let parent = k_minus_1 / 2;
        let up = heap[parent];
        let beats = entry.priority > up.priority || (ties_up && entry.priority == up.priority);
        if !beats {
            break;
        }
        place(heap, pos, k, up);
        k = parent;
    }
    place(heap, pos, k, entry);
    k
}

/// Moves `entry`, destined for position `k`, towards the leaves while a child has a
/// strictly larger priority. Returns its final position.
#[allow(
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    reason = "indices are < heap.len() by the loop conditions and slots < pos.len() by the \
              position-map invariant; `2k + 2` cannot overflow as k < heap.len() <= \
              isize::MAX / 8 (module doc)"
)]
pub(crate) fn sift_down(
    heap: &mut [HeapEntry],
    pos: &mut [u32],
    mut k: usize,
    entry: HeapEntry,
) -> usize {
    let len = heap.len();
    debug_assert!(k < len);
    loop {
        let left = 2 * k + 1;
        if left >= len {
            break;
        }
        let right = left + 1;
        let child = if right < len && heap[right].priority > heap[left].priority {
            right
        } else {
            left
        };
        let down = heap[child];
        if down.priority <= entry.priority {
            break;
        }
        place(heap, pos, k, down);
        k = child;
    }
    place(heap, pos, k, entry);
    k
}

/// Sets the priority of the entry at heap position `k < heap.len()` and restores heap
/// order.
#[allow(
    clippy::indexing_slicing,
    reason = "indices are < heap.len() by the loop conditions and slots < pos.len() by the \
              position-map invariant (module doc)"
)]
pub(crate) fn set_priority_at(heap: &mut [HeapEntry], pos: &mut [u32], k: usize, priority: f32) {
    let mut entry = heap[k];
    let old = entry.priority;
    entry.priority = priority;
    if priority > old {
        sift_up(heap, pos, k, entry, false);
    } else if priority < old {
        sift_down(heap, pos, k, entry);
    } else {
        heap[k] = entry;
    }
}

/// Full check of both invariants (`O(len)`); used by tests and by state restore.
/// Returns the first offending heap position, if any.
pub(crate) fn first_violation(heap: &[HeapEntry], pos: &[u32]) -> Option<usize> {
    for (k, entry) in heap.iter().enumerate() {
        let slot = entry.slot as usize;
        if pos.get(slot).map(|&p| p as usize) != Some(k) {
            return Some(k);
        }
        if let Some(parent) = k.checked_sub(1).and_then(|p| heap.get(p / 2))
            && parent.priority < entry.priority
        {
            return Some(k);
        }
    }
    None
}
