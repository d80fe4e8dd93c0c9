//! Safe, bounds-checked strided views over `f32` slices and the one matrix product of
//! the networks, `dst (+)= a · b`, on perch's own fixed-order kernels (`nn::kernels`).
//!
//! Shape contract: `a` is `m × k`, `b` is `k × n`, `dst` is `m × n`; any of `a` and `b`
//! may be a transposed or column-sliced view of a buffer, `dst` is row-major with a row
//! stride (`ld ≥ n`, so a layer can write into part of a wider buffer) or column-major.
//! Every view checks at construction that its last element lies inside its slice; the
//! driver asserts each tile's extent against those slices before a kernel runs, which is
//! what makes the `unsafe` calls sound.
//!
//! Operation order (the bits): element `(i, j)` is one chain of fused multiply-adds over
//! `p = 0, 1, …, k − 1` in increasing order, `c ← fma(a(i, p), b(p, j), c)`, starting
//! from `dst(i, j)` when accumulating and from `+0.0` otherwise. Nothing else enters it:
//! not the kernel path ([`Isa`]), not which dimension is vectorised ([`Along`]), not how
//! the product is cut into tiles, not the number of threads, not the cache sizes. So
//! every path and every thread count gives the same bits, and `f32::mul_add` in a plain
//! loop is the reference.
//!
//! Threads: inside a rayon pool (`perch train --threads N`) a product of at least
//! [`PARALLEL_MIN_FMAS`] is split by its (oriented) columns across the pool's threads,
//! never by `k`; outside one it runs on the calling thread.
//!
//! Packing: the vectorised operand is read in place when it is contiguous along the
//! vectorised dimension and that dimension is a multiple of 8, else copied into a
//! zero-padded panel (a copy: no arithmetic, no change to any bit).

use super::isa::{self, Isa};
use super::kernels::{self, MR, NR};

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

    /// A view with any strides.
    fn strided(data: &'a [f32], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        let view = Self {
            data,
            rows,
            cols,
            rs,
            cs,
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

/// `c = a · b` on the current path (and, inside a rayon pool, its threads) for operands
/// given as slices with element strides: `a(i, p) = a[i·a_rs + p·a_cs]`,
/// `b(p, j) = b[p·b_rs + j·b_cs]`, `c(i, j) = c[i·c_rs + j·c_cs]`, with `c_rs == 1` or
/// `c_cs == 1`. The benchmarks' handle on the products, at the layouts they choose.
///
/// # Panics
/// If a view exceeds its slice or `c` is contiguous along neither dimension.
#[allow(clippy::too_many_arguments)]
pub fn product(
    (m, n, k): (usize, usize, usize),
    c: &mut [f32],
    (c_rs, c_cs): (usize, usize),
    a: &[f32],
    (a_rs, a_cs): (usize, usize),
    b: &[f32],
    (b_rs, b_cs): (usize, usize),
) {
    assert!(
        c_rs == 1 || c_cs == 1,
        "the destination must be contiguous one way"
    );
    let a = MatRef::strided(a, m, k, a_rs, a_cs);
    let b = MatRef::strided(b, k, n, b_rs, b_cs);
    let c = MatMut::checked(c, m, n, c_rs, c_cs);
    matmul(c, a, b, false);
}

/// Which dimension of the destination the kernels vectorise (speed only: the bits are
/// the same either way, see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Along {
    /// Along `m` (the rows; a column-major destination is contiguous there).
    M,
    /// Along `n` (the columns; a row-major destination is contiguous there).
    N,
}

/// Lanes of one vector of the x86-64 kernels; panels are padded to a multiple of it.
const LANES: usize = 8;

/// Fused multiply-adds below which a product is not split across threads (a split
/// costs a few microseconds; 2¹⁸ FMAs take about 8 µs on one AVX2 core).
const PARALLEL_MIN_FMAS: usize = 1 << 18;

/// `dst = a · b`, or `dst += a · b` when `accumulate`, on the current kernel path
/// ([`isa::current`]) and, inside a rayon pool, on all of its threads.
///
/// # Panics
/// If the shapes disagree (`a` is `m × k`, `b` is `k × n`, `dst` is `m × n`).
pub(crate) fn matmul(dst: MatMut<'_>, a: MatRef<'_>, b: MatRef<'_>, accumulate: bool) {
    matmul_with(isa::current(), None, dst, a, b, accumulate);
}

