//! PER's parts one at a time (`perch experiment ablations`), as data: the main PER and
//! uniform configurations of the paper's grid, and PER's main configuration with one
//! part changed in each other point.
//!
//! Nothing here computes. [`crate::lab::experiment::ablations`] runs [`ABLATIONS`] (seeds
//! `0..seeds` of each, every run at the paper grid's fixed budget [`BUDGET`]), and
//! `perch report` writes their table beside the main rows, labelling each setting by
//! [`SETTING_NAMES`]. Invariants, checked by tests of the experiment:
//! - every point's flags are `perch train` flags with their values, none of them
//!   `--replay`, `--seed`, `--out`, `--resume` or a flag of [`BUDGET`];
//! - a point's label is its folder-name label, and the points the paper grid has too
//!   (the main pair, PER at replay 10^6) carry the paper grid's labels, so the two grids
//!   share those run folders when they share `--out`;
//! - no two points are one configuration.
//!
//! Why these values:
//! - β over a fixed 100,000 steps: about where PER's main configuration solves
//!   (median 116,818 env steps in the committed records, docs/results.md), so β is 1
//!   once the policy is learnt; the default anneals over the task's fixed horizon, for
//!   the pendulum 400,000 steps, the budget here.
//! - α 0.4 and 1.0 around the default 0.7 (Schaul et al.'s rank-based value).
//! - Rebalancing every 1,000 updates at replay 10^6, beside the default there (every
//!   10^6 / 32 = 31,250 updates), both PER.
//! - Uniform replay drawing falls 14.4 times as often as their share: PER's measured
//!   factor in its main configuration (docs/results.md, *Falls in the replay buffer*).
//! - The paper's preset with Lillicrap et al.'s critic L2 of 10^-2 (the paper says
//!   there is L2 but gives no value), with both replays; and with Lillicrap et al.'s
//!   batch normalisation (`--batch-norm`), with both replays.
//! - The deviations the README gives reasons for, each undone once (PER): no actor
//!   warm-up (`--actor-delay 0`), TD targets not clipped, observations normalised by the
//!   statistics of the first transitions (`--obs-norm`).
//! - Schaul et al.'s other prioritisation, proportional (`P ∝ (|δ| + ε)^α`, sum tree), at
//!   the values they chose for it (α 0.6, β₀ 0.4) where the rank-based main has theirs
//!   for rank-based (0.7, 0.5): the sampling rule is the part changed, each at its own
//!   published setting. Its *reference* is PER's main configuration
//!   ([`Ablation::reference_replay`]). It runs last, so adding it moved no other run.

#[cfg(doc)]
use crate::lab::paper::BUDGET;
use perch_core::replay::ReplayKind;

/// One point of the ablation grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ablation {
    /// The grid-point label in run folder names.
    pub label: &'static str,
    /// The replay it runs.
    pub replay: ReplayKind,
    /// `perch train` flags and values beyond the budget's.
    pub flags: &'static [(&'static str, &'static str)],
}

impl Ablation {
    /// The replay of the main configuration this point was changed from
    /// ([`reference_replay`]).
    pub const fn reference_replay(&self) -> ReplayKind {
        reference_replay(self.replay)
    }
}

/// The replay whose configurations a run of `replay` is read against: its own, but
/// rank-based for proportional replay (a change of PER's sampling rule). The grid and
/// the report's ablation table both use it.
pub const fn reference_replay(replay: ReplayKind) -> ReplayKind {
    match replay {
        ReplayKind::Proportional => ReplayKind::Rank,
        other => other,
    }
}

/// Seeds per point unless `--seeds` says otherwise.
pub const SEEDS: u64 = 5;

