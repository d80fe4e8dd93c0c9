//! The deterministic policy `μ(s)`: obs → H1 (ReLU) → H2 (ReLU) → act, with the output
//! mapped onto the action bounds by `a = offset + scale · tanh(z)`.
//!
//! Shape contract: observations are `batch × obs_dim` row-major, actions
//! `batch × act_dim`; the batch size is read from the observation length and may change
//! between calls. Layer `k` of [`Actor::layers`] is `layers[0]: obs_dim → h1`,
//! `layers[1]: h1 → h2`, `layers[2]: h2 → act_dim`, each row-major `[out][in]` like
//! perch-core's `Actor` (export copies the three layers and the scale and offset).
//!
//! Initialisation (Lillicrap et al. 2015, §7): hidden layers `U[±1/√fan_in]` for weights
//! and biases, the output layer `U[±3·10⁻³]` for weights and biases, drawn in layer order
//! from the caller's RNG.
//!
//! Buffers: [`ActorWorkspace`] holds the activations of the last forward and the
//! backward temporaries; it grows to the largest batch seen and then never allocates.
//!
//! With batch normalisation ([`Actor::with_batch_norm`], module [`super::norm`]) the
//! state input and both hidden layers (before their ReLU) are normalised: by the batch
//! in [`Actor::forward_train`], which the backward pass differentiates, and by the
//! running statistics in [`Actor::forward`], which is what acting, the target network
//! and the exported blob (folded, see `crate::export`) compute.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::activation::{ScaledTanh, relu, relu_backward};
use super::dense::{Dense, DenseGrad};
use super::matmul::{MatMut, MatRef, transpose_into};
use super::norm::{self, BatchNorm, BatchStats, NormGrad, input_layer_backward};
use super::params::ParamView;

/// Bound of the final layers' uniform initialisation (Lillicrap et al. 2015, §7).
pub const FINAL_LAYER_INIT: f32 = 3e-3;

/// Widths of the two hidden layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct HiddenSizes {
    /// First hidden layer width (paper: 400).
    pub h1: usize,
    /// Second hidden layer width (paper: 300).
    pub h2: usize,
}

impl HiddenSizes {
    /// Lillicrap et al.'s low-dimensional networks: 400-300.
    pub const PAPER: Self = Self { h1: 400, h2: 300 };
    /// A microcontroller-sized network: 64-64.
    pub const SMALL: Self = Self { h1: 64, h2: 64 };
}

impl Default for HiddenSizes {
    fn default() -> Self {
        Self::PAPER
    }
}

/// What an [`Actor`] is built from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorSpec {
    /// Observation dimension.
    pub obs_dim: usize,
    /// Hidden layer widths.
    pub hidden: HiddenSizes,
    /// Lower action bound per dimension (its length is the action dimension).
    pub action_low: Vec<f32>,
    /// Upper action bound per dimension.
    pub action_high: Vec<f32>,
}

/// The actor network (shape contract in the module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ActorRepr")]
pub struct Actor {
    layers: [Dense; 3],
    output: ScaledTanh,
    /// None, or the state input's, layer 1's and layer 2's batch normalisation.
    norms: Vec<BatchNorm>,
}

#[derive(Deserialize)]
struct ActorRepr {
    layers: [Dense; 3],
    output: ScaledTanh,
    norms: Vec<BatchNorm>,
}

impl TryFrom<ActorRepr> for Actor {
    type Error = String;

    fn try_from(r: ActorRepr) -> Result<Self, String> {
        let [l1, l2, l3] = &r.layers;
        if l1.out_dim() != l2.in_dim()
            || l2.out_dim() != l3.in_dim()
            || l3.out_dim() != r.output.dim()
            || r.output.offset.len() != r.output.dim()
        {
            return Err("actor layer shapes do not chain".into());
        }
        let dims: Vec<usize> = r.norms.iter().map(BatchNorm::dim).collect();
        if !dims.is_empty() && dims != [l1.in_dim(), l1.out_dim(), l2.out_dim()] {
            return Err("actor batch-norm layers do not fit its layers".into());
        }
        Ok(Self {
            layers: r.layers,
            output: r.output,
            norms: r.norms,
        })
    }
}

impl Actor {
    /// A freshly initialised actor (see the module doc for the initialisation).
    ///
    /// # Panics
    /// If a dimension is zero or the bounds are invalid (see [`ScaledTanh::from_bounds`]).
    pub fn new(spec: &ActorSpec, rng: &mut impl Rng) -> Self {
        let output = ScaledTanh::from_bounds(&spec.action_low, &spec.action_high);
        let HiddenSizes { h1, h2 } = spec.hidden;
        let l1 = Dense::fan_in(spec.obs_dim, h1, rng);
        let l2 = Dense::fan_in(h1, h2, rng);
        let l3 = Dense::uniform(h2, output.dim(), FINAL_LAYER_INIT, FINAL_LAYER_INIT, rng);
        Self {
            layers: [l1, l2, l3],
            output,
            norms: Vec::new(),
        }
    }

