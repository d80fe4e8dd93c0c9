//! The DDPG agent (Lillicrap et al. 2015): actor μ, critic Q, their target copies, two
//! Adam optimisers, and the update that one minibatch of replayed transitions drives;
//! with [`DdpgParams::td3`], TD3's three changes to it (Fujimoto et al. 2018).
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
//! TD3 changes three things: a second critic Q₂ with its own target and optimiser, and
//! the target uses `min(Q'₁, Q'₂)`; the target action is `μ'(s')` plus Gaussian noise
//! clipped to a band, then clamped to the action bounds (target-policy smoothing); and
//! steps 4 and 5 run only on the caller's *policy steps* (every d-th update), the
//! critics' Adam steps on every update. Both critics learn from the same targets and IS
//! weights; the TD error the update returns is, per sample, the larger in magnitude of
//! the two critics' (as Fujimoto et al. 2020's LAP prioritises), and the actor follows
//! Q₁. With TD3 off, no random number is drawn and every value is DDPG's.
//!
//! Invariants: [`Update::td_errors`] is the batch's `δ_j` in sample order, for the
//! caller to turn into priorities; [`Agent::is_finite`] is whether every parameter of
//! every network is finite, kept by the passes that write them, so no update rescans
//! them.

use crate::nn::{
    Actor, ActorGrad, ActorSpec, ActorWorkspace, Adam, AdamConfig, Critic, CriticGrad, CriticSpec,
    HiddenSizes, Optimizer, ParamView, TdBatch, Workspace, actor_loss_backward,
};
use crate::nn::{CriticWorkspace, ScaledTanh};
use perch_core::replay::Sample;
use rand::Rng;
use rand_distr::StandardNormal;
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
    /// Critic optimiser (learning rate and L2 weight decay), of both critics with TD3.
    pub critic_opt: AdamConfig,
    /// TD3's target-policy smoothing and twin critics, if on (see the module doc).
    pub td3: Option<Td3Params>,
    /// Batch normalisation in the actor and the critic(s) (`crate::nn::norm`).
    pub batch_norm: bool,
}

/// TD3's target-policy smoothing, in fractions of each action's half-range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Td3Params {
    /// Standard deviation of the Gaussian noise added to μ'(s').
    pub noise: f32,
    /// The noise is clipped to `[−noise_clip, noise_clip]`.
    pub noise_clip: f32,
}

/// TD3's second critic, with its target and optimiser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Twin {
    /// Q₂(s, a).
    pub critic: Critic,
    /// Its target Q'₂(s, a).
    pub critic_target: Critic,
    /// Adam state of Q₂.
    pub critic_opt: Adam,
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
    /// TD3's second critic (none for DDPG).
    pub twin: Option<Twin>,
}

