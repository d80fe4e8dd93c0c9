//! Every hyperparameter of a training run, in one documented struct that is at once the
//! `perch train` flags (clap) and the run's `config.json` (serde).
//!
//! Invariant: a [`TrainConfig`] that passed [`TrainConfig::validate`] can be trained
//! without any further argument checks. Learning rates and L2 come from the preset
//! unless a flag overrides them; [`TrainConfig::resolved`] fills them in, and the
//! resolved values are what `config.json` records.

use crate::error::Error;
use crate::nn::HiddenSizes;
use clap::{Args, ValueEnum};
use perch_core::replay::{ReplayKind, WeightNorm};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The largest replay `--buffer-size` allows: 100 times the paper's largest, and a
/// bound on the memory a configuration (a flag or a checkpoint's) can ask for.
pub const MAX_BUFFER_SIZE: usize = 100_000_000;

/// The `perch train` flags that set how prioritized replay samples and weights; uniform
/// replay reads none of them, so `perch train` refuses them with `--replay uniform`, and
/// `perch experiment` as extra train flags (they would reach its uniform runs too).
pub const PRIORITIZED_ONLY: [&str; 7] = [
    "--alpha",
    "--beta0",
    "--beta-steps",
    "--is-weights",
    "--is-norm",
    "--priority-eps",
    "--rebalance-every",
];

/// Learning-rate presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Hou et al. (2017): critic 1e-4, actor 1e-3, no critic L2.
    Paper,
    /// Lillicrap et al. (2015): actor 1e-4, critic 1e-3, critic L2 1e-2.
    Lillicrap,
}

/// The learning algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// DDPG (Lillicrap et al. 2015), the paper's.
    #[default]
    Ddpg,
    /// TD3 (Fujimoto et al. 2018): DDPG with twin critics (the smaller target Q),
    /// target-policy smoothing and delayed actor and target updates.
    Td3,
}

impl Preset {
    /// The task's default: the paper's on the paper's pendulum, Lillicrap et al.'s (whose
    /// low-dimensional tasks these are) on the others.
    pub fn of_task(task: perch_tasks::Task) -> Self {
        use perch_tasks::Task;
        match task {
            Task::InvertedPendulum => Self::Paper,
            Task::InvertedDoublePendulum | Task::Hopper => Self::Lillicrap,
        }
    }

    /// The actor learning rate `task` trains with when neither `--preset` nor
    /// `--actor-lr` is given, where its default preset's does not serve: on the double
    /// pendulum 1e-5, a tenth of Lillicrap's, at which DDPG reaches the ceiling and holds
    /// it, where at 1e-4 most runs reach it and fall away again (docs/tasks.md).
    pub fn task_actor_lr(task: perch_tasks::Task) -> Option<f64> {
        use perch_tasks::Task;
        match task {
            Task::InvertedDoublePendulum => Some(1e-5),
            Task::InvertedPendulum | Task::Hopper => None,
        }
    }
}

