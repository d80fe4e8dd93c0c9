//! The action-value function `Q(s, a)` of Lillicrap et al. (2015, §7): the action joins
//! at the second hidden layer. obs → H1 (ReLU); `[H1 ‖ a]` → H2 (ReLU); H2 → 1 (identity).
//!
//! Shape contract: observations `batch × obs_dim`, actions `batch × act_dim`, values
//! `batch` (one per row). [`Critic::layers`] are `layers[0]: obs_dim → h1`,
//! `layers[1]: (h1 + act_dim) → h2` whose input columns are the H1 activations first and
//! then the action, `layers[2]: h2 → 1`; all row-major `[out][in]`.
//!
//! Initialisation as the actor: hidden layers `U[±1/√fan_in]` (the second one's fan-in
//! counts the action inputs), the output layer `U[±3·10⁻³]`.
//!
//! The weighted TD loss is `L = (1/K) Σ_j w_j δ_j²` with `δ_j = Q(s_j, a_j) − y_j`
//! ([`Critic::td_loss_backward`]); the actor's update differentiates `Q` with respect to
//! its action input without touching the critic's gradient ([`Critic::backward_action`]).
//!
//! With batch normalisation ([`Critic::with_batch_norm`], module [`super::norm`]) the
//! state input and the first hidden layer (before its ReLU; the action joins after it)
//! are normalised: by the batch in [`Critic::forward_train`] and the TD loss, by the
//! running statistics in [`Critic::forward`] (the target network).

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::activation::{relu, relu_backward};
use super::actor::{FINAL_LAYER_INIT, HiddenSizes};
use super::dense::{Dense, DenseGrad};
use super::matmul::{MatMut, MatRef, transpose_into};
use super::norm::{self, BatchNorm, BatchStats, NormGrad, input_layer_backward};
use super::params::ParamView;

/// What a [`Critic`] is built from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CriticSpec {
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// Hidden layer widths.
    pub hidden: HiddenSizes,
}

/// A minibatch for the critic's regression (all row-major, `K` rows).
#[derive(Debug, Clone, Copy)]
pub struct TdBatch<'a> {
    /// States `s_j`, `K × obs_dim`.
    pub obs: &'a [f32],
    /// Actions `a_j` as stored in the replay, `K × act_dim`.
    pub action: &'a [f32],
    /// TD targets `y_j = r_j + γ (1 − terminated_j) Q'(s'_j, μ'(s'_j))`, `K`.
    pub target_q: &'a [f32],
    /// Importance-sampling weights `w_j` from prioritized replay, `K`; `None` means all 1.
    pub is_weights: Option<&'a [f32]>,
}

/// The critic network (shape contract in the module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "CriticRepr")]
pub struct Critic {
    layers: [Dense; 3],
    act_dim: usize,
    /// None, or the state input's and layer 1's batch normalisation.
    norms: Vec<BatchNorm>,
}

#[derive(Deserialize)]
struct CriticRepr {
    layers: [Dense; 3],
    act_dim: usize,
    norms: Vec<BatchNorm>,
}

impl TryFrom<CriticRepr> for Critic {
    type Error = String;

    fn try_from(r: CriticRepr) -> Result<Self, String> {
        let [l1, l2, l3] = &r.layers;
        if r.act_dim == 0
            || l1.out_dim().checked_add(r.act_dim) != Some(l2.in_dim())
            || l2.out_dim() != l3.in_dim()
            || l3.out_dim() != 1
        {
            return Err("critic layer shapes do not chain".into());
        }
        let dims: Vec<usize> = r.norms.iter().map(BatchNorm::dim).collect();
        if !dims.is_empty() && dims != [l1.in_dim(), l1.out_dim()] {
            return Err("critic batch-norm layers do not fit its layers".into());
        }
        Ok(Self {
            layers: r.layers,
            act_dim: r.act_dim,
            norms: r.norms,
        })
    }
}

impl Critic {
    /// A freshly initialised critic (see the module doc).
    ///
    /// # Panics
    /// If a dimension is zero.
    pub fn new(spec: &CriticSpec, rng: &mut impl Rng) -> Self {
        assert!(spec.act_dim > 0, "action dimension must be positive");
        let HiddenSizes { h1, h2 } = spec.hidden;
        let l1 = Dense::fan_in(spec.obs_dim, h1, rng);
        let l2 = Dense::fan_in(h1 + spec.act_dim, h2, rng);
        let l3 = Dense::uniform(h2, 1, FINAL_LAYER_INIT, FINAL_LAYER_INIT, rng);
        Self {
            layers: [l1, l2, l3],
            act_dim: spec.act_dim,
            norms: Vec::new(),
        }
    }

