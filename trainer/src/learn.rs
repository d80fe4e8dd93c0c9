//! The learner: DDPG (or TD3) with prioritized replay, one environment step's worth at
//! a time.
//!
//! [`Learner::learning_step`] is the algorithm in one place: sample a minibatch by rank
//! (or uniformly), update critic and actor on it ([`Agent::update`] returns the TD
//! errors δ), give the sampled transitions their new priorities |δ| + ε, and sort the
//! heap on schedule. Around it, each a short function: how actions are chosen
//! ([`Learner::explore`]: uniform at random until learning starts, then μ(s) plus
//! Ornstein–Uhlenbeck noise), when learning starts ([`Learner::learning`]), β's schedule
//! ([`beta`]), the actor's warm-up ([`actor_trains`]) and TD3's delay ([`policy_step`]).
//! The ablations of prioritized replay act here too: a new transition's priority
//! ([`Learner::remember`]: the maximum, or its own |δ| + ε), the cap of terminal
//! transitions' priorities at the median, and uniform replay that over-samples them
//! ([`crate::terminals`]); at their defaults each leaves every bit as it was.
//!
//! Invariants: every random number comes from the learner's own streams (`explore_rng`
//! for actions and noise, `replay_rng` for sampling, `target_rng` for TD3's smoothing
//! noise, which DDPG never draws from), so a seed fixes the run; the
//! learner keeps no record of the run (counters and logs are the caller's) and no second
//! copy of δ (priorities are made from the update's own TD errors).

use crate::config::{Algo, InsertPriority, TrainConfig};
use crate::ddpg::{Agent, ObsNorm, UpdateOutcome};
use crate::error::Error;
use crate::terminals::{self, TerminalIndex};
use perch_core::noise::OrnsteinUhlenbeck;
use perch_core::replay::{HostReplay, ReplayKind, Sample, Transition};
use rand::RngCore;
use rand_pcg::Pcg64;

/// Smallest standard deviation an observation normalisation divides by.
pub const OBS_STD_FLOOR: f32 = 1e-3;

/// The learning agent, its replay, its exploration and their random streams.
pub(crate) struct Learner<const OBS: usize, const ACT: usize> {
    pub(crate) agent: Agent,
    pub(crate) replay: HostReplay<OBS, ACT>,
    pub(crate) noise: OrnsteinUhlenbeck<ACT>,
    pub(crate) explore_rng: Pcg64,
    pub(crate) replay_rng: Pcg64,
    pub(crate) target_rng: Pcg64,
    pub(crate) action_low: [f32; ACT],
    pub(crate) action_high: [f32; ACT],
    /// The last minibatch, in sample order.
    samples: Vec<Sample<OBS, ACT>>,
    slots: Vec<usize>,
    priorities: Vec<f32>,
    /// The terminal slots, kept only for `--terminal-oversample` (empty otherwise).
    terminals: TerminalIndex,
    /// The median's selection buffer (`--cap-terminal-priority`).
    scratch: Vec<f32>,
}

/// β, the exponent of the importance-sampling weights, after `total_steps` steps: linear
/// from `--beta0` to 1 over `--beta-steps` (which [`TrainConfig::resolved`] sets to the
/// task's fixed horizon; the step limit only for a configuration never resolved), then 1;
/// 0 throughout with `--is-weights false`.
pub(crate) fn beta(config: &TrainConfig, total_steps: u64) -> f32 {
    if !config.is_weights {
        return 0.0;
    }
    let horizon = config.beta_steps.unwrap_or(config.step_limit()).max(1) as f64;
    let frac = (total_steps as f64 / horizon).min(1.0);
    (config.beta0 + (1.0 - config.beta0) * frac) as f32
}

/// An exploring action: `mu` plus `noise`, each component clamped to its bounds. Training
/// episodes act so, and `perch eval --ou-sigma` acts as they do.
pub(crate) fn with_noise<const ACT: usize>(
    mu: &[f32],
    noise: &[f32; ACT],
    low: &[f32; ACT],
    high: &[f32; ACT],
) -> [f32; ACT] {
    let mut action = [0.0f32; ACT];
    for i in 0..ACT {
        action[i] = (mu[i] + noise[i]).clamp(low[i], high[i]);
    }
    action
}

/// Whether the actor (and its target) take a step in update `update` (from 0): not during
/// the critic-only warm-up of `--actor-delay` updates.
pub(crate) fn actor_trains(config: &TrainConfig, update: u64) -> bool {
    update >= config.actor_delay
}

