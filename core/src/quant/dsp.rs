//! The Cortex-M4 (Armv7E-M DSP extension; compiled where `core/build.rs` sets
//! `cfg(perch_dsp)`, the `thumbv7em-*` targets) int8 kernels: dot products with `SXTB16`
//! and `SMLAD`, as CMSIS-NN computes them.
//!
//! `SXTB16 d, w` sign-extends bytes 0 and 2 of `w` into the two halfwords of `d`;
//! with `ROR #8` it takes bytes 1 and 3. `SMLAD d, a, b, acc` adds both halfword
//! products to `acc`: `acc + a.lo · b.lo + a.hi · b.hi`.
//!
//! Two paths:
//! - [`Asm`], the packed kernels of `quant/packed.rs` (inputs already int16 pairs in
//!   the weights' order), each a single assembly block: a hidden layer two rows at a
//!   time with the loop counted down, per eight inputs one `LDM` of four pair words
//!   shared by both rows, one `LDM`/`LDRD` of each row's eight weights, four `SXTB16` and
//!   four `SMLAD` per row (19 instructions per 16 multiply-accumulates, fully unrolled over
//!   the inputs), then each row's requantisation (`LDM` of its [`Requant`], `SMMLAR`,
//!   `ASR`, `USAT`) stored as the next layer's int16 pair entry. [`Asm`] checks its
//!   preconditions (shape, alignment, offsets in reach) itself and hands anything else to
//!   [`Emulated`], so it is safe to call with any arguments.
//! - [`map_rows`], for layers that are not packable (e.g. 9 observations): int8 inputs
//!   widened per call into `(x0, x2), (x1, x3)` pairs, rows four at a time.
//!
//! Numerics: the same integers as the portable [`super::dot_i8`]. Integer addition is
//! associative, and `SMLAD` wraps modulo 2^32 (setting the sticky Q flag) exactly as
//! `wrapping_add` does, so the order of the pair sums does not matter; the decoder's
//! bias bound means no sum wraps anyway. `SMMLAR d, n, m, a` is `(a · 2^32 + n · m +
//! 2^31) >> 32`, i.e. [`Requant`]'s rounded high word plus its `half`, which cannot wrap
//! (`|high| < 2^30`, `half ≤ 2^30`); `ASR` by the shift (0..=31) and `USAT #7` (clamp to
//! `[0, 127]`) finish [`Requant::apply`] for ReLU.
//!
//! `core::arch::arm`'s `__sxtb16` and `__smlad` are unstable (`stdarch_arm_dsp`), hence
//! `asm!`. The blocks name their registers (`LDM` lists must be in ascending order,
//! which compiler-chosen registers do not promise); r6, r7 (the frame pointer), sp and pc
//! are never used.

use super::Requant;
use super::packed::{Emulated, Kernels, Pairs, packable};

/// The packed kernels in assembly (module doc).
pub(crate) struct Asm;

/// The largest `LDRD`/`LDR` offset the hidden kernel uses (`IN` bytes, the second row's
/// weights) must be an `LDRD` immediate: a multiple of 4 up to 1020.
const MAX_ROW_BYTES: usize = 1020;

/// `p` is 4-byte aligned.
#[inline(always)]
fn aligned<T>(p: *const T) -> bool {
    (p as usize).is_multiple_of(4)
}

/// The eight-input step of the hidden kernel: with r12 the pairs, r11 the first row's
/// weights and the second row `IN` bytes further, r0/r1 the two rows' sums.
macro_rules! hidden_step8 {
    () => {
        concat!(
            "ldm r12!, {{r2, r3, r4, r5}}\n",
            "ldrd r8, r9, [r11, #{inb}]\n",
            "sxtb16 r10, r8\n",
            "smlad r1, r10, r2, r1\n",
            "sxtb16 r8, r8, ror #8\n",
            "smlad r1, r8, r3, r1\n",
            "sxtb16 r10, r9\n",
            "smlad r1, r10, r4, r1\n",
            "sxtb16 r9, r9, ror #8\n",
            "smlad r1, r9, r5, r1\n",
            "ldm r11!, {{r8, r9}}\n",
            "sxtb16 r10, r8\n",
            "smlad r0, r10, r2, r0\n",
            "sxtb16 r8, r8, ror #8\n",
            "smlad r0, r8, r3, r0\n",
            "sxtb16 r10, r9\n",
            "smlad r0, r10, r4, r0\n",
            "sxtb16 r9, r9, ror #8\n",
            "smlad r0, r9, r5, r0\n",
        )
    };
}