/// The `perch train` configuration.
#[derive(Debug, Clone, PartialEq, Args, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Task to learn (`perch tasks` lists them; docs/tasks.md).
    #[arg(long, default_value = "inverted-pendulum")]
    pub task: String,
    /// Replay buffer: rank-based prioritized, uniform, or proportional prioritized (sum
    /// tree; not in the experiment grids, which compare rank-based with uniform).
    #[arg(long, value_enum, default_value_t = ReplayKind::Rank)]
    pub replay: ReplayKind,
    /// Seed of every random number in the run (networks, noise, replay, resets).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run folder, new or empty (default: runs/{task}__{replay}__{seed}__{unix_time}).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Stop after this many episodes if not solved [default: the task's: 3000 for
    /// inverted-pendulum, 1000000 (no limit) for the others].
    #[arg(long)]
    pub max_episodes: Option<u64>,
    /// Stop after this many environment steps if not solved [default: the task's,
    /// `perch tasks` lists them].
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Learning algorithm. TD3's own settings are the three `--td3-*` flags; every other
    /// flag means what it means for DDPG.
    #[arg(long, value_enum, default_value_t = Algo::Ddpg)]
    // Absent from the config.json of runs made before the flag existed: DDPG.
    #[serde(default)]
    pub algo: Algo,
    /// TD3's target-policy smoothing: the standard deviation of the Gaussian noise added
    /// to μ'(s') in the TD target, as a fraction of each action's half-range [default
    /// with --algo td3: 0.2, Fujimoto et al.'s].
    #[arg(long)]
    #[serde(default)]
    pub td3_noise: Option<f64>,
    /// TD3's bound on that noise, as a fraction of each action's half-range [default with
    /// --algo td3: 0.5].
    #[arg(long)]
    #[serde(default)]
    pub td3_noise_clip: Option<f64>,
    /// TD3's delay: the actor and all target networks take a step every this many
    /// critic updates [default with --algo td3: 2].
    #[arg(long)]
    #[serde(default)]
    pub td3_delay: Option<u64>,
    /// Learning-rate preset; the flags below override single values [default: the
    /// task's: paper for inverted-pendulum, lillicrap for the others, which learn the
    /// double pendulum far faster than the paper's rates, there with the actor's at 1e-5,
    /// which holds what 1e-4 reaches; docs/tasks.md].
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// Actor learning rate (Adam) (default: the preset's).
    #[arg(long)]
    pub actor_lr: Option<f64>,
    /// Critic learning rate (Adam) (default: the preset's).
    #[arg(long)]
    pub critic_lr: Option<f64>,
    /// L2 weight decay on the critic's weights (default: the preset's).
    #[arg(long)]
    pub critic_l2: Option<f64>,
    /// Hidden layer sizes of actor and critic, `H1,H2` (microcontrollers: 64,64).
    #[arg(long, value_parser = parse_hidden, default_value = "400,300")]
    pub hidden: HiddenSizes,
    /// Discount factor γ.
    #[arg(long, default_value_t = 0.99)]
    pub gamma: f64,
    /// Soft target-update rate τ.
    #[arg(long, default_value_t = 0.01)]
    pub tau: f64,
    /// Clip every TD target to the range of returns the task's rewards allow,
    /// `[r_min / (1 − γ), r_max / (1 − γ)]` (0 to 100 for the pendulum at γ = 0.99). A
    /// value outside it is an estimation error by construction; clipping stops the
    /// critic's overestimation from feeding on itself through the bootstrap (the ablation
    /// grid's measurement: docs/engineering-notes.md).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    // Absent from the config.json of runs made before the flag existed: those ran
    // unclipped, so it reads as false.
    #[serde(default)]
    pub clip_targets: bool,
    /// Minibatch size (also the number K of rank segments).
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    /// Replay capacity in transitions.
    #[arg(long, default_value_t = 10_000)]
    pub buffer_size: usize,
    /// Transitions stored before the first update, and at least --batch-size (then one
    /// update per step).
    #[arg(long, default_value_t = 1_000)]
    pub learning_starts: u64,
    /// Critic-only updates before the actor's first step: the actor and its target stay
    /// at their initial weights until the critic has had this many updates, so the
    /// actor never follows the gradient of a critic that has learnt nothing yet (the
    /// ablation grid's measurement: docs/engineering-notes.md).
    #[arg(long, default_value_t = 1_000)]
    pub actor_delay: u64,
    /// Act uniformly at random until learning starts (instead of the initial policy
    /// plus noise), so the first updates see actions across the whole range.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub random_start: bool,
    /// Batch normalisation (Lillicrap et al. 2015, §7): on the state input and the actor's
    /// hidden layers and the critic's first (before the action joins); by the batch in
    /// updates, by running statistics when acting, in the targets and, folded into the
    /// dense layers, in the exported blob.
    #[arg(long = "batch-norm", num_args = 0..=1, default_value_t = false, default_missing_value = "true", action = clap::ArgAction::Set)]
    #[serde(default)]
    pub batch_norm: bool,
    /// Ornstein–Uhlenbeck mean-reversion rate θ.
    #[arg(long, default_value_t = 0.15)]
    pub ou_theta: f64,
    /// Ornstein–Uhlenbeck volatility σ (in action units).
    #[arg(long, default_value_t = 0.2)]
    pub ou_sigma: f64,
    /// Ornstein–Uhlenbeck time step per environment step (1: x ← x + θ(μ−x) + σ·N(0,1),
    /// the form of Lillicrap et al.'s implementation).
    #[arg(long, default_value_t = 1.0)]
    pub ou_dt: f64,
    /// Normalise observations: the mean and standard deviation of the observations
    /// stored before learning starts are frozen into a map that both networks see and
    /// the exported blob carries. Off by default: statistics frozen from the short
    /// pre-learning episodes misdescribe the states a good policy reaches later (the
    /// ablation grid's measurement: docs/engineering-notes.md).
    #[arg(long = "obs-norm", num_args = 0..=1, default_value_t = false, default_missing_value = "true", action = clap::ArgAction::Set)]
    pub obs_norm: bool,
    /// Priority exponent α of prioritized replay (of the ranks, or of the priorities for
    /// proportional).
    #[arg(long, default_value_t = 0.7)]
    pub alpha: f64,
    /// Initial importance-sampling exponent β0, annealed linearly to 1.
    #[arg(long, default_value_t = 0.5)]
    pub beta0: f64,
    /// Environment steps over which β goes from β0 to 1: β at step t is
    /// β0 + (1 − β0) · min(1, t / --beta-steps). The default is the task's fixed horizon
    /// (`perch tasks`; 400,000 for the pendulum), not --max-steps, so the budget never
    /// changes a run's schedule.
    #[arg(long)]
    pub beta_steps: Option<u64>,
    /// Importance-sampling weights: with `false`, β = 0 at every step (every weight 1),
    /// whatever --beta0 and --beta-steps say; prioritized replay then samples as with
    /// `true` but corrects nothing (the ablation of the IS correction).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    // Absent from the config.json of runs made before the flag existed: weighted.
    #[serde(default = "yes")]
    pub is_weights: bool,
    /// The priority a new transition enters prioritized replay with: `max`, the current
    /// maximum (Schaul et al.), or `td`, its own |δ| + --priority-eps from the critic
    /// and targets at push time (the TD target clipped as in the updates). DDPG only.
    #[arg(long, value_enum, default_value_t = InsertPriority::Max)]
    // Absent from the config.json of runs made before the flag existed: the maximum.
    #[serde(default)]
    pub insert_priority: InsertPriority,
    /// Cap the priority of every terminal transition (a fall) at the buffer's median
    /// priority, on insertion and on every update (prioritized replay only): the lower
    /// median, the ⌈n/2⌉-th smallest of the n stored priorities before the write,
    /// found by selection on a copy, O(n) per minibatch or push that holds a terminal
    /// transition.
    #[arg(long, value_enum)]
    #[serde(default)]
    pub cap_terminal_priority: Option<TerminalCap>,
    /// Uniform replay that draws each terminal transition F times as often as each
    /// other one: every draw picks slot j with probability w_j / Σw, w_j = F for a
    /// terminal transition and 1 otherwise, independently, with IS weights 1 (uniform
    /// replay only; F > 0).
    #[arg(long, value_name = "F")]
    #[serde(default)]
    pub terminal_oversample: Option<f64>,
    /// Added to |δ| when it becomes a priority.
    #[arg(long, default_value_t = 1e-6)]
    pub priority_eps: f64,
    /// Sort the priority heap exactly every this many updates (0: never) [default:
    /// max(1000, --buffer-size / --batch-size)]. Between sorts the heap's order only
    /// approximates the ranks. The default sorts at most once per buffer's worth of
    /// rewritten priorities (N/K updates of K each), so an exact sort's O(N log N) costs
    /// O(K log N) per update, the order of a minibatch's own heap work, at any size.
    #[arg(long)]
    pub rebalance_every: Option<u64>,
    /// Normaliser of the importance-sampling weights.
    #[arg(long, value_enum, default_value_t = WeightNorm::Batch)]
    pub is_norm: WeightNorm,
    /// Average return over the last `--solve-window` episodes that counts as solved
    /// [default: the task's, Gymnasium's reward_threshold; `perch tasks` lists them].
    #[arg(long)]
    pub solve_threshold: Option<f64>,
    /// Episodes averaged for the solve criterion.
    #[arg(long, default_value_t = 100)]
    pub solve_window: usize,
    /// Stop when solved. With `false` the run notes its first solve (summary.json's
    /// solved_episode and solved_steps) and trains on to --max-steps or --max-episodes.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    // Absent from the config.json of runs made before the flag existed: those stopped.
    #[serde(default = "stops_at_solve")]
    pub stop_at_solve: bool,
    /// Evaluate the actor without noise every this many environment steps (0: never),
    /// on --eval-episodes episodes of their own environment, written to evals.csv; with
    /// it, best.perch is the actor of the best evaluation.
    #[arg(long, default_value_t = 0)]
    pub eval_every: u64,
    /// Episodes per evaluation (the same start states every time).
    #[arg(long, default_value_t = 10)]
    pub eval_episodes: u64,
    /// Write a checkpoint every this many episodes (0: only at the end).
    #[arg(long, default_value_t = 25)]
    pub checkpoint_every: u64,
    /// Print a progress line every this many episodes when stdout is not a terminal.
    #[arg(long, default_value_t = 10)]
    pub log_every: u64,
    /// Threads that share each update's products and Adam passes (1 to four per core).
    /// The results are the same bits for every count, so this is not part of the
    /// configuration: config.json and the checkpoint leave it out, summary.json records
    /// the count used, and a resumed run uses the --threads given with --resume. For
    /// several runs on a few cores, `perch experiment --jobs` (one run per core) uses
    /// them better than threads within each run.
    #[arg(long, default_value_t = 1)]
    #[serde(skip, default = "one_thread")]
    pub threads: usize,
}