/// Whether update `update` (from 0) is a policy step, in which the actor may step and
/// the targets follow: every update for DDPG; for TD3 every `--td3-delay`-th, from the
/// first.
pub(crate) fn policy_step(config: &TrainConfig, update: u64) -> bool {
    match config.algo {
        Algo::Ddpg => true,
        Algo::Td3 => update.is_multiple_of(config.td3_delay.unwrap_or(1).max(1)),
    }
}

impl<const OBS: usize, const ACT: usize> Learner<OBS, ACT> {
    /// A learner around its parts; the minibatch buffers are sized for `batch_size`.
    pub(crate) fn new(
        agent: Agent,
        replay: HostReplay<OBS, ACT>,
        noise: OrnsteinUhlenbeck<ACT>,
        [explore_rng, replay_rng, target_rng]: [Pcg64; 3],
        (action_low, action_high): ([f32; ACT], [f32; ACT]),
        batch_size: usize,
        oversample: bool,
    ) -> Self {
        let capacity = if oversample { replay.capacity() } else { 0 };
        Self {
            agent,
            replay,
            noise,
            explore_rng,
            replay_rng,
            target_rng,
            action_low,
            action_high,
            samples: vec![Sample::EMPTY; batch_size],
            slots: Vec::with_capacity(batch_size),
            priorities: Vec::with_capacity(batch_size),
            terminals: TerminalIndex::new(capacity),
            scratch: Vec::new(),
        }
    }

    /// Rebuilds what the learner derives from the replay's contents (after a restore).
    pub(crate) fn replay_restored(&mut self) {
        self.terminals.rebuild(&self.replay);
    }

    /// The buffer's lower median priority, if it holds anything.
    fn median_priority(&mut self) -> Option<f32> {
        let priorities = self.replay.heap_entries().iter().map(|e| e.priority);
        terminals::lower_median(priorities, &mut self.scratch)
    }

    /// Whether enough transitions are stored for updates to run: `--learning-starts`,
    /// and at least one minibatch.
    pub(crate) fn learning(&self, config: &TrainConfig) -> bool {
        self.replay.len() as u64 >= config.learning_starts.max(config.batch_size as u64)
    }