/// The last four inputs of the hidden kernel when `IN % 8 == 4`.
macro_rules! hidden_step4 {
    () => {
        concat!(
            "ldm r12!, {{r2, r3}}\n",
            "ldr r8, [r11, #{inb}]\n",
            "sxtb16 r10, r8\n",
            "smlad r1, r10, r2, r1\n",
            "sxtb16 r8, r8, ror #8\n",
            "smlad r1, r8, r3, r1\n",
            "ldr r8, [r11], #4\n",
            "sxtb16 r10, r8\n",
            "smlad r0, r10, r2, r0\n",
            "sxtb16 r8, r8, ror #8\n",
            "smlad r0, r8, r3, r0\n",
        )
    };
}

/// Requantises the sum in r0 (`$a = "r0"`) or r1 with the next [`Requant`] at r3
/// (post-incremented; r5, r8, r9 take its three words) and stores it as the halfword at
/// byte `$off` of r4.
macro_rules! requant_store {
    ($a:literal, $off:literal) => {
        concat!(
            "ldm r3!, {{r5, r8, r9}}\n",
            "smmlar ",
            $a,
            ", ",
            $a,
            ", r5, r8\n",
            "asr ",
            $a,
            ", ",
            $a,
            ", r9\n",
            "usat ",
            $a,
            ", #7, ",
            $a,
            "\n",
            "strh ",
            $a,
            ", [r4, #",
            $off,
            "]\n",
        )
    };
}

/// One pair of rows of the hidden kernel, stored at bytes `$o0` and `$o1` of r4.
/// Entry: r2 biases, r3 requantisations, r4 output, r11 the first row's weights, r12
/// the pairs. Exit: r2, r3 past the pair's entries, r11 at the next pair's first row,
/// r12 back at the pairs' start.
macro_rules! hidden_pair {
    ($o0:literal, $o1:literal) => {
        concat!(
            "ldm r2!, {{r0, r1}}\n",
            "push {{r2, r3, r4, r5}}\n",
            ".rept {n8}\n",
            hidden_step8!(),
            ".endr\n",
            ".if {t4}\n",
            hidden_step4!(),
            ".endif\n",
            "pop {{r2, r3, r4, r5}}\n",
            "sub r12, r12, #{xb}\n",
            "add r11, r11, #{inb}\n",
            requant_store!("r0", $o0),
            requant_store!("r1", $o1),
        )
    };
}

/// One pair of rows of the four-input hidden kernel: the pairs in r9, r10, stored at
/// bytes `$o0` and `$o1` of r4 (r5, r8, r12 scratch).
macro_rules! hidden4_pair {
    ($o0:literal, $o1:literal) => {
        concat!(
            "ldm r2!, {{r0, r1}}\n",
            "ldm r11!, {{r5, r8}}\n",
            "sxtb16 r12, r5\n",
            "smlad r0, r12, r9, r0\n",
            "sxtb16 r5, r5, ror #8\n",
            "smlad r0, r5, r10, r0\n",
            "sxtb16 r12, r8\n",
            "smlad r1, r12, r9, r1\n",
            "sxtb16 r8, r8, ror #8\n",
            "smlad r1, r8, r10, r1\n",
            "ldm r3!, {{r5, r8, r12}}\n",
            "smmlar r0, r0, r5, r8\n",
            "asr r0, r0, r12\n",
            "usat r0, #7, r0\n",
            "strh r0, [r4, #",
            $o0,
            "]\n",
            "ldm r3!, {{r5, r8, r12}}\n",
            "smmlar r1, r1, r5, r8\n",
            "asr r1, r1, r12\n",
            "usat r1, #7, r1\n",
            "strh r1, [r4, #",
            $o1,
            "]\n",
        )
    };
}

