//! Adam (Kingma & Ba 2015, Algorithm 1) with bias correction and optional L2 weight
//! decay, behind a small [`Optimizer`] trait whose `Config: Default` (candle's shape).
//!
//! Per scalar, at step `t` (counted from 1):
//! `g ← g + λ·θ` (weights only, see below), `m ← β1·m + (1−β1)·g`,
//! `v ← β2·v + (1−β2)·g²`, `θ ← θ − s · m / (√(v · r) + ε)` with the step's two
//! constants `s = lr / (1−β1ᵗ)` and `r = 1 / (1−β2ᵗ)` computed in f64 and rounded once
//! (Kingma & Ba's `lr · m̂ / (√v̂ + ε)`, with the bias corrections folded into constants
//! as PyTorch folds them, so a step costs one division and one square root per scalar).
//! Once `1−β2ᵗ` has rounded to 1, `r = 1` and `v · r = v` exactly. Moments that fall
//! (and parameters) below the smallest normal f32 are flushed to 0 (see
//! `flush_subnormal`: subnormal arithmetic made a step 25× slower once some gradients
//! were exactly 0).
//!
//! Operation order: every scalar's update is the same sequence of IEEE 754 operations
//! (no fused multiply-add, no reduction), so the vector width the pass runs at changes
//! no bit; a test holds the dispatched pass to a one-scalar reference.
//!
//! Weight decay is classic L2 added to the gradient (so it passes through Adam's scaling;
//! this is not AdamW), applied to [`ParamKind::Weight`] slices only: Lillicrap et al.
//! (2015, §7) "used L2 weight decay of 10⁻² for Q", and penalising biases only shifts
//! the fitted function's level, so biases are not decayed.
//!
//! State invariant: `m` and `v` have one entry per scalar of the flat parameter view
//! ([`ParamView`]); [`Optimizer::step`] asserts the lengths match.

use serde::{Deserialize, Serialize};

use super::params::{ParamKind, ParamView, ParamViewMut, soft_step};

/// A first-order optimiser over a flat parameter view.
pub trait Optimizer {
    /// Hyperparameters.
    type Config: Default;

    /// An optimiser with zeroed state for parameters shaped like `params`.
    fn new(config: Self::Config, params: &impl ParamView) -> Self;

    /// One update of `params` from `grads` (same shapes and order).
    fn step(&mut self, params: &mut impl ParamViewMut, grads: &impl ParamView);

    /// The current learning rate.
    fn learning_rate(&self) -> f32;

    /// Changes the learning rate (for schedules).
    fn set_learning_rate(&mut self, lr: f32);
}

/// Adam's hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Learning rate `lr` (Lillicrap: 1e-4 actor, 1e-3 critic).
    pub lr: f32,
    /// First-moment decay `β1`.
    pub beta1: f32,
    /// Second-moment decay `β2`.
    pub beta2: f32,
    /// Denominator floor `ε`.
    pub eps: f32,
    /// L2 coefficient `λ` on weights (Lillicrap: 1e-2 for the critic, 0 for the actor).
    pub weight_decay: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

/// Adam's state: hyperparameters, step count and both moment estimates; serialisable
/// for checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    config: AdamConfig,
    /// Steps taken so far (`t` of the last step).
    step: u64,
    /// First moments, one per scalar of the flat view.
    m: Vec<f32>,
    /// Second moments, one per scalar of the flat view.
    v: Vec<f32>,
}

impl Adam {
    /// The hyperparameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Number of steps taken.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// The first-moment estimates (flat view order).
    pub fn first_moments(&self) -> &[f32] {
        &self.m
    }

    /// The second-moment estimates (flat view order).
    pub fn second_moments(&self) -> &[f32] {
        &self.v
    }
}

/// `x`, or 0 when `|x|` is below the smallest normal f32; applied to both moments and to
/// the updated parameter (pure weight decay on a dead unit drives its weights toward 0
/// geometrically). A parameter whose gradient is
/// exactly 0 (a dead ReLU unit's weights, with no decay) has its moments decay
/// geometrically into the subnormal range (`m` after ~800 steps at β1 = 0.9), where x86
/// arithmetic is ~25× slower: measured, a 400-300 critic's step went from ~0.2 ms to
/// ~5 ms. Flushing changes a moment by less than 1.2e-38 and keeps the result
/// deterministic.
#[inline(always)]
pub(crate) fn flush_subnormal(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
}