    /// This critic with batch normalisation on its state input and first hidden layer,
    /// each starting as the identity (see [`super::norm`]); draws nothing from any RNG.
    pub fn with_batch_norm(mut self) -> Self {
        let l1 = &self.layers[0];
        self.norms = vec![BatchNorm::new(l1.in_dim()), BatchNorm::new(l1.out_dim())];
        self
    }

    /// The batch-normalisation layers (state input, layer 1), or none.
    pub fn norms(&self) -> &[BatchNorm] {
        &self.norms
    }

    /// Moves the running statistics towards the batch of the last training-mode
    /// forward in `ws` (nothing without batch normalisation).
    ///
    /// # Panics
    /// If `ws` holds no training-mode forward of this critic.
    pub fn commit_batch_stats(&mut self, ws: &CriticWorkspace) {
        norm::commit_all(&mut self.norms, &ws.stats, ws.trained);
    }

    /// The three dense layers, input side first.
    pub fn layers(&self) -> &[Dense; 3] {
        &self.layers
    }

    /// The three dense layers, mutably.
    pub fn layers_mut(&mut self) -> &mut [Dense; 3] {
        &mut self.layers
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.layers[0].in_dim()
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Hidden layer widths.
    pub fn hidden(&self) -> HiddenSizes {
        HiddenSizes {
            h1: self.layers[0].out_dim(),
            h2: self.layers[1].out_dim(),
        }
    }

    /// `true` when no parameter is NaN or infinite (same as [`ParamView::is_finite`],
    /// callable without importing the trait).
    pub fn is_finite(&self) -> bool {
        ParamView::is_finite(self)
    }

    /// A zero gradient of this network's shape.
    pub fn zero_grad(&self) -> CriticGrad {
        CriticGrad {
            layers: self.layers.each_ref().map(Dense::zero_grad),
            norms: self.norms.iter().map(BatchNorm::zero_grad).collect(),
        }
    }

    /// `Q(obs, action)` for a batch, batch normalisation (if any) by its running
    /// statistics; the values live in `ws` until its next use.
    ///
    /// # Panics
    /// If the lengths are not `K × obs_dim` and `K × act_dim` for one `K`.
    pub fn forward<'w>(
        &self,
        obs: &[f32],
        action: &[f32],
        ws: &'w mut CriticWorkspace,
    ) -> &'w [f32] {
        self.run(obs, action, ws, false)
    }

    /// `Q(obs, action)` with batch normalisation (if any) by the batch's own statistics,
    /// which the backward passes differentiate; without it the same as
    /// [`Critic::forward`].
    ///
    /// # Panics
    /// As [`Critic::forward`], or if a normalised critic gets an empty batch.
    pub fn forward_train<'w>(
        &self,
        obs: &[f32],
        action: &[f32],
        ws: &'w mut CriticWorkspace,
    ) -> &'w [f32] {
        self.run(obs, action, ws, true)
    }

    fn run<'w>(
        &self,
        obs: &[f32],
        action: &[f32],
        ws: &'w mut CriticWorkspace,
        train: bool,
    ) -> &'w [f32] {
        let (obs_dim, act_dim) = (self.obs_dim(), self.act_dim);
        assert!(
            obs.len().is_multiple_of(obs_dim),
            "observation length {} not a multiple of {obs_dim}",
            obs.len()
        );
        let batch = obs.len() / obs_dim;
        assert_eq!(
            action.len(),
            batch * act_dim,
            "action length for {batch} rows"
        );
        ws.resize(self, batch);
        ws.trained = train;
        let HiddenSizes { h1, h2 } = self.hidden();
        let ld = h1 + act_dim;
        let [l1, l2, l3] = &self.layers;
        let norm = |i: usize, x: &mut [f32], stats: &mut [BatchStats; 2]| {
            norm::apply(&self.norms, i, x, batch, train, stats);
        };
        // x2 = [relu(H1) ‖ a] is column-major: layer 1 writes its first h1 columns, the
        // actions fill the last act_dim.
        let (x2_h1, x2_a) = ws.x2.split_at_mut(batch * h1);
        if self.norms.is_empty() {
            l1.forward_view(
                MatRef::row_major(obs, batch, obs_dim),
                MatMut::col_major(x2_h1, batch, h1),
            );
        } else {
            transpose_into(MatRef::row_major(obs, batch, obs_dim), &mut ws.x0);
            norm(0, &mut ws.x0, &mut ws.stats);
            l1.forward_view(
                MatRef::col_major(&ws.x0, batch, obs_dim),
                MatMut::col_major(x2_h1, batch, h1),
            );
        }
        norm(1, x2_h1, &mut ws.stats);
        relu(x2_h1);
        transpose_into(MatRef::row_major(action, batch, act_dim), x2_a);
        l2.forward_view(
            MatRef::col_major(&ws.x2, batch, ld),
            MatMut::col_major(&mut ws.h2, batch, h2),
        );
        relu(&mut ws.h2);
        // The output layer reads H2 as it is (column-major); its weight gradient reads a
        // row-major copy, made by the backward pass that needs it.
        l3.forward_view(
            MatRef::col_major(&ws.h2, batch, h2),
            MatMut::row_major(&mut ws.q, batch, l3.out_dim()),
        );
        &ws.q
    }

    /// Forward on `batch`, the weighted TD loss `L = (1/K) Σ_j w_j δ_j²`, and its
    /// gradient with respect to every critic parameter, written over `grad`. Returns `L`;
    /// the per-sample `δ_j = Q(s_j, a_j) − y_j` are in [`CriticWorkspace::td_error`] for
    /// the caller's priority update (`|δ_j|`).
    ///
    /// # Panics
    /// If the lengths disagree (see [`TdBatch`]).
    pub fn td_loss_backward(
        &self,
        batch: &TdBatch<'_>,
        ws: &mut CriticWorkspace,
        grad: &mut CriticGrad,
    ) -> f32 {
        self.forward_train(batch.obs, batch.action, ws);
        let k = ws.batch;
        assert_eq!(batch.target_q.len(), k, "target_q length");
        if let Some(w) = batch.is_weights {
            assert_eq!(w.len(), k, "is_weights length");
        }
        let inv_k = 1.0 / k as f32;
        let mut loss = 0.0f64;
        for j in 0..k {
            let w = batch.is_weights.map_or(1.0, |w| w[j]);
            let delta = ws.q[j] - batch.target_q[j];
            ws.td_error[j] = delta;
            loss += f64::from(w) * f64::from(delta) * f64::from(delta);
            ws.d_q[j] = 2.0 * w * delta * inv_k;
        }
        self.backward_from_dq(batch.obs, ws, grad);
        (loss / k as f64) as f32
    }

    /// Backward from `ws.d_q` through all layers into `grad`.
    fn backward_from_dq(&self, obs: &[f32], ws: &mut CriticWorkspace, grad: &mut CriticGrad) {
        let (batch, obs_dim, act_dim) = (ws.batch, self.obs_dim(), self.act_dim);
        let HiddenSizes { h1, h2 } = self.hidden();
        let ld = h1 + act_dim;
        let [l1, l2, l3] = &self.layers;
        let [g1, g2, g3] = &mut grad.layers;
        let d_q = MatRef::row_major(&ws.d_q, batch, 1);
        transpose_into(MatRef::col_major(&ws.h2, batch, h2), &mut ws.h2_rows);
        l3.backward_params_view(MatRef::row_major(&ws.h2_rows, batch, h2), d_q, g3);
        l3.backward_input_view(d_q, 0, h2, MatMut::col_major(&mut ws.d_h2, batch, h2));
        relu_backward(&ws.h2, &mut ws.d_h2);
        let d_h2 = MatRef::col_major(&ws.d_h2, batch, h2);
        l2.backward_params_view(MatRef::col_major(&ws.x2, batch, ld), d_h2, g2);
        // Only the H1 part of dL/d[h1 ‖ a] is needed here.
        l2.backward_input_view(d_h2, 0, h1, MatMut::col_major(&mut ws.d_h1, batch, h1));
        relu_backward(&ws.x2[..batch * h1], &mut ws.d_h1);
        if self.norms.is_empty() {
            l1.backward_params_view(
                MatRef::row_major(obs, batch, obs_dim),
                MatRef::col_major(&ws.d_h1, batch, h1),
                g1,
            );
            return;
        }
        // Through layer 1's normalisation, then the state input's (its parameters only).
        let [g0, gn1] = &mut grad.norms[..] else {
            unreachable!("a normalised critic has two normalisations")
        };
        self.norms[1].backward_in_place(&ws.stats[1], &mut ws.d_h1, &mut ws.d_pre, gn1);
        input_layer_backward(
            l1,
            (&self.norms[0], &ws.stats[0]),
            &ws.x0,
            &ws.d_h1,
            &mut ws.d_x0,
            (g1, g0),
        );
    }

    /// `dL/da` for the batch whose forward is in `ws`, given `d_q = dL/dQ` (one per
    /// row), without computing or changing any parameter gradient. For the DDPG actor
    /// loss `−(1/K) Σ Q(s, μ(s))`, `d_q = −1/K`.
    ///
    /// # Panics
    /// If `d_q.len()` is not the forward's batch.
    pub fn backward_action<'w>(&self, ws: &'w mut CriticWorkspace, d_q: &[f32]) -> &'w [f32] {
        let batch = ws.batch;
        assert_eq!(d_q.len(), batch, "d_q length");
        let HiddenSizes { h1, h2 } = self.hidden();
        let [_, l2, l3] = &self.layers;
        ws.d_q.copy_from_slice(d_q);
        l3.backward_input_view(
            MatRef::row_major(&ws.d_q, batch, 1),
            0,
            h2,
            MatMut::col_major(&mut ws.d_h2, batch, h2),
        );
        relu_backward(&ws.h2, &mut ws.d_h2);
        l2.backward_input_view(
            MatRef::col_major(&ws.d_h2, batch, h2),
            h1,
            self.act_dim,
            MatMut::row_major(&mut ws.d_action, batch, self.act_dim),
        );
        &ws.d_action
    }
}