impl Kernels for Asm {
    #[inline(always)]
    fn hidden_relu<const IN: usize, const OUT: usize>(
        w: &[[i8; IN]; OUT],
        bias: &[i32; OUT],
        requant: &[Requant; OUT],
        x: &Pairs<IN>,
        out: &mut Pairs<OUT>,
    ) {
        if !packable(IN, OUT) || IN > MAX_ROW_BYTES || !aligned(w.as_ptr()) {
            Emulated::hidden_relu(w, bias, requant, x, out);
            return;
        }
        let quads = OUT / 4;
        if IN == 4 {
            // SAFETY (the four-input kernel; every pointer below is 4-byte aligned: `w`
            // checked above, the others by their types, `Pairs` being `align(4)` and
            // `Requant` three `i32`s):
            // - reads: the two pair words of `x` (its 4 inputs); per pair of rows two
            //   bias words, the rows' 8 weight bytes (`IN == 4`, rows contiguous) and two
            //   `Requant`s (12 bytes each, `repr(C)`), post-incremented; `quads` loops of
            //   two pairs cover exactly the `OUT` rows, biases and requantisations.
            // - writes: four halfwords per loop, at bytes 0, 2, 4, 6 of r4, which then
            //   moves 8: `OUT` halfwords in all, the whole of `out` (`OUT % 4 == 0`), each
            //   row `j` at halfword `slot(j)`.
            // - registers: all named ones are declared clobbered or `inout`; `quads ≥ 1`
            //   so the count-down loop ends; flags (and the sticky Q) are clobbered.
            unsafe {
                core::arch::asm!(
                    "ldm r12, {{r9, r10}}",
                    "2:",
                    hidden4_pair!("0", "4"),
                    hidden4_pair!("2", "6"),
                    "add r4, r4, #8",
                    "subs lr, lr, #1",
                    "bne 2b",
                    inout("r2") bias.as_ptr() => _,
                    inout("r3") requant.as_ptr() => _,
                    inout("r4") out.0.as_mut_ptr() => _,
                    inout("r11") w.as_ptr() => _,
                    inout("r12") x.0.as_ptr() => _,
                    inout("lr") quads => _,
                    out("r0") _,
                    out("r1") _,
                    out("r5") _,
                    out("r8") _,
                    out("r9") _,
                    out("r10") _,
                    options(nostack)
                );
            }
            return;
        }
        // SAFETY (the general kernel, `IN ≥ 8`, `IN % 4 == 0`, `IN ≤ 1020`; pointers
        // 4-byte aligned as above, and every row starts 4-aligned since `IN % 4 == 0`):
        // - reads, per pair of rows: two bias words; the `2 · IN` bytes of the pairs
        //   (`LDM` with writeback, then rewound by `SUB #2·IN`); each row's `IN` weight
        //   bytes, the first row's through `LDM`/`LDR` with writeback, the second's at
        //   offset `IN` from the first's current position (`LDRD`/`LDR` immediates: `IN`
        //   is a multiple of 4 below 1021), then `ADD #IN` moves past the second row; two
        //   `Requant`s. `quads` loops of two pairs read exactly `OUT` rows.
        // - writes: as the four-input kernel, the `OUT` halfwords of `out`.
        // - stack: each pair pushes four words and pops them before anything else uses
        //   the stack (no `nostack`); sp is back where it was at the end.
        // - registers and flags: as the four-input kernel.
        unsafe {
            core::arch::asm!(
                "2:",
                hidden_pair!("0", "4"),
                hidden_pair!("2", "6"),
                "add r4, r4, #8",
                "subs lr, lr, #1",
                "bne 2b",
                n8 = const IN / 8,
                t4 = const (IN % 8) / 4,
                inb = const IN,
                xb = const 2 * IN,
                inout("r2") bias.as_ptr() => _,
                inout("r3") requant.as_ptr() => _,
                inout("r4") out.0.as_mut_ptr() => _,
                inout("r11") w.as_ptr() => _,
                inout("r12") x.0.as_ptr() => _,
                inout("lr") quads => _,
                out("r0") _,
                out("r1") _,
                out("r5") _,
                out("r8") _,
                out("r9") _,
                out("r10") _,
            );
        }
    }