fn one_thread() -> usize {
    1
}

/// What a `config.json` without a boolean setting that defaults to on did: on.
fn yes() -> bool {
    true
}

/// The priority of a new transition in prioritized replay (`--insert-priority`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InsertPriority {
    /// The current maximum priority (Schaul et al. 2016, §3.3).
    #[default]
    Max,
    /// The transition's own |δ| + ε, computed on insertion.
    Td,
}

/// The cap of terminal transitions' priorities (`--cap-terminal-priority`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TerminalCap {
    /// The buffer's lower median priority.
    Median,
}

/// What a `config.json` without `stop_at_solve` did: stop at the solve.
fn stops_at_solve() -> bool {
    true
}

/// Fewest updates between two exact sorts of the priority heap by default.
pub const DEFAULT_REBALANCE_EVERY: u64 = 1_000;

/// `command` with every option that takes a value (its subcommands' too) taking a
/// negative number as one, so `--gamma -0.5` reaches the range check that names the flag
/// instead of being read as a flag `-0`.
pub fn negative_values(command: clap::Command) -> clap::Command {
    command
        .mut_args(|a| {
            let takes = a.get_action().takes_values();
            if takes {
                a.allow_negative_numbers(true)
            } else {
                a
            }
        })
        .mut_subcommands(negative_values)
}

