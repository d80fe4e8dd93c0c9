//! The sections on runs that trained on: *After the first solve* (the stability
//! measure) and *Paired by seed* (PER against uniform, seed by seed), and *Compute*.
//!
//! Contracts:
//! - Stability, per run that solved and trained on (`stop_at_solve: false`), over the
//!   episodes after the first solve: a *fall-back* is an episode whose 100-episode
//!   average is below the threshold while the one before it was not; the *share below*
//!   is the fraction of those episodes below it, the *deepest fall* the largest amount by
//!   which the average went below it (0 if it never did); the evaluations over the same
//!   span are those made at or after the step of the solve. A configuration's row gives
//!   the median over its runs, and the range where it says so.
//! - Pairing: runs of one seed start from the same initial networks and the same
//!   transitions before learning starts, whatever the replay (the seed fixes both; a
//!   test of the trainer holds it). Each seed run once with each replay at a grid point
//!   is one pair (a seed with two runs on either side is none: either could be its
//!   partner), scored as the rank test scores a pair (`stats`): PER sooner, uniform
//!   sooner, or undecided (tied, or both unsolved); the sign test's two-sided p is exact
//!   (binomial, ½) over the decided pairs.
//! - Compute: environment steps and CPU-hours (a run's `wall_s` times the threads it
//!   used, one where `summary.json` does not say) of the finished runs, per configuration
//!   and in total.

use super::comparison::section_pairs;
use super::groups::Group;
use super::runs::RunData;
use super::stats::Obs;
use super::text::{p_text, thousands};
use std::fmt::Write as _;

/// One run's record after its first solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AfterSolve {
    /// Episodes after the one that solved.
    pub episodes: usize,
    /// Times the 100-episode average fell back below the threshold.
    pub fall_backs: usize,
    /// Share of those episodes with the average below the threshold.
    pub share_below: f64,
    /// The largest amount by which the average went below the threshold.
    pub deepest: f64,
    /// Mean and lowest of the evaluations' mean returns at or after the solve's step.
    pub evals: Option<(f64, f64)>,
}

/// The stability measure of `run` against `threshold`; `None` unless it solved and ran
/// on after the solve.
pub fn after_solve(run: &RunData, threshold: f64) -> Option<AfterSolve> {
    let summary = run.summary.as_ref()?;
    let (solved_episode, solved_steps) = (summary.solved_episode?, summary.solved_steps?);
    let start = run
        .episodes
        .iter()
        .position(|e| e.episode == solved_episode)?;
    let after = &run.episodes[start + 1..];
    if after.is_empty() {
        return None;
    }
    let mut previous_below = false;
    let (mut fall_backs, mut below, mut deepest) = (0, 0, 0.0f64);
    for e in after {
        let is_below = e.avg100 < threshold;
        fall_backs += usize::from(is_below && !previous_below);
        below += usize::from(is_below);
        deepest = deepest.max(threshold - e.avg100);
        previous_below = is_below;
    }
    let evals: Vec<f64> = run
        .evals
        .iter()
        .filter(|e| e.total_steps >= solved_steps)
        .map(|e| e.mean_return)
        .collect();
    let evals = (!evals.is_empty()).then(|| {
        let mean = evals.iter().sum::<f64>() / evals.len() as f64;
        (mean, evals.iter().copied().fold(f64::INFINITY, f64::min))
    });
    Some(AfterSolve {
        episodes: after.len(),
        fall_backs,
        share_below: below as f64 / after.len() as f64,
        deepest,
        evals,
    })
}

