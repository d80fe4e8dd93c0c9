//! Runs the trainer's element-wise loops (Adam with its fused soft update, ReLU forward
//! and backward, soft updates and finiteness scans outside the update) compiled for the
//! widest vector instruction set the CPU offers, chosen at run time through [`pulp`]'s
//! dispatch (the same mechanism `gemm` uses for its kernels). In the release binary the
//! dispatched AVX-512 copies of Adam's pass and of ReLU forward and backward use 512-bit
//! registers (read off `objdump -d`); a closure the compiler leaves out of line would
//! silently run at the baseline width, which only the profile would show.
//!
//! The release binary targets baseline x86-64, where such a loop runs four lanes at a
//! time (SSE2); the dispatched copy runs eight on an AVX2 machine and sixteen on an
//! AVX-512 one (pulp's `x86-v3` and `x86-v4` features must both be on: the second does
//! not imply the first; a test below checks that AVX2 is used, and `objdump -d` shows
//! the V3 copy of Adam's pass on 256-bit registers). Invariant: the bits do not depend
//! on the instruction set picked. The loops use only exactly rounded IEEE 754
//! operations (add, multiply, divide, square root, compare, select) and Rust never
//! fuses a multiply and an add on its own, so every lane width computes the same
//! values; `nn::adam`'s tests check the dispatched Adam step bit for bit against a
//! one-scalar reference compiled for the baseline.

/// Runs `f` inside a function compiled for the best instruction set this CPU supports.
/// `f` (and what it inlines) is compiled once per supported set; loops must be written
/// directly in `f` or in `#[inline(always)]` helpers for the wider copy to see them. The
/// compiler may still leave a large closure out of line (compiled for the baseline);
/// such a pass implements [`pulp::WithSimd`] with an `#[inline(always)]` body instead
/// (Adam's step does).
#[inline(always)]
pub(crate) fn widest<R>(f: impl FnOnce() -> R) -> R {
    pulp::Arch::new().dispatch(f)
}

/// The instruction-set level [`widest`] dispatches to on this CPU: `x86-64-v4`
/// (AVX-512), `x86-64-v3` (AVX2 + FMA) or `baseline` (gemm's kernels follow the same
/// detection).
pub(crate) fn level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        match pulp::Arch::new() {
            pulp::Arch::V4(_) => "x86-64-v4",
            pulp::Arch::V3(_) => "x86-64-v3",
            _ => "baseline",
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        "baseline"
    }
}

#[cfg(test)]
mod tests {
    /// pulp's `x86-v4` feature does not bring `x86-v3` along; with only v4 enabled an
    /// AVX2 CPU without AVX-512 dispatched to the baseline copy. Naming `Arch::V3` makes
    /// this test fail to build wherever `x86-v3` is off, whatever the CPU; where pulp can
    /// use V3 (`V3::try_new`: AVX2, FMA and the other v3 features), dispatch must not
    /// fall to scalar.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn an_avx2_cpu_gets_a_wide_copy() {
        let arch = pulp::Arch::new();
        let wide = matches!(arch, pulp::Arch::V3(_) | pulp::Arch::V4(_));
        if pulp::x86::V3::try_new().is_some() {
            assert!(
                wide,
                "the CPU has x86-64-v3, but pulp dispatches to {arch:?}"
            );
        }
    }
}