/// `--rebalance-every`'s default for a replay of `buffer_size` and minibatches of
/// `batch_size`: one sort per buffer's worth of rewritten priorities, at least
/// [`DEFAULT_REBALANCE_EVERY`] updates apart.
pub fn default_rebalance_every(buffer_size: usize, batch_size: usize) -> u64 {
    ((buffer_size / batch_size.max(1)) as u64).max(DEFAULT_REBALANCE_EVERY)
}

fn parse_hidden(s: &str) -> Result<HiddenSizes, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [a, b] = parts.as_slice() else {
        return Err(format!("expected two sizes H1,H2, got '{s}'"));
    };
    let size = |t: &str| match t.parse::<usize>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(format!("'{t}' is not a positive layer size")),
    };
    Ok(HiddenSizes {
        h1: size(a)?,
        h2: size(b)?,
    })
}

impl TrainConfig {
    /// The step limit (`--max-steps`, the task's once [resolved](Self::resolved)).
    pub fn step_limit(&self) -> u64 {
        self.max_steps.unwrap_or(u64::MAX)
    }

    /// The episode limit (`--max-episodes`, the task's once [resolved](Self::resolved)).
    pub fn episode_limit(&self) -> u64 {
        self.max_episodes.unwrap_or(u64::MAX)
    }

    /// The configuration with the preset's learning rates and L2 filled in (with the
    /// task's own actor rate, [`Preset::task_actor_lr`], when no preset was given).
    pub fn resolved(mut self) -> Self {
        let task = perch_tasks::Task::from_name(&self.task).ok();
        let task_default = self.preset.is_none();
        let preset = *self
            .preset
            .get_or_insert(task.map_or(Preset::Paper, Preset::of_task));
        let (mut actor, critic, l2) = match preset {
            Preset::Paper => (1e-3, 1e-4, 0.0),
            Preset::Lillicrap => (1e-4, 1e-3, 1e-2),
        };
        if let Some(lr) = task
            .filter(|_| task_default)
            .and_then(Preset::task_actor_lr)
        {
            actor = lr;
        }
        self.actor_lr.get_or_insert(actor);
        self.critic_lr.get_or_insert(critic);
        self.critic_l2.get_or_insert(l2);
        if let Some(task) = task {
            let spec = task.spec();
            self.solve_threshold.get_or_insert(spec.solve_threshold);
            self.max_steps.get_or_insert(spec.default_max_steps);
            self.max_episodes.get_or_insert(spec.default_max_episodes);
            self.beta_steps.get_or_insert(spec.default_beta_steps);
        }
        if self.algo == Algo::Td3 {
            self.td3_noise.get_or_insert(0.2);
            self.td3_noise_clip.get_or_insert(0.5);
            self.td3_delay.get_or_insert(2);
        }
        self.beta_steps.get_or_insert(self.step_limit());
        self.rebalance_every
            .get_or_insert(default_rebalance_every(self.buffer_size, self.batch_size));
        self
    }