impl Networks {
    /// Whether these networks fit a run of `obs` observations, `act` actions and hidden
    /// widths `hidden`, with a second critic exactly when `td3`: every actor and critic
    /// of that shape, and each optimiser holding one pair of moments per parameter. An
    /// update relies on all of it, so a checkpoint's networks are checked before a
    /// resume uses them.
    pub fn check(
        &self,
        obs: usize,
        act: usize,
        hidden: HiddenSizes,
        td3: bool,
    ) -> Result<(), String> {
        let shape = |o: usize, h: HiddenSizes, a: usize| format!("{o}-{}-{}-{a}", h.h1, h.h2);
        let want = shape(obs, hidden, act);
        match (&self.twin, td3) {
            (None, true) => return Err("TD3's second critic is missing".into()),
            (Some(_), false) => return Err("there is a second critic, for TD3".into()),
            _ => {}
        }
        for (name, a) in [("actor", &self.actor), ("actor target", &self.actor_target)] {
            let got = shape(a.obs_dim(), a.hidden(), a.act_dim());
            if got != want {
                return Err(format!("the {name} is {got}, the run's networks {want}"));
            }
        }
        let mut critics = vec![
            ("critic", &self.critic),
            ("critic target", &self.critic_target),
        ];
        let mut moments = vec![
            ("actor", &self.actor_opt, self.actor.num_params()),
            ("critic", &self.critic_opt, self.critic.num_params()),
        ];
        if let Some(t) = &self.twin {
            critics.extend([
                ("second critic", &t.critic),
                ("second critic target", &t.critic_target),
            ]);
            moments.push(("second critic", &t.critic_opt, t.critic.num_params()));
        }
        for (name, c) in critics {
            let got = shape(c.obs_dim(), c.hidden(), c.act_dim());
            if got != want {
                return Err(format!("the {name} is {got}, the run's networks {want}"));
            }
        }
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
    /// Weighted critic loss before the step (the first critic's, with TD3).
    pub critic_loss: f32,
    /// Actor loss −mean Q(s, μ(s)) before the step; none on a TD3 update that is not a
    /// policy step, which does not run the actor.
    pub actor_loss: Option<f32>,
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
    /// TD3: the smoothed target actions, and the per-sample δ of larger magnitude.
    next_action: Vec<f32>,
    td: Vec<f32>,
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
    /// critic target, second critic and its target (true without one); they change
    /// only in [`Agent::update`], which keeps this current.
    finite: [bool; 6],
    actor_grad: ActorGrad,
    critic_grad: CriticGrad,
    /// TD3's second critic's workspace and gradient.
    twin_ws: CriticWorkspace,
    twin_grad: Option<CriticGrad>,
    batch: Batch,
    /// [`Agent::td_error`]'s own buffers (batch 1), apart from the minibatch's.
    probe: Probe,
}

/// The buffers of one transition's TD error.
#[derive(Debug, Clone, Default)]
struct Probe {
    batch: Batch,
    actor: ActorWorkspace,
    critic: CriticWorkspace,
    target: CriticWorkspace,
}

impl Agent {
    /// A fresh agent: networks initialised from `rng` (actor, critic, then TD3's second
    /// critic), targets copied from them.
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
        let bn = params.batch_norm;
        let actor = Actor::new(&actor_spec, rng);
        let actor = if bn { actor.with_batch_norm() } else { actor };
        let new_critic = |rng: &mut _| {
            let critic = Critic::new(&critic_spec, rng);
            if bn { critic.with_batch_norm() } else { critic }
        };
        let critic = new_critic(rng);
        let twin = params.td3.map(|_| {
            let critic = new_critic(rng);
            Twin {
                critic_opt: Adam::new(params.critic_opt, &critic),
                critic_target: critic.clone(),
                critic,
            }
        });
        let actor_target = actor.clone();
        let critic_target = critic.clone();
        let nets = Networks {
            actor_opt: Adam::new(params.actor_opt, &actor),
            critic_opt: Adam::new(params.critic_opt, &critic),
            actor,
            actor_target,
            critic,
            critic_target,
            twin,
        };
        Self::from_networks(nets, params)
    }