    /// This actor with batch normalisation on its state input and hidden layers, each
    /// starting as the identity (see [`super::norm`]); draws nothing from any RNG.
    pub fn with_batch_norm(mut self) -> Self {
        let [l1, l2, _] = &self.layers;
        self.norms = [l1.in_dim(), l1.out_dim(), l2.out_dim()]
            .into_iter()
            .map(BatchNorm::new)
            .collect();
        self
    }

    /// The batch-normalisation layers (state input, layer 1, layer 2), or none.
    pub fn norms(&self) -> &[BatchNorm] {
        &self.norms
    }

    /// Moves the running statistics towards the batch of the last
    /// [`Actor::forward_train`] in `ws` (nothing without batch normalisation).
    ///
    /// # Panics
    /// If `ws` holds no training-mode forward of this actor.
    pub fn commit_batch_stats(&mut self, ws: &ActorWorkspace) {
        norm::commit_all(&mut self.norms, &ws.stats, ws.trained);
    }

    /// The three dense layers, input side first.
    pub fn layers(&self) -> &[Dense; 3] {
        &self.layers
    }

    /// The three dense layers, mutably (shapes cannot change through slices).
    pub fn layers_mut(&mut self) -> &mut [Dense; 3] {
        &mut self.layers
    }

    /// The output map onto the action bounds.
    pub fn output_map(&self) -> &ScaledTanh {
        &self.output
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.layers[0].in_dim()
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.output.dim()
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
    pub fn zero_grad(&self) -> ActorGrad {
        ActorGrad {
            layers: self.layers.each_ref().map(Dense::zero_grad),
            norms: self.norms.iter().map(BatchNorm::zero_grad).collect(),
        }
    }

    /// `μ(obs)` for a batch, batch normalisation (if any) by its running statistics; the
    /// actions live in `ws` until its next use.
    ///
    /// # Panics
    /// If `obs.len()` is not a multiple of `obs_dim`.
    pub fn forward<'w>(&self, obs: &[f32], ws: &'w mut ActorWorkspace) -> &'w [f32] {
        self.run(obs, ws, false)
    }

    /// `μ(obs)` with batch normalisation (if any) by the batch's own statistics, which
    /// [`Actor::backward`] differentiates; without it the same as [`Actor::forward`].
    ///
    /// # Panics
    /// As [`Actor::forward`], or if a normalised actor gets an empty batch.
    pub fn forward_train<'w>(&self, obs: &[f32], ws: &'w mut ActorWorkspace) -> &'w [f32] {
        self.run(obs, ws, true)
    }

    fn run<'w>(&self, obs: &[f32], ws: &'w mut ActorWorkspace, train: bool) -> &'w [f32] {
        let obs_dim = self.obs_dim();
        assert!(
            obs.len().is_multiple_of(obs_dim),
            "observation length {} not a multiple of {obs_dim}",
            obs.len()
        );
        let batch = obs.len() / obs_dim;
        ws.resize(self, batch);
        ws.trained = train;
        let HiddenSizes { h1, h2 } = self.hidden();
        let [l1, l2, l3] = &self.layers;
        let stats = &mut ws.stats;
        let norm = |i: usize, x: &mut [f32], stats: &mut [BatchStats; 3]| {
            norm::apply(&self.norms, i, x, batch, train, stats);
        };
        if self.norms.is_empty() {
            l1.forward_view(
                MatRef::row_major(obs, batch, obs_dim),
                MatMut::col_major(&mut ws.h1, batch, h1),
            );
        } else {
            transpose_into(MatRef::row_major(obs, batch, obs_dim), &mut ws.x0);
            norm(0, &mut ws.x0, stats);
            l1.forward_view(
                MatRef::col_major(&ws.x0, batch, obs_dim),
                MatMut::col_major(&mut ws.h1, batch, h1),
            );
        }
        norm(1, &mut ws.h1, stats);
        relu(&mut ws.h1);
        l2.forward_view(
            MatRef::col_major(&ws.h1, batch, h1),
            MatMut::col_major(&mut ws.h2, batch, h2),
        );
        norm(2, &mut ws.h2, stats);
        relu(&mut ws.h2);
        // The output layer reads H2 as it is (column-major); its weight gradient reads a
        // row-major copy, made by the backward pass that needs it.
        l3.forward_view(
            MatRef::col_major(&ws.h2, batch, h2),
            MatMut::row_major(&mut ws.tanh, batch, l3.out_dim()),
        );
        self.output.forward(&mut ws.tanh, &mut ws.action);
        &ws.action
    }

    /// Backward through the actor: given `d_action = dL/da` for the batch whose forward
    /// is in `ws` (the same `obs`), overwrites `grad` with `dL/dθ`.
    ///
    /// # Panics
    /// If the lengths disagree with the last forward, or a normalised actor's last
    /// forward was not [`Actor::forward_train`].
    pub fn backward(
        &self,
        obs: &[f32],
        ws: &mut ActorWorkspace,
        d_action: &[f32],
        grad: &mut ActorGrad,
    ) {
        assert_eq!(
            obs.len(),
            ws.batch * self.obs_dim(),
            "backward needs the forward's batch"
        );
        assert_eq!(d_action.len(), ws.action.len(), "d_action shape");
        assert!(
            self.norms.is_empty() || ws.trained,
            "a normalised actor's backward needs forward_train"
        );
        let (batch, obs_dim, act_dim) = (ws.batch, self.obs_dim(), self.act_dim());
        let HiddenSizes { h1, h2 } = self.hidden();
        let [l1, l2, l3] = &self.layers;
        let [g1, g2, g3] = &mut grad.layers;
        let normed = !self.norms.is_empty();
        ws.d_z3.copy_from_slice(d_action);
        self.output.backward(&ws.tanh, &mut ws.d_z3);
        let d_z3 = MatRef::row_major(&ws.d_z3, batch, act_dim);
        transpose_into(MatRef::col_major(&ws.h2, batch, h2), &mut ws.h2_rows);
        l3.backward_params_view(MatRef::row_major(&ws.h2_rows, batch, h2), d_z3, g3);
        l3.backward_input_view(d_z3, 0, h2, MatMut::col_major(&mut ws.d_h2, batch, h2));
        relu_backward(&ws.h2, &mut ws.d_h2);
        if normed {
            // Through layer 2's normalisation: d_h2 becomes dL/d(l2's output).
            let n = &self.norms[2];
            n.backward_in_place(
                &ws.stats[2],
                &mut ws.d_h2,
                &mut ws.d_pre,
                &mut grad.norms[2],
            );
        }
        let d_h2 = MatRef::col_major(&ws.d_h2, batch, h2);
        l2.backward_params_view(MatRef::col_major(&ws.h1, batch, h1), d_h2, g2);
        l2.backward_input_view(d_h2, 0, h1, MatMut::col_major(&mut ws.d_h1, batch, h1));
        relu_backward(&ws.h1, &mut ws.d_h1);
        if !normed {
            l1.backward_params_view(
                MatRef::row_major(obs, batch, obs_dim),
                MatRef::col_major(&ws.d_h1, batch, h1),
                g1,
            );
            return;
        }
        let [g0, gn1, _] = &mut grad.norms[..] else {
            unreachable!("a normalised actor has three normalisations")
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
}

/// Activations and temporaries of [`Actor::forward`] / [`Actor::backward`].
#[derive(Debug, Clone, Default)]
pub struct ActorWorkspace {
    batch: usize,
    /// Hidden activations `batch × width`, column-major, as are `d_h1` and `d_h2`.
    h1: Vec<f32>,
    h2: Vec<f32>,
    /// `h2` row-major, the output layer's weight gradient's input (written by the
    /// backward pass).
    h2_rows: Vec<f32>,
    tanh: Vec<f32>,
    action: Vec<f32>,
    d_z3: Vec<f32>,
    d_h2: Vec<f32>,
    d_h1: Vec<f32>,
    /// Batch normalisation only: the normalised state input (column-major), its
    /// gradient, a gradient before a normalisation, and each normalisation's batch
    /// statistics from the last [`Actor::forward_train`] (`trained`).
    x0: Vec<f32>,
    d_x0: Vec<f32>,
    d_pre: Vec<f32>,
    stats: [BatchStats; 3],
    trained: bool,
}

impl ActorWorkspace {
    /// An empty workspace; it grows on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// Batch size of the last forward.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Actions of the last forward (`batch × act_dim`).
    pub fn action(&self) -> &[f32] {
        &self.action
    }

    fn resize(&mut self, actor: &Actor, batch: usize) {
        let HiddenSizes { h1, h2 } = actor.hidden();
        let act = actor.act_dim();
        self.batch = batch;
        self.h1.resize(batch * h1, 0.0);
        self.h2.resize(batch * h2, 0.0);
        self.h2_rows.resize(batch * h2, 0.0);
        self.tanh.resize(batch * act, 0.0);
        self.action.resize(batch * act, 0.0);
        self.d_z3.resize(batch * act, 0.0);
        self.d_h2.resize(batch * h2, 0.0);
        self.d_h1.resize(batch * h1, 0.0);
        if !actor.norms.is_empty() {
            self.x0.resize(batch * actor.obs_dim(), 0.0);
            self.d_x0.resize(batch * actor.obs_dim(), 0.0);
        }
    }
}

/// Gradient of the actor's parameters, same order as [`Actor`]'s [`ParamView`].
#[derive(Debug, Clone, PartialEq)]
pub struct ActorGrad {
    /// One gradient per dense layer, input side first.
    pub layers: [DenseGrad; 3],
    /// One per batch-normalisation layer, in the actor's order (none without).
    pub norms: Vec<NormGrad>,
}

super::params::layered_param_view!(Actor, ActorGrad);