/// The median of non-empty `v` (mean of the middle two for an even count).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// The *After the first solve* section: one row per configuration with runs that
/// trained on after solving.
pub(super) fn write_after_solve(md: &mut String, groups: &[Group<'_>]) {
    let _ = writeln!(md, "## After the first solve\n");
    let rows: Vec<(&Group<'_>, Vec<AfterSolve>)> = groups
        .iter()
        .map(|g| {
            let threshold = g.number("solve_threshold").unwrap_or(950.0);
            let runs = g
                .runs
                .iter()
                .filter_map(|r| after_solve(r, threshold))
                .collect();
            (g, runs)
        })
        .filter(|(_, runs): &(_, Vec<AfterSolve>)| !runs.is_empty())
        .collect();
    if rows.is_empty() {
        let _ = writeln!(
            md,
            "No run trained on after its first solve (these runs stopped when they solved), so \
             there is nothing to measure here.\n"
        );
        return;
    }
    let _ = writeln!(
        md,
        "Runs that trained on to their budget after solving: how steady the 100-episode \
         average stayed over the episodes after the first solve. A *fall-back* is an episode \
         whose average is below the threshold when the one before was not; *below* is the \
         share of those episodes under it; *deepest* the most it went under. *Evaluations* \
         are the deterministic evaluations made from the solve on: each run's mean of their \
         mean returns, and its lowest. Medians over the configuration's runs that solved, \
         [min – max] or [max] where given; for the evaluations [min]: the lowest run mean, \
         and the lowest evaluation of any run.\n"
    );
    let _ = writeln!(
        md,
        "| configuration | runs solved and trained on | episodes after the solve | fall-backs [min – max] | below | deepest [max] | evaluations: mean [min] | evaluations: lowest [min] |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- | --- |");
    for (g, runs) in rows {
        let pick = |f: &dyn Fn(&AfterSolve) -> f64| -> Vec<f64> { runs.iter().map(f).collect() };
        let range = |v: &[f64]| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (lo, hi)
        };
        let falls = pick(&|a| a.fall_backs as f64);
        let (flo, fhi) = range(&falls);
        let deepest = pick(&|a| a.deepest);
        let (_, dhi) = range(&deepest);
        let evals: Vec<(f64, f64)> = runs.iter().filter_map(|a| a.evals).collect();
        let (eval_mean, eval_low) = if evals.is_empty() {
            ("—".to_string(), "—".to_string())
        } else {
            let mut means: Vec<f64> = evals.iter().map(|e| e.0).collect();
            let mut lows: Vec<f64> = evals.iter().map(|e| e.1).collect();
            let (mean_lo, _) = range(&means);
            let (low_lo, _) = range(&lows);
            (
                format!("{} [{}]", thousands(median(&mut means)), thousands(mean_lo)),
                format!("{} [{}]", thousands(median(&mut lows)), thousands(low_lo)),
            )
        };
        let _ = writeln!(
            md,
            "| {} | {} / {} | {} | {} [{} – {}] | {:.0}% | {} [{}] | {eval_mean} | {eval_low} |",
            g.label(),
            runs.len(),
            g.runs.len(),
            thousands(median(&mut pick(&|a| a.episodes as f64))),
            fmt_count(median(&mut falls.clone())),
            thousands(flo),
            thousands(fhi),
            100.0 * median(&mut pick(&|a| a.share_below)),
            thousands(median(&mut deepest.clone())),
            thousands(dhi),
        );
    }
    md.push('\n');
}

/// A median count: whole, or with one decimal when it is a half.
fn fmt_count(v: f64) -> String {
    if v.fract() == 0.0 {
        thousands(v)
    } else {
        format!("{v:.1}")
    }
}

/// PER's and uniform's times of one seed at one grid point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeedPair {
    /// The seed.
    pub seed: u64,
    /// PER's time to solve.
    pub per: Obs,
    /// Uniform's.
    pub uniform: Obs,
}

/// The seeds run once with each replay, in seed order, with their times (episodes, or
/// steps). A seed with two runs on either side (two folders of one configuration and
/// seed, which `perch report` warns of) is no pair: either run could be its partner.
pub fn seed_pairs(per: &Group<'_>, uniform: &Group<'_>, steps: bool) -> Vec<SeedPair> {
    let time = |r: &RunData| {
        r.summary
            .as_ref()
            .map(|s| super::groups::solve_time(s, steps))
    };
    let once = |g: &Group<'_>, seed| g.runs.iter().filter(|r| r.seed() == seed).count() == 1;
    per.runs
        .iter()
        .filter_map(|p| {
            if !once(per, p.seed()) || !once(uniform, p.seed()) {
                return None;
            }
            let u = uniform.runs.iter().find(|u| u.seed() == p.seed())?;
            Some(SeedPair {
                seed: p.seed(),
                per: time(p)?,
                uniform: time(u)?,
            })
        })
        .collect()
}

/// `(PER sooner, uniform sooner, undecided)` over `pairs`.
pub fn sign_counts(pairs: &[SeedPair]) -> (usize, usize, usize) {
    let mut counts = (0, 0, 0);
    for p in pairs {
        match super::stats::score(p.per, p.uniform) {
            1 => counts.0 += 1,
            -1 => counts.1 += 1,
            _ => counts.2 += 1,
        }
    }
    counts
}

/// The exact two-sided sign test's p for `k` successes of `n` decided pairs at ½:
/// `min(1, 2 P(X >= max(k, n - k)))`, `X ~ Binomial(n, ½)`; 1 for no pairs.
pub fn sign_test_p(k: usize, n: usize) -> f64 {
    if n == 0 {
        return 1.0;
    }
    let m = k.max(n - k);
    let mut tail = 0.0;
    let mut c = 1.0f64; // C(n, j), from j = n down
    for j in (m..=n).rev() {
        tail += c;
        c = c * j as f64 / (n - j + 1) as f64;
    }
    (2.0 * tail / 2f64.powi(n as i32)).min(1.0)
}

