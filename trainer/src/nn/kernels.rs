//! The product's micro-kernels: one `MR × NR` tile of `C (+)= A·B` per call, with `MR`
//! rows along the vectorised dimension (8 or 16) and `NR ≤ 6` broadcast columns.
//!
//! Operation order (the contract every path keeps, see `nn::matmul`): element `(i, j)`
//! starts from `C(i, j)` when accumulating, else from `+0.0`, and takes one fused
//! multiply-add per `p = 0, 1, …, k − 1` in that order, `c ← fma(A(i, p), B(p, j), c)`,
//! rounded once each. No lane ever holds a partial sum over part of `k`, so the result
//! depends neither on the vector width nor on how tiles are cut.
//!
//! Operand layout: `A` comes as a panel, element `(i, p)` at `a[p·lda + i]` with the
//! tile's `MR` rows contiguous; `B(p, j)` is at `b[p·b_rs + j·b_cs]` (any strides); the
//! tile is written to `c[i + j·c_cs]`.
//!
//! Invariants: [`tile_portable`] checks every index (safe code); [`tile_v3`] is unsafe:
//! its caller guarantees the extents listed in its `# Safety` and that the CPU has AVX2
//! and FMA.

/// Largest tile height (two 256-bit vectors of f32).
pub(crate) const MR: usize = 16;
/// Largest tile width.
pub(crate) const NR: usize = 6;

/// The portable tile: `mr × nr` elements, each a scalar `f32::mul_add` chain over `p` in
/// increasing order (`mul_add` rounds once, like the FMA instruction; on x86-64 it runs
/// that instruction when the CPU has it). `c` holds the tile column-major with stride
/// `c_cs`, read first when `accumulate`.
///
/// # Panics
/// If an index falls outside a slice.
#[allow(clippy::too_many_arguments)]
pub(crate) fn tile_portable(
    mr: usize,
    nr: usize,
    k: usize,
    a: &[f32],
    lda: usize,
    b: &[f32],
    b_rs: usize,
    b_cs: usize,
    c: &mut [f32],
    c_cs: usize,
    accumulate: bool,
) {
    for j in 0..nr {
        for i in 0..mr {
            let mut acc = if accumulate { c[i + j * c_cs] } else { 0.0 };
            for p in 0..k {
                acc = a[p * lda + i].mul_add(b[p * b_rs + j * b_cs], acc);
            }
            c[i + j * c_cs] = acc;
        }
    }
}

/// The AVX2 + FMA tile: `8·MV × NR` elements in `MV·NR` 256-bit accumulators, one
/// `vfmadd` per element per `p`, `p` increasing (the order of [`tile_portable`]).
///
/// # Safety
/// The CPU has AVX2 and FMA; for every `p < k`, `i < 8·MV`, `j < NR`: `a.add(p·lda + i)`,
/// `b.add(p·b_rs + j·b_cs)` are readable and `c.add(i + j·c_cs)` is readable and
/// writable, and no other thread writes those `c` elements.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn tile_v3<const MV: usize, const NR_: usize>(
    k: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    b_rs: usize,
    b_cs: usize,
    c: *mut f32,
    c_cs: usize,
    accumulate: bool,
) {
    use core::arch::x86_64::{
        __m256, _mm256_broadcast_ss, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_setzero_ps,
        _mm256_storeu_ps,
    };
    let mut acc: [[__m256; MV]; NR_] = [[_mm256_setzero_ps(); MV]; NR_];
    if accumulate {
        for (j, col) in acc.iter_mut().enumerate() {
            for (v, x) in col.iter_mut().enumerate() {
                // SAFETY: element (8v, j) and the 7 after it lie in the tile (caller).
                *x = unsafe { _mm256_loadu_ps(c.add(j * c_cs + 8 * v)) };
            }
        }
    }
    let (mut ap, mut bp) = (a, b);
    for _ in 0..k {
        let mut av = [_mm256_setzero_ps(); MV];
        for (v, x) in av.iter_mut().enumerate() {
            // SAFETY: rows 8v..8v + 8 of this p are in the panel (caller).
            *x = unsafe { _mm256_loadu_ps(ap.add(8 * v)) };
        }
        for (j, col) in acc.iter_mut().enumerate() {
            // SAFETY: B(p, j) is readable (caller).
            let bj = unsafe { _mm256_broadcast_ss(&*bp.add(j * b_cs)) };
            for (x, a) in col.iter_mut().zip(&av) {
                *x = _mm256_fmadd_ps(*a, bj, *x);
            }
        }
        // Wrapping: after the last p the pointers may pass the end; they are not read.
        ap = ap.wrapping_add(lda);
        bp = bp.wrapping_add(b_rs);
    }
    for (j, col) in acc.iter().enumerate() {
        for (v, x) in col.iter().enumerate() {
            // SAFETY: as for the loads above.
            unsafe { _mm256_storeu_ps(c.add(j * c_cs + 8 * v), *x) };
        }
    }
}

/// Runs [`tile_v3`] for a tile of `8·mv × nr` (`mv` 1 or 2, `nr` 1..=[`NR`]).
///
/// # Safety
/// As [`tile_v3`] for that tile; `mv ∈ {1, 2}` and `1 ≤ nr ≤ NR`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn tile_v3_any(
    mv: usize,
    nr: usize,
    k: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    b_rs: usize,
    b_cs: usize,
    c: *mut f32,
    c_cs: usize,
    accumulate: bool,
) {
    macro_rules! arms {
        ($(($m:literal, $n:literal)),+) => {
            match (mv, nr) {
                // SAFETY: the caller's guarantees are those of this tile shape.
                $(($m, $n) => unsafe {
                    tile_v3::<$m, $n>(k, a, lda, b, b_rs, b_cs, c, c_cs, accumulate)
                },)+
                _ => unreachable!("tile shape {mv}×{nr}"),
            }
        };
    }
    arms!(
        (2, 6),
        (2, 5),
        (2, 4),
        (2, 3),
        (2, 2),
        (2, 1),
        (1, 6),
        (1, 5),
        (1, 4),
        (1, 3),
        (1, 2),
        (1, 1)
    )
}