/// [`matmul`] on the path `isa`, vectorised along `along` (`None`: the cheaper one).
///
/// # Panics
/// As [`matmul`]; if `isa` is not available on this CPU.
pub(crate) fn matmul_with(
    isa: Isa,
    along: Option<Along>,
    dst: MatMut<'_>,
    a: MatRef<'_>,
    b: MatRef<'_>,
    accumulate: bool,
) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(
        b.rows, k,
        "inner dimensions differ: a is {m}×{k}, b is {}×{n}",
        b.rows
    );
    assert_eq!((dst.rows, dst.cols), (m, n), "destination shape");
    assert!(isa.is_available(), "{isa} is not available on this CPU");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        // An empty chain: the destination as it was, or +0.0.
        if !accumulate {
            let mut dst = dst;
            dst.fill_cols(|_| 0.0);
        }
        return;
    }
    let along = along.unwrap_or_else(|| cheaper_along(&dst, &a, &b));
    // Oriented so that the vectorised dimension is `m`: along N, compute Cᵀ = Bᵀ·Aᵀ.
    let (m, n, pa, pb, c_rs, c_cs) = match along {
        Along::M => (m, n, a, b, dst.rs, dst.cs),
        Along::N => (n, m, b.t(), a.t(), dst.cs, dst.rs),
    };
    let c_len = dst.data.len();
    let c = CPtr(dst.data.as_mut_ptr());
    PACK.with_borrow_mut(|scratch| {
        let (panel, lda) = if pa.rs == 1 && m.is_multiple_of(LANES) {
            (pa.data, pa.cs)
        } else {
            pack(pa, scratch);
            (&scratch[..], m.next_multiple_of(LANES))
        };
        let job = Job {
            isa,
            m,
            n,
            k,
            a: panel,
            lda,
            b: pb.data,
            b_rs: pb.rs,
            b_cs: pb.cs,
            c,
            c_len,
            c_rs,
            c_cs,
            accumulate,
        };
        let col_tiles = n.div_ceil(NR);
        let threads = if m.saturating_mul(n).saturating_mul(k) >= PARALLEL_MIN_FMAS {
            super::pool::parts().min(col_tiles)
        } else {
            1
        };
        job.run_split(0, col_tiles, threads);
    });
}

/// The dimension whose vectorisation costs fewer operations: padding to whole vectors,
/// packing an operand that is not contiguous along it, and writing a destination that
/// is not contiguous along it element by element.
fn cheaper_along(dst: &MatMut<'_>, a: &MatRef<'_>, b: &MatRef<'_>) -> Along {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let cost = |len: usize, other: usize, operand_rs: usize, c_unit: bool| {
        let fmas = len.div_ceil(LANES) * other * k;
        let packing = if operand_rs == 1 && len.is_multiple_of(LANES) {
            0
        } else {
            len * k
        };
        let scatter = if c_unit { 0 } else { len * other };
        fmas + packing + scatter
    };
    let along_m = cost(m, n, a.rs, dst.rs == 1);
    let along_n = cost(n, m, b.cs, dst.cs == 1);
    if along_m <= along_n {
        Along::M
    } else {
        Along::N
    }
}

thread_local! {
    /// Each thread's packing buffer; it grows to the largest panel and then stays.
    static PACK: core::cell::RefCell<Vec<f32>> = const { core::cell::RefCell::new(Vec::new()) };
}

/// Copies `a` (`m × k`, any strides) into `out` as a panel: element `(i, p)` at
/// `out[p·m_pad + i]`, `m_pad` the next multiple of [`LANES`], padding rows zero.
fn pack(a: MatRef<'_>, out: &mut Vec<f32>) {
    let (m, k) = (a.rows, a.cols);
    let m_pad = m.next_multiple_of(LANES);
    out.clear();
    out.resize(m_pad * k, 0.0);
    if a.cs == 1 {
        // Rows contiguous: read them in order.
        for i in 0..m {
            let row = &a.data[i * a.rs..][..k];
            for (p, x) in row.iter().enumerate() {
                out[p * m_pad + i] = *x;
            }
        }
    } else {
        for p in 0..k {
            let line = &mut out[p * m_pad..][..m];
            for (i, x) in line.iter_mut().enumerate() {
                *x = a.data[i * a.rs + p * a.cs];
            }
        }
    }
}

