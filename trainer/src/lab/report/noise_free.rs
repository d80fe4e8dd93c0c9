//! The *Evaluations without noise* section: when each run's actor, acting without
//! exploration noise, first reached the solve threshold in a periodic evaluation, beside
//! when its training average (with the noise) did.
//!
//! Contracts:
//! - Per finished run with evaluations (`evals.csv`): its *time* is the environment step
//!   of its first evaluation whose mean return is at or above the configuration's
//!   `solve_threshold`, censored at the run's total steps if none is; so it is resolved
//!   to the evaluation interval, and a run with no evaluation row is left out. Its
//!   *share* is the fraction of its evaluations at or above the threshold.
//! - A configuration's row: the censored median of the times with its interquartile
//!   range and 95 % bootstrap interval (`stats`, `intervals`), the median share with its
//!   range, and the median steps to solve by the training criterion of the same runs.
//! - At each grid point with evaluated runs of both replays: Gehan's test on the times,
//!   as *PER vs uniform* reads it.
//! - With no evaluated run the section is left out, so a page of runs made without
//!   `--eval-every` is what it was.

use super::comparison::{pairs, test_cells};
use super::groups::{Group, solve_time};
use super::intervals::{median_interval_text, sooner_text};
use super::runs::RunData;
use super::stats::Obs;
use super::text::{median_iqr, quantile_text};
use std::fmt::Write as _;

/// One evaluated run's record against `threshold`: the time to its first evaluation at
/// the threshold, and the share of its evaluations there; `None` unless it finished and
/// was evaluated.
pub fn noise_free(run: &RunData, threshold: f64) -> Option<(Obs, f64)> {
    let summary = run.summary.as_ref()?;
    if run.evals.is_empty() {
        return None;
    }
    let at = |e: &&crate::runlog::EvalRow| e.mean_return >= threshold;
    let time = match run.evals.iter().find(at) {
        Some(e) => Obs::solved(e.total_steps as f64),
        None => Obs::censored(summary.total_steps as f64),
    };
    let share = run.evals.iter().filter(at).count() as f64 / run.evals.len() as f64;
    Some((time, share))
}

/// The times and shares of a group's evaluated runs.
fn records(g: &Group<'_>) -> (Vec<Obs>, Vec<f64>) {
    let threshold = g.number("solve_threshold").unwrap_or(950.0);
    g.runs
        .iter()
        .filter_map(|r| noise_free(r, threshold))
        .unzip()
}

/// The steps to solve by the training criterion of a group's evaluated runs.
fn training_times(g: &Group<'_>) -> Vec<Obs> {
    g.runs
        .iter()
        .filter(|r| !r.evals.is_empty())
        .filter_map(|r| r.summary.as_ref())
        .map(|s| solve_time(s, true))
        .collect()
}

/// The section (left out when no run was evaluated).
pub(super) fn write_noise_free(md: &mut String, groups: &[Group<'_>]) {
    let rows: Vec<(&Group<'_>, Vec<Obs>, Vec<f64>)> = groups
        .iter()
        .map(|g| {
            let (times, shares) = records(g);
            (g, times, shares)
        })
        .filter(|(_, times, _)| !times.is_empty())
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(md, "## Evaluations without noise\n");
    let _ = writeln!(
        md,
        "The criterion above is the training average, whose episodes act with exploration \
         noise. The periodic evaluations (`evals.csv`) act without it: *first at the \
         threshold* is the environment step of a run's first evaluation whose mean return \
         reaches the solve threshold (a run whose evaluations never do is censored at its \
         budget, `> n`; the step is resolved to the evaluation interval), *share* the \
         fraction of its evaluations at or above it, and the last column the same runs' \
         steps to solve by the training average, for comparison. Medians over the \
         configuration's evaluated runs; intervals as in the tables above.\n"
    );
    let _ = writeln!(
        md,
        "| configuration | runs evaluated | reached the threshold | first at the threshold, env steps: median [IQR] | 95% CI of the median | share at the threshold: median [min – max] | env steps to solve (training average): median |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- |");
    for (g, times, shares) in &rows {
        let reached = times.iter().filter(|t| !t.censored).count();
        let mut sorted = shares.clone();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let median_share = if n % 2 == 1 {
            sorted[n / 2]
        } else {
            (sorted[n / 2 - 1] + sorted[n / 2]) / 2.0
        };
        let training = super::stats::quantile(&training_times(g), 0.5);
        let _ = writeln!(
            md,
            "| {} | {} | {reached} / {} | {} | {} | {:.0}% [{:.0}% – {:.0}%] | {} |",
            g.label(),
            times.len(),
            times.len(),
            median_iqr(times),
            median_interval_text(times),
            100.0 * median_share,
            100.0 * sorted[0],
            100.0 * sorted[n - 1],
            quantile_text(training),
        );
    }
    md.push('\n');
    let compared: Vec<_> = pairs(groups)
        .into_iter()
        .map(|(per, uni)| (per, records(per).0, records(uni).0))
        .filter(|(_, per, uni)| !per.is_empty() && !uni.is_empty())
        .collect();
    if compared.is_empty() {
        return;
    }
    let _ = writeln!(
        md,
        "PER against uniform replay by the first evaluation at the threshold (Gehan's test, \
         as in *PER vs uniform*; *P(PER sooner)* with its 95% bootstrap interval):\n"
    );
    let _ = writeln!(
        md,
        "| grid point | P(PER sooner) [95% CI] | p | PER: median | uniform: median |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- |");
    for (per, p, u) in compared {
        let (_, pv) = test_cells(&p, &u);
        let _ = writeln!(
            md,
            "| {} | {} | {pv} | {} | {} |",
            per.point_label(),
            sooner_text(&p, &u),
            quantile_text(super::stats::quantile(&p, 0.5)),
            quantile_text(super::stats::quantile(&u, 0.5)),
        );
    }
    md.push('\n');
}
