//! The page's opening sections: what *solved* means, and the table of episodes and steps
//! to solve per configuration beside the paper's values ([`EPISODES_TO_SOLVE`]).

use super::groups::Group;
use super::intervals::{LOWER, RESAMPLES, UPPER, median_interval_text};
use super::text::{median_iqr, thousands};
use crate::lab::paper::EPISODES_TO_SOLVE;
use perch_core::replay::ReplayKind;
use serde_json::Value;
use std::fmt::Write as _;

/// What *solved*, *episodes to solve* and *censored* mean, with the runs' own window
/// and threshold (the first group's; 100 and 950 where its config.json lacks them).
pub(super) fn write_criterion(md: &mut String, groups: &[Group<'_>]) {
    let Some(g) = groups.first() else {
        let _ = writeln!(md, "No finished runs.\n");
        return;
    };
    let window = g.number("solve_window").unwrap_or(100.0);
    let threshold = g.number("solve_threshold").unwrap_or(950.0);
    let _ = writeln!(
        md,
        "**Solved** means the mean return of the last {} episodes first reaches {} (Gym's \
         criterion for the inverted pendulum). *Episodes to solve* is the episode at which that \
         happens (the {}-episode window included: Gym's leaderboard counted the episodes before \
         the window, which is {} fewer; the paper does not say which it counts); *env steps to \
         solve* the environment steps run by then. A run that never solved is **censored** at \
         its limit: it needed more than the episodes (steps) it ran. It ranks after every \
         solved run and ties with the other unsolved ones; a median or quartile that depends on \
         such a run is printed as a lower bound (`> n`).\n",
        thousands(window),
        thousands(threshold),
        thousands(window),
        thousands(window)
    );
}

/// One row per configuration: runs solved, the censored median [IQR] of episodes and of
/// steps to solve, and the paper's value.
pub(super) fn write_solve_table(md: &mut String, groups: &[Group<'_>]) {
    let _ = writeln!(md, "## Episodes and steps to solve\n");
    let _ = writeln!(
        md,
        "| configuration | config | solved / runs | episodes to solve: median [IQR] | env steps to solve: median [IQR] | episodes: 95% CI of the median | paper: episodes to solve |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- |");
    for g in groups {
        let _ = writeln!(
            md,
            "| {} | `{}` | {} / {} | {} | {} | {} | {} |",
            g.label(),
            g.hash,
            g.solved(),
            g.runs.len(),
            median_iqr(&g.times(false)),
            median_iqr(&g.times(true)),
            median_interval_text(&g.times(false)),
            paper_value(g)
        );
    }
    let _ = writeln!(
        md,
        "\n`config` is the hash of the configuration that the experiment's run-folder names carry \
         (`{{task}}__{{replay}}__{{label}}__{{config}}__{{seed}}`). Paper values: Hou et al. (2017), \
         read off their text and figures; the paper gives none for the minibatch sweep or τ = 0.05, \
         and for uniform replay only the trend from about 1,300 episodes at 10^4 to about 1,400 at \
         10^6 (the 10^5 entry is that range, not a value of theirs). The 95% interval of the \
         median is a percentile bootstrap: {} resamples of the configuration's runs with \
         replacement, fixed seed, the values ranked {} and {} of their sorted medians; an end that \
         depends on unsolved runs is a bound. With three runs it can only span the runs \
         themselves.\n",
        thousands(RESAMPLES as f64),
        thousands(LOWER as f64),
        thousands(UPPER as f64)
    );
}

/// The paper's reported episodes to solve for a grid point (Hou et al. 2017), as text;
/// `—` where it reports none, and for proportional replay, which it did not run.
pub fn paper_value(g: &Group<'_>) -> &'static str {
    EPISODES_TO_SOLVE
        .iter()
        .filter(|_| g.replay != Some(ReplayKind::Proportional))
        .find(|r| (r.replay == ReplayKind::Rank) == g.is_per() && at_point(r.point, &g.diffs))
        .map_or("—", |r| r.episodes)
}

/// Whether a group's differences from the main configuration are exactly `point`
/// (`None`: no difference); values compare as JSON values, so the integer `100000`
/// is not the float `1e5`.
fn at_point(point: Option<(&str, &str)>, diffs: &[(String, Value)]) -> bool {
    match (point, diffs) {
        (None, []) => true,
        (Some((key, value)), [(k, v)]) => {
            k == key && serde_json::from_str::<Value>(value).is_ok_and(|p| p == *v)
        }
        _ => false,
    }
}
