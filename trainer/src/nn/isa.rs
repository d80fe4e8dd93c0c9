//! The instruction set the numeric kernels run on: the widest this CPU has, or the one
//! `PERCH_ISA` forces (`portable`, `x86-64-v3`, `x86-64-v4`).
//!
//! Contract: the choice changes speed only, never a bit of any result. Every kernel
//! follows one operation order (see `nn::matmul` for the products, `nn::simd` for the
//! element-wise loops), so the paths are interchangeable at any time, also in the middle
//! of a run; `portable` (`f32::mul_add`, no vector code of its own) is the reference the
//! others are tested against.
//!
//! - `portable`: always available;
//! - `x86-64-v3`: AVX2 + FMA (and the rest of the x86-64-v3 level);
//! - `x86-64-v4`: AVX-512 (F, BW, CD, DQ, VL). Its products run the `x86-64-v3` kernels:
//!   no AVX-512 product kernel was written, because none could be tested on the
//!   project's machines (AVX2 only, and QEMU's user emulation has no AVX-512). The
//!   element-wise loops do use 512-bit registers there.
//!
//! Invariant: [`select_from_env`] refuses an unknown or unavailable name before any work
//! starts; [`current`] never fails (an unset or bad `PERCH_ISA` gives the widest path
//! to callers that did not check it).

use core::sync::atomic::{AtomicU8, Ordering};

use crate::error::Error;

/// A kernel path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// Scalar `f32::mul_add` chains: the reference, on every CPU.
    Portable,
    /// AVX2 + FMA, 256-bit.
    X86_64V3,
    /// AVX-512 CPUs (products on the `x86-64-v3` kernels; see the module doc).
    X86_64V4,
}

/// The environment variable that forces a path.
pub const ENV: &str = "PERCH_ISA";

impl Isa {
    /// Every path, narrowest first.
    pub const ALL: [Isa; 3] = [Isa::Portable, Isa::X86_64V3, Isa::X86_64V4];

    /// The name `PERCH_ISA` and `summary.json` use.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            Isa::X86_64V3 => "x86-64-v3",
            Isa::X86_64V4 => "x86-64-v4",
        }
    }

    /// The path called `name`, if any.
    pub fn from_name(name: &str) -> Option<Isa> {
        Isa::ALL.into_iter().find(|i| i.name() == name)
    }

    /// Whether this CPU can run the path.
    pub fn is_available(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::X86_64V3 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                    && std::arch::is_x86_feature_detected!("bmi1")
                    && std::arch::is_x86_feature_detected!("bmi2")
                    && std::arch::is_x86_feature_detected!("lzcnt")
                    && std::arch::is_x86_feature_detected!("movbe")
                    && std::arch::is_x86_feature_detected!("f16c")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::X86_64V4 => {
                Isa::X86_64V3.is_available()
                    && std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512cd")
                    && std::arch::is_x86_feature_detected!("avx512dq")
                    && std::arch::is_x86_feature_detected!("avx512vl")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The paths this CPU can run, narrowest first (`portable` always).
    pub fn available() -> Vec<Isa> {
        Isa::ALL.into_iter().filter(|i| i.is_available()).collect()
    }

    /// The widest path this CPU can run.
    pub fn widest() -> Isa {
        Isa::ALL
            .into_iter()
            .rev()
            .find(|i| i.is_available())
            .unwrap_or(Isa::Portable)
    }

    /// Whether the products run the AVX2 + FMA kernels on this path.
    pub(crate) fn has_fma_kernels(self) -> bool {
        matches!(self, Isa::X86_64V3 | Isa::X86_64V4)
    }

    fn code(self) -> u8 {
        match self {
            Isa::Portable => 1,
            Isa::X86_64V3 => 2,
            Isa::X86_64V4 => 3,
        }
    }
}

impl core::fmt::Display for Isa {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// 0 while no path is chosen, else [`Isa::code`].
static CURRENT: AtomicU8 = AtomicU8::new(0);

/// The path `value` (a `PERCH_ISA` value; `None` or empty: the widest) names, checked.
pub fn parse(value: Option<&str>) -> Result<Isa, Error> {
    let Some(name) = value.filter(|v| !v.is_empty()) else {
        return Ok(Isa::widest());
    };
    let known = || {
        Isa::ALL
            .iter()
            .map(|i| i.name())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let available = || {
        Isa::available()
            .iter()
            .map(|i| i.name())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let isa = Isa::from_name(name).ok_or_else(|| Error::Isa {
        requested: name.to_string(),
        why: format!("unknown instruction set; known: {}", known()),
    })?;
    if !isa.is_available() {
        return Err(Error::Isa {
            requested: name.to_string(),
            why: format!("this CPU lacks it; it has: {}", available()),
        });
    }
    Ok(isa)
}

/// Reads `PERCH_ISA`, checks it and makes its path the current one; returns it. Called
/// before a run does any work, so a bad value stops it with a clear error.
pub fn select_from_env() -> Result<Isa, Error> {
    let value = std::env::var_os(ENV);
    let text = match &value {
        Some(v) => Some(v.to_str().ok_or_else(|| Error::Isa {
            requested: v.to_string_lossy().into_owned(),
            why: "not valid UTF-8".into(),
        })?),
        None => None,
    };
    let isa = parse(text)?;
    set(isa);
    Ok(isa)
}

/// Makes `isa` the current path.
///
/// # Panics
/// If this CPU cannot run it (callers check with [`Isa::is_available`] first).
pub fn set(isa: Isa) {
    assert!(isa.is_available(), "{isa} is not available on this CPU");
    CURRENT.store(isa.code(), Ordering::Relaxed);
}

/// The current path: the one last [`set`] or [`select_from_env`], else `PERCH_ISA`'s if
/// it is valid, else the widest.
pub fn current() -> Isa {
    match CURRENT.load(Ordering::Relaxed) {
        1 => Isa::Portable,
        2 => Isa::X86_64V3,
        3 => Isa::X86_64V4,
        _ => {
            let value = std::env::var(ENV).ok();
            let isa = parse(value.as_deref()).unwrap_or_else(|_| Isa::widest());
            CURRENT.store(isa.code(), Ordering::Relaxed);
            isa
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_portable_is_always_there() {
        for isa in Isa::ALL {
            assert_eq!(Isa::from_name(isa.name()), Some(isa));
        }
        assert!(Isa::Portable.is_available());
        assert!(Isa::available().contains(&Isa::widest()));
        assert_eq!(parse(None), Ok(Isa::widest()));
        assert_eq!(parse(Some("")), Ok(Isa::widest()));
        assert_eq!(parse(Some("portable")), Ok(Isa::Portable));
    }

    #[test]
    fn unknown_and_unavailable_names_are_refused_naming_the_choices() {
        let e = parse(Some("avx2")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "PERCH_ISA=avx2: unknown instruction set; known: portable, x86-64-v3, x86-64-v4"
        );
        if let Some(missing) = Isa::ALL.into_iter().find(|i| !i.is_available()) {
            let e = parse(Some(missing.name())).unwrap_err().to_string();
            assert!(e.contains("this CPU lacks it; it has: portable"), "{e}");
        }
    }
}
