//! Safe, bounds-checked strided views over `f32` slices and one matrix product,
//! `dst (+)= a · b`, delegated to the [`gemm`] crate on one thread.
//!
//! Shape contract: `a` is `m × k`, `b` is `k × n`, `dst` is `m × n`; any of `a` and `b`
//! may be a transposed or column-sliced view of a buffer, `dst` is row-major with a row
//! stride (`ld ≥ n`, so a layer can write into part of a wider buffer) or column-major.
//! The networks keep hidden activations column-major (`batch × width` with the batch
//! contiguous per unit): with the batch as gemm's `m` dimension no operand of a layer's
//! forward product needs repacking (see `nn`'s module doc for the measurement). Every
//! view checks at construction that its last element lies inside its slice, which is what
//! makes the single `unsafe` call below sound.
//!
//! Determinism: `gemm::Parallelism::None` and the crate built without its `rayon` feature,
//! so a product runs on the calling thread and the same inputs give the same bits on the
//! same machine. The kernel is picked at run time from the CPU's features (AVX-512,
//! AVX2+FMA, …), so bits may differ between machines with different instruction sets.

/// Panics unless the farthest element of a `rows × cols` view with strides `rs`, `cs`,
/// `(rows − 1)·rs + (cols − 1)·cs`, lies inside a slice of `len` elements. The
/// arithmetic is checked, so no view can wrap around to pass: what makes the `unsafe`
/// product sound.
fn check_extent(len: usize, rows: usize, cols: usize, rs: usize, cs: usize) {
    if rows > 0 && cols > 0 {
        let last = (rows - 1)
            .checked_mul(rs)
            .zip((cols - 1).checked_mul(cs))
            .and_then(|(a, b)| a.checked_add(b));
        assert!(
            last.is_some_and(|last| last < len),
            "matrix view exceeds its slice"
        );
    }
}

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

    /// A contiguous column-major view: column `j` is `data[j·rows..(j + 1)·rows]`.
    pub(crate) fn col_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::row_major(data, cols, rows).t()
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
        check_extent(self.data.len(), self.rows, self.cols, self.rs, self.cs);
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

    /// Column `j` as a slice when the view's rows are contiguous (`rs == 1`), else `None`.
    pub(crate) fn col(&self, j: usize) -> Option<&'a [f32]> {
        self.t().row(j)
    }

    /// Number of rows.
    pub(crate) fn nrows(&self) -> usize {
        self.rows
    }
}