/// `(lr / (1 − β1ᵗ), 1 / (1 − β2ᵗ))` of step `t`, computed in f64 (`libm`'s `pow`, the
/// same bits on every CPU) and rounded once each.
fn step_constants(lr: f32, beta1: f32, beta2: f32, t: u64) -> (f32, f32) {
    let t = t as f64;
    let bc1 = 1.0 - libm::pow(f64::from(beta1), t);
    let bc2 = 1.0 - libm::pow(f64::from(beta2), t);
    ((f64::from(lr) / bc1) as f32, (1.0 / bc2) as f32)
}

/// The per-step constants of one Adam slice update.
#[derive(Clone, Copy)]
struct Coefficients {
    beta1: f32,
    beta2: f32,
    eps: f32,
    /// The slice's L2 coefficient (0 for biases).
    decay: f32,
    /// `lr / (1 − β1ᵗ)`, computed in f64 and rounded to f32.
    step: f32,
    /// `1 / (1 − β2ᵗ)`, computed in f64 and rounded to f32.
    rbc2: f32,
    /// The soft target update's `τ` (unused by a plain step).
    tau: f32,
}

/// One Adam step over a slice (the formulas of the module doc, one scalar at a time in
/// the same operation order). With `SOFT` the target slice `t` follows in the same pass,
/// `t ← t + τ·(p − t)` from the updated `p` ([`super::soft_update`]'s arithmetic; `p`
/// itself when `τ = 1`). Written as an indexed loop over equal-length slices,
/// branch-free, so it compiles to one vectorised pass. Returns whether every `p` (and
/// `t`) written is finite.
#[inline(always)]
fn adam_slice<const SOFT: bool>(
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    t: &mut [f32],
    c: &Coefficients,
) -> (bool, bool) {
    let n = p.len();
    let (g, m, v) = (&g[..n], &mut m[..n], &mut v[..n]);
    let t = if SOFT { &mut t[..n] } else { t };
    let Coefficients {
        beta1,
        beta2,
        eps,
        decay,
        step,
        rbc2,
        tau,
    } = *c;
    let (mut p_bad, mut t_bad) = (0u32, 0u32);
    for i in 0..n {
        let p_i = p[i];
        let g_i = g[i] + decay * p_i;
        let m_i = flush_subnormal(beta1 * m[i] + (1.0 - beta1) * g_i);
        let v_i = flush_subnormal(beta2 * v[i] + (1.0 - beta2) * g_i * g_i);
        m[i] = m_i;
        v[i] = v_i;
        let p_new = flush_subnormal(p_i - step * m_i / ((v_i * rbc2).sqrt() + eps));
        p[i] = p_new;
        p_bad |= u32::from(!p_new.is_finite());
        if SOFT {
            let t_new = soft_step(t[i], p_new, tau);
            t[i] = t_new;
            t_bad |= u32::from(!t_new.is_finite());
        }
    }
    (p_bad == 0, t_bad == 0)
}

/// One slice's Adam step as a [`pulp::WithSimd`] operation, so that the whole pass is
/// compiled inside the dispatched function for the CPU's widest instruction set (see
/// `nn::simd`; a closure here was left out of line and ran four lanes wide). `t` is the
/// target slice, `None` for a plain step.
struct AdamPass<'a> {
    p: &'a mut [f32],
    g: &'a [f32],
    m: &'a mut [f32],
    v: &'a mut [f32],
    t: Option<&'a mut [f32]>,
    c: Coefficients,
}

impl pulp::WithSimd for AdamPass<'_> {
    type Output = (bool, bool);

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> (bool, bool) {
        let Self { p, g, m, v, t, c } = self;
        match t {
            Some(t) => adam_slice::<true>(p, g, m, v, t, &c),
            None => adam_slice::<false>(p, g, m, v, &mut [], &c),
        }
    }
}

/// Scalars below which an Adam slice is not split across threads.
const PARALLEL_MIN_LEN: usize = 1 << 14;