/// Floats of the panel one block of [`Job::run_tiles`] reads: 16 KB, half of L1d on
/// the x86-64 cores this runs on, the rest for `B`'s lines and the destination's tiles.
/// Speed only: blocks cut the work, never a chain's order.
const BLOCK_FLOATS: usize = 4096;

/// One range of a tile's chains: steps `p0..p0 + len`, continuing from the destination
/// (`accumulate`) or starting from `+0.0`.
#[derive(Debug, Clone, Copy)]
struct Chain {
    p0: usize,
    len: usize,
    accumulate: bool,
}

/// The rows (a multiple of [`MR`], or all `m_pad`) and the steps of `k` of one block of
/// a product whose panel has `m_pad` rows: all of it when it fits [`BLOCK_FLOATS`];
/// else, for a panel of at most 64 rows (the minibatch), every row and `k` in ranges;
/// else, ranges of rows over `k` up to 256 at a time.
fn block_sizes(m_pad: usize, k: usize) -> (usize, usize) {
    if m_pad * k <= BLOCK_FLOATS {
        return (m_pad, k);
    }
    let rows = if m_pad <= 64 {
        m_pad
    } else {
        (BLOCK_FLOATS / k.min(256) / MR * MR).max(MR)
    };
    (rows, (BLOCK_FLOATS / rows).max(LANES).min(k))
}

/// The destination's pointer, shared by the threads of one product; each writes only
/// the columns (of the oriented product) it was given.
#[derive(Clone, Copy)]
struct CPtr(*mut f32);

// SAFETY: the threads of a product write disjoint sets of elements (their own column
// tiles) and nothing reads the destination meanwhile; the pointer outlives the product
// (the `&mut` it came from is borrowed for the whole call).
unsafe impl Send for CPtr {}
// SAFETY: as above.
unsafe impl Sync for CPtr {}

/// One oriented product: `C (+)= A·B` with `C(i, j)` at `c[i·c_rs + j·c_cs]`, `A` as a
/// panel (`A(i, p)` at `a[p·lda + i]`, rows `m..lda` zero or absent), `B(p, j)` at
/// `b[p·b_rs + j·b_cs]`.
struct Job<'a> {
    isa: Isa,
    m: usize,
    n: usize,
    k: usize,
    a: &'a [f32],
    lda: usize,
    b: &'a [f32],
    b_rs: usize,
    b_cs: usize,
    c: CPtr,
    c_len: usize,
    c_rs: usize,
    c_cs: usize,
    accumulate: bool,
}