    /// An agent around restored networks (from a checkpoint).
    pub fn from_networks(nets: Networks, params: DdpgParams) -> Self {
        let twin = nets.twin.as_ref();
        let finite = [
            nets.actor.is_finite(),
            nets.critic.is_finite(),
            nets.actor_target.is_finite(),
            nets.critic_target.is_finite(),
            twin.is_none_or(|t| t.critic.is_finite()),
            twin.is_none_or(|t| t.critic_target.is_finite()),
        ];
        Self {
            finite,
            actor_grad: nets.actor.zero_grad(),
            critic_grad: nets.critic.zero_grad(),
            twin_ws: CriticWorkspace::new(),
            twin_grad: twin.map(|t| t.critic.zero_grad()),
            nets,
            norm: None,
            act_in: Vec::new(),
            act_ws: ActorWorkspace::new(),
            params,
            ws: Workspace::new(),
            batch: Batch::default(),
            probe: Probe::default(),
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

    /// The TD error `δ = Q(s, a) − y` of one transition under the current critic and
    /// targets, `y` the DDPG target of the update (clipped to
    /// [`DdpgParams::target_range`] when one is set): what the next update would compute
    /// for it. Changes no parameter and draws no random number; TD3's smoothing and
    /// twin are not applied (callers use it with DDPG).
    pub fn td_error<const OBS: usize, const ACT: usize>(
        &mut self,
        transition: &perch_core::replay::Transition<OBS, ACT>,
    ) -> f32 {
        let (lo, hi) = self
            .params
            .target_range
            .unwrap_or((f32::NEG_INFINITY, f32::INFINITY));
        let sample = Sample {
            transition: *transition,
            is_weight: 1.0,
            ..Sample::EMPTY
        };
        let Probe {
            batch,
            actor,
            critic,
            target,
        } = &mut self.probe;
        gather(std::slice::from_ref(&sample), self.norm.as_ref(), batch);
        let next_action = self.nets.actor_target.forward(&batch.next_obs, actor);
        let next_q = self
            .nets
            .critic_target
            .forward(&batch.next_obs, next_action, target);
        let y = (batch.reward[0] + self.params.gamma * batch.not_terminated[0] * next_q[0])
            .clamp(lo, hi);
        let q = self.nets.critic.forward(&batch.obs, &batch.action, critic);
        q[0] - y
    }

    /// Whether every parameter of every network is finite.
    pub fn is_finite(&self) -> bool {
        self.finite.iter().all(|&f| f)
    }

    /// One update on `samples` (see the module doc for the steps). With `train_actor`
    /// false the actor's loss is still computed and reported but the actor and its
    /// target are left unchanged (the critic-only warm-up of `--actor-delay`). With
    /// `policy_step` false (TD3 between its delayed steps; DDPG always passes true),
    /// only the critics step: the actor is not run and no target moves. TD3's smoothing
    /// noise is drawn from `rng`, which DDPG leaves untouched.
    pub fn update<const OBS: usize, const ACT: usize>(
        &mut self,
        samples: &[Sample<OBS, ACT>],
        train_actor: bool,
        policy_step: bool,
        rng: &mut impl Rng,
    ) -> Update<'_> {
        let DdpgParams {
            gamma,
            tau,
            target_range,
            td3,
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
            twin,
        } = &mut self.nets;
        let batch = &mut self.batch;
        gather(samples, self.norm.as_ref(), batch);

        // 2. TD targets from the target networks (TD3: smoothed action, smaller Q').
        let mut next_action = actor_target.forward(&batch.next_obs, &mut self.ws.actor);
        if let Some(td3) = td3 {
            smooth(
                next_action,
                actor.output_map(),
                td3,
                rng,
                &mut batch.next_action,
            );
            next_action = &batch.next_action;
        }
        let next_q = critic_target.forward(&batch.next_obs, next_action, &mut self.ws.critic);
        batch.target_q.clear();
        batch.target_q.extend_from_slice(next_q);
        if let Some(t) = twin.as_ref() {
            let q2 = t
                .critic_target
                .forward(&batch.next_obs, next_action, &mut self.twin_ws);
            for (q, q2) in batch.target_q.iter_mut().zip(q2) {
                *q = q.min(*q2);
            }
        }
        for ((q, r), nt) in batch
            .target_q
            .iter_mut()
            .zip(&batch.reward)
            .zip(&batch.not_terminated)
        {
            *q = (r + gamma * nt * *q).clamp(lo, hi);
        }

        // 3. Critic step(s) on the importance-weighted TD loss.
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
        critic.commit_batch_stats(&self.ws.critic);
        // 5a. The critic's target follows in the same pass, on a policy step.
        [self.finite[1], self.finite[3]] = adam_step(
            critic_opt,
            (critic, critic_target),
            &self.critic_grad,
            (policy_step, tau),
            self.finite[3],
        );
        if let (Some(t), Some(grad)) = (twin.as_mut(), self.twin_grad.as_mut()) {
            t.critic
                .td_loss_backward(&td_batch, &mut self.twin_ws, grad);
            t.critic.commit_batch_stats(&self.twin_ws);
            let Twin {
                critic,
                critic_target,
                critic_opt,
            } = t;
            [self.finite[4], self.finite[5]] = adam_step(
                critic_opt,
                (critic, critic_target),
                grad,
                (policy_step, tau),
                self.finite[5],
            );
        }

        // 4. Actor step through the updated critic, 5b. and its target.
        let actor_loss = policy_step.then(|| {
            let loss = actor_loss_backward(
                actor,
                critic,
                &batch.obs,
                &mut self.ws,
                &mut self.actor_grad,
            );
            actor.commit_batch_stats(&self.ws.actor);
            loss
        });
        if policy_step && train_actor {
            let f = actor_opt.step_with_target(actor, &self.actor_grad, actor_target, tau);
            [self.finite[0], self.finite[2]] = [f.params, f.target];
        }

        let mut td_errors = self.ws.critic.td_error();
        if twin.is_some() {
            batch.td.clear();
            batch.td.extend(
                td_errors
                    .iter()
                    .zip(self.twin_ws.td_error())
                    .map(|(d1, d2)| if d2.abs() > d1.abs() { *d2 } else { *d1 }),
            );
            td_errors = &batch.td;
        }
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

/// Step 1: the minibatch into `batch`'s row-major buffers, observations normalised by
/// `norm` if there is one.
fn gather<const OBS: usize, const ACT: usize>(
    samples: &[Sample<OBS, ACT>],
    norm: Option<&ObsNorm>,
    batch: &mut Batch,
) {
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
        match norm {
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
}

/// TD3's target-policy smoothing: `out` = `action` (rows of `map`'s width) plus noise
/// `clip(σ·ε, −c, c)`, ε ~ N(0, 1) drawn row by row from `rng`, σ and c the fractions
/// of [`Td3Params`] times each action's half-range, clamped to the action bounds.
fn smooth(
    action: &[f32],
    map: &ScaledTanh,
    td3: Td3Params,
    rng: &mut impl Rng,
    out: &mut Vec<f32>,
) {
    out.clear();
    let width = map.scale.len().max(1);
    out.extend(action.iter().enumerate().map(|(j, a)| {
        let (scale, offset) = (map.scale[j % width], map.offset[j % width]);
        let z: f32 = rng.sample(StandardNormal);
        let clip = td3.noise_clip * scale;
        let noise = (td3.noise * scale * z).clamp(-clip, clip);
        (a + noise).clamp(offset - scale, offset + scale)
    }));
}

/// One critic's Adam step, its target following in the same pass when `with_target`;
/// whether the critic and its target are finite after it (`target_finite`, what the
/// target was, when it did not move).
fn adam_step(
    opt: &mut Adam,
    (critic, target): (&mut Critic, &mut Critic),
    grad: &CriticGrad,
    (with_target, tau): (bool, f32),
    target_finite: bool,
) -> [bool; 2] {
    if with_target {
        let f = opt.step_with_target(critic, grad, target, tau);
        [f.params, f.target]
    } else {
        [opt.step_finite(critic, grad), target_finite]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{CriticWorkspace, HiddenSizes};
    use perch_core::replay::Transition;
    use rand::SeedableRng;

    fn agent(target_range: Option<(f32, f32)>) -> Agent {
        agent_with(target_range, None)
    }

    fn agent_with(target_range: Option<(f32, f32)>, td3: Option<Td3Params>) -> Agent {
        let params = DdpgParams {
            gamma: 0.99,
            tau: 0.01,
            target_range,
            actor_opt: AdamConfig::default(),
            critic_opt: AdamConfig::default(),
            td3,
            batch_norm: false,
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

    /// A transition's TD error alone is the one the next update computes for it (with
    /// the clipped target), and asking for it changes nothing.
    #[test]
    fn one_transitions_td_error_is_the_updates() {
        for range in [Some((0.0, 100.0)), None] {
            let mut a = agent(range);
            let before = a.networks().critic.clone();
            let alone: Vec<f32> = samples()
                .iter()
                .map(|s| a.td_error(&s.transition))
                .collect();
            assert_eq!(a.networks().critic, before);
            for (s, want) in samples().iter().zip(&alone) {
                let mut b = agent(range);
                let step = b.update(std::slice::from_ref(s), false, true, &mut rng());
                let got = step.td_errors[0];
                assert!(
                    (got - want).abs() <= 1e-5 * want.abs().max(1.0),
                    "{got} {want}"
                );
            }
            // The first sample's target is clipped to 100 only with the range.
            assert_eq!(alone[0].abs() < 200.0, range.is_some(), "{alone:?}");
        }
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
            let step = a.update(&samples, true, true, &mut rng());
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
        a.update(&s, true, true, &mut rng());
        assert!(a.is_finite());
        s[0].transition.reward = f32::NAN;
        a.update(&s, false, true, &mut rng());
        let n = a.networks();
        assert!(!n.critic.is_finite() && !n.critic_target.is_finite());
        assert!(n.actor.is_finite() && n.actor_target.is_finite());
        assert!(!a.is_finite());
        // A fresh agent from the same networks scans them and agrees.
        let restored = Agent::from_networks(n.clone(), a.params);
        assert!(!restored.is_finite());
    }

    fn rng() -> rand_pcg::Pcg64 {
        rand_pcg::Pcg64::seed_from_u64(11)
    }

    /// Smoothing with no noise, so the target is exactly `r + γ(1 − d)·min(Q'₁, Q'₂)` at
    /// `μ'(s')`.
    const NO_NOISE: Td3Params = Td3Params {
        noise: 0.0,
        noise_clip: 0.0,
    };

    /// The bootstraps `Q'(s'_j, μ'(s'_j))` of the first and second target critics.
    fn target_qs(a: &Agent, samples: &[Sample<2, 1>]) -> [Vec<f32>; 2] {
        let n = a.networks();
        let next: Vec<f32> = samples.iter().flat_map(|s| s.transition.next_obs).collect();
        let mu = n
            .actor_target
            .forward(&next, &mut ActorWorkspace::new())
            .to_vec();
        let twin = n.twin.as_ref().expect("a TD3 agent");
        [&n.critic_target, &twin.critic_target]
            .map(|c| c.forward(&next, &mu, &mut CriticWorkspace::new()).to_vec())
    }

    #[test]
    fn td3_targets_bootstrap_from_the_smaller_target_critic() {
        let samples = samples();
        let mut a = agent_with(None, Some(NO_NOISE));
        let [q1, q2] = target_qs(&a, &samples);
        assert!(
            q1.iter().zip(&q2).any(|(a, b)| a != b),
            "the critics differ"
        );
        let n = a.networks().clone();
        let (obs, action): (Vec<f32>, Vec<f32>) = (
            samples.iter().flat_map(|s| s.transition.obs).collect(),
            samples.iter().flat_map(|s| s.transition.action).collect(),
        );
        let mut ws = CriticWorkspace::new();
        let q_now = n.critic.forward(&obs, &action, &mut ws).to_vec();
        let twin = n.twin.as_ref().expect("a TD3 agent");
        let q2_now = twin.critic.forward(&obs, &action, &mut ws).to_vec();
        let step = a.update(&samples, true, true, &mut rng());
        for (j, s) in samples.iter().enumerate() {
            let t = &s.transition;
            let nt = if t.terminated { 0.0 } else { 1.0 };
            let y = t.reward + 0.99 * nt * q1[j].min(q2[j]);
            // The priority's δ is the larger in magnitude of the two critics'.
            let (d1, d2) = (q_now[j] - y, q2_now[j] - y);
            let want = if d2.abs() > d1.abs() { d2 } else { d1 };
            assert_eq!(step.td_errors[j], want, "sample {j}");
        }
    }

    #[test]
    fn between_td3_policy_steps_only_the_critics_move() {
        let mut a = agent_with(None, Some(NO_NOISE));
        let before = a.networks().clone();
        let out = a.update(&samples(), true, false, &mut rng()).outcome;
        assert_eq!(out.actor_loss, None);
        let after = a.networks();
        assert_eq!(after.actor, before.actor);
        assert_eq!(after.actor_target, before.actor_target);
        assert_eq!(after.critic_target, before.critic_target);
        let (t0, t1) = (before.twin.as_ref(), after.twin.as_ref());
        assert_eq!(t1.map(|t| &t.critic_target), t0.map(|t| &t.critic_target));
        assert_ne!(after.critic, before.critic);
        assert_ne!(t1.map(|t| &t.critic), t0.map(|t| &t.critic));
        // A policy step moves the actor and every target.
        let out = a.update(&samples(), true, true, &mut rng()).outcome;
        assert!(out.actor_loss.is_some());
        let moved = a.networks();
        assert_ne!(moved.actor, before.actor);
        assert_ne!(moved.actor_target, before.actor_target);
        assert_ne!(moved.critic_target, before.critic_target);
        assert_ne!(
            moved.twin.as_ref().map(|t| &t.critic_target),
            t0.map(|t| &t.critic_target)
        );
    }

    #[test]
    fn ddpg_draws_no_random_number_and_td3_does() {
        for (td3, draws) in [(None, false), (Some(NO_NOISE), true)] {
            let mut a = agent_with(None, td3);
            let mut r = rng();
            a.update(&samples(), true, true, &mut r);
            assert_eq!(r != rng(), draws, "td3 {td3:?}");
        }
    }

    #[test]
    fn smoothing_noise_stays_in_its_band_and_the_action_in_its_bounds() {
        // Bounds [-3, 1]: half-range 2, centre -1; a clip of 0.25 is ±0.5.
        let map = ScaledTanh::from_bounds(&[-3.0], &[1.0]);
        let td3 = Td3Params {
            noise: 10.0,
            noise_clip: 0.25,
        };
        let action = [-1.0, 0.9, -2.9, 0.0];
        let (mut out, mut r) = (Vec::new(), rng());
        let mut spread = [f32::INFINITY, f32::NEG_INFINITY];
        for _ in 0..200 {
            smooth(&action, &map, td3, &mut r, &mut out);
            for (a, o) in action.iter().zip(&out) {
                assert!(
                    (o - a).abs() <= 0.5 + 1e-6 && (-3.0..=1.0).contains(o),
                    "{a} -> {o}"
                );
            }
            spread = [spread[0].min(out[0]), spread[1].max(out[0])];
        }
        // σ = 20 saturates the band: both edges are reached.
        assert_eq!(spread, [-1.5, -0.5]);
    }

    /// A checkpoint's networks must have a second critic exactly when the run is TD3.
    #[test]
    fn networks_check_requires_the_twin_exactly_for_td3() {
        let hidden = HiddenSizes { h1: 8, h2: 6 };
        let ddpg = agent(None).networks().clone();
        let td3 = agent_with(None, Some(NO_NOISE)).networks().clone();
        assert!(ddpg.check(2, 1, hidden, false).is_ok());
        assert!(td3.check(2, 1, hidden, true).is_ok());
        assert!(
            ddpg.check(2, 1, hidden, true)
                .unwrap_err()
                .contains("missing")
        );
        assert!(
            td3.check(2, 1, hidden, false)
                .unwrap_err()
                .contains("second critic")
        );
    }
}