/// Runs `op` over its slices cut into `parts` ranges on the pool's threads (the calling
/// thread takes the first); each scalar's update is computed alone, so the cut changes
/// no bit.
fn pass(op: AdamPass<'_>, parts: usize) -> (bool, bool) {
    let n = op.p.len();
    if parts <= 1 || n < 2 * 64 {
        return super::simd::dispatch(op);
    }
    let left = parts / 2;
    let mid = (n * left / parts).next_multiple_of(64).min(n);
    let AdamPass { p, g, m, v, t, c } = op;
    let (p0, p1) = p.split_at_mut(mid);
    let (g0, g1) = g.split_at(mid);
    let (m0, m1) = m.split_at_mut(mid);
    let (v0, v1) = v.split_at_mut(mid);
    let (t0, t1) = match t {
        Some(t) => {
            let (t0, t1) = t.split_at_mut(mid);
            (Some(t0), Some(t1))
        }
        None => (None, None),
    };
    let (a, b) = rayon::join(
        || {
            let op = AdamPass {
                p: p0,
                g: g0,
                m: m0,
                v: v0,
                t: t0,
                c,
            };
            pass(op, left)
        },
        || {
            let op = AdamPass {
                p: p1,
                g: g1,
                m: m1,
                v: v1,
                t: t1,
                c,
            };
            pass(op, parts - left)
        },
    );
    (a.0 && b.0, a.1 && b.1)
}

/// Whether every value a [`Adam::step_with_target`] wrote is finite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepFinite {
    /// Every updated parameter is finite.
    pub params: bool,
    /// Every updated target parameter is finite.
    pub target: bool,
}

impl Adam {
    /// [`Optimizer::step`] and then the soft target update of `target` from the updated
    /// parameters, bit for bit what `step` followed by [`super::soft_update`] computes,
    /// in one pass over memory; it also reports whether what it wrote is finite, so the
    /// caller needs no separate scan. (Measured in a profile of training: the separate
    /// soft update and finiteness scan were ~9 % of a step.)
    ///
    /// # Panics
    /// As [`Optimizer::step`], if `target`'s slices differ from the parameters', or if
    /// `tau` is outside `[0, 1]`.
    pub fn step_with_target<P: ParamViewMut>(
        &mut self,
        params: &mut P,
        grads: &impl ParamView,
        target: &mut P,
        tau: f32,
    ) -> StepFinite {
        assert!((0.0..=1.0).contains(&tau), "tau {tau} outside [0, 1]");
        self.run(params, grads, Some(target), tau)
    }

    /// [`Optimizer::step`], reporting whether every updated parameter is finite.
    pub fn step_finite<P: ParamViewMut>(&mut self, params: &mut P, grads: &impl ParamView) -> bool {
        self.run::<P>(params, grads, None, 0.0).params
    }

    /// The shared pass of [`Optimizer::step`] and [`Adam::step_with_target`].
    fn run<P: ParamViewMut>(
        &mut self,
        params: &mut P,
        grads: &impl ParamView,
        target: Option<&mut P>,
        tau: f32,
    ) -> StepFinite {
        self.step += 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
            weight_decay,
        } = self.config;
        let (step, rbc2) = step_constants(lr, beta1, beta2, self.step);
        let step_constants = Coefficients {
            beta1,
            beta2,
            eps,
            decay: 0.0,
            step,
            rbc2,
            tau,
        };
        let mut grads = grads.params();
        let mut targets = target.map(|t| t.params_mut());
        let mut finite = StepFinite {
            params: true,
            target: true,
        };
        let mut offset = 0;
        for (kind, p) in params.params_mut() {
            let (_, g) = grads
                .next()
                .expect("gradient has fewer slices than parameters");
            assert_eq!(p.len(), g.len(), "gradient slice length");
            let t = targets.as_mut().map(|ts| {
                let (_, t) = ts.next().expect("target has fewer slices than parameters");
                assert_eq!(t.len(), p.len(), "target slice length");
                t
            });
            let end = offset + p.len();
            assert!(
                end <= self.m.len(),
                "optimiser state is smaller than the parameters"
            );
            let decay = if kind == ParamKind::Weight {
                weight_decay
            } else {
                0.0
            };
            let (m, v) = (&mut self.m[offset..end], &mut self.v[offset..end]);
            let c = Coefficients {
                decay,
                ..step_constants
            };
            let parts = if p.len() >= PARALLEL_MIN_LEN {
                super::pool::parts()
            } else {
                1
            };
            let (p_ok, t_ok) = pass(AdamPass { p, g, m, v, t, c }, parts);
            finite.params &= p_ok;
            finite.target &= t_ok;
            offset = end;
        }
        assert!(
            grads.next().is_none(),
            "gradient has more slices than parameters"
        );
        if let Some(ts) = targets.as_mut() {
            assert!(
                ts.next().is_none(),
                "target has more slices than parameters"
            );
        }
        assert_eq!(
            offset,
            self.m.len(),
            "optimiser state is larger than the parameters"
        );
        finite
    }
}