impl Job<'_> {
    /// Column tiles `first..end` on `threads` threads (halves on each side of a
    /// `rayon::join`, the calling thread taking the first).
    fn run_split(&self, first: usize, end: usize, threads: usize) {
        if threads <= 1 || end - first <= 1 {
            self.run_tiles(first, end);
            return;
        }
        let left = threads / 2;
        let mid = first + (end - first) * left / threads;
        rayon::join(
            || self.run_split(first, mid, left),
            || self.run_split(mid, end, threads - left),
        );
    }

    /// Every tile of the column tiles `first..end`, blocked so that the part of the
    /// panel a block reads (at most [`BLOCK_FLOATS`]) stays in L1 while the column tiles
    /// pass: `k` in consecutive ranges (each range continues the chains from the values
    /// the previous one stored, so every element is still one chain over `p` in
    /// increasing order), the rows in ranges of whole tiles, and inside them the column
    /// tiles, row tiles inner (the tile's `B` columns stay in L1 while its rows pass).
    fn run_tiles(&self, first: usize, end: usize) {
        let m_pad = self.m.next_multiple_of(LANES);
        let (rows_per_block, k_per_block) = block_sizes(m_pad, self.k);
        let mut p0 = 0;
        while p0 < self.k {
            let chain = Chain {
                p0,
                len: k_per_block.min(self.k - p0),
                accumulate: self.accumulate || p0 > 0,
            };
            let mut r0 = 0;
            while r0 < m_pad {
                let r1 = (r0 + rows_per_block).min(m_pad);
                for tile in first..end {
                    let j0 = tile * NR;
                    let nr = NR.min(self.n - j0);
                    let mut i0 = r0;
                    while i0 < r1 {
                        let mr = if r1 - i0 >= MR { MR } else { LANES };
                        self.tile(i0, mr, j0, nr, chain);
                        i0 += mr;
                    }
                }
                r0 = r1;
            }
            p0 += chain.len;
        }
    }

    /// The steps `chain.p0..chain.p0 + chain.len` of the tile of rows `i0..i0 + mr`
    /// (`mr` 8 or 16; rows from `m` on are padding) and columns `j0..j0 + nr`.
    fn tile(&self, i0: usize, mr: usize, j0: usize, nr: usize, chain: Chain) {
        let rows = mr.min(self.m - i0);
        let (k, lda, accumulate) = (chain.len, self.lda, chain.accumulate);
        let last = chain.p0 + k - 1;
        // The panel holds rows i0..i0 + mr of every p; B(p, j0 + j) for p ≤ last, j < nr.
        assert!(k > 0 && last < self.k, "chain range");
        assert!(i0 + mr <= self.m.next_multiple_of(LANES), "panel rows");
        assert!(last * lda + i0 + mr <= self.a.len(), "panel extent");
        assert!(
            last * self.b_rs + (j0 + nr - 1) * self.b_cs < self.b.len(),
            "B extent"
        );
        let a_at = chain.p0 * lda + i0;
        let b_at = chain.p0 * self.b_rs + j0 * self.b_cs;
        let direct = self.c_rs == 1 && rows == mr && self.isa.has_fma_kernels();
        if direct {
            let origin = i0 + j0 * self.c_cs;
            assert!(origin + (nr - 1) * self.c_cs + mr <= self.c_len, "C extent");
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX2 and FMA (`isa` is available and has the FMA
            // kernels). Panel rows i0..i0 + mr exist for every p of the chain range, B(p, j0 + j) and
            // C(i0 + i, j0 + j) lie inside their slices (asserted above), and only this
            // thread writes columns j0..j0 + nr of C.
            unsafe {
                kernels::tile_v3_any(
                    mr / LANES,
                    nr,
                    k,
                    self.a.as_ptr().add(a_at),
                    lda,
                    self.b.as_ptr().add(b_at),
                    self.b_rs,
                    self.b_cs,
                    self.c.0.add(origin),
                    self.c_cs,
                    accumulate,
                );
            }
            return;
        }
        // Through a tile buffer: padding rows, a strided destination, or the portable path.
        let mut tmp = [0.0f32; MR * NR];
        let at = |i: usize, j: usize| (i0 + i) * self.c_rs + (j0 + j) * self.c_cs;
        if accumulate {
            for j in 0..nr {
                for i in 0..rows {
                    let idx = at(i, j);
                    assert!(idx < self.c_len, "C extent");
                    // SAFETY: inside the destination slice (asserted), and only this
                    // thread touches column j0 + j of C.
                    tmp[i + j * MR] = unsafe { *self.c.0.add(idx) };
                }
            }
        }
        match self.isa {
            Isa::Portable => kernels::tile_portable(
                mr,
                nr,
                k,
                &self.a[a_at..],
                lda,
                &self.b[b_at..],
                self.b_rs,
                self.b_cs,
                &mut tmp,
                MR,
                accumulate,
            ),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX2 and FMA; the panel and B extents are asserted
            // above and the tile buffer holds MR × NR elements.
            Isa::X86_64V3 | Isa::X86_64V4 => unsafe {
                kernels::tile_v3_any(
                    mr / LANES,
                    nr,
                    k,
                    self.a.as_ptr().add(a_at),
                    lda,
                    self.b.as_ptr().add(b_at),
                    self.b_rs,
                    self.b_cs,
                    tmp.as_mut_ptr(),
                    MR,
                    accumulate,
                )
            },
            #[cfg(not(target_arch = "x86_64"))]
            _ => unreachable!("only the portable path exists off x86-64"),
        }
        for j in 0..nr {
            for i in 0..rows {
                let idx = at(i, j);
                assert!(idx < self.c_len, "C extent");
                // SAFETY: as for the reads above.
                unsafe { *self.c.0.add(idx) = tmp[i + j * MR] };
            }
        }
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
                // element is the same dot product whichever dimension is vectorised.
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

    /// The operation order's reference, written as the contract says: element `(i, j)`
    /// is `init(i, j)` (or `+0.0`) followed by one `mul_add` per `p`, `p` increasing.
    /// Row-major `m × n`.
    fn chain(a: MatRef<'_>, b: MatRef<'_>, init: Option<&[f32]>) -> Vec<f32> {
        let (m, k, n) = (a.rows, a.cols, b.cols);
        let mut out = vec![0.0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut c = init.map_or(0.0, |c| c[i * n + j]);
                for p in 0..k {
                    c = a.get(i, p).mul_add(b.get(p, j), c);
                }
                out[i * n + j] = c;
            }
        }
        out
    }

    /// Copies a row-major `m × n` into `dst`'s layout (`col`: column-major).
    fn lay_out(row_major: &[f32], m: usize, n: usize, col: bool) -> Vec<f32> {
        if col {
            let mut c = vec![0.0; m * n];
            transpose_into(MatRef::row_major(row_major, m, n), &mut c);
            c
        } else {
            row_major.to_vec()
        }
    }

    /// Every product of a dense layer (forward onto the bias, weight gradient, input
    /// gradient, and the output layers' row-major forms), at the shapes training uses
    /// (4→400, 400→300, 401→300, 300→1, the 64-64 and 16-16 networks, whose products
    /// are where gemm took its small-matrix kernel) and odd ones for the tails, at
    /// batches 1, 3, 32, 64: every kernel path available here, both vectorised
    /// dimensions, one thread and two, give the reference chain's bits exactly.
    #[test]
    fn every_path_gives_the_reference_chains_bits() {
        let mut rng = Pcg64Mcg::seed_from_u64(16);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let layers = [
            (4, 400),
            (400, 300),
            (401, 300),
            (300, 1),
            (300, 2),
            (4, 64),
            (65, 64),
            (64, 1),
            (11, 16),
            (17, 16),
            (16, 1),
            (3, 5),
            (13, 9),
        ];
        for batch in [1, 3, 32, 64] {
            for &(inp, out) in &layers {
                if batch == 64 && inp * out < 1000 && inp != 4 {
                    continue;
                }
                // Scales spread over several binades, so that a different order of
                // the same terms rounds differently.
                let mut random = |len: usize| -> Vec<f32> {
                    (0..len)
                        .map(|_| rng.random_range(-1.0..1.0f32) * rng.random_range(0.01..4.0f32))
                        .collect()
                };
                let x = random(batch * inp);
                let w = random(out * inp);
                let dy = random(batch * out);
                let bias_init = random(batch * out);
                let (xc, dyc) = (
                    lay_out(&x, batch, inp, true),
                    lay_out(&dy, batch, out, true),
                );
                let wt = MatRef::row_major(&w, out, inp).t();
                let w_r = MatRef::row_major(&w, out, inp);
                // (name, a, b, destination column-major?, accumulate onto)
                type Case<'a> = (&'a str, MatRef<'a>, MatRef<'a>, bool, Option<&'a [f32]>);
                let cases: Vec<Case<'_>> = vec![
                    (
                        "forward",
                        MatRef::col_major(&xc, batch, inp),
                        wt,
                        true,
                        Some(&bias_init),
                    ),
                    (
                        "forward, row-major input",
                        MatRef::row_major(&x, batch, inp),
                        wt,
                        true,
                        Some(&bias_init),
                    ),
                    (
                        "forward, row-major",
                        MatRef::row_major(&x, batch, inp),
                        wt,
                        false,
                        Some(&bias_init),
                    ),
                    (
                        "dW",
                        MatRef::col_major(&dyc, batch, out).t(),
                        MatRef::col_major(&xc, batch, inp),
                        false,
                        None,
                    ),
                    (
                        "dW, row-major",
                        MatRef::row_major(&dy, batch, out).t(),
                        MatRef::row_major(&x, batch, inp),
                        false,
                        None,
                    ),
                    ("dX", MatRef::col_major(&dyc, batch, out), w_r, true, None),
                    (
                        "dX, row-major",
                        MatRef::row_major(&dy, batch, out),
                        w_r,
                        false,
                        None,
                    ),
                ];
                for (name, a, b, col, init) in cases {
                    let (m, n) = (a.nrows(), b.cols);
                    let want = bits(&chain(a, b, init));
                    for isa in Isa::available() {
                        for along in [Along::M, Along::N] {
                            for threads in [1, 2] {
                                let mut got = match init {
                                    Some(init) => lay_out(init, m, n, col),
                                    None => vec![f32::NAN; m * n],
                                };
                                let dst = if col {
                                    MatMut::col_major(&mut got, m, n)
                                } else {
                                    MatMut::row_major(&mut got, m, n)
                                };
                                let run =
                                    || matmul_with(isa, Some(along), dst, a, b, init.is_some());
                                if threads == 1 {
                                    run();
                                } else {
                                    pool.install(run);
                                }
                                let got = if col {
                                    let mut r = vec![0.0; m * n];
                                    transpose_into(MatRef::col_major(&got, m, n), &mut r);
                                    r
                                } else {
                                    got
                                };
                                assert!(
                                    bits(&got) == want,
                                    "{name} {inp}→{out} at batch {batch}: {isa}, along {along:?}, \
                                     {threads} thread(s)"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// What training calls, [`matmul`] on the current path, keeps the reference order
    /// too (before perch's own kernels, gemm's small-matrix kernel split `k` across
    /// lanes, and this failed at the 16-16 and 64-64 shapes).
    #[test]
    fn matmul_is_the_reference_chain_at_small_shapes() {
        let mut rng = Pcg64Mcg::seed_from_u64(17);
        for &(m, k, n) in &[
            (16, 32, 16),
            (64, 32, 64),
            (16, 64, 16),
            (1, 300, 1),
            (32, 17, 16),
        ] {
            let a = random(&mut rng, k * m);
            let b = random(&mut rng, k * n);
            // dW's orientation: both operands contiguous along k.
            let av = MatRef::row_major(&a, m, k);
            let bv = MatRef::row_major(&b, n, k).t();
            let mut got = vec![0.0f32; m * n];
            matmul(MatMut::row_major(&mut got, m, n), av, bv, false);
            let want = chain(av, bv, None);
            let same = got
                .iter()
                .zip(&want)
                .all(|(g, w)| g.to_bits() == w.to_bits());
            assert!(same, "{m}×{k}×{n}");
        }
    }

    /// Products large enough to be cut into blocks of rows and of `k` (every kind of
    /// block [`block_sizes`] makes, ragged last blocks included) give the reference
    /// chain's bits on every path, accumulating or not, on one thread and on two.
    #[test]
    fn blocked_products_keep_the_reference_chain() {
        let mut rng = Pcg64Mcg::seed_from_u64(18);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let shapes: [(usize, usize, usize); 4] =
            [(2000, 3, 5), (200, 700, 7), (40, 1000, 13), (300, 33, 9)];
        for &(m, k, n) in &shapes {
            assert!(m.next_multiple_of(LANES) * k > BLOCK_FLOATS);
            let a = random(&mut rng, m * k);
            let b = random(&mut rng, k * n);
            let init = random(&mut rng, m * n);
            let av = MatRef::row_major(&a, m, k);
            let bv = MatRef::row_major(&b, k, n);
            for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
                for along in [Along::M, Along::N] {
                    for (start, want) in [
                        (None, chain(av, bv, None)),
                        (Some(&init), chain(av, bv, Some(&init))),
                    ] {
                        for threads in [false, true] {
                            let mut got = start.cloned().unwrap_or_else(|| vec![f32::NAN; m * n]);
                            let mut run = || {
                                let dst = MatMut::row_major(&mut got, m, n);
                                matmul_with(isa, Some(along), dst, av, bv, start.is_some())
                            };
                            if threads {
                                pool.install(run)
                            } else {
                                run()
                            }
                            let same = got
                                .iter()
                                .zip(&want)
                                .all(|(g, w)| g.to_bits() == w.to_bits());
                            assert!(same, "{m}×{k}×{n} {isa} {along:?} threads {threads}");
                        }
                    }
                }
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
