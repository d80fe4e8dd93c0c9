//! The paper the lab reproduces (Hou et al. 2017), as data: the grid it sweeps, the
//! figures it draws, the episodes to solve it reports and its rank segments; and the
//! budget, seeds and `--quick` values our grid runs it with.
//!
//! Nothing here computes or formats. [`crate::lab::experiment`] runs [`SWEEPS`];
//! [`crate::lab::report`] recognises the same settings in run folders, draws
//! [`FIGURES`] and sets [`EPISODES_TO_SOLVE`] and [`SEGMENTS`] beside what the runs did.
//! A value the paper gives is written as the paper gives it (read off its text and
//! figures), never derived from our runs; [`BUDGET`] and [`SEEDS`] are our choices,
//! with their reasons.

use perch_core::replay::ReplayKind;

/// One setting the paper sweeps one at a time around its main configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sweep {
    /// The `perch train` flag that sets it.
    pub flag: &'static str,
    /// Its key in `config.json`.
    pub key: &'static str,
    /// How the results page names it (`replay 10^5`, `τ 0.05`).
    pub name: &'static str,
    /// The values the grid runs, as flag values; each is also the setting's JSON text in
    /// `config.json`.
    pub values: &'static [&'static str],
}

/// The fixed budget of every run of the paper's grid and of the ablation grid ([`crate::lab::ablations`]): 400,000
/// environment steps whether solved or not, evaluated every 20,000 steps on 10 episodes.
/// Why 400,000: PER's main configuration solves by 115,155–371,300 env steps in the
/// committed records (median 116,818), which leaves most of a run for the stability
/// measure after the solve; uniform's solved at 395,354 steps or later (two of five
/// not within 1,500,000), so at this budget a uniform run is mostly censored, which the
/// censored statistics account for; and a run costs 9–22 minutes at the 305–734 steps/s
/// the main pair's committed summaries record, so this grid and the ablations' take one
/// to two days on two cores (docs/cluster.md).
pub const BUDGET: &[(&str, &str)] = &[
    ("--max-steps", "400000"),
    ("--stop-at-solve", "false"),
    ("--eval-every", "20000"),
    ("--eval-episodes", "10"),
];

/// What `--quick` puts in place of the budget (and adds) in both grids: tiny networks,
/// 5,400 steps (one `sampling.csv` window of 5,000 updates after 300 stored), two
/// evaluations of 2 episodes and few checkpoints, so a whole grid takes seconds.
pub const QUICK: &[(&str, &str)] = &[
    ("--hidden", "16,16"),
    ("--max-steps", "5400"),
    ("--learning-starts", "300"),
    ("--eval-every", "2500"),
    ("--eval-episodes", "2"),
    ("--checkpoint-every", "1000"),
    ("--log-every", "1000"),
];

/// Seeds of the main pair and of every other point of the paper's grid, unless
/// `--seeds` and `--sensitivity-seeds` say otherwise.
pub const SEEDS: (u64, u64) = (10, 3);

/// Seeds of a sensitivity point whose verdict is within one run of flipping once its
/// first [`SEEDS`] runs are in, unless `--close-seeds` says otherwise.
pub const CLOSE_SEEDS: u64 = 5;

/// The paper's sensitivity grid (Figs. 3–8), in the order the page lists the sweeps.
pub const SWEEPS: [Sweep; 3] = [
    Sweep {
        flag: "--buffer-size",
        key: "buffer_size",
        name: "replay",
        values: &["10000", "100000", "1000000"],
    },
    Sweep {
        flag: "--batch-size",
        key: "batch_size",
        name: "minibatch",
        values: &["16", "32", "64"],
    },
    Sweep {
        flag: "--tau",
        key: "tau",
        name: "τ",
        values: &["0.01", "0.05", "0.1"],
    },
];

/// One of the paper's learning-curve figures: which configurations it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PaperFigure {
    /// File name without extension, under `figures/`.
    pub stem: &'static str,
    /// Title, also the page's heading for it.
    pub title: &'static str,
    /// The replay it shows, or both.
    pub replay: Option<ReplayKind>,
    /// The [`Sweep::key`] it varies, or none: the main configuration of each replay.
    pub sweep: Option<&'static str>,
}