    #[inline(always)]
    fn row<const IN: usize>(w: &[i8; IN], x: &Pairs<IN>, init: i32) -> i32 {
        if IN < 4 || !IN.is_multiple_of(4) || !aligned(w.as_ptr()) {
            return Emulated::row(w, x, init);
        }
        let acc: i32;
        // SAFETY: `w` is 4-byte aligned (checked) and `IN % 4 == 0`; the block reads the
        // `IN` weight bytes (`LDM`/`LDR` with writeback, eight then four at a time) and
        // the `2 · IN` bytes of `x` (4-aligned by type) once each, writes no memory and
        // no stack; every named register is declared.
        unsafe {
            core::arch::asm!(
                ".rept {n8}",
                "ldm r12!, {{r2, r3, r4, r5}}",
                "ldm r11!, {{r8, r9}}",
                "sxtb16 r10, r8",
                "smlad r0, r10, r2, r0",
                "sxtb16 r8, r8, ror #8",
                "smlad r0, r8, r3, r0",
                "sxtb16 r10, r9",
                "smlad r0, r10, r4, r0",
                "sxtb16 r9, r9, ror #8",
                "smlad r0, r9, r5, r0",
                ".endr",
                ".if {t4}",
                "ldm r12!, {{r2, r3}}",
                "ldr r8, [r11], #4",
                "sxtb16 r10, r8",
                "smlad r0, r10, r2, r0",
                "sxtb16 r8, r8, ror #8",
                "smlad r0, r8, r3, r0",
                ".endif",
                n8 = const IN / 8,
                t4 = const (IN % 8) / 4,
                inout("r0") init => acc,
                inout("r11") w.as_ptr() => _,
                inout("r12") x.0.as_ptr() => _,
                out("r2") _,
                out("r3") _,
                out("r4") _,
                out("r5") _,
                out("r8") _,
                out("r9") _,
                out("r10") _,
                options(readonly, nostack)
            );
        }
        acc
    }
}

/// `SXTB16 r, x`: bytes 0 and 2 of `x`, sign-extended to halfwords.
#[inline(always)]
fn sxtb16(x: u32) -> u32 {
    let r: u32;
    // SAFETY: a register-to-register instruction of ARMv7E-M (this module is compiled
    // only for `thumbv7em` targets, whose cores all have it): it reads `x`, writes `r`, touches no memory,
    // no stack and no flags.
    unsafe {
        core::arch::asm!(
            "sxtb16 {r}, {x}",
            r = lateout(reg) r,
            x = in(reg) x,
            options(pure, nomem, nostack, preserves_flags)
        );
    }
    r
}

/// `SXTB16 r, x, ROR #8`: bytes 1 and 3 of `x`, sign-extended to halfwords.
#[inline(always)]
fn sxtb16_ror8(x: u32) -> u32 {
    let r: u32;
    // SAFETY: as in `sxtb16`.
    unsafe {
        core::arch::asm!(
            "sxtb16 {r}, {x}, ror #8",
            r = lateout(reg) r,
            x = in(reg) x,
            options(pure, nomem, nostack, preserves_flags)
        );
    }
    r
}

/// `SMLAD r, a, b, acc`: `acc + a.lo · b.lo + a.hi · b.hi` (signed halfwords, wrapping).
#[inline(always)]
fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    let r: i32;
    // SAFETY: a register-to-register DSP instruction: reads `a`, `b`, `acc`, writes `r`,
    // touches no memory and no stack. It may set the sticky Q flag on overflow, so
    // `preserves_flags` is not given (no compiled code reads Q).
    unsafe {
        core::arch::asm!(
            "smlad {r}, {a}, {b}, {acc}",
            r = lateout(reg) r,
            a = in(reg) a,
            b = in(reg) b,
            acc = in(reg) acc,
            options(pure, nomem, nostack)
        );
    }
    r
}

