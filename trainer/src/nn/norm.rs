//! Batch normalisation (Ioffe and Szegedy 2015) as Lillicrap et al. (2015, §7) use it in
//! DDPG's low-dimensional networks, `--batch-norm`: on the state input and on the hidden
//! layers before their ReLU (the actor's two, the critic's first, which comes before the
//! action joins).
//!
//! Contract:
//! - Data is column-major, `batch × dim` with each feature's batch contiguous (the
//!   engine's layout for hidden activations).
//! - Training mode ([`BatchNorm::forward_train`]) normalises by the batch's own mean and
//!   biased variance, `x̂ = (x − m_B) · s_B` with `s_B = 1/√(v_B + ε)`, then `y = γ·x̂ + β`;
//!   [`BatchNorm::backward`] is its exact gradient. Inference mode
//!   ([`BatchNorm::forward_infer`]) uses the running statistics instead, as the deployed
//!   actor does once folded into its dense layers ([`BatchNorm::affine`]).
//! - The running statistics move by [`MOMENTUM`] towards each training batch's
//!   ([`BatchNorm::commit`]), and start at mean 0, variance 1; `γ` starts at 1, `β` at 0,
//!   so a new network draws nothing from the RNG for them.
//! - Bits: the sums are sequential `f64` loops in batch order, every per-element
//!   operation is one exactly rounded `f32` operation, so the results are the same on
//!   every path and thread count (docs/kernels.md).
//! - The flat parameter view lists `γ`, `β` (trained) and then the running mean and
//!   variance, whose gradient is always zero: Adam leaves them exactly as they are and
//!   the fused soft update carries them into the target network with `τ`.

use serde::{Deserialize, Serialize};

use super::dense::{Dense, DenseGrad};
use super::matmul::{MatMut, MatRef};
use super::params::ParamKind;

/// `ε` added to the variance (Keras' default, as in the TensorFlow DDPG implementations
/// of Lillicrap et al.'s time).
pub const EPSILON: f64 = 1e-3;

/// Weight of a new batch's statistics in the running ones (a decay of 0.99).
pub const MOMENTUM: f32 = 0.01;

/// One batch-normalisation layer over `dim` features.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "BatchNormRepr")]
pub struct BatchNorm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
    mean: Vec<f32>,
    var: Vec<f32>,
}

#[derive(Deserialize)]
struct BatchNormRepr {
    gamma: Vec<f32>,
    beta: Vec<f32>,
    mean: Vec<f32>,
    var: Vec<f32>,
}

impl TryFrom<BatchNormRepr> for BatchNorm {
    type Error = String;

    fn try_from(r: BatchNormRepr) -> Result<Self, String> {
        let n = r.gamma.len();
        if n == 0 || r.beta.len() != n || r.mean.len() != n || r.var.len() != n {
            return Err("batch-norm layer: statistics of different lengths".into());
        }
        if r.var.iter().any(|v| v.is_nan() || *v < 0.0) {
            return Err("batch-norm layer: a negative or NaN running variance".into());
        }
        Ok(Self {
            gamma: r.gamma,
            beta: r.beta,
            mean: r.mean,
            var: r.var,
        })
    }
}

/// What a training-mode forward leaves for the backward pass and for
/// [`BatchNorm::commit`]: `x̂` (column-major) and each feature's batch statistics.
#[derive(Debug, Clone, Default)]
pub struct BatchStats {
    x_hat: Vec<f32>,
    mean: Vec<f32>,
    var: Vec<f32>,
    inv_std: Vec<f32>,
}

/// The gradient of a [`BatchNorm`]'s parameters, in the order of its parameter view (the
/// statistics' entries stay zero).
#[derive(Debug, Clone, PartialEq)]
pub struct NormGrad {
    gamma: Vec<f32>,
    beta: Vec<f32>,
    zeros_mean: Vec<f32>,
    zeros_var: Vec<f32>,
}

impl BatchNorm {
    /// Identity at the start: `γ = 1`, `β = 0`, running mean 0 and variance 1.
    ///
    /// # Panics
    /// If `dim` is zero.
    pub fn new(dim: usize) -> Self {
        assert!(dim > 0, "batch-norm over zero features");
        Self {
            gamma: vec![1.0; dim],
            beta: vec![0.0; dim],
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
        }
    }

    /// Number of features.
    pub fn dim(&self) -> usize {
        self.gamma.len()
    }

    /// A zero gradient of this layer's shape.
    pub fn zero_grad(&self) -> NormGrad {
        let z = vec![0.0; self.dim()];
        NormGrad {
            gamma: z.clone(),
            beta: z.clone(),
            zeros_mean: z.clone(),
            zeros_var: z,
        }
    }