/// The paper's Figs. 2–8.
pub const FIGURES: [PaperFigure; 7] = [
    PaperFigure {
        stem: "fig2-main",
        title: "Fig. 2: PER vs uniform replay",
        replay: None,
        sweep: None,
    },
    PaperFigure {
        stem: "fig3-replay-size-per",
        title: "Fig. 3: PER, replay size",
        replay: Some(ReplayKind::Rank),
        sweep: Some("buffer_size"),
    },
    PaperFigure {
        stem: "fig4-replay-size-uniform",
        title: "Fig. 4: uniform, replay size",
        replay: Some(ReplayKind::Uniform),
        sweep: Some("buffer_size"),
    },
    PaperFigure {
        stem: "fig5-minibatch-per",
        title: "Fig. 5: PER, minibatch size",
        replay: Some(ReplayKind::Rank),
        sweep: Some("batch_size"),
    },
    PaperFigure {
        stem: "fig6-minibatch-uniform",
        title: "Fig. 6: uniform, minibatch size",
        replay: Some(ReplayKind::Uniform),
        sweep: Some("batch_size"),
    },
    PaperFigure {
        stem: "fig7-tau-per",
        title: "Fig. 7: PER, soft target update τ",
        replay: Some(ReplayKind::Rank),
        sweep: Some("tau"),
    },
    PaperFigure {
        stem: "fig8-tau-uniform",
        title: "Fig. 8: uniform, soft target update τ",
        replay: Some(ReplayKind::Uniform),
        sweep: Some("tau"),
    },
];

/// Episodes to solve the paper reports for one grid point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reported {
    /// The replay: [`ReplayKind::Rank`] is PER; [`ReplayKind::Uniform`] stands for every
    /// configuration that is not PER.
    pub replay: ReplayKind,
    /// The one setting that differs from the main configuration, as `(key, JSON text)`,
    /// or `None` for the main configuration itself.
    pub point: Option<(&'static str, &'static str)>,
    /// What the paper says, as the page prints it.
    pub episodes: &'static str,
}

/// Every grid point the paper gives a number for. It gives none for the minibatch sweep
/// or τ = 0.05, and for uniform replay only the trend from about 1,300 episodes at 10^4
/// to about 1,400 at 10^6 (the 10^5 entry is that range, not a value of theirs).
pub const EPISODES_TO_SOLVE: [Reported; 10] = [
    Reported {
        replay: ReplayKind::Rank,
        point: None,
        episodes: "≈ 700 (Gym leaderboard best ≈ 850)",
    },
    Reported {
        replay: ReplayKind::Uniform,
        point: None,
        episodes: "≈ 1,300",
    },
    Reported {
        replay: ReplayKind::Rank,
        point: Some(("buffer_size", "10000")),
        episodes: "≈ 700",
    },
    Reported {
        replay: ReplayKind::Rank,
        point: Some(("buffer_size", "100000")),
        episodes: "≈ 700",
    },
    Reported {
        replay: ReplayKind::Rank,
        point: Some(("buffer_size", "1000000")),
        episodes: "≈ 700",
    },
    Reported {
        replay: ReplayKind::Uniform,
        point: Some(("buffer_size", "10000")),
        episodes: "≈ 1,300",
    },
    Reported {
        replay: ReplayKind::Uniform,
        point: Some(("buffer_size", "100000")),
        episodes: "1,300–1,400",
    },
    Reported {
        replay: ReplayKind::Uniform,
        point: Some(("buffer_size", "1000000")),
        episodes: "≈ 1,400",
    },
    Reported {
        replay: ReplayKind::Rank,
        point: Some(("tau", "0.1")),
        episodes: "≈ 600",
    },
    Reported {
        replay: ReplayKind::Uniform,
        point: Some(("tau", "0.1")),
        episodes: "≈ 1,000",
    },
];

/// The paper's reading of what PER replays: one transition drawn from each of
/// `segments` equal-probability rank segments of a full buffer, the first `high` of them
/// called high ranks, the last `low` low ranks and those between medium.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segments {
    /// The buffer the paper analyses (transitions).
    pub buffer: usize,
    /// Equal-probability segments, one sample each (the minibatch size).
    pub segments: usize,
    /// Segments counted as high ranks, from the first.
    pub high: usize,
    /// Segments counted as low ranks, up to the last.
    pub low: usize,
    /// The last rank of the high segments, as the paper gives it.
    pub high_last_rank: usize,
    /// The first rank of the low segments, as the paper gives it.
    pub low_first_rank: usize,
}

/// The paper's segments: 32 over a 10^4 buffer, ranks 1–98 high, 3,544 on low.
pub const SEGMENTS: Segments = Segments {
    buffer: 10_000,
    segments: 32,
    high: 8,
    low: 8,
    high_last_rank: 98,
    low_first_rank: 3_544,
};