/// `out[j] = f(bias[j] + Σ w[j][i] · x[i], &params[j])` for every row (module doc).
#[inline(always)]
pub(super) fn map_rows<const IN: usize, const OUT: usize, P, T>(
    w: &[[i8; IN]; OUT],
    bias: &[i32; OUT],
    x: &[i8; IN],
    params: &[P; OUT],
    out: &mut [T; OUT],
    f: impl Fn(i32, &P) -> T,
) {
    let (x_groups, x_tail) = x.as_chunks::<4>();
    // The widened inputs: group g is (x0, x2), (x1, x3) of x[4g..4g + 4], as the word pair
    // 2g, 2g + 1. `[u32; IN]` has room for the IN / 4 groups (an array length cannot be
    // computed from IN on stable); only the first IN / 2 words are written and read.
    let mut words = [0u32; IN];
    let (wide, _) = words.as_chunks_mut::<2>();
    for (d, g) in wide.iter_mut().zip(x_groups) {
        let word = u32::from_le_bytes(g.map(|b| b.to_le_bytes()[0]));
        *d = [sxtb16(word), sxtb16_ror8(word)];
    }
    let wide = &*wide;
    let (w_quads, w_rest) = w.as_chunks::<4>();
    let (out_quads, out_rest) = out.as_chunks_mut::<4>();
    let (bias_quads, bias_rest) = bias.as_chunks::<4>();
    let (param_quads, param_rest) = params.as_chunks::<4>();
    for (((o, rows), b), p) in out_quads
        .iter_mut()
        .zip(w_quads)
        .zip(bias_quads)
        .zip(param_quads)
    {
        let mut sums = *b;
        let [r0, r1, r2, r3] = rows;
        let (g0, t0) = r0.as_chunks::<4>();
        let (g1, t1) = r1.as_chunks::<4>();
        let (g2, t2) = r2.as_chunks::<4>();
        let (g3, t3) = r3.as_chunks::<4>();
        if !quad_asm::<IN>(rows, wide, &mut sums) {
            for ((((xw, w0), w1), w2), w3) in wide.iter().zip(g0).zip(g1).zip(g2).zip(g3) {
                let [lo, hi] = *xw;
                for (s, wg) in sums.iter_mut().zip([w0, w1, w2, w3]) {
                    let word = u32::from_le_bytes(wg.map(|b| b.to_le_bytes()[0]));
                    *s = smlad(sxtb16(word), lo, *s);
                    *s = smlad(sxtb16_ror8(word), hi, *s);
                }
            }
        }
        for (((o, s), t), p) in o.iter_mut().zip(sums).zip([t0, t1, t2, t3]).zip(p) {
            *o = f(tail(t, x_tail, s), p);
        }
    }
    for (((o, row), b), p) in out_rest
        .iter_mut()
        .zip(w_rest)
        .zip(bias_rest)
        .zip(param_rest)
    {
        let (groups, t) = row.as_chunks::<4>();
        let mut s = *b;
        for (xw, wg) in wide.iter().zip(groups) {
            let word = u32::from_le_bytes(wg.map(|b| b.to_le_bytes()[0]));
            s = smlad(sxtb16(word), xw[0], s);
            s = smlad(sxtb16_ror8(word), xw[1], s);
        }
        *o = f(tail(t, x_tail, s), p);
    }
}

