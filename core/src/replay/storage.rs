//! Where a replay buffer keeps its `N`-element arrays.
//!
//! A [`Storage`] names one array type per element type: [`Inline`] is `[T; N]` (the
//! buffer can live in a `static` on a microcontroller); [`Boxed`] (feature `alloc`) is a
//! `Box<[T]>` of the buffer's run-time capacity (at most `N`), filled in place on the
//! heap, so a host trainer can hold 10^6 transitions without the stack ever seeing them
//! and choose the capacity from a flag.
//!
//! Invariant: every `Buf<T, N>` a `Storage` hands out has length at least the buffer's
//! capacity (`N` for `Inline`, exactly the capacity for `Boxed`); the buffer's index
//! arithmetic stays below the capacity (and is still bounds-checked).

#[cfg(feature = "alloc")]
extern crate alloc;

/// A family of fixed-length arrays, one per element type (see the module doc).
pub trait Storage {
    /// An array of exactly `N` values of `T`.
    type Buf<T: Copy, const N: usize>: AsRef<[T]> + AsMut<[T]>;

    /// A new array of copies of `value`: exactly `N` for fixed-size storage, exactly
    /// `len` (`<= N`) for run-time-sized storage.
    fn filled<T: Copy, const N: usize>(value: T, len: usize) -> Self::Buf<T, N>;
}

/// Arrays held inline, `[T; N]`: no allocator, `const` construction, fits a `static`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Inline;

impl Storage for Inline {
    type Buf<T: Copy, const N: usize> = [T; N];

    fn filled<T: Copy, const N: usize>(value: T, _len: usize) -> [T; N] {
        [value; N]
    }
}

/// Arrays on the heap, `Box<[T]>` of length `N` (feature `alloc`): for host trainers
/// with large capacities. Construction allocates once per array and never copies an
/// array through the stack.
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Boxed;

#[cfg(feature = "alloc")]
impl Storage for Boxed {
    type Buf<T: Copy, const N: usize> = alloc::boxed::Box<[T]>;

    fn filled<T: Copy, const N: usize>(value: T, len: usize) -> alloc::boxed::Box<[T]> {
        alloc::vec![value; len.min(N)].into_boxed_slice()
    }
}