/// Activations and temporaries of the critic's forward and backward passes.
#[derive(Debug, Clone, Default)]
pub struct CriticWorkspace {
    batch: usize,
    /// `[relu(h1) ‖ a]`, `batch × (h1 + act_dim)`, column-major.
    x2: Vec<f32>,
    /// `relu(h2)`, `batch × h2`, column-major; `d_h2` and `d_h1` share the layout.
    h2: Vec<f32>,
    /// The same values row-major, the output layer's weight gradient's input (written
    /// by the backward pass).
    h2_rows: Vec<f32>,
    q: Vec<f32>,
    d_q: Vec<f32>,
    d_h2: Vec<f32>,
    d_h1: Vec<f32>,
    d_action: Vec<f32>,
    td_error: Vec<f32>,
    /// Batch normalisation only: the normalised state input (column-major), its
    /// gradient, a gradient before a normalisation, and each normalisation's batch
    /// statistics from the last training-mode forward (`trained`).
    x0: Vec<f32>,
    d_x0: Vec<f32>,
    d_pre: Vec<f32>,
    stats: [BatchStats; 2],
    trained: bool,
}

impl CriticWorkspace {
    /// An empty workspace; it grows on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// Batch size of the last forward.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// `Q` values of the last forward.
    pub fn q(&self) -> &[f32] {
        &self.q
    }