/// The whole groups of four rows in one assembly loop (module doc), added to `sums`;
/// `false` (nothing done) unless `IN` has at least one group and `3 · IN ≤ 4095` (the
/// reach of `LDR`'s immediate offset), in which case the caller's loop does it.
///
/// Per group of four inputs: one `LDRD` of the widened pair, then for each row one `LDR`
/// of its four weights (rows 1–3 at offsets `IN`, `2 · IN`, `3 · IN` from row 0, row 0
/// last with post-increment), two `SXTB16` and two `SMLAD`: 23 instructions per 16
/// multiply-accumulates with the loop's `SUBS`/`BNE`. The compiled loop needs a register
/// per row pointer and spills them on large layers (28 per 16 at 4-400-300-1).
#[inline(always)]
fn quad_asm<const IN: usize>(rows: &[[i8; IN]; 4], wide: &[[u32; 2]], sums: &mut [i32; 4]) -> bool {
    let groups = IN / 4;
    if groups == 0 || IN > 4095 / 3 || wide.len() < groups {
        return false;
    }
    let [mut a0, mut a1, mut a2, mut a3] = *sums;
    // SAFETY:
    // - memory: the loop runs `groups` times; iteration g reads the 8 bytes of `wide[g]`
    //   (`LDRD`, post-incremented by 8: `wide` has at least `groups` pairs, checked above,
    //   and `[u32; 2]` is 4-byte aligned as `LDRD` requires), and 4 bytes at offsets
    //   `4g`, `IN + 4g`, `2 · IN + 4g` and `3 · IN + 4g` from `rows` (four rows of `IN`
    //   bytes, contiguous in `[[i8; IN]; 4]`; `4g + 4 ≤ IN`, so every byte is inside its
    //   row). Those word loads may be unaligned, which ARMv7-M's `LDR` permits (the
    //   unaligned trap, CCR.UNALIGN_TRP, is off from reset and nothing here turns it on).
    //   The offsets `IN`, `2 · IN`, `3 · IN` are at most 4095 (checked), so each is an
    //   `LDR` immediate. It writes no memory (`readonly`) and does not touch the stack.
    // - registers: the pointers and count are `inout` and discarded, the four sums are
    //   `inout`, the scratch registers are outputs written before the inputs' last use
    //   (plain `out`, not `lateout`).
    // - flags: `SUBS` changes N, Z, C, V and `SMLAD` may set Q, so `preserves_flags` is not
    //   given.
    unsafe {
        core::arch::asm!(
            "2:",
            "ldrd {xa}, {xb}, [{x}], #8",
            "ldr {t}, [{w}, #{k1}]",
            "sxtb16 {u}, {t}",
            "smlad {a1}, {u}, {xa}, {a1}",
            "sxtb16 {u}, {t}, ror #8",
            "smlad {a1}, {u}, {xb}, {a1}",
            "ldr {t}, [{w}, #{k2}]",
            "sxtb16 {u}, {t}",
            "smlad {a2}, {u}, {xa}, {a2}",
            "sxtb16 {u}, {t}, ror #8",
            "smlad {a2}, {u}, {xb}, {a2}",
            "ldr {t}, [{w}, #{k3}]",
            "sxtb16 {u}, {t}",
            "smlad {a3}, {u}, {xa}, {a3}",
            "sxtb16 {u}, {t}, ror #8",
            "smlad {a3}, {u}, {xb}, {a3}",
            "ldr {t}, [{w}], #4",
            "sxtb16 {u}, {t}",
            "smlad {a0}, {u}, {xa}, {a0}",
            "sxtb16 {u}, {t}, ror #8",
            "smlad {a0}, {u}, {xb}, {a0}",
            "subs {n}, {n}, #1",
            "bne 2b",
            w = inout(reg) rows.as_ptr() => _,
            x = inout(reg) wide.as_ptr() => _,
            n = inout(reg) groups => _,
            a0 = inout(reg) a0,
            a1 = inout(reg) a1,
            a2 = inout(reg) a2,
            a3 = inout(reg) a3,
            xa = out(reg) _,
            xb = out(reg) _,
            t = out(reg) _,
            u = out(reg) _,
            k1 = const IN,
            k2 = const 2 * IN,
            k3 = const 3 * IN,
            options(readonly, nostack)
        );
    }
    *sums = [a0, a1, a2, a3];
    true
}

/// The portable sum over the last `IN % 4` elements.
#[inline(always)]
fn tail(w: &[i8], x: &[i8], init: i32) -> i32 {
    w.iter().zip(x).fold(init, |acc, (w, x)| {
        acc.wrapping_add(i32::from(*w).wrapping_mul(i32::from(*x)))
    })
}