    /// Inference mode's map as `y = x·scale + shift` per feature, from the running
    /// statistics: what folding into a dense layer uses.
    pub fn affine(&self) -> (Vec<f32>, Vec<f32>) {
        let scale: Vec<f32> = (self.gamma.iter().zip(&self.var))
            .map(|(g, v)| g * inv_std(f64::from(*v)))
            .collect();
        let shift = (self.beta.iter().zip(&self.mean).zip(&scale))
            .map(|((b, m), s)| b - m * s)
            .collect();
        (scale, shift)
    }

    /// Inference mode in place on column-major `x` (`batch × dim`).
    pub fn forward_infer(&self, x: &mut [f32], batch: usize) {
        assert_eq!(x.len(), batch * self.dim(), "batch-norm input length");
        if batch == 0 {
            return;
        }
        let (scale, shift) = self.affine();
        for ((col, s), t) in x.chunks_exact_mut(batch).zip(&scale).zip(&shift) {
            for v in col {
                *v = *v * s + t;
            }
        }
    }

    /// Training mode in place on column-major `x` (`batch × dim`), keeping `x̂` and the
    /// batch statistics in `stats`.
    pub fn forward_train(&self, x: &mut [f32], batch: usize, stats: &mut BatchStats) {
        let dim = self.dim();
        assert_eq!(x.len(), batch * dim, "batch-norm input length");
        assert!(batch > 0, "batch-norm training needs a batch");
        stats.x_hat.resize(batch * dim, 0.0);
        stats.mean.resize(dim, 0.0);
        stats.var.resize(dim, 0.0);
        stats.inv_std.resize(dim, 0.0);
        let n = batch as f64;
        for (j, (col, x_hat)) in x
            .chunks_exact_mut(batch)
            .zip(stats.x_hat.chunks_exact_mut(batch))
            .enumerate()
        {
            let mean = col.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
            let var = col
                .iter()
                .map(|&v| (f64::from(v) - mean).powi(2))
                .sum::<f64>()
                / n;
            let (m, s) = (mean as f32, inv_std(var));
            stats.mean[j] = m;
            stats.var[j] = var as f32;
            stats.inv_std[j] = s;
            let (g, b) = (self.gamma[j], self.beta[j]);
            for (v, h) in col.iter_mut().zip(x_hat.iter_mut()) {
                *h = (*v - m) * s;
                *v = g * *h + b;
            }
        }
    }

    /// Given `dy` (column-major, the forward's batch) for the training-mode forward that
    /// left `stats`, overwrites `grad` with `dL/dγ`, `dL/dβ` and, if `dx` is given, writes
    /// `dL/dx` there.
    pub fn backward(
        &self,
        stats: &BatchStats,
        dy: &[f32],
        grad: &mut NormGrad,
        mut dx: Option<&mut [f32]>,
    ) {
        let dim = self.dim();
        let batch = dy.len() / dim;
        assert_eq!(dy.len(), batch * dim, "batch-norm gradient length");
        assert_eq!(
            stats.x_hat.len(),
            dy.len(),
            "backward needs the forward's batch"
        );
        let n = batch as f64;
        for (j, (dy, x_hat)) in dy
            .chunks_exact(batch)
            .zip(stats.x_hat.chunks_exact(batch))
            .enumerate()
        {
            let d_beta = dy.iter().map(|&v| f64::from(v)).sum::<f64>();
            let d_gamma = (dy.iter().zip(x_hat))
                .map(|(&d, &h)| f64::from(d) * f64::from(h))
                .sum::<f64>();
            grad.gamma[j] = d_gamma as f32;
            grad.beta[j] = d_beta as f32;
            if let Some(dx) = dx.as_deref_mut() {
                // dx_i = γ s / K · (K dy_i − Σ dy − x̂_i Σ dy·x̂)
                let c = (f64::from(self.gamma[j]) * f64::from(stats.inv_std[j]) / n) as f32;
                let (k, db, dg) = (n as f32, d_beta as f32, d_gamma as f32);
                let col = &mut dx[j * batch..(j + 1) * batch];
                for ((out, &d), &h) in col.iter_mut().zip(dy).zip(x_hat) {
                    *out = c * ((k * d - db) - h * dg);
                }
            }
        }
    }

    /// [`BatchNorm::backward`] turning `dy` into `dL/dx` in place (through `scratch`).
    pub(crate) fn backward_in_place(
        &self,
        stats: &BatchStats,
        dy: &mut Vec<f32>,
        scratch: &mut Vec<f32>,
        grad: &mut NormGrad,
    ) {
        scratch.resize(dy.len(), 0.0);
        self.backward(stats, dy, grad, Some(scratch));
        std::mem::swap(dy, scratch);
    }