/// The ablation grid, in the order it runs and the report lists it.
pub const ABLATIONS: [Ablation; 19] = [
    Ablation {
        label: "main",
        replay: ReplayKind::Rank,
        flags: &[],
    },
    Ablation {
        label: "main",
        replay: ReplayKind::Uniform,
        flags: &[],
    },
    Ablation {
        label: "is-weights-false",
        replay: ReplayKind::Rank,
        flags: &[("--is-weights", "false")],
    },
    Ablation {
        label: "beta-steps-100000",
        replay: ReplayKind::Rank,
        flags: &[("--beta-steps", "100000")],
    },
    Ablation {
        label: "alpha-0.4",
        replay: ReplayKind::Rank,
        flags: &[("--alpha", "0.4")],
    },
    Ablation {
        label: "alpha-1.0",
        replay: ReplayKind::Rank,
        flags: &[("--alpha", "1.0")],
    },
    Ablation {
        label: "insert-priority-td",
        replay: ReplayKind::Rank,
        flags: &[("--insert-priority", "td")],
    },
    Ablation {
        label: "buffer-size-1000000",
        replay: ReplayKind::Rank,
        flags: &[("--buffer-size", "1000000")],
    },
    Ablation {
        label: "buffer-size-1000000-rebalance-every-1000",
        replay: ReplayKind::Rank,
        flags: &[("--buffer-size", "1000000"), ("--rebalance-every", "1000")],
    },
    Ablation {
        label: "cap-terminal-priority-median",
        replay: ReplayKind::Rank,
        flags: &[("--cap-terminal-priority", "median")],
    },
    Ablation {
        label: "terminal-oversample-14.4",
        replay: ReplayKind::Uniform,
        flags: &[("--terminal-oversample", "14.4")],
    },
    Ablation {
        label: "critic-l2-0.01",
        replay: ReplayKind::Rank,
        flags: &[("--critic-l2", "1e-2")],
    },
    Ablation {
        label: "critic-l2-0.01",
        replay: ReplayKind::Uniform,
        flags: &[("--critic-l2", "1e-2")],
    },
    Ablation {
        label: "batch-norm",
        replay: ReplayKind::Rank,
        flags: &[("--batch-norm", "true")],
    },
    Ablation {
        label: "batch-norm",
        replay: ReplayKind::Uniform,
        flags: &[("--batch-norm", "true")],
    },
    Ablation {
        label: "actor-delay-0",
        replay: ReplayKind::Rank,
        flags: &[("--actor-delay", "0")],
    },
    Ablation {
        label: "clip-targets-false",
        replay: ReplayKind::Rank,
        flags: &[("--clip-targets", "false")],
    },
    Ablation {
        label: "obs-norm",
        replay: ReplayKind::Rank,
        flags: &[("--obs-norm", "true")],
    },
    Ablation {
        label: "alpha-0.6-beta0-0.4",
        replay: ReplayKind::Proportional,
        flags: &[("--alpha", "0.6"), ("--beta0", "0.4")],
    },
];

/// The names the report gives an ablated setting's values where the value's own word
/// says little (`insert_priority: "td"` is insertion at the transition's own TD error).
pub const VALUE_NAMES: [(&str, &str, &str); 2] = [
    ("insert_priority", "td", "own TD error"),
    ("insert_priority", "max", "max. priority"),
];

/// The `config.json` keys the ablations change, with the name the report gives each (a
/// switch is labelled by its name when on, `no {name}` when off).
pub const SETTING_NAMES: [(&str, &str); 13] = [
    ("is_weights", "IS weights"),
    ("beta0", "β₀"),
    ("beta_steps", "β over steps"),
    ("alpha", "α"),
    ("insert_priority", "insertion at"),
    ("rebalance_every", "sort every"),
    ("cap_terminal_priority", "falls capped at"),
    ("terminal_oversample", "falls drawn ×"),
    ("critic_l2", "critic L2"),
    ("batch_norm", "batch norm"),
    ("actor_delay", "actor delay"),
    ("clip_targets", "TD-target clipping"),
    ("obs_norm", "obs. normalisation"),
];
