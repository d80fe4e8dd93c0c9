//! The *Evaluations without noise* section: when each run's actor, acting without
//! exploration noise, first reached the solve threshold in a periodic evaluation, beside
//! when its training average did.
//!
//! Contracts:
//! - Per finished run with at least one evaluation (`evals.csv`; a run that ended before
//!   its first is left out): its *time* is [`groups::reach_time`]'s, the training steps
//!   of its first evaluation whose mean return is at or above the threshold, censored at
//!   its last evaluation — the same rule as the task page's. So a time is known to
//!   within the evaluation interval: the actor got there after the evaluation before.
//!   Its *share* is the fraction of its evaluations at or above the threshold (a NaN
//!   mean counts as below). The threshold is the configuration's `solve_threshold`, else
//!   the task's ([`groups::threshold`]).
//! - A configuration's row: the censored median of the times with its interquartile
//!   range and 95 % bootstrap interval (`stats`, `intervals`), the median share with its
//!   range, and the censored median steps to solve by the training average of the same
//!   runs.
//! - At each grid point with evaluated runs of both replays: Gehan's test on the times,
//!   as *PER vs uniform* reads it, with the smallest p its run counts allow.
//! - With no evaluated run the section is left out, so a page of runs made without
//!   `--eval-every` is what it was.
//!
//! [`groups::reach_time`]: super::groups::reach_time
//! [`groups::threshold`]: super::groups::threshold

use super::comparison::{pairs, test_cells};
use super::groups::{Group, reach_time, solve_time, threshold};
use super::intervals::{median_interval_text, sooner_text};
use super::runs::RunData;
use super::stats::{Obs, quantile, smallest_p};
use super::text::{median_iqr, quantile_text, smallest_p_text};
use std::fmt::Write as _;

/// One run's record against `threshold`: the time to its first evaluation at the
/// threshold, and the share of its evaluations there; `None` unless it finished and was
/// evaluated at least once.
pub fn noise_free(run: &RunData, threshold: f64) -> Option<(Obs, f64)> {
    run.summary.as_ref()?;
    if run.evals.is_empty() {
        return None;
    }
    let at = run
        .evals
        .iter()
        .filter(|e| e.mean_return >= threshold)
        .count();
    Some((
        reach_time(run, threshold),
        at as f64 / run.evals.len() as f64,
    ))
}

/// A group's evaluated runs: their times and shares, and their steps to solve by the
/// training average.
fn records(g: &Group<'_>) -> (Vec<Obs>, Vec<f64>, Vec<Obs>) {
    let Some(first) = g.runs.first() else {
        return Default::default();
    };
    let t = threshold(g, first.task());
    let (mut times, mut shares, mut training) = (Vec::new(), Vec::new(), Vec::new());
    for r in &g.runs {
        if let (Some((time, share)), Some(s)) = (noise_free(r, t), r.summary.as_ref()) {
            times.push(time);
            shares.push(share);
            training.push(solve_time(s, true));
        }
    }
    (times, shares, training)
}

/// `median [min – max]` of non-empty `shares`, as percentages with one decimal.
fn share_text(shares: &[f64]) -> String {
    let mut v = shares.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    };
    format!(
        "{:.1}% [{:.1}% – {:.1}%]",
        100.0 * median,
        100.0 * v[0],
        100.0 * v[n - 1]
    )
}

/// The section (left out when no run was evaluated).
pub(super) fn write_noise_free(md: &mut String, groups: &[Group<'_>]) {
    let rows: Vec<_> = groups
        .iter()
        .map(|g| (g, records(g)))
        .filter(|(_, (times, _, _))| !times.is_empty())
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(md, "## Evaluations without noise\n");
    let _ = writeln!(
        md,
        "The solve criterion above is a training average, which differs from a periodic \
         evaluation (`evals.csv`) in two ways: its episodes act with exploration noise, an \
         evaluation's without; and it is the mean of the last 100 episodes, which lags the \
         policy and spans its changes, where an evaluation is the mean of a few episodes \
         (from the same start states each time) of the actor as it is at that step. *First \
         at the threshold* is the training steps at a run's first evaluation whose mean \
         return reaches the solve threshold (known to within the evaluation interval; a run \
         whose evaluations never do is censored at its last, `> n`); *share* is the \
         fraction of its evaluations at or above it; the last column is the same runs' \
         steps to solve by the training average. Medians over the configuration's \
         evaluated runs; intervals as in the tables above.\n"
    );
    let _ = writeln!(
        md,
        "| configuration | runs evaluated | reached the threshold | first at the threshold, env steps: median [IQR] | 95% CI of the median | share at the threshold: median [min – max] | env steps to solve (training average): median |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- |");
    for (g, (times, shares, training)) in &rows {
        let reached = times.iter().filter(|t| !t.censored).count();
        let _ = writeln!(
            md,
            "| {} | {} | {reached} / {} | {} | {} | {} | {} |",
            g.label(),
            times.len(),
            times.len(),
            median_iqr(times),
            median_interval_text(times),
            share_text(shares),
            quantile_text(quantile(training, 0.5)),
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
         as in *PER vs uniform*; *P(PER sooner)* with its 95% bootstrap interval; the \
         smallest p the evaluated runs allow, 2 / C(n₁ + n₂, n₁), beside it):\n"
    );
    let _ = writeln!(
        md,
        "| grid point | runs evaluated (PER, uniform) | P(PER sooner) [95% CI] | p | smallest p possible | PER: median | uniform: median |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- |");
    for (per, p, u) in compared {
        let (_, pv) = test_cells(&p, &u);
        let _ = writeln!(
            md,
            "| {} | {}, {} | {} | {pv} | {} | {} | {} |",
            per.point_label(),
            p.len(),
            u.len(),
            sooner_text(&p, &u),
            smallest_p_text(smallest_p(p.len(), u.len())),
            quantile_text(quantile(&p, 0.5)),
            quantile_text(quantile(&u, 0.5)),
        );
    }
    md.push('\n');
}