/// The *Paired by seed* section: at each grid point with both replays, the seeds run
/// with both, how many each replay solved sooner, and the sign test.
pub(super) fn write_paired(md: &mut String, groups: &[Group<'_>]) {
    let Some(pairs) = section_pairs(md, "PER vs uniform, paired by seed", groups) else {
        return;
    };
    let _ = writeln!(
        md,
        "Runs of one seed start from the same initial networks and the same transitions \
         before learning starts, whatever the replay (the seed fixes both), so the two runs \
         of a seed differ in the replay alone from the first update on (and in the machine, \
         for runs made on two; *Machines* says which). Each seed run once with \
         each replay is a pair (a seed run twice on one side is left out): *PER sooner* when its PER run solved in fewer episodes (or \
         solved and the uniform run did not), *uniform sooner* the other way, *undecided* \
         when tied or both unsolved. *p*: the exact two-sided sign test over the decided \
         pairs (the smallest it can be with n decided pairs is 2 / 2ⁿ).\n"
    );
    let _ = writeln!(
        md,
        "| grid point | seeds paired | PER sooner | uniform sooner | undecided | p (sign test) | uniform − PER, episodes: median over pairs both solved |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- |");
    for (per, uni) in pairs {
        let seeds = seed_pairs(per, uni, false);
        let (p, u, undecided) = sign_counts(&seeds);
        let mut diffs: Vec<f64> = seeds
            .iter()
            .filter(|s| !s.per.censored && !s.uniform.censored)
            .map(|s| s.uniform.value - s.per.value)
            .collect();
        let diff = if diffs.is_empty() {
            "—".into()
        } else {
            let pairs = if diffs.len() == 1 { "pair" } else { "pairs" };
            format!(
                "{} ({} {pairs})",
                thousands(median(&mut diffs)),
                diffs.len()
            )
        };
        let _ = writeln!(
            md,
            "| {} | {} | {p} | {u} | {undecided} | {} | {diff} |",
            per.point_label(),
            seeds.len(),
            p_text(sign_test_p(p, p + u))
        );
    }
    md.push('\n');
}

/// The *Compute* section under `heading` (its Markdown line, e.g. `## Compute`): env
/// steps and CPU-hours per configuration and in total.
pub(super) fn write_compute(md: &mut String, heading: &str, groups: &[Group<'_>]) {
    let _ = writeln!(md, "{heading}\n");
    let _ = writeln!(
        md,
        "What the finished runs cost: environment steps, and CPU-hours (each run's training \
         wall-clock time from `summary.json` times the threads it ran on, one where the \
         summary does not say; evaluations included).\n"
    );
    let _ = writeln!(md, "| configuration | runs | env steps | CPU-hours |");
    let _ = writeln!(md, "| --- | --- | --- | --- |");
    let (mut all_runs, mut all_steps, mut all_hours) = (0, 0u64, 0.0);
    for g in groups {
        let summaries: Vec<_> = g.runs.iter().filter_map(|r| r.summary.as_ref()).collect();
        let steps: u64 = summaries.iter().map(|s| s.total_steps).sum();
        let hours: f64 = summaries
            .iter()
            .map(|s| s.wall_s * s.threads.unwrap_or(1) as f64 / 3600.0)
            .sum();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {hours:.2} |",
            g.label(),
            summaries.len(),
            thousands(steps as f64)
        );
        all_runs += summaries.len();
        all_steps += steps;
        all_hours += hours;
    }
    let _ = writeln!(
        md,
        "| **total** | {all_runs} | {} | {all_hours:.2} |\n",
        thousands(all_steps as f64)
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sign_test_is_exact() {
        assert_eq!(sign_test_p(0, 0), 1.0);
        assert!((sign_test_p(5, 5) - 2.0 / 32.0).abs() < 1e-12);
        assert!((sign_test_p(0, 5) - 2.0 / 32.0).abs() < 1e-12);
        // 8 of 10: 2 (C(10,8) + C(10,9) + C(10,10)) / 1024 = 112 / 1024.
        assert!((sign_test_p(8, 10) - 112.0 / 1024.0).abs() < 1e-12);
        assert_eq!(sign_test_p(5, 10), 1.0);
        let pairs = [
            SeedPair {
                seed: 0,
                per: Obs::solved(5.0),
                uniform: Obs::solved(9.0),
            },
            SeedPair {
                seed: 1,
                per: Obs::censored(9.0),
                uniform: Obs::solved(7.0),
            },
            SeedPair {
                seed: 2,
                per: Obs::censored(9.0),
                uniform: Obs::censored(9.0),
            },
        ];
        assert_eq!(sign_counts(&pairs), (1, 1, 1));
    }
}