/// A mutable `rows × cols` matrix view: element `(i, j)` is `data[i·rs + j·cs]`, either
/// row-major (`cs = 1`, `rs = ld ≥ cols`) or column-major (`rs = 1`, `cs = ld ≥ rows`).
#[derive(Debug)]
pub(crate) struct MatMut<'a> {
    data: &'a mut [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> MatMut<'a> {
    /// A row-major view with row stride `ld`.
    pub(crate) fn with_ld(data: &'a mut [f32], rows: usize, cols: usize, ld: usize) -> Self {
        assert!(ld >= cols, "row stride {ld} below column count {cols}");
        Self::checked(data, rows, cols, ld, 1)
    }

    /// A contiguous row-major view.
    pub(crate) fn row_major(data: &'a mut [f32], rows: usize, cols: usize) -> Self {
        Self::with_ld(data, rows, cols, cols)
    }

    /// A contiguous column-major view: column `j` is `data[j·rows..(j + 1)·rows]`.
    pub(crate) fn col_major(data: &'a mut [f32], rows: usize, cols: usize) -> Self {
        Self::checked(data, rows, cols, 1, rows)
    }

    fn checked(data: &'a mut [f32], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        check_extent(data.len(), rows, cols, rs, cs);
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// Sets every element of column `j` to `value(j)`.
    pub(crate) fn fill_cols(&mut self, value: impl Fn(usize) -> f32) {
        for j in 0..self.cols {
            let v = value(j);
            if self.rs == 1 {
                let start = j * self.cs;
                self.data[start..start + self.rows].fill(v);
            } else {
                for i in 0..self.rows {
                    self.data[i * self.rs + j * self.cs] = v;
                }
            }
        }
    }
}

/// Writes `src` into `dst` in the other layout: a row-major `src` becomes column-major
/// and vice versa (`dst.len()` must be `rows · cols`).
///
/// # Panics
/// If `src` is neither row- nor column-contiguous, or `dst` has the wrong length.
pub(crate) fn transpose_into(src: MatRef<'_>, dst: &mut [f32]) {
    let (rows, cols) = (src.rows, src.cols);
    assert_eq!(dst.len(), rows * cols, "transpose destination length");
    if rows == 0 || cols == 0 {
        return;
    }
    // `dst` is written in order and `src` read with a stride; consecutive destination
    // lines read the same source cache lines, which stay in L1 at the layer sizes here
    // (writing with the stride instead took twice the time in a profile of training).
    let (len, stride) = if src.cs == 1 {
        (rows, src.rs)
    } else {
        assert_eq!(src.rs, 1, "transpose needs a contiguous source");
        (cols, src.cs)
    };
    for (o, line) in dst.chunks_exact_mut(len).enumerate() {
        let column = &src.data[o..];
        for (x, d) in line.iter_mut().enumerate() {
            *d = column[x * stride];
        }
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
            dst.fill_cols(|_| 0.0);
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
            dst.cs as isize,
            dst.rs as isize,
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
                (
                    MatRef::col_major(&a, m, k),
                    MatRef::row_major(&bt, n, k).t(),
                ),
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
                // A column-major destination holds the same values, bit for bit: each
                // element is the same dot product whichever dimension gemm blocks.
                let mut col = vec![f32::NAN; m * n];
                matmul(MatMut::col_major(&mut col, m, n), av, bv, false);
                for i in 0..m {
                    for j in 0..n {
                        assert_eq!(col[j * m + i].to_bits(), got[i * n + j].to_bits());
                    }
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

    /// The activations' layout does not change a product's bits at the 400-300 shapes:
    /// forward `x·Wᵀ`, weight gradient `dyᵀ·x` and input gradient `dy·W`, with `x` and
    /// `dy` row-major (the layout before) or column-major (now), and the first layer's
    /// row-major input into a column-major output. (Below `m·n = 256` gemm may pick a
    /// different kernel per layout; see `nn`'s module doc.)
    #[test]
    fn activation_layout_keeps_bits_at_the_paper_shapes() {
        let mut rng = Pcg64Mcg::seed_from_u64(10);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let col = |v: &[f32], rows: usize, cols: usize| {
            let mut c = vec![0.0; rows * cols];
            transpose_into(MatRef::row_major(v, rows, cols), &mut c);
            c
        };
        for batch in [16, 32, 64] {
            for (inp, out) in [(4, 400), (400, 300), (401, 300), (300, 400)] {
                let x = random(&mut rng, batch * inp);
                let w = random(&mut rng, out * inp);
                let dy = random(&mut rng, batch * out);
                let (xc, dyc) = (col(&x, batch, inp), col(&dy, batch, out));
                let wt = MatRef::row_major(&w, out, inp).t();
                let (x_r, x_c) = (
                    MatRef::row_major(&x, batch, inp),
                    MatRef::col_major(&xc, batch, inp),
                );
                let (dy_r, dy_c) = (
                    MatRef::row_major(&dy, batch, out),
                    MatRef::col_major(&dyc, batch, out),
                );
                let mut y_r = vec![0.0; batch * out];
                matmul(MatMut::row_major(&mut y_r, batch, out), x_r, wt, false);
                for x_view in [x_c, x_r] {
                    let mut y_c = vec![0.0; batch * out];
                    matmul(MatMut::col_major(&mut y_c, batch, out), x_view, wt, false);
                    assert_eq!(
                        bits(&y_c),
                        bits(&col(&y_r, batch, out)),
                        "forward {inp}→{out}"
                    );
                }
                let (mut dw_r, mut dw_c) = (vec![0.0; out * inp], vec![0.0; out * inp]);
                matmul(MatMut::row_major(&mut dw_r, out, inp), dy_r.t(), x_r, false);
                matmul(MatMut::row_major(&mut dw_c, out, inp), dy_c.t(), x_c, false);
                assert_eq!(bits(&dw_c), bits(&dw_r), "dW {inp}→{out} at batch {batch}");
                let w_r = MatRef::row_major(&w, out, inp);
                let (mut dx_r, mut dx_c) = (vec![0.0; batch * inp], vec![0.0; batch * inp]);
                matmul(MatMut::row_major(&mut dx_r, batch, inp), dy_r, w_r, false);
                matmul(MatMut::col_major(&mut dx_c, batch, inp), dy_c, w_r, false);
                assert_eq!(bits(&dx_c), bits(&col(&dx_r, batch, inp)), "dX {inp}→{out}");
            }
        }
    }

    #[test]
    fn transpose_into_swaps_layouts_both_ways() {
        let mut rng = Pcg64Mcg::seed_from_u64(9);
        for &(rows, cols) in &[(32, 300), (1, 7), (5, 1), (3, 4)] {
            let x = random(&mut rng, rows * cols);
            let mut col = vec![f32::NAN; rows * cols];
            transpose_into(MatRef::row_major(&x, rows, cols), &mut col);
            for i in 0..rows {
                for j in 0..cols {
                    assert_eq!(col[j * rows + i], x[i * cols + j]);
                }
            }
            let mut back = vec![f32::NAN; rows * cols];
            transpose_into(MatRef::col_major(&col, rows, cols), &mut back);
            assert_eq!(back, x);
        }
    }

    #[test]
    fn column_major_fill_and_columns() {
        let mut data = vec![0.0f32; 6];
        MatMut::col_major(&mut data, 2, 3).fill_cols(|j| j as f32);
        assert_eq!(data, [0.0, 0.0, 1.0, 1.0, 2.0, 2.0]);
        MatMut::row_major(&mut data, 2, 3).fill_cols(|j| -(j as f32));
        assert_eq!(data, [0.0, -1.0, -2.0, 0.0, -1.0, -2.0]);
        let view = MatRef::col_major(&data, 3, 2);
        assert_eq!(view.col(1), Some(&data[3..6]));
        assert_eq!(MatRef::row_major(&data, 3, 2).col(0), None);
    }

    #[test]
    #[should_panic(expected = "exceeds its slice")]
    fn a_view_whose_extent_overflows_panics() {
        // (2 − 1)·2^63 + (3 − 1)·2^63 overflows; unchecked, it wraps to 2^63 in release.
        let mut d = [0.0f32; 4];
        let _ = MatMut::checked(&mut d, 2, 3, 1 << 63, 1 << 63);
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
