//! The DDPG agent (Lillicrap et al. 2015): actor μ, critic Q, their target copies, two
//! Adam optimisers, and the update that one minibatch of replayed transitions drives.
//!
//! The update, in order (each step is one short block in [`Agent::update`]):
//! 1. gather the minibatch into row-major buffers, normalising observations if the
//!    agent has an [`ObsNorm`] (frozen statistics, so the deployed actor applies the
//!    very same map);
//! 2. TD targets `y_j = r_j + γ (1 − terminated_j) Q'(s'_j, μ'(s'_j))` — only
//!    `terminated` masks the bootstrap, a time-limit truncation does not — clipped to
//!    [`DdpgParams::target_range`] when one is set;
//! 3. critic step on the importance-weighted loss `(1/K) Σ w_j δ_j²`, `δ_j = Q(s_j, a_j) − y_j`;
//! 4. actor step along `∇a Q(s, a)|a=μ(s) · ∇θ μ(s)` through the just-updated critic
//!    (skipped while the caller holds the actor back, see [`Agent::update`]);
//! 5. soft target updates `θ' ← τ θ + (1 − τ) θ'`, each made in the same pass as its
//!    network's Adam step ([`Adam::step_with_target`]; the critic's target is not read
//!    by step 4, so the values are those of updating it after step 4).
//!
//! Invariants: after [`Agent::update`], [`Agent::td_errors`] holds the batch's `δ_j` in
//! sample order, for the caller to turn into priorities; [`Agent::is_finite`] is whether
//! every parameter of the four networks is finite, kept by the passes that write them,
//! so no update rescans them.

use crate::nn::{
    Actor, ActorGrad, ActorSpec, ActorWorkspace, Adam, AdamConfig, Critic, CriticGrad, CriticSpec,
    HiddenSizes, Optimizer, ParamView, TdBatch, Workspace, actor_loss_backward,
};
use perch_core::replay::Sample;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The agent's hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DdpgParams {
    /// Discount γ.
    pub gamma: f32,
    /// Soft target-update rate τ.
    pub tau: f32,
    /// The closed range every TD target is clipped to, if any (`lo <= hi`).
    pub target_range: Option<(f32, f32)>,
    /// Actor optimiser (learning rate; no weight decay).
    pub actor_opt: AdamConfig,
    /// Critic optimiser (learning rate and L2 weight decay).
    pub critic_opt: AdamConfig,
}

/// Everything learned: networks, targets and optimiser state (a checkpoint's core).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Networks {
    /// The policy μ(s).
    pub actor: Actor,
    /// Its slowly tracking target μ'(s).
    pub actor_target: Actor,
    /// The action-value function Q(s, a).
    pub critic: Critic,
    /// Its slowly tracking target Q'(s, a).
    pub critic_target: Critic,
    /// Adam state of the actor.
    pub actor_opt: Adam,
    /// Adam state of the critic.
    pub critic_opt: Adam,
}

impl Networks {
    /// Whether these networks fit a run of `obs` observations, `act` actions and hidden
    /// widths `hidden`: both actors and both critics of that shape, and each optimiser
    /// holding one pair of moments per parameter. An update relies on all of it, so a
    /// checkpoint's networks are checked before a resume uses them.
    pub fn check(&self, obs: usize, act: usize, hidden: HiddenSizes) -> Result<(), String> {
        let shape = |o: usize, h: HiddenSizes, a: usize| format!("{o}-{}-{}-{a}", h.h1, h.h2);
        let want = shape(obs, hidden, act);
        for (name, a) in [("actor", &self.actor), ("actor target", &self.actor_target)] {
            let got = shape(a.obs_dim(), a.hidden(), a.act_dim());
            if got != want {
                return Err(format!("the {name} is {got}, the run's networks {want}"));
            }
        }
        for (name, c) in [
            ("critic", &self.critic),
            ("critic target", &self.critic_target),
        ] {
            let got = shape(c.obs_dim(), c.hidden(), c.act_dim());
            if got != want {
                return Err(format!("the {name} is {got}, the run's networks {want}"));
            }
        }
        let moments = [
            ("actor", &self.actor_opt, self.actor.num_params()),
            ("critic", &self.critic_opt, self.critic.num_params()),
        ];
        for (name, opt, n) in moments {
            let (m, v) = (opt.first_moments().len(), opt.second_moments().len());
            if m != n || v != n {
                return Err(format!(
                    "the {name} optimiser has {m} and {v} moments for {n} parameters"
                ));
            }
        }
        Ok(())
    }
}