    /// Moves the running statistics by [`MOMENTUM`] towards the batch's in `stats`.
    pub fn commit(&mut self, stats: &BatchStats) {
        assert_eq!(stats.mean.len(), self.dim(), "statistics of another layer");
        for (r, b) in self.mean.iter_mut().zip(&stats.mean) {
            *r += MOMENTUM * (b - *r);
        }
        for (r, b) in self.var.iter_mut().zip(&stats.var) {
            *r += MOMENTUM * (b - *r);
        }
    }

    /// The parameter slices in the flat view's order (module doc).
    pub(crate) fn params(&self) -> impl Iterator<Item = (ParamKind, &[f32])> {
        [
            (ParamKind::Norm, &self.gamma[..]),
            (ParamKind::Norm, &self.beta[..]),
            (ParamKind::Statistic, &self.mean[..]),
            (ParamKind::Statistic, &self.var[..]),
        ]
        .into_iter()
    }

    /// The same slices, mutably.
    pub(crate) fn params_mut(&mut self) -> impl Iterator<Item = (ParamKind, &mut [f32])> {
        [
            (ParamKind::Norm, &mut self.gamma[..]),
            (ParamKind::Norm, &mut self.beta[..]),
            (ParamKind::Statistic, &mut self.mean[..]),
            (ParamKind::Statistic, &mut self.var[..]),
        ]
        .into_iter()
    }
}

impl NormGrad {
    /// The gradient slices in the layer's parameter order.
    pub(crate) fn params(&self) -> impl Iterator<Item = (ParamKind, &[f32])> {
        [
            (ParamKind::Norm, &self.gamma[..]),
            (ParamKind::Norm, &self.beta[..]),
            (ParamKind::Statistic, &self.zeros_mean[..]),
            (ParamKind::Statistic, &self.zeros_var[..]),
        ]
        .into_iter()
    }

    /// The same slices, mutably.
    pub(crate) fn params_mut(&mut self) -> impl Iterator<Item = (ParamKind, &mut [f32])> {
        [
            (ParamKind::Norm, &mut self.gamma[..]),
            (ParamKind::Norm, &mut self.beta[..]),
            (ParamKind::Statistic, &mut self.zeros_mean[..]),
            (ParamKind::Statistic, &mut self.zeros_var[..]),
        ]
        .into_iter()
    }
}

/// `1/√(v + ε)` in `f64`, rounded once to `f32`.
fn inv_std(v: f64) -> f32 {
    (1.0 / (v + EPSILON).sqrt()) as f32
}

/// The first dense layer's backward when the state input is normalised (the actor's and
/// the critic's alike): `layer`'s gradient from the normalised input `x0` (column-major,
/// `batch × in`) and `d_z` (`batch × out`), then `dL/dx0` into `d_x0` and from it the
/// input normalisation's gradient.
pub(crate) fn input_layer_backward(
    layer: &Dense,
    (input_norm, stats): (&BatchNorm, &BatchStats),
    x0: &[f32],
    d_z: &[f32],
    d_x0: &mut [f32],
    (grad, norm_grad): (&mut DenseGrad, &mut NormGrad),
) {
    let (n_in, n_out) = (layer.in_dim(), layer.out_dim());
    let batch = d_z.len() / n_out;
    let d_z = MatRef::col_major(d_z, batch, n_out);
    layer.backward_params_view(MatRef::col_major(x0, batch, n_in), d_z, grad);
    layer.backward_input_view(d_z, 0, n_in, MatMut::col_major(d_x0, batch, n_in));
    input_norm.backward(stats, d_x0, norm_grad, None);
}

/// Normalisation `i` of a network's `norms` (if it has one) on column-major `x`: by the
/// batch into `stats[i]` when `train`, else by the running statistics. The actor's and
/// the critic's forwards share it.
pub(crate) fn apply(
    norms: &[BatchNorm],
    i: usize,
    x: &mut [f32],
    batch: usize,
    train: bool,
    stats: &mut [BatchStats],
) {
    if let Some(n) = norms.get(i) {
        if train {
            n.forward_train(x, batch, &mut stats[i]);
        } else {
            n.forward_infer(x, batch);
        }
    }
}

/// Moves every normalisation of `norms` towards the batch statistics a training-mode
/// forward left (`trained`); nothing without normalisation.
///
/// # Panics
/// If there are normalisations and no training-mode forward left statistics.
pub(crate) fn commit_all(norms: &mut [BatchNorm], stats: &[BatchStats], trained: bool) {
    if norms.is_empty() {
        return;
    }
    assert!(trained, "no training-mode forward to take statistics from");
    for (n, s) in norms.iter_mut().zip(stats) {
        n.commit(s);
    }
}
