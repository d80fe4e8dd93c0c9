//! Safe, bounds-checked strided views over `f32` slices and one matrix product,
//! `dst (+)= a · b`, delegated to the [`gemm`] crate on one thread.
//!
//! Shape contract: `a` is `m × k`, `b` is `k × n`, `dst` is `m × n`; any of `a` and `b`
//! may be a transposed or column-sliced view of a row-major buffer, `dst` is row-major
//! with a row stride (`ld ≥ n`) so a layer can write into part of a wider buffer. Every
//! view checks at construction that its last element lies inside its slice, which is what
//! makes the single `unsafe` call below sound.
//!
//! Determinism: `gemm::Parallelism::None` and the crate built without its `rayon` feature,
//! so a product runs on the calling thread and the same inputs give the same bits on the
//! same machine. The kernel is picked at run time from the CPU's features (AVX-512,
//! AVX2+FMA, …), so bits may differ between machines with different instruction sets.

/// A read-only `rows × cols` matrix view: element `(i, j)` is `data[i·rs + j·cs]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MatRef<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> MatRef<'a> {
    /// A row-major view with row stride `ld` (`ld ≥ cols`).
    pub(crate) fn with_ld(data: &'a [f32], rows: usize, cols: usize, ld: usize) -> Self {
        assert!(ld >= cols, "row stride {ld} below column count {cols}");
        let view = Self {
            data,
            rows,
            cols,
            rs: ld,
            cs: 1,
        };
        view.check();
        view
    }

    /// A contiguous row-major view.
    pub(crate) fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::with_ld(data, rows, cols, cols)
    }

    /// The transposed view (no copy).
    pub(crate) fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..self
        }
    }

    /// The columns `start..start + len` of this view.
    pub(crate) fn cols(self, start: usize, len: usize) -> Self {
        assert!(start + len <= self.cols, "column range out of bounds");
        let offset = (start * self.cs).min(self.data.len());
        let view = Self {
            data: &self.data[offset..],
            cols: len,
            ..self
        };
        view.check();
        view
    }

    fn check(&self) {
        if self.rows > 0 && self.cols > 0 {
            let last = (self.rows - 1) * self.rs + (self.cols - 1) * self.cs;
            assert!(last < self.data.len(), "matrix view exceeds its slice");
        }
    }

    /// Element `(i, j)`.
    pub(crate) fn get(&self, i: usize, j: usize) -> f32 {
        assert!(i < self.rows && j < self.cols, "index out of bounds");
        self.data[i * self.rs + j * self.cs]
    }

    /// Row `i` as a slice when the view's columns are contiguous (`cs == 1`), else `None`.
    pub(crate) fn row(&self, i: usize) -> Option<&'a [f32]> {
        assert!(i < self.rows, "row index out of bounds");
        if self.cs != 1 {
            return None;
        }
        let start = i * self.rs;
        Some(&self.data[start..start + self.cols])
    }

    /// Number of rows.
    pub(crate) fn nrows(&self) -> usize {
        self.rows
    }
}

/// A mutable row-major `rows × cols` view with row stride `ld ≥ cols`.
#[derive(Debug)]
pub(crate) struct MatMut<'a> {
    data: &'a mut [f32],
    rows: usize,
    cols: usize,
    ld: usize,
}

impl<'a> MatMut<'a> {
    /// A row-major view with row stride `ld`.
    pub(crate) fn with_ld(data: &'a mut [f32], rows: usize, cols: usize, ld: usize) -> Self {
        assert!(ld >= cols, "row stride {ld} below column count {cols}");
        if rows > 0 && cols > 0 {
            assert!(
                (rows - 1) * ld + cols <= data.len(),
                "matrix view exceeds its slice"
            );
        }
        Self {
            data,
            rows,
            cols,
            ld,
        }
    }

    /// A contiguous row-major view.
    pub(crate) fn row_major(data: &'a mut [f32], rows: usize, cols: usize) -> Self {
        Self::with_ld(data, rows, cols, cols)
    }

    /// Row `i` of the view (its `cols` elements).
    pub(crate) fn row_mut(&mut self, i: usize) -> &mut [f32] {
        let start = i * self.ld;
        &mut self.data[start..start + self.cols]
    }

    /// Number of rows.
    pub(crate) fn rows(&self) -> usize {
        self.rows
    }
}