    /// The action to take in `obs`: uniform on the bounds until learning starts (with
    /// `--random-start`), then μ(s) plus OU noise (in action units), clamped to the bounds.
    pub(crate) fn explore(&mut self, config: &TrainConfig, obs: &[f32; OBS]) -> [f32; ACT] {
        let mut action = [0.0f32; ACT];
        let (low, high) = (&self.action_low, &self.action_high);
        if config.random_start && !self.learning(config) {
            for (i, a) in action.iter_mut().enumerate() {
                let u = (self.explore_rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32;
                *a = low[i] + u * (high[i] - low[i]);
            }
        } else {
            let noise = self.noise.sample(&mut self.explore_rng);
            action = with_noise(self.agent.act(obs), &noise, low, high);
        }
        action
    }

    /// Stores one transition: at the maximum priority, or with `--insert-priority td` at
    /// its own |δ| + ε from the critic and targets as they are; a terminal one capped at
    /// the buffer's median priority (of the priorities stored before it) with
    /// `--cap-terminal-priority`.
    ///
    /// # Errors
    /// perch-core's error if the priority is not finite (a non-finite δ).
    pub(crate) fn remember(
        &mut self,
        config: &TrainConfig,
        transition: Transition<OBS, ACT>,
    ) -> Result<(), Error> {
        let mut priority = match config.insert_priority {
            InsertPriority::Max => None,
            InsertPriority::Td => {
                Some(self.agent.td_error(&transition).abs() + config.priority_eps as f32)
            }
        };
        if config.cap_terminal_priority.is_some()
            && transition.terminated
            && let Some(median) = self.median_priority()
        {
            let p = priority.unwrap_or(self.replay.max_priority());
            priority = Some(p.min(median));
        }
        let slot = match priority {
            None => self.replay.push(transition),
            Some(p) => self.replay.push_with_priority(transition, p)?,
        };
        if config.terminal_oversample.is_some() {
            self.terminals.set(slot, transition.terminated);
        }
        Ok(())
    }

    /// With `--obs-norm`, freezes the normalisation on everything stored so far, once.
    pub(crate) fn freeze_obs_norm(&mut self, config: &TrainConfig) {
        if config.obs_norm && self.agent.obs_norm().is_none() {
            let rows = self.replay.transitions().iter().map(|t| &t.obs[..]);
            let norm = ObsNorm::from_rows(rows, OBS, OBS_STD_FLOOR);
            self.agent.set_obs_norm(Some(norm));
        }
    }

    /// One learning step, the `update`-th (from 0) of a run at `total_steps` steps.
    ///
    /// # Errors
    /// [`Error::NonFinite`] if the update produced a non-finite loss or parameter;
    /// perch-core's error if the replay refuses an operation.
    pub(crate) fn learning_step(
        &mut self,
        config: &TrainConfig,
        total_steps: u64,
        update: u64,
    ) -> Result<UpdateOutcome, Error> {
        // 1. A minibatch: by rank with IS weights (S·P(j))^−β, or uniformly (weights 1).
        //    With `--terminal-oversample F`: uniformly, falls F times as likely.
        let beta = beta(config, total_steps);
        match config.terminal_oversample {
            None => self
                .replay
                .sample(&mut self.replay_rng, beta, &mut self.samples)?,
            Some(factor) => terminals::sample_oversampled(
                &self.replay,
                &self.terminals,
                factor,
                &mut self.replay_rng,
                &mut self.samples,
            )?,
        }
        // 2. The DDPG (TD3) update on it: critic(s), then the actor unless still warming
        //    up (or between TD3's delayed steps); it returns the minibatch's TD errors δ_j.
        let step = self.agent.update(
            &self.samples,
            actor_trains(config, update),
            policy_step(config, update),
            &mut self.target_rng,
        );
        let out = step.outcome;
        let actor_ok = out.actor_loss.is_none_or(f32::is_finite);
        if !(out.critic_loss.is_finite() && actor_ok && step.finite) {
            // The trainer, which knows the run folder, says whether it holds a checkpoint.
            return Err(Error::NonFinite {
                update: update + 1,
                checkpoint: false,
            });
        }
        // 3. New priorities |δ| + ε for the sampled slots.
        let eps = config.priority_eps as f32;
        self.slots.clear();
        self.priorities.clear();
        for (s, d) in self.samples.iter().zip(step.td_errors) {
            self.slots.push(s.slot);
            self.priorities.push(d.abs() + eps);
        }
        //    With `--cap-terminal-priority`: the falls' at most the median before the write.
        let falls = self.samples.iter().any(|s| s.transition.terminated);
        if config.cap_terminal_priority.is_some()
            && falls
            && let Some(median) = self.median_priority()
        {
            let terminal = self.samples.iter().map(|s| s.transition.terminated);
            terminals::cap_terminals(&mut self.priorities, terminal, median);
        }
        // 4. Prioritized replay keeps them: rank-based in its heap, sorted exactly on
        //    schedule; proportional in its heap and sum tree (exact after every update,
        //    so never sorted).
        match config.replay {
            ReplayKind::Rank => {
                self.replay
                    .update_priorities(&self.slots, &self.priorities)?;
                let every = config.rebalance_every.unwrap_or(0);
                if every > 0 && (update + 1).is_multiple_of(every) {
                    self.replay.rebalance();
                }
            }
            ReplayKind::Proportional => {
                self.replay
                    .update_priorities(&self.slots, &self.priorities)?;
            }
            ReplayKind::Uniform => {}
        }
        Ok(out)
    }

    /// The last learning step's minibatch, in sample order.
    pub(crate) fn minibatch(&self) -> &[Sample<OBS, ACT>] {
        &self.samples
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TerminalCap;
    use crate::ddpg::DdpgParams;
    use crate::nn::{AdamConfig, HiddenSizes};
    use perch_core::noise::OuParams;
    use perch_core::replay::ReplayParams;
    use rand::SeedableRng;

    fn learner(kind: ReplayKind, capacity: usize) -> Learner<2, 1> {
        let params = DdpgParams {
            gamma: 0.99,
            tau: 0.01,
            target_range: Some((0.0, 100.0)),
            actor_opt: AdamConfig::default(),
            critic_opt: AdamConfig::default(),
            td3: None,
            batch_norm: false,
        };
        let mut rng = Pcg64::seed_from_u64(5);
        let hidden = HiddenSizes { h1: 8, h2: 6 };
        let agent = Agent::new(2, &[-1.0], &[1.0], hidden, params, &mut rng);
        let replay_params = ReplayParams {
            kind,
            ..ReplayParams::DEFAULT
        };
        let replay = HostReplay::with_capacity(replay_params, capacity).unwrap();
        let noise = OrnsteinUhlenbeck::new(OuParams::default()).unwrap();
        let rngs = [1, 2, 3].map(Pcg64::seed_from_u64);
        Learner::new(agent, replay, noise, rngs, ([-1.0], [1.0]), 4, false)
    }

    fn transition(i: usize, terminated: bool) -> Transition<2, 1> {
        Transition {
            obs: [i as f32 / 10.0, 0.5],
            action: [0.25],
            reward: 1.0 + i as f32,
            next_obs: [i as f32 / 10.0 + 0.1, 0.4],
            terminated,
        }
    }

    /// `--insert-priority td` pushes each transition at its own |δ| + ε (not the
    /// maximum); `max` keeps the maximum.
    #[test]
    fn insertion_at_td_pushes_each_transitions_own_td_error() {
        let config = TrainConfig {
            insert_priority: InsertPriority::Td,
            priority_eps: 1e-3,
            ..TrainConfig::default()
        };
        let mut l = learner(ReplayKind::Rank, 16);
        for i in 0..6 {
            let t = transition(i, i == 3);
            let want = l.agent.td_error(&t).abs() + 1e-3;
            l.remember(&config, t).unwrap();
            assert_eq!(l.replay.priority(i).unwrap(), want, "slot {i}");
        }
        let priorities: Vec<f32> = (0..6).map(|i| l.replay.priority(i).unwrap()).collect();
        assert!(priorities.iter().all(|&p| p != 1.0), "{priorities:?}");
        let mut max = learner(ReplayKind::Rank, 16);
        for i in 0..6 {
            max.remember(&TrainConfig::default(), transition(i, false))
                .unwrap();
            assert_eq!(max.replay.priority(i).unwrap(), 1.0);
        }
    }

    /// `--cap-terminal-priority median` holds a fall's priority to the lower median of
    /// those stored, on insertion; the others keep theirs.
    #[test]
    fn a_falls_priority_is_capped_at_the_median() {
        let config = TrainConfig {
            cap_terminal_priority: Some(TerminalCap::Median),
            ..TrainConfig::default()
        };
        let mut l = learner(ReplayKind::Rank, 16);
        for i in 0..4 {
            l.remember(&config, transition(i, false)).unwrap();
        }
        l.replay
            .update_priorities(&[0, 1, 2, 3], &[4.0, 0.5, 2.0, 1.0])
            .unwrap();
        // Sorted: 0.5, 1, 2, 4; the lower median is 1.
        l.remember(&config, transition(4, true)).unwrap();
        assert_eq!(l.replay.priority(4).unwrap(), 1.0);
        l.remember(&config, transition(5, false)).unwrap();
        assert_eq!(
            l.replay.priority(5).unwrap(),
            4.0,
            "not a fall: the maximum"
        );
        let mut uncapped = learner(ReplayKind::Rank, 16);
        uncapped
            .remember(&TrainConfig::default(), transition(0, true))
            .unwrap();
        uncapped.replay.update_priority(0, 4.0).unwrap();
        uncapped
            .remember(&TrainConfig::default(), transition(1, true))
            .unwrap();
        assert_eq!(uncapped.replay.priority(1).unwrap(), 4.0);
    }

    #[test]
    fn without_is_weights_beta_is_zero_throughout() {
        let on = TrainConfig::default().resolved();
        let off = TrainConfig {
            is_weights: false,
            ..on.clone()
        };
        // The pendulum's horizon, 400,000 steps, whatever the 1.5 M budget.
        assert_eq!(beta(&on, 0), 0.5);
        assert_eq!(beta(&on, 200_000), 0.75);
        assert!(beta(&on, 399_999) < 1.0);
        assert_eq!(beta(&on, 400_000), 1.0);
        assert!(beta(&on, on.step_limit()) == 1.0);
        for t in [0, 1_000, on.step_limit()] {
            assert_eq!(beta(&off, t), 0.0);
        }
        // A fixed horizon does not move with the budget.
        let fixed = |max_steps| {
            TrainConfig {
                beta_steps: Some(100_000),
                max_steps: Some(max_steps),
                ..TrainConfig::default()
            }
            .resolved()
        };
        assert_eq!(
            beta(&fixed(400_000), 50_000),
            beta(&fixed(1_000_000), 50_000)
        );
        assert_eq!(beta(&fixed(400_000), 50_000), 0.75);
    }
}
