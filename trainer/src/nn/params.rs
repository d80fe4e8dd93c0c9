//! The flat parameter view: every network, layer and gradient lists its parameter slices
//! in one fixed order, so soft target updates, L2 decay, Adam, finite-difference checks
//! and NaN checks are written once, over slices, instead of once per network.
//!
//! Invariant: a network and its gradient type yield slices of the same lengths, kinds and
//! order (layer by layer, weight then bias); the functions here assert the lengths.

use super::simd::dispatch;

/// What a parameter slice is; L2 weight decay applies to [`ParamKind::Weight`] only.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// A weight matrix, row-major `[out][in]`.
    Weight,
    /// A bias vector, one per output unit.
    Bias,
    /// A batch-normalisation scale `γ` or shift `β` (trained, no decay).
    Norm,
    /// A batch-normalisation running mean or variance: its gradient is always zero, so
    /// Adam leaves it as it is, and soft updates carry it into the target network.
    Statistic,
}

/// Read access to the parameter (or gradient) slices, in the fixed order.
pub trait ParamView {
    /// The slices with their kinds, layer by layer, weight before bias.
    fn params(&self) -> impl Iterator<Item = (ParamKind, &[f32])>;

    /// Total number of scalars.
    fn num_params(&self) -> usize {
        self.params().map(|(_, p)| p.len()).sum()
    }

    /// `true` when no parameter is NaN or infinite.
    fn is_finite(&self) -> bool {
        self.params().all(|(_, p)| all_finite(p))
    }
}

/// `true` when every element of `x` is finite. Counts the non-finite ones of each block
/// of [`FINITE_BLOCK`] without branching, which the compiler vectorises (an early-exit
/// `all` runs one scalar at a time: 145 µs for the four 400-300 networks, vs ~45 µs
/// this way); a block with a non-finite element still stops the scan.
pub(crate) fn all_finite(x: &[f32]) -> bool {
    dispatch(|| {
        x.chunks(FINITE_BLOCK)
            .all(|block| block.iter().map(|v| u32::from(!v.is_finite())).sum::<u32>() == 0)
    })
}

/// Elements per branch-free block of [`all_finite`].
const FINITE_BLOCK: usize = 256;

/// Write access to the same slices, in the same order as [`ParamView::params`].
pub trait ParamViewMut: ParamView {
    /// The slices with their kinds, mutably.
    fn params_mut(&mut self) -> impl Iterator<Item = (ParamKind, &mut [f32])>;
}

/// Soft target update `θ' ← τ·θ + (1 − τ)·θ'` for every parameter, computed as
/// `θ' + τ·(θ − θ')` (one rounding fewer; `τ = 1` gives `θ` exactly, `τ = 0` keeps
/// `θ'` exactly). A result below the smallest normal f32 is flushed to 0, as in
/// [`crate::nn::Adam`], so a parameter decaying towards 0 cannot slow every later update
/// with subnormal arithmetic.
///
/// # Panics
/// If the two networks' slices differ in number or length, or `tau` is outside `[0, 1]`.
pub fn soft_update(target: &mut impl ParamViewMut, source: &impl ParamView, tau: f32) {
    assert!((0.0..=1.0).contains(&tau), "tau {tau} outside [0, 1]");
    let mut src = source.params();
    for (_, t) in target.params_mut() {
        let (_, s) = src.next().expect("source has fewer parameter slices");
        assert_eq!(t.len(), s.len(), "parameter slice lengths differ");
        dispatch(|| {
            for (t, s) in t.iter_mut().zip(s) {
                *t = soft_step(*t, *s, tau);
            }
        });
    }
    assert!(src.next().is_none(), "source has more parameter slices");
}

/// One scalar of the soft update: `t + τ·(s − t)` flushed as [`soft_update`] says, or
/// `s` itself when `τ = 1` (which that formula would round). Shared with Adam's fused
/// pass, so both compute the same bits.
#[inline(always)]
pub(crate) fn soft_step(t: f32, s: f32, tau: f32) -> f32 {
    if tau == 1.0 {
        s
    } else {
        super::adam::flush_subnormal(t + tau * (s - t))
    }
}

/// Copies every parameter of `source` into `target` (a hard update, `τ = 1`).
pub fn copy_params(target: &mut impl ParamViewMut, source: &impl ParamView) {
    soft_update(target, source, 1.0);
}

/// The largest `|x|` over all parameters (0 for none); a cheap health metric.
pub fn max_abs(params: &impl ParamView) -> f32 {
    params
        .params()
        .flat_map(|(_, p)| p.iter())
        .fold(0.0f32, |m, x| m.max(x.abs()))
}

/// Implements [`ParamView`] and [`ParamViewMut`] for types whose parameters are their
/// `layers` field, in order, then their `norms` field's (batch normalisation, empty
/// without it): the networks and their gradients share this one definition.
macro_rules! layered_param_view {
    ($($t:ty),+) => {$(
        impl $crate::nn::ParamView for $t {
            fn params(&self) -> impl Iterator<Item = ($crate::nn::ParamKind, &[f32])> {
                self.layers
                    .iter()
                    .flat_map(|l| l.params())
                    .chain(self.norms.iter().flat_map(|n| n.params()))
            }
        }

        impl $crate::nn::ParamViewMut for $t {
            fn params_mut(&mut self) -> impl Iterator<Item = ($crate::nn::ParamKind, &mut [f32])> {
                self.layers
                    .iter_mut()
                    .flat_map(|l| l.params_mut())
                    .chain(self.norms.iter_mut().flat_map(|n| n.params_mut()))
            }
        }
    )+};
}
pub(crate) use layered_param_view;