    /// Settings of a [resolved](Self::resolved) configuration that are valid but can never
    /// take effect within the run's limits, one sentence each, for a warning before the
    /// run starts (none for a configuration whose every setting can act).
    pub fn unreachable(&self) -> Vec<String> {
        let mut said = Vec::new();
        let steps = self.step_limit();
        if self.eval_every > steps {
            said.push(format!(
                "--eval-every {} is beyond --max-steps {steps}: no evaluation will run, and \
                 best.perch will be the final policy",
                self.eval_every
            ));
        }
        // Updates start once the replay holds both (counted after each step's push).
        let first_update = self.learning_starts.max(self.batch_size as u64);
        if first_update > steps {
            said.push(format!(
                "--learning-starts {} and --batch-size {} need {first_update} transitions, more \
                 than --max-steps {steps}: the networks will never be updated",
                self.learning_starts, self.batch_size
            ));
        }
        let episodes = self.episode_limit();
        if self.solve_window as u64 > episodes {
            said.push(format!(
                "--solve-window {} is longer than --max-episodes {episodes}: the run can never \
                 count as solved",
                self.solve_window
            ));
        }
        said
    }

    /// Checks every value before any work starts; the error names the flag.
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |flag: &'static str, why: String| Err(Error::InvalidConfig { flag, why });
        crate::nn::pool::check(self.threads)?;
        for (flag, lr) in [
            ("--actor-lr", self.actor_lr),
            ("--critic-lr", self.critic_lr),
        ] {
            if let Some(lr) = lr
                && !(lr > 0.0 && lr.is_finite())
            {
                return bad(flag, format!("must be a positive number, got {lr}"));
            }
        }
        if let Some(l2) = self.critic_l2
            && !(l2 >= 0.0 && l2.is_finite())
        {
            return bad("--critic-l2", format!("must be >= 0, got {l2}"));
        }
        self.validate_td3()?;
        self.validate_ablations()?;
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("--tau", format!("must be in (0, 1], got {}", self.tau));
        }
        if !(self.gamma >= 0.0 && self.gamma < 1.0) {
            return bad("--gamma", format!("must be in [0, 1), got {}", self.gamma));
        }
        if !(0.0..=1.0).contains(&self.alpha) {
            return bad("--alpha", format!("must be in [0, 1], got {}", self.alpha));
        }
        if !(0.0..=1.0).contains(&self.beta0) {
            return bad("--beta0", format!("must be in [0, 1], got {}", self.beta0));
        }
        if !(self.priority_eps >= 0.0 && self.priority_eps.is_finite()) {
            return bad(
                "--priority-eps",
                format!("must be >= 0, got {}", self.priority_eps),
            );
        }
        validate_ou(self.ou_theta, self.ou_sigma, self.ou_dt)?;
        if self.batch_size == 0 {
            return bad("--batch-size", "must be at least 1".into());
        }
        if self.buffer_size == 0 || self.buffer_size > MAX_BUFFER_SIZE {
            return bad(
                "--buffer-size",
                format!("must be in 1..={MAX_BUFFER_SIZE}, got {}", self.buffer_size),
            );
        }
        if self.batch_size > self.buffer_size {
            return bad(
                "--batch-size",
                format!(
                    "{} is larger than the replay (--buffer-size {})",
                    self.batch_size, self.buffer_size
                ),
            );
        }
        if self.learning_starts > self.buffer_size as u64 {
            return bad(
                "--learning-starts",
                format!(
                    "{} is larger than the replay (--buffer-size {}): learning would never start",
                    self.learning_starts, self.buffer_size
                ),
            );
        }
        let shipped = perch_core::shipped::SHIPPED_HIDDEN;
        if !shipped.contains(&(self.hidden.h1, self.hidden.h2)) {
            let list: Vec<String> = shipped.iter().map(|(a, b)| format!("{a},{b}")).collect();
            return bad(
                "--hidden",
                format!(
                    "{},{} is not a size the deployed actor ships; use one of {}",
                    self.hidden.h1,
                    self.hidden.h2,
                    list.join(" ")
                ),
            );
        }
        if self.solve_window == 0 {
            return bad("--solve-window", "must be at least 1".into());
        }
        if !self.solve_threshold.is_none_or(f64::is_finite) {
            return bad("--solve-threshold", "must be a finite number".into());
        }
        if self.eval_every > 0 && self.eval_episodes == 0 {
            return bad(
                "--eval-episodes",
                "must be at least 1 with --eval-every".into(),
            );
        }
        if self.max_episodes == Some(0) {
            return bad("--max-episodes", "must be at least 1".into());
        }
        if self.max_steps == Some(0) {
            return bad("--max-steps", "must be at least 1".into());
        }
        perch_tasks::Task::from_name(&self.task)
            .map(drop)
            .map_err(Error::Task)
    }
}