impl Optimizer for Adam {
    type Config = AdamConfig;

    fn new(config: AdamConfig, params: &impl ParamView) -> Self {
        let n = params.num_params();
        Self {
            config,
            step: 0,
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }

    fn step(&mut self, params: &mut impl ParamViewMut, grads: &impl ParamView) {
        self.run(params, grads, None, 0.0);
    }

    fn learning_rate(&self) -> f32 {
        self.config.lr
    }

    fn set_learning_rate(&mut self, lr: f32) {
        self.config.lr = lr;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Dense;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    /// The step as the module doc writes it, one scalar at a time: the reference the
    /// vectorised [`Adam::step`] must match bit for bit.
    fn reference_step(opt: &mut Adam, params: &mut Dense, grads: &Dense) {
        opt.step += 1;
        let c = opt.config;
        let t = opt.step as f64;
        let step = (f64::from(c.lr) / (1.0 - libm::pow(f64::from(c.beta1), t))) as f32;
        let rbc2 = (1.0 / (1.0 - libm::pow(f64::from(c.beta2), t))) as f32;
        let mut offset = 0;
        for ((kind, p), (_, g)) in params.params_mut().zip(grads.params()) {
            let decay = if kind == ParamKind::Weight {
                c.weight_decay
            } else {
                0.0
            };
            let end = offset + p.len();
            let (m, v) = (&mut opt.m[offset..end], &mut opt.v[offset..end]);
            for (((p, g), m), v) in p.iter_mut().zip(g).zip(m).zip(v) {
                let g = *g + decay * *p;
                *m = flush_subnormal(c.beta1 * *m + (1.0 - c.beta1) * g);
                *v = flush_subnormal(c.beta2 * *v + (1.0 - c.beta2) * g * g);
                *p = flush_subnormal(*p - step * *m / ((*v * rbc2).sqrt() + c.eps));
            }
            offset = end;
        }
    }

    fn bits(x: &[f32]) -> Vec<u32> {
        x.iter().map(|x| x.to_bits()).collect()
    }

    /// Gradients of mixed scales, with exact zeros, subnormals and signed zeros, so the
    /// flushes, the decay and both moments see every kind of value.
    fn random_grad(rng: &mut impl Rng, like: &Dense) -> Dense {
        let mut g = Dense::zeros(like.in_dim(), like.out_dim());
        for (_, s) in g.params_mut() {
            for x in s.iter_mut() {
                *x = match rng.random_range(0..10) {
                    0 => 0.0,
                    1 => -0.0,
                    2 => rng.random_range(-1e-39..1e-39),
                    3 => rng.random_range(-1e-20..1e-20),
                    4 => rng.random_range(-1e3..1e3),
                    _ => rng.random_range(-1.0..1.0),
                };
            }
        }
        g
    }

    /// Bit-identical to the reference across the steps where each bias correction is
    /// still below 1, reaches 1, and is 1, with and without weight decay.
    #[test]
    fn step_matches_the_scalar_reference_bit_for_bit() {
        let mut rng = Pcg64Mcg::seed_from_u64(11);
        // The swapped betas reach `1 − β2ᵗ = 1` while `1 − β1ᵗ` is still below 1.
        for (weight_decay, beta1, beta2) in
            [(0.0, 0.9, 0.999), (1e-2, 0.9, 0.999), (1e-2, 0.999, 0.9)]
        {
            let config = AdamConfig {
                weight_decay,
                beta1,
                beta2,
                ..AdamConfig::default()
            };
            // 37 × 29 weights: not a multiple of any vector width.
            let mut p = Dense::uniform(37, 29, 0.5, 0.5, &mut rng);
            let mut opt = Adam::new(config, &p);
            let mut p_ref = p.clone();
            let mut opt_ref = opt.clone();
            for phase_start in [0u64, 17_300] {
                opt.step = phase_start;
                opt_ref.step = phase_start;
                for _ in 0..200 {
                    let g = random_grad(&mut rng, &p);
                    opt.step(&mut p, &g);
                    reference_step(&mut opt_ref, &mut p_ref, &g);
                    assert_eq!(bits(p.weight()), bits(p_ref.weight()), "t = {}", opt.step);
                    assert_eq!(bits(p.bias()), bits(p_ref.bias()), "t = {}", opt.step);
                    assert_eq!(bits(&opt.m), bits(&opt_ref.m), "t = {}", opt.step);
                    assert_eq!(bits(&opt.v), bits(&opt_ref.v), "t = {}", opt.step);
                }
            }
        }
    }

    /// A non-finite value is reported wherever it lies: at any lane of a vector or in the
    /// scalars after the last whole vector (40 weights), in the parameters (from a NaN gradient) or only in the target.
    #[test]
    fn a_non_finite_value_is_reported_at_every_position() {
        let mut rng = Pcg64Mcg::seed_from_u64(13);
        let p0 = Dense::uniform(20, 2, 0.5, 0.5, &mut rng);
        let g0 = random_grad(&mut rng, &p0);
        let config = AdamConfig::default();
        for tau in [0.01, 1.0] {
            for at in 0..40 {
                let (mut p, mut target, mut g) = (p0.clone(), p0.clone(), g0.clone());
                g.params_mut().next().unwrap().1[at] = f32::NAN;
                let mut opt = Adam::new(config, &p);
                let finite = opt.step_with_target(&mut p, &g, &mut target, tau);
                assert_eq!(
                    (finite.params, finite.target),
                    (false, false),
                    "NaN at {at}"
                );

                let (mut p, mut target) = (p0.clone(), p0.clone());
                target.params_mut().next().unwrap().1[at] = f32::INFINITY;
                let mut opt = Adam::new(config, &p);
                let finite = opt.step_with_target(&mut p, &g0, &mut target, tau);
                // At τ = 1 the target is overwritten by the (finite) parameters.
                assert_eq!(
                    (finite.params, finite.target),
                    (true, tau == 1.0),
                    "∞ at {at}"
                );
                assert!(opt.step_finite(&mut p, &g0), "plain step, ∞ target at {at}");
            }
        }
    }

    /// The fused pass is `step` followed by `soft_update`, bit for bit, for τ < 1 and
    /// τ = 1, and reports non-finite values in either network.
    #[test]
    fn step_with_target_is_step_then_soft_update() {
        let mut rng = Pcg64Mcg::seed_from_u64(12);
        for tau in [0.01, 0.3, 1.0] {
            let config = AdamConfig {
                weight_decay: 1e-2,
                ..AdamConfig::default()
            };
            let mut p = Dense::uniform(23, 19, 0.5, 0.5, &mut rng);
            let mut target = Dense::uniform(23, 19, 0.5, 0.5, &mut rng);
            let mut opt = Adam::new(config, &p);
            let (mut p_ref, mut target_ref, mut opt_ref) = (p.clone(), target.clone(), opt.clone());
            for _ in 0..50 {
                let g = random_grad(&mut rng, &p);
                let finite = opt.step_with_target(&mut p, &g, &mut target, tau);
                opt_ref.step(&mut p_ref, &g);
                crate::nn::soft_update(&mut target_ref, &p_ref, tau);
                assert_eq!(
                    finite,
                    StepFinite {
                        params: true,
                        target: true
                    }
                );
                assert_eq!(bits(p.weight()), bits(p_ref.weight()), "τ = {tau}");
                assert_eq!(bits(p.bias()), bits(p_ref.bias()), "τ = {tau}");
                assert_eq!(
                    bits(target.weight()),
                    bits(target_ref.weight()),
                    "τ = {tau}"
                );
                assert_eq!(bits(target.bias()), bits(target_ref.bias()), "τ = {tau}");
                assert_eq!(bits(&opt.m), bits(&opt_ref.m));
                assert_eq!(bits(&opt.v), bits(&opt_ref.v));
            }
            // A NaN gradient poisons one parameter and, through the soft update, its
            // target; an infinite target parameter stays infinite on its own.
            let mut g = random_grad(&mut rng, &p);
            g.params_mut().next().unwrap().1[7] = f32::NAN;
            let finite = opt.step_with_target(&mut p, &g, &mut target, tau);
            assert_eq!(
                finite,
                StepFinite {
                    params: false,
                    target: false
                }
            );
            let mut p = Dense::uniform(3, 2, 0.5, 0.5, &mut rng);
            let mut target = p.clone();
            target.bias_mut()[1] = f32::INFINITY;
            let mut opt = Adam::new(config, &p);
            let g = random_grad(&mut rng, &p);
            let finite = opt.step_with_target(&mut p, &g, &mut target, tau);
            assert!(finite.params);
            assert_eq!(finite.target, tau == 1.0, "τ = {tau}");
        }
    }
}