/// What [`Agent::update`] returns: its losses and the minibatch's TD errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Update<'a> {
    /// The losses and mean |δ|.
    pub outcome: UpdateOutcome,
    /// The TD errors `δ_j = Q(s_j, a_j) − y_j` before the step, in sample order (the
    /// critic workspace's own, borrowed until the next update).
    pub td_errors: &'a [f32],
    /// Whether every parameter of every network is finite after the step (as
    /// [`Agent::is_finite`]).
    pub finite: bool,
}

/// What one update reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateOutcome {
    /// Weighted critic loss before the step.
    pub critic_loss: f32,
    /// Actor loss −mean Q(s, μ(s)) before the step.
    pub actor_loss: f32,
    /// Mean |δ| over the batch.
    pub mean_abs_td: f32,
}

/// Observation normalisation `x ↦ (x − mean) / std`, computed as perch-core's deployed
/// actor computes it, so the exported blob carries it unchanged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNorm {
    /// Per-dimension mean.
    pub mean: Vec<f32>,
    /// Per-dimension standard deviation (> 0).
    pub std: Vec<f32>,
}

impl ObsNorm {
    /// Whether this normalisation fits `dim` observations: `dim` finite means and `dim`
    /// finite standard deviations, each > 0.
    pub fn check(&self, dim: usize) -> Result<(), String> {
        let ok = self.mean.len() == dim
            && self.std.len() == dim
            && self.mean.iter().all(|m| m.is_finite())
            && self.std.iter().all(|s| s.is_finite() && *s > 0.0);
        if ok {
            Ok(())
        } else {
            Err(format!(
                "the observation normalisation is not {dim} finite means and positive deviations"
            ))
        }
    }

    /// Statistics of `rows` (each `dim` long); a standard deviation below `floor` is
    /// raised to it so near-constant inputs are not blown up.
    pub fn from_rows<'a>(rows: impl Iterator<Item = &'a [f32]>, dim: usize, floor: f32) -> Self {
        let (mut n, mut sum, mut sq) = (0.0f64, vec![0.0f64; dim], vec![0.0f64; dim]);
        for r in rows {
            n += 1.0;
            for ((s, q), x) in sum.iter_mut().zip(sq.iter_mut()).zip(r) {
                *s += f64::from(*x);
                *q += f64::from(*x) * f64::from(*x);
            }
        }
        let n = n.max(1.0);
        let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
        let std = sum
            .iter()
            .zip(&sq)
            .map(|(s, q)| ((q / n - (s / n) * (s / n)).max(0.0).sqrt() as f32).max(floor))
            .collect();
        Self { mean, std }
    }

    /// Appends the normalised `x` to `out`.
    fn apply_into(&self, x: &[f32], out: &mut Vec<f32>) {
        out.extend(
            x.iter()
                .zip(&self.mean)
                .zip(&self.std)
                .map(|((x, m), s)| (*x - *m) / *s),
        );
    }
}

/// Row-major minibatch buffers, reused across updates.
#[derive(Debug, Clone, Default)]
struct Batch {
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    not_terminated: Vec<f32>,
    is_weights: Vec<f32>,
    target_q: Vec<f32>,
}

/// A DDPG learner with its reusable buffers.
#[derive(Debug, Clone)]
pub struct Agent {
    nets: Networks,
    norm: Option<ObsNorm>,
    act_in: Vec<f32>,
    /// [`Agent::act`]'s own buffers: batch 1 there, the minibatch in `ws`, so neither
    /// is resized (and re-zeroed) on every step.
    act_ws: ActorWorkspace,
    params: DdpgParams,
    ws: Workspace,
    /// Whether every parameter is finite, per network: actor, critic, actor target,
    /// critic target (they change only in [`Agent::update`], which keeps this current).
    finite: [bool; 4],
    actor_grad: ActorGrad,
    critic_grad: CriticGrad,
    batch: Batch,
}

impl Agent {
    /// A fresh agent: networks initialised from `rng`, targets copied from them.
    pub fn new(
        obs_dim: usize,
        action_low: &[f32],
        action_high: &[f32],
        hidden: HiddenSizes,
        params: DdpgParams,
        rng: &mut impl Rng,
    ) -> Self {
        let actor_spec = ActorSpec {
            obs_dim,
            hidden,
            action_low: action_low.to_vec(),
            action_high: action_high.to_vec(),
        };
        let critic_spec = CriticSpec {
            obs_dim,
            act_dim: action_low.len(),
            hidden,
        };
        let actor = Actor::new(&actor_spec, rng);
        let critic = Critic::new(&critic_spec, rng);
        let actor_target = actor.clone();
        let critic_target = critic.clone();
        let nets = Networks {
            actor_opt: Adam::new(params.actor_opt, &actor),
            critic_opt: Adam::new(params.critic_opt, &critic),
            actor,
            actor_target,
            critic,
            critic_target,
        };
        Self::from_networks(nets, params)
    }

