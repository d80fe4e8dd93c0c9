//! Export of a trained actor as a perch-core weight blob (`policy.perch`, `best.perch`).
//!
//! The trainer's dense layers already store weights row-major `[out][in]`, perch-core's
//! layout, so export is a copy of the slices plus the header; the blob's own checks
//! (finite values, consistent shapes) run on the way out. An actor with batch
//! normalisation is exported with each normalisation (its inference map, from the running
//! statistics) folded into the dense layer beside it ([`folded_layers`]), so the blob is a
//! plain three-layer actor that every deployed path already runs.

use crate::ddpg::ObsNorm;
use crate::error::Error;
use crate::nn::Actor;
use perch_core::blob::{self, BlobSpec, LayerSpec, Meta, NormalisationSpec};
use perch_core::mlp::{Activation, Shape};

/// The blob of `actor` (after the observation normalisation `norm`, if any), with the task, seed and training steps as metadata.
pub fn actor_blob(
    actor: &Actor,
    norm: Option<&ObsNorm>,
    task: &str,
    seed: u64,
    training_steps: u64,
) -> Result<Vec<u8>, Error> {
    let meta = Meta::new(task, seed, training_steps)?;
    let [l1, l2, l3] = folded_layers(actor);
    let hidden = actor.hidden();
    let output = actor.output_map();
    let spec = BlobSpec {
        shape: Shape::new(actor.obs_dim(), hidden.h1, hidden.h2, actor.act_dim()),
        activations: [Activation::Relu, Activation::Relu, Activation::Tanh],
        normalisation: norm.map(|n| NormalisationSpec {
            mean: &n.mean,
            std: &n.std,
        }),
        layers: [&l1, &l2, &l3].map(|(w, b)| LayerSpec {
            weights: w,
            bias: b,
        }),
        action_scale: &output.scale,
        action_offset: &output.offset,
        meta: &meta,
    };
    let mut out = vec![0u8; blob::encoded_len(&spec)?];
    let n = blob::encode(&spec, &mut out)?;
    out.truncate(n);
    Ok(out)
}

/// The actor's three dense layers as (weights, biases), with its batch normalisations
/// folded in when it has them: the state input's `x ↦ x·s₀ + t₀` into layer 1's columns
/// (`W₁·diag(s₀)`, `b₁ + W₁·t₀`), and each hidden one's into the rows of the layer before
/// it (`diag(s)·W`, `s·b + t`). Computed in `f64`, rounded once, so the blob's actor
/// equals the trainer's inference-mode forward to within `f32` rounding.
pub fn folded_layers(actor: &Actor) -> [(Vec<f32>, Vec<f32>); 3] {
    let [l1, l2, l3] = actor.layers();
    let copy = |l: &crate::nn::Dense| (l.weight().to_vec(), l.bias().to_vec());
    let [n0, n1, n2] = actor.norms() else {
        return [copy(l1), copy(l2), copy(l3)];
    };
    let (s0, t0) = n0.affine();
    let fold =
        |l: &crate::nn::Dense, input: Option<(&[f32], &[f32])>, (s, t): (Vec<f32>, Vec<f32>)| {
            let n_in = l.in_dim();
            let mut w = Vec::with_capacity(l.weight().len());
            let mut b = Vec::with_capacity(l.out_dim());
            for (o, (row, bias)) in l.weight().chunks_exact(n_in).zip(l.bias()).enumerate() {
                let (so, to) = (f64::from(s[o]), f64::from(t[o]));
                let mut bo = f64::from(*bias);
                for (i, wi) in row.iter().enumerate() {
                    let mut wi = f64::from(*wi);
                    if let Some((si, ti)) = input {
                        bo += wi * f64::from(ti[i]);
                        wi *= f64::from(si[i]);
                    }
                    w.push((so * wi) as f32);
                }
                b.push((so * bo + to) as f32);
            }
            (w, b)
        };
    [
        fold(l1, Some((&s0, &t0)), n1.affine()),
        fold(l2, None, n2.affine()),
        copy(l3),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{ActorSpec, ActorWorkspace, HiddenSizes, ParamKind, ParamViewMut};
    use rand::{Rng, SeedableRng};

    /// A normalised actor's blob, run by perch-core's actor, computes what the trainer's
    /// inference-mode forward does (running statistics, not the batch's), to within
    /// `f32` rounding; and a plain actor's blob holds its layers bit for bit.
    #[test]
    fn batch_norm_folds_into_the_blob() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let spec = ActorSpec {
            obs_dim: 4,
            hidden: HiddenSizes { h1: 16, h2: 16 },
            action_low: vec![-3.0],
            action_high: vec![3.0],
        };
        let plain = Actor::new(&spec, &mut rng);
        let [w, _, _] = folded_layers(&plain);
        assert_eq!(w.0, plain.layers()[0].weight());
        let mut actor = plain.clone().with_batch_norm();
        for (kind, p) in actor.params_mut() {
            for v in p {
                match kind {
                    ParamKind::Norm => *v += rng.random_range(-0.5..0.5),
                    ParamKind::Statistic => *v = rng.random_range(0.2..2.0),
                    _ => {}
                }
            }
        }
        let blob = actor_blob(&actor, None, "inverted-pendulum", 0, 0).unwrap();
        let mut core = perch_core::mlp::Actor::<4, 16, 16, 1>::zeroed();
        perch_core::blob::decode_into(&blob, &mut core).unwrap();
        let mut ws = ActorWorkspace::new();
        let mut worst = 0.0f32;
        for _ in 0..50 {
            let obs: [f32; 4] = std::array::from_fn(|_| rng.random_range(-2.0..2.0));
            let want = actor.forward(&obs, &mut ws)[0];
            let got = core.forward(&obs)[0];
            worst = worst.max((want - got).abs());
        }
        assert!(worst < 1e-4, "folded blob differs by {worst}");
        // The batch's statistics are not the running ones: training mode differs.
        let obs: Vec<f32> = (0..32).map(|_| rng.random_range(-2.0..2.0)).collect();
        let infer = actor.forward(&obs, &mut ws).to_vec();
        assert_ne!(actor.forward_train(&obs, &mut ws), &infer[..]);
    }
}
