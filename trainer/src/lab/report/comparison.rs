//! The *PER vs uniform* section: at each grid point with runs of both replays, Gehan's
//! censored rank test on the times to solve ([`stats::gehan`]).

use super::groups::Group;
use super::stats;
use super::text::{p_text, smallest_p_text};
use perch_core::replay::ReplayKind;
use std::fmt::Write as _;

/// Pairs of a PER and a uniform group at the same grid point.
pub(super) type Pair<'g, 'a> = (&'g Group<'a>, &'g Group<'a>);

/// The section: how the test reads, the smallest p-values the run counts allow, and one
/// row per grid point with both replays.
pub(super) fn write_comparison(md: &mut String, groups: &[Group<'_>]) {
    let Some(pairs) = section_pairs(md, "PER vs uniform", groups) else {
        return;
    };
    let _ = writeln!(
        md,
        "At each grid point that has runs of both replays: Gehan's generalisation of the \
         Mann–Whitney U test to censored times, two-sided. *P(PER sooner)* is the chance that a \
         PER run solves sooner than a uniform run, ties and undecidable pairs (both unsolved) \
         counted half: 0.5 means no difference, 1 means every PER run is sooner. *p* is exact \
         (all splits of the pooled runs enumerated) for small samples, else from the normal \
         approximation with tie correction. In brackets: the 95% percentile bootstrap \
         interval of P(PER sooner) (each replay's runs resampled on their own; as in the table \
         above).\n"
    );
    write_smallest_p(md, &pairs);
    let _ = writeln!(
        md,
        "| grid point | PER solved | uniform solved | episodes: P(PER sooner) | episodes: p | env steps: P(PER sooner) | env steps: p | episodes: P(PER sooner) [95% CI] |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- | --- |");
    for (per, uni) in pairs {
        write_row(md, per, uni);
    }
    md.push('\n');
}

/// Writes the heading of a section on `pairs`, and its note when there are none;
/// `None` then.
pub(super) fn section_pairs<'g, 'a>(
    md: &mut String,
    heading: &str,
    groups: &'g [Group<'a>],
) -> Option<Vec<Pair<'g, 'a>>> {
    let pairs = pairs(groups);
    let _ = writeln!(md, "## {heading}\n");
    if pairs.is_empty() {
        let _ = writeln!(md, "No grid point has finished runs of both replays.\n");
        return None;
    }
    Some(pairs)
}

/// Every PER group with the uniform group of the same grid point, in table order.
pub(super) fn pairs<'g, 'a>(groups: &'g [Group<'a>]) -> Vec<Pair<'g, 'a>> {
    groups
        .iter()
        .filter(|g| g.is_per())
        .filter_map(|per| {
            groups
                .iter()
                .find(|u| u.replay == Some(ReplayKind::Uniform) && u.diffs == per.diffs)
                .map(|u| (per, u))
        })
        .collect()
}

/// The smallest p-value the exact test can give for each pair of run counts present.
pub(super) fn write_smallest_p(md: &mut String, pairs: &[Pair<'_, '_>]) {
    let mut sizes: Vec<(usize, usize)> = pairs
        .iter()
        .map(|(p, u)| (p.runs.len(), u.runs.len()))
        .collect();
    sizes.sort_unstable();
    sizes.dedup();
    let _ = writeln!(
        md,
        "With few runs the exact test cannot give small p-values: the smallest possible is \
         2 / C(n₁ + n₂, n₁) (every run of one replay sooner than every run of the other): {}. \
         A grid point whose bound is above 0.05 cannot show a significant difference at that \
         level, however large the effect; read *P(PER sooner)* there.\n",
        sizes
            .iter()
            .map(|&(a, b)| {
                format!(
                    "{} for {a} against {b} runs",
                    smallest_p_text(stats::smallest_p(a, b))
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    );
}

/// One grid point's row: runs solved per replay, then the test in episodes and in steps.
fn write_row(md: &mut String, per: &Group<'_>, uni: &Group<'_>) {
    let (se, pe) = test_cells(&per.times(false), &uni.times(false));
    let (ss, ps) = test_cells(&per.times(true), &uni.times(true));
    let interval = super::intervals::sooner_text(&per.times(false), &uni.times(false));
    let _ = writeln!(
        md,
        "| {} | {} / {} | {} / {} | {se} | {pe} | {ss} | {ps} | {interval} |",
        per.point_label(),
        per.solved(),
        per.runs.len(),
        uni.solved(),
        uni.runs.len()
    );
}

/// Gehan's test of PER's times against uniform's as the cells `P(PER sooner)` and `p
/// (exact|normal)`; `—` twice when either side has no runs.
pub(super) fn test_cells(per: &[stats::Obs], uni: &[stats::Obs]) -> (String, String) {
    match stats::gehan(per, uni) {
        Some(t) => (
            format!("{:.2}", t.sooner),
            format!(
                "{} ({})",
                p_text(t.p),
                if t.exact { "exact" } else { "normal" }
            ),
        ),
        None => ("—".into(), "—".into()),
    }
}