    /// An agent around restored networks (from a checkpoint).
    pub fn from_networks(nets: Networks, params: DdpgParams) -> Self {
        let finite = [
            nets.actor.is_finite(),
            nets.critic.is_finite(),
            nets.actor_target.is_finite(),
            nets.critic_target.is_finite(),
        ];
        Self {
            finite,
            actor_grad: nets.actor.zero_grad(),
            critic_grad: nets.critic.zero_grad(),
            nets,
            norm: None,
            act_in: Vec::new(),
            act_ws: ActorWorkspace::new(),
            params,
            ws: Workspace::new(),
            batch: Batch::default(),
        }
    }

    /// The learned state, for checkpoints and export.
    pub fn networks(&self) -> &Networks {
        &self.nets
    }

    /// The observation normalisation in force, if any.
    pub fn obs_norm(&self) -> Option<&ObsNorm> {
        self.norm.as_ref()
    }

    /// Sets (or removes) the observation normalisation applied before both networks.
    pub fn set_obs_norm(&mut self, norm: Option<ObsNorm>) {
        self.norm = norm;
    }

    /// The current policy's action for one raw observation (no noise).
    pub fn act(&mut self, obs: &[f32]) -> &[f32] {
        self.act_in.clear();
        match &self.norm {
            Some(n) => n.apply_into(obs, &mut self.act_in),
            None => self.act_in.extend_from_slice(obs),
        }
        self.nets.actor.forward(&self.act_in, &mut self.act_ws)
    }

    /// Whether every parameter of every network is finite.
    pub fn is_finite(&self) -> bool {
        self.finite.iter().all(|&f| f)
    }

    /// One DDPG update on `samples` (see the module doc for the steps). With
    /// `train_actor` false the actor's loss is still computed and reported but the actor
    /// and its target are left unchanged (the critic-only warm-up of `--actor-delay`).
    pub fn update<const OBS: usize, const ACT: usize>(
        &mut self,
        samples: &[Sample<OBS, ACT>],
        train_actor: bool,
    ) -> Update<'_> {
        let DdpgParams {
            gamma,
            tau,
            target_range,
            ..
        } = self.params;
        let (lo, hi) = target_range.unwrap_or((f32::NEG_INFINITY, f32::INFINITY));
        let Networks {
            actor,
            actor_target,
            critic,
            critic_target,
            actor_opt,
            critic_opt,
        } = &mut self.nets;
        let batch = &mut self.batch;

        // 1. Gather the minibatch.
        for v in [
            &mut batch.obs,
            &mut batch.action,
            &mut batch.reward,
            &mut batch.next_obs,
            &mut batch.not_terminated,
            &mut batch.is_weights,
        ] {
            v.clear();
        }
        for s in samples {
            let t = &s.transition;
            match &self.norm {
                Some(n) => {
                    n.apply_into(&t.obs, &mut batch.obs);
                    n.apply_into(&t.next_obs, &mut batch.next_obs);
                }
                None => {
                    batch.obs.extend_from_slice(&t.obs);
                    batch.next_obs.extend_from_slice(&t.next_obs);
                }
            }
            batch.action.extend_from_slice(&t.action);
            batch.reward.push(t.reward);
            batch
                .not_terminated
                .push(if t.terminated { 0.0 } else { 1.0 });
            batch.is_weights.push(s.is_weight);
        }

        // 2. TD targets from the target networks.
        let next_action = actor_target.forward(&batch.next_obs, &mut self.ws.actor);
        let next_q = critic_target.forward(&batch.next_obs, next_action, &mut self.ws.critic);
        batch.target_q.clear();
        batch.target_q.extend(
            next_q
                .iter()
                .zip(&batch.reward)
                .zip(&batch.not_terminated)
                .map(|((q, r), nt)| (r + gamma * nt * q).clamp(lo, hi)),
        );