impl TrainConfig {
    /// TD3's flags: only with `--algo td3`, each in range.
    fn validate_td3(&self) -> Result<(), Error> {
        let bad = |flag: &'static str, why: String| Err(Error::InvalidConfig { flag, why });
        if self.algo != Algo::Td3 {
            let given = [
                ("--td3-noise", self.td3_noise.is_some()),
                ("--td3-noise-clip", self.td3_noise_clip.is_some()),
                ("--td3-delay", self.td3_delay.is_some()),
            ];
            if let Some((flag, _)) = given.iter().find(|(_, g)| *g) {
                return bad(flag, "is a TD3 setting; it needs --algo td3".into());
            }
            return Ok(());
        }
        for (flag, v) in [
            ("--td3-noise", self.td3_noise),
            ("--td3-noise-clip", self.td3_noise_clip),
        ] {
            if let Some(v) = v
                && !(v >= 0.0 && v.is_finite())
            {
                return bad(flag, format!("must be a number >= 0, got {v}"));
            }
        }
        if self.td3_delay == Some(0) {
            return bad("--td3-delay", "must be at least 1".into());
        }
        Ok(())
    }
}

impl TrainConfig {
    /// The ablation settings: each only where it means something.
    fn validate_ablations(&self) -> Result<(), Error> {
        let bad = |flag: &'static str, why: String| Err(Error::InvalidConfig { flag, why });
        let prioritized = self.replay != ReplayKind::Uniform;
        if self.insert_priority == InsertPriority::Td && !prioritized {
            return bad(
                "--insert-priority",
                "td sets a priority; it needs a prioritized --replay".into(),
            );
        }
        if self.insert_priority == InsertPriority::Td && self.algo != Algo::Ddpg {
            return bad("--insert-priority", "td needs --algo ddpg".into());
        }
        if self.cap_terminal_priority.is_some() && !prioritized {
            return bad(
                "--cap-terminal-priority",
                "caps priorities; it needs a prioritized --replay".into(),
            );
        }
        if let Some(f) = self.terminal_oversample {
            if self.replay != ReplayKind::Uniform {
                return bad(
                    "--terminal-oversample",
                    "is a uniform-replay setting; it needs --replay uniform".into(),
                );
            }
            if !(f > 0.0 && f.is_finite()) {
                return bad(
                    "--terminal-oversample",
                    format!("must be a positive number, got {f}"),
                );
            }
        }
        Ok(())
    }
}

impl Default for TrainConfig {
    /// The `perch train` defaults: exactly what the command line gives with no flags.
    fn default() -> Self {
        use clap::Parser;
        #[derive(Parser)]
        struct Flags {
            #[command(flatten)]
            config: TrainConfig,
        }
        Flags::parse_from(["perch"]).config
    }
}

