//! Export of a trained actor as a perch-core weight blob (`policy.perch`, `best.perch`).
//!
//! The trainer's dense layers already store weights row-major `[out][in]`, perch-core's
//! layout, so export is a borrow of the slices plus the header; the blob's own checks
//! (finite values, consistent shapes) run on the way out.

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
    let [l1, l2, l3] = actor.layers();
    let hidden = actor.hidden();
    let output = actor.output_map();
    let spec = BlobSpec {
        shape: Shape::new(actor.obs_dim(), hidden.h1, hidden.h2, actor.act_dim()),
        activations: [Activation::Relu, Activation::Relu, Activation::Tanh],
        normalisation: norm.map(|n| NormalisationSpec {
            mean: &n.mean,
            std: &n.std,
        }),
        layers: [l1, l2, l3].map(|l| LayerSpec {
            weights: l.weight(),
            bias: l.bias(),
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