        // 3. Critic step on the importance-weighted TD loss.
        let td_batch = TdBatch {
            obs: &batch.obs,
            action: &batch.action,
            target_q: &batch.target_q,
            is_weights: Some(&batch.is_weights),
        };
        // δ stays in the critic's workspace: the actor's pass below runs the critic
        // forward and backward but leaves `td_error` as this loss wrote it.
        let critic_loss =
            critic.td_loss_backward(&td_batch, &mut self.ws.critic, &mut self.critic_grad);
        // 5a. The critic's target follows in the same pass.
        let f = critic_opt.step_with_target(critic, &self.critic_grad, critic_target, tau);
        [self.finite[1], self.finite[3]] = [f.params, f.target];

        // 4. Actor step through the updated critic, 5b. and its target.
        let actor_loss = actor_loss_backward(
            actor,
            critic,
            &batch.obs,
            &mut self.ws,
            &mut self.actor_grad,
        );
        if train_actor {
            let f = actor_opt.step_with_target(actor, &self.actor_grad, actor_target, tau);
            [self.finite[0], self.finite[2]] = [f.params, f.target];
        }

        let td_errors = self.ws.critic.td_error();
        let k = td_errors.len().max(1) as f32;
        Update {
            outcome: UpdateOutcome {
                critic_loss,
                actor_loss,
                mean_abs_td: td_errors.iter().map(|d| d.abs()).sum::<f32>() / k,
            },
            td_errors,
            finite: self.finite.iter().all(|&f| f),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{CriticWorkspace, HiddenSizes};
    use perch_core::replay::Transition;
    use rand::SeedableRng;

    fn agent(target_range: Option<(f32, f32)>) -> Agent {
        let params = DdpgParams {
            gamma: 0.99,
            tau: 0.01,
            target_range,
            actor_opt: AdamConfig::default(),
            critic_opt: AdamConfig::default(),
        };
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let hidden = HiddenSizes { h1: 8, h2: 6 };
        Agent::new(2, &[-1.0], &[1.0], hidden, params, &mut rng)
    }

    /// Transitions whose rewards push the TD targets far outside `[0, 100]` both ways.
    fn samples() -> Vec<Sample<2, 1>> {
        [(0.1, 500.0, false), (-0.3, -40.0, true), (0.7, 0.5, true)]
            .iter()
            .map(|&(x, reward, terminated)| Sample {
                transition: Transition {
                    obs: [x, -x],
                    action: [x / 2.0],
                    reward,
                    next_obs: [x + 0.1, x],
                    terminated,
                },
                is_weight: 1.0,
                ..Sample::EMPTY
            })
            .collect()
    }

    #[test]
    fn td_targets_are_clipped_to_the_target_range_only_when_one_is_set() {
        let samples = samples();
        let (obs, action): (Vec<f32>, Vec<f32>) = (
            samples.iter().flat_map(|s| s.transition.obs).collect(),
            samples.iter().flat_map(|s| s.transition.action).collect(),
        );
        for (range, expected_targets) in [
            (Some((0.0, 100.0)), [100.0, 0.0, 0.5]),
            (None, [f32::NAN, -40.0, 0.5]),
        ] {
            let mut a = agent(range);
            let q: Vec<f32> = a
                .networks()
                .critic
                .forward(&obs, &action, &mut CriticWorkspace::new())
                .to_vec();
            let step = a.update(&samples, true);
            // δ_j = Q(s_j, a_j) − y_j, with Q before the step.
            let targets: Vec<f32> = q.iter().zip(step.td_errors).map(|(q, d)| q - d).collect();
            for (j, (y, want)) in targets.iter().zip(expected_targets).enumerate() {
                if want.is_nan() {
                    // Unclipped bootstrap: 500 + 0.99·Q'(s', μ'(s')), far above 100.
                    assert!(*y > 400.0, "target {j} = {y}");
                } else {
                    assert!((y - want).abs() < 1e-4, "target {j} = {y}, want {want}");
                }
            }
        }
    }

    /// The finiteness the update passes report: a NaN reward (no clipping) makes the
    /// critic's step non-finite, and with it the critic's target through the fused soft
    /// update; held back, the actor stays finite. The flags agree with a full scan.
    #[test]
    fn is_finite_follows_the_networks_the_update_wrote() {
        let mut a = agent(None);
        let mut s = samples();
        a.update(&s, true);
        assert!(a.is_finite());
        s[0].transition.reward = f32::NAN;
        a.update(&s, false);
        let n = a.networks();
        assert!(!n.critic.is_finite() && !n.critic_target.is_finite());
        assert!(n.actor.is_finite() && n.actor_target.is_finite());
        assert!(!a.is_finite());
        // A fresh agent from the same networks scans them and agrees.
        let restored = Agent::from_networks(n.clone(), a.params);
        assert!(!restored.is_finite());
    }
}
