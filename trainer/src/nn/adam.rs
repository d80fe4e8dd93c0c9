//! Adam (Kingma & Ba 2015, Algorithm 1) with bias correction and optional L2 weight
//! decay, behind a small [`Optimizer`] trait whose `Config: Default` (candle's shape).
//!
//! Per scalar, at step `t` (counted from 1):
//! `g ← g + λ·θ` (weights only, see below), `m ← β1·m + (1−β1)·g`,
//! `v ← β2·v + (1−β2)·g²`, `θ ← θ − lr · (m / (1−β1ᵗ)) / (√(v / (1−β2ᵗ)) + ε)`.
//! The bias corrections `1−βᵗ` are computed in f64 and rounded once. Moments that fall
//! (and parameters) below the smallest normal f32 are flushed to 0 (see `flush_subnormal`: subnormal
//! arithmetic made a step 25× slower once some gradients were exactly 0).
//!
//! Weight decay is classic L2 added to the gradient (so it passes through Adam's scaling;
//! this is not AdamW), applied to [`ParamKind::Weight`] slices only: Lillicrap et al.
//! (2015, §7) "used L2 weight decay of 10⁻² for Q", and penalising biases only shifts
//! the fitted function's level, so biases are not decayed.
//!
//! State invariant: `m` and `v` have one entry per scalar of the flat parameter view
//! ([`ParamView`]); [`Optimizer::step`] asserts the lengths match.

use serde::{Deserialize, Serialize};

use super::params::{ParamKind, ParamView, ParamViewMut};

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
#[inline]
pub(crate) fn flush_subnormal(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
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
        self.step += 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
            weight_decay,
        } = self.config;
        let t = self.step as f64;
        let bc1 = (1.0 - f64::from(beta1).powf(t)) as f32;
        let bc2 = (1.0 - f64::from(beta2).powf(t)) as f32;
        let mut grads = grads.params();
        let mut offset = 0;
        for (kind, p) in params.params_mut() {
            let (_, g) = grads
                .next()
                .expect("gradient has fewer slices than parameters");
            assert_eq!(p.len(), g.len(), "gradient slice length");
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
            for (((p, g), m), v) in p.iter_mut().zip(g).zip(m).zip(v) {
                let g = *g + decay * *p;
                *m = flush_subnormal(beta1 * *m + (1.0 - beta1) * g);
                *v = flush_subnormal(beta2 * *v + (1.0 - beta2) * g * g);
                *p = flush_subnormal(*p - lr * (*m / bc1) / ((*v / bc2).sqrt() + eps));
            }
            offset = end;
        }
        assert!(
            grads.next().is_none(),
            "gradient has more slices than parameters"
        );
        assert_eq!(
            offset,
            self.m.len(),
            "optimiser state is larger than the parameters"
        );
    }

    fn learning_rate(&self) -> f32 {
        self.config.lr
    }

    fn set_learning_rate(&mut self, lr: f32) {
        self.config.lr = lr;
    }
}
