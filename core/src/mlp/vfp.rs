//! The scalar-VFP kernel behind [`super::dot2`] (Cortex-M4F and other 32-bit Arm cores with
//! a hard-float FPU and no NEON): two rows' dot products with `x`, in the numerical
//! contract's order, in hand-written assembly.
//!
//! Why assembly. On a scalar FPU the contract costs one `vmla.f32` per multiply-accumulate
//! plus the loads that feed it. Compiled code loads every weight with its own `vldr`:
//! LLVM forms `vldmia` only when its register allocator happens to pick consecutive
//! registers, and `vldr` reaches only ±1020 bytes from its base, so far rows also cost an
//! address computation per load. `vldmia` loads a whole eight-lane chunk in one
//! instruction and advances its pointer, so a chunk of two rows costs 3 loads and 16
//! `vmla` instead of 24 loads and 16 `vmla`. `scripts/firmware-measure.sh` counts (exactly,
//! under QEMU) about 2.1 instructions per multiply-accumulate for the 4-64-64-1 actor with
//! this kernel and 4.3 with the compiled loop. Safe Rust cannot go below two per
//! multiply-accumulate (a `vldr` per weight plus its `vmla`), and the best safe schedule
//! tried (eight rows a block, lane by lane, each `x` element loaded once for eight rows)
//! was reported at 2.62, over the 2.5 target.
//!
//! How the FP registers are declared. Rust 1.95 accepts no `s` or `d` register *operands*
//! in `asm!` on a single-precision FPU: the `sreg` class demands the `vfp2` target feature,
//! which implies double precision and which `thumbv7em-none-eabihf` does not enable (try
//! `in(sreg) x` there: "register class `sreg` requires the `vfp2` target feature"). Clobbers
//! are exempt from that check, so the block names `s0`–`s31` as discarded outputs
//! (`out("s0") _`, …): the compiler keeps nothing live in them across the block and saves
//! the callee-saved `d8`–`d15` in the enclosing function's prologue if that function
//! returns at all (in the firmware, inference inlines into the never-returning `main`,
//! which saves nothing), instead of the block pushing and popping all 32 registers on
//! every call. The two results leave through core registers (`vmov r, s`).
//!
//! Numerics, bit for bit those of the portable [`super::dot2`] (see the module doc of
//! [`super`]): lane `l` of each row is `w[0][l]·x[0][l]`, then `+= w[c][l]·x[c][l]` for
//! `c = 1, 2, …` with `vmla.f32`, which rounds the product and then the sum (the ARMv7-M
//! ARM, VMLA; `vfma` would fuse them); the first product is a plain `vmul.f32` because the
//! contract's start value `−0.0` is an exact identity (`−0.0 + p == p` for every `p`, NaN
//! and signed zeros included). The lanes are then summed left to right with `vadd.f32`:
//! `((l0 + l1) + l2) + … + l7`. Rounding is the FPSCR's (round to nearest, no flush to
//! zero after reset), the same as for compiled code.
//!
//! Invariant: the assembly runs only when `N` is a non-zero multiple of [`LANES`] (no tail
//! elements, at least one chunk); [`dot2_whole_chunks`] checks it, at compile time once
//! inlined, and returns `None` otherwise.

use super::LANES;