/// Checks Ornstein–Uhlenbeck parameters as the flags `--ou-theta`, `--ou-sigma` and
/// `--ou-dt` give them (of `perch train` and of `perch eval`): finite, θ and σ ≥ 0, dt > 0,
/// representable in the f32 the noise runs in, and θ·dt < 2 (where the Euler step stops
/// diverging). The error names the flag.
pub fn validate_ou(theta: f64, sigma: f64, dt: f64) -> Result<(), Error> {
    let bad = |flag: &'static str, why: String| Err(Error::InvalidConfig { flag, why });
    if !(theta >= 0.0 && theta.is_finite()) {
        return bad("--ou-theta", format!("must be >= 0, got {}", theta));
    }
    if !(dt > 0.0 && dt.is_finite()) {
        return bad("--ou-dt", format!("must be > 0, got {}", dt));
    }
    if !(sigma >= 0.0 && sigma.is_finite()) {
        return bad("--ou-sigma", format!("must be >= 0, got {}", sigma));
    }
    // The noise runs in f32: a value that is finite here but not there is refused by
    // its own flag, not by the noise's constructor in the middle of a run.
    for (flag, v) in [
        ("--ou-theta", theta),
        ("--ou-dt", dt),
        ("--ou-sigma", sigma),
    ] {
        if !(v as f32).is_finite() {
            return bad(
                flag,
                format!("{v} is beyond the f32 range the noise runs in"),
            );
        }
    }
    // The Euler step multiplies the deviation from the mean by 1 − θ·dt, so it grows
    // without bound (to infinity, then NaN actions) once θ·dt ≥ 2; and σ·√dt must be
    // representable.
    if theta * dt >= 2.0 {
        return bad(
            "--ou-theta",
            format!(
                "--ou-theta {} × --ou-dt {} must be below 2, or the noise's Euler step \
                 diverges",
                theta, dt
            ),
        );
    }
    if !((sigma as f32) * (dt as f32).sqrt()).is_finite() {
        return bad(
            "--ou-sigma",
            format!(
                "--ou-sigma {} × √(--ou-dt {}) is beyond the f32 range",
                sigma, dt
            ),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Without `--preset`, each task trains with its own (the double pendulum with its
    /// own actor rate); a given preset wins, and `--actor-lr` over both.
    #[test]
    fn the_preset_defaults_to_the_tasks() {
        let resolved = |task: &str, preset: Option<Preset>| {
            let config = TrainConfig {
                task: task.into(),
                preset,
                ..TrainConfig::default()
            }
            .resolved();
            (config.preset, config.actor_lr, config.critic_l2)
        };
        let paper = (Some(Preset::Paper), Some(1e-3), Some(0.0));
        let lillicrap = (Some(Preset::Lillicrap), Some(1e-4), Some(1e-2));
        assert_eq!(resolved("inverted-pendulum", None), paper);
        let double = (Some(Preset::Lillicrap), Some(1e-5), Some(1e-2));
        assert_eq!(resolved("inverted-double-pendulum", None), double);
        let given = Some(Preset::Lillicrap);
        assert_eq!(resolved("inverted-double-pendulum", given), lillicrap);
        assert_eq!(resolved("hopper", None), lillicrap);
        assert_eq!(resolved("hopper", Some(Preset::Paper)), paper);
        let own_rate = TrainConfig {
            task: "inverted-double-pendulum".into(),
            actor_lr: Some(3e-4),
            ..TrainConfig::default()
        }
        .resolved();
        assert_eq!(own_rate.actor_lr, Some(3e-4));
    }

    /// β's horizon is the task's fixed one whatever the budget, so a run with a longer or
    /// shorter `--max-steps` anneals β the same; a given `--beta-steps` wins.
    #[test]
    fn the_beta_horizon_is_the_tasks_whatever_the_budget() {
        let beta_steps = |task: &str, max_steps: Option<u64>, beta_steps: Option<u64>| {
            TrainConfig {
                task: task.into(),
                max_steps,
                beta_steps,
                ..TrainConfig::default()
            }
            .resolved()
            .beta_steps
        };
        for task in perch_tasks::Task::ALL {
            let spec = task.spec();
            for budget in [None, Some(50_000), Some(400_000), Some(5_000_000)] {
                assert_eq!(
                    beta_steps(spec.name, budget, None),
                    Some(spec.default_beta_steps),
                    "{} at {budget:?}",
                    spec.name
                );
            }
            assert_eq!(beta_steps(spec.name, Some(50_000), Some(7)), Some(7));
        }
        assert_eq!(
            perch_tasks::Task::from_name("inverted-pendulum")
                .unwrap()
                .spec()
                .default_beta_steps,
            400_000
        );
    }

    /// Settings that can never act within the run's limits are named; the defaults and
    /// settings within the limits are not.
    #[test]
    fn settings_beyond_the_runs_limits_are_named() {
        let resolved = |f: fn(&mut TrainConfig)| {
            let mut c = TrainConfig::default();
            f(&mut c);
            c.resolved().unreachable()
        };
        assert!(resolved(|_| {}).is_empty());
        // At the limits (the 20,000th step's push makes the first update).
        assert!(
            resolved(|c| {
                c.max_steps = Some(20_000);
                c.eval_every = 20_000;
                c.learning_starts = 20_000;
            })
            .is_empty()
        );
        let said = resolved(|c| {
            c.max_steps = Some(500);
            c.eval_every = 5_000;
        });
        assert_eq!(said.len(), 2, "{said:?}");
        assert!(said[0].starts_with("--eval-every 5000 is beyond --max-steps 500"));
        assert!(said[1].starts_with("--learning-starts 1000 and --batch-size 32 need 1000"));
        let said = resolved(|c| {
            c.max_steps = Some(40);
            c.learning_starts = 10;
            c.batch_size = 64;
        });
        assert_eq!(said.len(), 1, "{said:?}");
        assert!(said[0].contains("need 64 transitions, more than --max-steps 40"));
        let said = resolved(|c| {
            c.max_episodes = Some(50);
        });
        assert_eq!(said.len(), 1, "{said:?}");
        assert!(said[0].starts_with("--solve-window 100 is longer than --max-episodes 50"));
    }

    /// Noise settings that would make the exploration noise infinite (and the actions
    /// NaN) in the middle of a run are refused before it, naming their flag.
    #[test]
    fn noise_settings_that_diverge_are_refused_before_the_run() {
        let flag = |theta: f64, dt: f64, sigma: f64| {
            let config = TrainConfig {
                ou_theta: theta,
                ou_dt: dt,
                ou_sigma: sigma,
                ..TrainConfig::default()
            };
            match config.validate() {
                Err(Error::InvalidConfig { flag, .. }) => Some(flag),
                Ok(()) => None,
                Err(e) => panic!("{e}"),
            }
        };
        assert_eq!(flag(0.15, 1e-2, 0.2), None, "the defaults");
        assert_eq!(flag(1.9, 1.0, 0.2), None, "θ·dt below 2");
        assert_eq!(flag(1e20, 1e-2, 0.2), Some("--ou-theta"));
        assert_eq!(flag(0.15, 1e20, 0.2), Some("--ou-theta"), "θ·dt ≥ 2");
        assert_eq!(flag(0.0, 1e39, 0.2), Some("--ou-dt"), "beyond f32");
        assert_eq!(flag(0.15, 1e-2, 1e39), Some("--ou-sigma"), "beyond f32");
        assert_eq!(
            flag(0.0, 1e30, 1e30),
            Some("--ou-sigma"),
            "σ·√dt beyond f32"
        );
    }

    /// Each ablation setting is refused where it means nothing, naming its flag.
    #[test]
    fn ablation_settings_are_refused_where_they_mean_nothing() {
        let refused = |config: TrainConfig| match config.validate() {
            Err(Error::InvalidConfig { flag, .. }) => flag,
            other => panic!("accepted: {other:?}"),
        };
        let uniform = TrainConfig {
            replay: ReplayKind::Uniform,
            ..TrainConfig::default()
        };
        let td = TrainConfig {
            insert_priority: InsertPriority::Td,
            ..uniform.clone()
        };
        assert_eq!(refused(td.clone()), "--insert-priority");
        let td3 = TrainConfig {
            replay: ReplayKind::Rank,
            algo: Algo::Td3,
            ..td
        };
        assert_eq!(refused(td3), "--insert-priority");
        let cap = TrainConfig {
            cap_terminal_priority: Some(TerminalCap::Median),
            ..uniform.clone()
        };
        assert_eq!(refused(cap), "--cap-terminal-priority");
        let rank = TrainConfig {
            terminal_oversample: Some(2.0),
            ..TrainConfig::default()
        };
        assert_eq!(refused(rank), "--terminal-oversample");
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let c = TrainConfig {
                terminal_oversample: Some(bad),
                ..uniform.clone()
            };
            assert_eq!(refused(c), "--terminal-oversample", "{bad}");
        }
        let ok = TrainConfig {
            terminal_oversample: Some(14.4),
            ..uniform
        };
        assert!(ok.validate().is_ok());
    }
}
