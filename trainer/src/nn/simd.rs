//! Runs the trainer's element-wise loops (Adam with its fused soft update, ReLU forward
//! and backward, soft updates and finiteness scans outside the update) compiled for the
//! current kernel path ([`isa::current`]: the widest the CPU offers unless `PERCH_ISA`
//! says otherwise), through [`pulp`]'s dispatch: 256-bit registers on `x86-64-v3`,
//! 512-bit on `x86-64-v4`, the baseline build (SSE2) on `portable`. A closure the
//! compiler leaves out of line silently runs at the baseline width, which only the
//! profile (or `objdump -d`) shows.
//!
//! Invariant: the bits do not depend on the path. The loops use only exactly rounded
//! IEEE 754 operations (add, multiply, divide, square root, compare, select), element by
//! element with no reduction across lanes, and Rust never fuses a multiply and an add on
//! its own, so every lane width computes the same values; `nn::adam`'s tests check the
//! dispatched Adam step bit for bit against a one-scalar reference compiled for the
//! baseline.

use super::isa::{self, Isa};

/// The pulp dispatcher of the current path.
fn arch() -> pulp::Arch {
    #[cfg(target_arch = "x86_64")]
    {
        let v3 = || pulp::x86::V3::try_new().map_or(pulp::Arch::Scalar, pulp::Arch::V3);
        match isa::current() {
            Isa::Portable => pulp::Arch::Scalar,
            Isa::X86_64V3 => v3(),
            Isa::X86_64V4 => pulp::x86::V4::try_new().map_or_else(v3, pulp::Arch::V4),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        pulp::Arch::Scalar
    }
}

/// Runs `op` inside a function compiled for the current path's instruction set. A
/// closure is such an operation; its loops must be written directly in it or in
/// `#[inline(always)]` helpers for the wider copy to see them. The compiler may still
/// leave a large closure out of line (compiled for the baseline); such a pass implements
/// [`pulp::WithSimd`] with an `#[inline(always)]` body instead (Adam's step does).
#[inline(always)]
pub(crate) fn dispatch<Op: pulp::WithSimd>(op: Op) -> Op::Output {
    arch().dispatch(op)
}

/// The current path's name (`portable`, `x86-64-v3` or `x86-64-v4`), as `summary.json`
/// records it.
pub(crate) fn level() -> &'static str {
    isa::current().name()
}

#[cfg(test)]
mod tests {
    /// pulp's `x86-v4` feature does not bring `x86-v3` along; with only v4 enabled an
    /// AVX2 CPU without AVX-512 dispatched to the baseline copy. Naming `Arch::V3` makes
    /// this test fail to build wherever `x86-v3` is off, whatever the CPU; where pulp can
    /// use V3 (`V3::try_new`: AVX2, FMA and the other v3 features), the x86-64-v3 path
    /// must not fall to scalar.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn an_avx2_cpu_gets_a_wide_copy() {
        if pulp::x86::V3::try_new().is_some() {
            let arch = pulp::x86::V3::try_new().map_or(pulp::Arch::Scalar, pulp::Arch::V3);
            assert!(matches!(arch, pulp::Arch::V3(_)));
            assert!(matches!(
                pulp::Arch::new(),
                pulp::Arch::V3(_) | pulp::Arch::V4(_)
            ));
        }
    }
}
