//! The trainer's batched network engine: everything a DDPG update needs, in `f32`.
//!
//! - [`Dense`] layers (weights row-major `[out][in]`, perch-core's layout), ReLU and tanh
//!   ([`activation`]), the actor's [`ScaledTanh`] output map;
//! - [`Actor`] `μ(s)` and [`Critic`] `Q(s, a)` (Lillicrap et al. 2015, §7), with
//!   runtime hidden sizes ([`HiddenSizes`]) and reusable [`ActorWorkspace`] /
//!   [`CriticWorkspace`] buffers that grow to the largest batch and then stay (gemm
//!   allocates its own packing scratch inside a call);
//! - the critic's weighted TD loss and gradient ([`Critic::td_loss_backward`]), the
//!   actor's gradient through the critic ([`actor_loss_backward`]);
//! - [`Adam`] behind the [`Optimizer`] trait, and the flat parameter view
//!   ([`ParamView`]) with [`soft_update`] and `is_finite`.
//!
//! Batches are row-major `K × dim` slices; each module states its shape contract.
//!
//! # One DDPG update
//! ```text
//! a'  = actor_target.forward(s', &mut ws.actor)              // μ'(s')
//! q'  = critic_target.forward(s', a', &mut ws.critic)        // Q'(s', μ'(s'))
//! y_j = r_j + γ (1 − terminated_j) q'_j                       // caller's buffer
//! critic.td_loss_backward(&TdBatch { s, a, y, w }, &mut ws.critic, &mut critic_grad)
//! critic_opt.step_with_target(&mut critic, &critic_grad, &mut critic_target, τ)
//!                                                             // priorities ← |ws.critic.td_error()|
//! actor_loss_backward(&actor, &critic, s, &mut ws, &mut actor_grad)
//! actor_opt.step_with_target(&mut actor, &actor_grad, &mut actor_target, τ)
//! ```
//! (`step_with_target` is `step` then `soft_update(target, params, τ)` in one pass.)
//!
//! # GEMM
//! Products go through the [`gemm`] crate (0.19, `default-features = false`,
//! features `std` + `x86-v4`: no rayon, so single-threaded by construction, and its
//! AVX-512 kernels). Measured against `matrixmultiply` 0.3.11 (AVX2+FMA, its best kernel
//! here) at our shapes, single thread, 10th-percentile of 3000 calls per shape on the
//! 2-core Xeon (AVX-512F) shared with other builds, so noisy:
//!
//! | M = 32, forward + dW + dX | matrixmultiply | gemm |
//! | --- | --- | --- |
//! | 400→300 | 126 + 95 + 75 µs | 122 + 75 + 61 µs |
//! | 300→1 | 7.4 + 4.0 + 2.3 µs | 0.4 + 0.9 + 1.6 µs |
//! | sum over 4→400, 400→300, 401→300, 300→1 | 557 µs | 525 µs |
//! | same sum at M = 64 | 1045 µs | 835 µs |
//!
//! `gemm` is a little ahead on the big products and an order of magnitude ahead on the
//! `N = 1` output layers, where matrixmultiply pads to its 8×8 kernel; without `x86-v4`
//! (AVX2 only) `gemm` was slower than matrixmultiply on the big shapes, which is why
//! that feature is on. Both agree with each other to ~2e-6 relative.
//!
//! Layout: hidden activations (and their gradients) are column-major, `batch × width`
//! with each unit's batch contiguous. gemm's microkernel runs along the destination's
//! contiguous dimension and repacks an operand that is not contiguous along it, so with
//! row-major activations every forward product repacked the whole `out × in` weight
//! matrix (18 % of a training step in `perf`). Column-major, the batch is that dimension
//! and nothing large is repacked: the 400→300 forward at batch 32 went from 81 µs to
//! 51 µs (single thread, quiet machine), dX and dW unchanged (57 µs each). Observations,
//! actions and the output layers stay row-major (the output layers read a row-major copy
//! of H2, their products' layout from before).
//!
//! Bits: gemm sums each element's `k` products in one sequential FMA chain whichever
//! operand layout it is given, except for products with `m·n ≤ 256` and both operands
//! contiguous along `k`, which it sends to a small-matrix kernel that splits `k` across
//! lanes. At the 400-300 networks and minibatches of 16 or more no hidden-layer product
//! is that small, so the layout change kept every bit there (a test in `matmul` holds the
//! two layouts to the same bits at those shapes; a whole `perch train` run reproduced
//! byte for byte). Small networks cross that line (e.g. a 16-16 layer's weight
//! gradient, `16·16 = 256`), so their runs changed in the last bits with the layout:
//! the same algorithm, rounded differently.
//!
//! Determinism: same inputs, same machine → same bits (no threads, no reduction order
//! that depends on timing). `gemm` picks its kernel from the CPU at run time, so results
//! may differ in the last bits between an AVX-512 and an AVX2 machine.