/// `dst = a · b`, or `dst += a · b` when `accumulate`.
///
/// # Panics
/// If the shapes disagree (`a` is `m × k`, `b` is `k × n`, `dst` is `m × n`).
pub(crate) fn matmul(dst: MatMut<'_>, a: MatRef<'_>, b: MatRef<'_>, accumulate: bool) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(
        b.rows, k,
        "inner dimensions differ: a is {m}×{k}, b is {}×{n}",
        b.rows
    );
    assert_eq!((dst.rows, dst.cols), (m, n), "destination shape");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            let mut dst = dst;
            for i in 0..m {
                dst.row_mut(i).fill(0.0);
            }
        }
        return;
    }
    // SAFETY: each view checked at construction that its farthest element,
    // (rows − 1)·rs + (cols − 1)·cs, lies inside its slice, and all strides are
    // non-negative, so every element gemm reads or writes is in bounds. `dst` is borrowed
    // mutably, so it cannot alias `a` or `b`. `gemm::gemm` computes
    // `dst := alpha·dst + beta·lhs·rhs`, reading `dst` only when `read_dst` is true.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.data.as_mut_ptr(),
            1,
            dst.ld as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    /// The naive triple loop, accumulated in f64.
    fn reference(a: MatRef<'_>, b: MatRef<'_>) -> Vec<f64> {
        let (m, k, n) = (a.rows, a.cols, b.cols);
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                out[i * n + j] = (0..k)
                    .map(|p| a.get(i, p) as f64 * b.get(p, j) as f64)
                    .sum();
            }
        }
        out
    }

    fn random(rng: &mut impl Rng, len: usize) -> Vec<f32> {
        (0..len).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    /// Every orientation the layers use, at the DDPG shapes and odd small ones, agrees
    /// with the f64 triple loop to `|Δ| ≤ 1e-5·(1 + Σ|a_ip·b_pj|)` (f32 rounding of a
    /// k-term dot product is bounded by about k·2⁻²⁴ times that sum).
    #[test]
    fn matmul_matches_naive_reference() {
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        for &(m, k, n) in &[
            (32, 4, 400),
            (32, 401, 300),
            (64, 300, 1),
            (3, 5, 4),
            (1, 1, 1),
            (7, 13, 2),
        ] {
            let a = random(&mut rng, m * k);
            let bt = random(&mut rng, n * k); // n × k, used transposed like a weight
            let b = random(&mut rng, k * n);
            for (av, bv) in [
                (
                    MatRef::row_major(&a, m, k),
                    MatRef::row_major(&bt, n, k).t(),
                ),
                (MatRef::row_major(&a, m, k), MatRef::row_major(&b, k, n)),
                (MatRef::row_major(&a, k, m).t(), MatRef::row_major(&b, k, n)),
            ] {
                let want = reference(av, bv);
                let abs: Vec<f64> = {
                    let mut s = vec![0.0; m * n];
                    for i in 0..m {
                        for j in 0..n {
                            s[i * n + j] = (0..k)
                                .map(|p| (av.get(i, p) as f64 * bv.get(p, j) as f64).abs())
                                .sum();
                        }
                    }
                    s
                };
                let mut got = vec![f32::NAN; m * n];
                matmul(MatMut::row_major(&mut got, m, n), av, bv, false);
                for ((g, w), s) in got.iter().zip(&want).zip(&abs) {
                    assert!(
                        (*g as f64 - w).abs() <= 1e-5 * (1.0 + s),
                        "{m}×{k}×{n}: {g} vs {w}"
                    );
                }
                // Accumulation adds onto what is there.
                let mut acc = vec![1.0f32; m * n];
                matmul(MatMut::row_major(&mut acc, m, n), av, bv, true);
                for ((g, w), s) in acc.iter().zip(&want).zip(&abs) {
                    assert!((*g as f64 - (w + 1.0)).abs() <= 1e-5 * (2.0 + s));
                }
            }
        }
    }

    #[test]
    fn strided_destination_and_column_slices() {
        let mut rng = Pcg64Mcg::seed_from_u64(8);
        let (m, k, n, ld) = (4, 6, 3, 5);
        let a = random(&mut rng, m * 9);
        let b = random(&mut rng, k * n);
        let av = MatRef::with_ld(&a, m, 9, 9).cols(2, k);
        let bv = MatRef::row_major(&b, k, n);
        let mut dst = vec![-7.0f32; m * ld];
        matmul(MatMut::with_ld(&mut dst, m, n, ld), av, bv, false);
        let want = reference(av, bv);
        for i in 0..m {
            for j in 0..ld {
                let g = dst[i * ld + j];
                if j < n {
                    assert!((g as f64 - want[i * n + j]).abs() < 1e-5);
                } else {
                    assert_eq!(g, -7.0, "padding columns untouched");
                }
            }
        }
    }

    #[test]
    #[should_panic(expected = "exceeds its slice")]
    fn out_of_bounds_view_panics() {
        let data = [0.0f32; 5];
        let _ = MatRef::row_major(&data, 2, 3);
    }

    #[test]
    fn empty_inner_dimension_zeroes() {
        let mut dst = vec![3.0f32; 4];
        matmul(
            MatMut::row_major(&mut dst, 2, 2),
            MatRef::row_major(&[], 2, 0),
            MatRef::row_major(&[], 0, 2),
            false,
        );
        assert_eq!(dst, [0.0; 4]);
    }
}