    /// `δ_j = Q(s_j, a_j) − y_j` of the last [`Critic::td_loss_backward`].
    pub fn td_error(&self) -> &[f32] {
        &self.td_error
    }

    /// `dL/da` of the last [`Critic::backward_action`].
    pub fn d_action(&self) -> &[f32] {
        &self.d_action
    }

    fn resize(&mut self, critic: &Critic, batch: usize) {
        let HiddenSizes { h1, h2 } = critic.hidden();
        let act = critic.act_dim;
        self.batch = batch;
        self.x2.resize(batch * (h1 + act), 0.0);
        self.h2.resize(batch * h2, 0.0);
        self.h2_rows.resize(batch * h2, 0.0);
        self.q.resize(batch, 0.0);
        self.d_q.resize(batch, 0.0);
        self.d_h2.resize(batch * h2, 0.0);
        self.d_h1.resize(batch * h1, 0.0);
        self.d_action.resize(batch * act, 0.0);
        self.td_error.resize(batch, 0.0);
        if !critic.norms.is_empty() {
            self.x0.resize(batch * critic.obs_dim(), 0.0);
            self.d_x0.resize(batch * critic.obs_dim(), 0.0);
        }
    }
}

/// Gradient of the critic's parameters, same order as [`Critic`]'s [`ParamView`].
#[derive(Debug, Clone, PartialEq)]
pub struct CriticGrad {
    /// One gradient per dense layer, input side first.
    pub layers: [DenseGrad; 3],
    /// One per batch-normalisation layer, in the critic's order (none without).
    pub norms: Vec<NormGrad>,
}

super::params::layered_param_view!(Critic, CriticGrad);