pub mod activation;
mod actor;
mod adam;
mod critic;
mod dense;
pub mod isa;
mod kernels;
mod matmul;
mod params;
pub mod pool;
pub(crate) mod simd;

pub use activation::ScaledTanh;
pub use actor::{Actor, ActorGrad, ActorSpec, ActorWorkspace, FINAL_LAYER_INIT, HiddenSizes};
pub use adam::{Adam, AdamConfig, Optimizer, StepFinite};
pub use critic::{Critic, CriticGrad, CriticSpec, CriticWorkspace, TdBatch};
pub use dense::{Dense, DenseGrad};
pub use matmul::product;
pub use params::{ParamKind, ParamView, ParamViewMut, copy_params, max_abs, soft_update};

#[cfg(test)]
mod tests;

/// The buffers one DDPG update needs: one actor and one critic workspace serve the
/// target networks, the critic update and the actor update in turn.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    /// Actor activations and temporaries.
    pub actor: ActorWorkspace,
    /// Critic activations and temporaries.
    pub critic: CriticWorkspace,
    /// `dL/dQ` for the actor loss, one per row.
    d_q: Vec<f32>,
}

impl Workspace {
    /// Empty buffers; they grow on first use.
    pub fn new() -> Self {
        Self::default()
    }
}

/// The DDPG actor update's gradient (Silver et al. 2014; Lillicrap et al. 2015, eq. 6):
/// `∇θ J ≈ (1/K) Σ_j ∇a Q(s_j, a)|_{a = μ(s_j)} · ∇θ μ(s_j)`, i.e. the gradient of the
/// actor loss `L = −(1/K) Σ_j Q(s_j, μ(s_j))` backpropagated through the critic into its
/// action input and on through the actor. The critic is read, never changed; its
/// parameter gradients are not computed. Overwrites `grad`; returns `L`.
///
/// # Panics
/// If the networks disagree on dimensions or `obs` is not `K × obs_dim`.
pub fn actor_loss_backward(
    actor: &Actor,
    critic: &Critic,
    obs: &[f32],
    ws: &mut Workspace,
    grad: &mut ActorGrad,
) -> f32 {
    assert_eq!(
        actor.obs_dim(),
        critic.obs_dim(),
        "actor and critic obs_dim"
    );
    assert_eq!(
        actor.act_dim(),
        critic.act_dim(),
        "actor and critic act_dim"
    );
    let action = actor.forward(obs, &mut ws.actor);
    let q = critic.forward(obs, action, &mut ws.critic);
    let k = q.len();
    let loss = -(q.iter().map(|&q| f64::from(q)).sum::<f64>() / k as f64) as f32;
    ws.d_q.clear();
    ws.d_q.resize(k, -1.0 / k as f32);
    let d_action = critic.backward_action(&mut ws.critic, &ws.d_q);
    actor.backward(obs, &mut ws.actor, d_action, grad);
    loss
}