/// `(dot(w0, x), dot(w1, x))` computed with `vldmia`/`vmla.f32` (module doc), or `None`
/// unless `N` is a non-zero multiple of [`LANES`], in which case the caller computes it.
#[inline(always)]
pub(super) fn dot2_whole_chunks<const N: usize>(
    w0: &[f32; N],
    w1: &[f32; N],
    x: &[f32; N],
) -> Option<(f32, f32)> {
    const { assert!(LANES == 8, "the assembly spells out eight lanes") };
    if N == 0 || !N.is_multiple_of(LANES) {
        return None;
    }
    // N / LANES chunks of each row; LANES != 0 (asserted above).
    let chunks = N / LANES;
    let (sum0, sum1): (u32, u32);
    // SAFETY:
    // - memory: the block reads `chunks` chunks of 32 bytes from each of `x`, `w0` and `w1`
    //   (one `vldmia` of eight words per chunk and pointer), i.e. exactly the arrays' `N`
    //   elements (no tail, checked above), which are live, initialised and 4-byte aligned
    //   as `vldmia` requires (`f32`'s alignment); `chunks >= 1` was checked above, since
    //   the first chunk is loaded before the loop test. It writes no memory (`readonly`)
    //   and does not touch the stack (`nostack`).
    // - registers: the four pointer/count registers are `inout` and discarded; the two
    //   results are `lateout`, written after the last read of the inputs; every FP
    //   register it writes (`s0`–`s31`) is declared clobbered, so the compiler saves what
    //   the calling convention requires and keeps nothing live in them.
    // - flags: `subs` changes APSR and the FP operations may set FPSCR's cumulative
    //   exception bits, so `preserves_flags` is not given. The block changes no FPSCR
    //   control bits (rounding mode, flush-to-zero), so later compiled code is unaffected.
    unsafe {
        core::arch::asm!(
            // Chunk 0: products only (−0.0 + p == p).
            "vldmia {x}!, {{s16-s23}}",
            "vldmia {w0}!, {{s24-s31}}",
            "vmul.f32 s0, s24, s16",
            "vmul.f32 s1, s25, s17",
            "vmul.f32 s2, s26, s18",
            "vmul.f32 s3, s27, s19",
            "vmul.f32 s4, s28, s20",
            "vmul.f32 s5, s29, s21",
            "vmul.f32 s6, s30, s22",
            "vmul.f32 s7, s31, s23",
            "vldmia {w1}!, {{s24-s31}}",
            "vmul.f32 s8, s24, s16",
            "vmul.f32 s9, s25, s17",
            "vmul.f32 s10, s26, s18",
            "vmul.f32 s11, s27, s19",
            "vmul.f32 s12, s28, s20",
            "vmul.f32 s13, s29, s21",
            "vmul.f32 s14, s30, s22",
            "vmul.f32 s15, s31, s23",
            "subs {chunks}, {chunks}, #1",
            "beq 3f",
            // Chunks 1.. : lane l += w[c][l] * x[c][l], product rounded, then the sum.
            "2:",
            "vldmia {x}!, {{s16-s23}}",
            "vldmia {w0}!, {{s24-s31}}",
            "vmla.f32 s0, s24, s16",
            "vmla.f32 s1, s25, s17",
            "vmla.f32 s2, s26, s18",
            "vmla.f32 s3, s27, s19",
            "vmla.f32 s4, s28, s20",
            "vmla.f32 s5, s29, s21",
            "vmla.f32 s6, s30, s22",
            "vmla.f32 s7, s31, s23",
            "vldmia {w1}!, {{s24-s31}}",
            "vmla.f32 s8, s24, s16",
            "vmla.f32 s9, s25, s17",
            "vmla.f32 s10, s26, s18",
            "vmla.f32 s11, s27, s19",
            "vmla.f32 s12, s28, s20",
            "vmla.f32 s13, s29, s21",
            "vmla.f32 s14, s30, s22",
            "vmla.f32 s15, s31, s23",
            "subs {chunks}, {chunks}, #1",
            "bne 2b",
            // Lane sums, left to right.
            "3:",
            "vadd.f32 s0, s0, s1",
            "vadd.f32 s0, s0, s2",
            "vadd.f32 s0, s0, s3",
            "vadd.f32 s0, s0, s4",
            "vadd.f32 s0, s0, s5",
            "vadd.f32 s0, s0, s6",
            "vadd.f32 s0, s0, s7",
            "vadd.f32 s8, s8, s9",
            "vadd.f32 s8, s8, s10",
            "vadd.f32 s8, s8, s11",
            "vadd.f32 s8, s8, s12",
            "vadd.f32 s8, s8, s13",
            "vadd.f32 s8, s8, s14",
            "vadd.f32 s8, s8, s15",
            "vmov {sum0}, s0",
            "vmov {sum1}, s8",
            x = inout(reg) x.as_ptr() => _,
            w0 = inout(reg) w0.as_ptr() => _,
            w1 = inout(reg) w1.as_ptr() => _,
            chunks = inout(reg) chunks => _,
            sum0 = lateout(reg) sum0,
            sum1 = lateout(reg) sum1,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            out("s16") _, out("s17") _, out("s18") _, out("s19") _,
            out("s20") _, out("s21") _, out("s22") _, out("s23") _,
            out("s24") _, out("s25") _, out("s26") _, out("s27") _,
            out("s28") _, out("s29") _, out("s30") _, out("s31") _,
            options(readonly, nostack),
        );
    }
    Some((f32::from_bits(sum0), f32::from_bits(sum1)))
}
