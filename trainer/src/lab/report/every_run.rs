//! The *Every run* section: each finished run's time to solve, one row per
//! configuration and one column per seed, so per-seed figures are read off, not copied.

use super::groups::{Group, solve_time};
use super::machines::{machine_letter, machines};
use super::stats::Quantile;
use super::text::quantile_text;
use crate::runlog::Summary;
use std::fmt::Write as _;

/// One run's time to solve as a table cell: `559 (118,358)` when it solved, the
/// censored bound `> 2,474 (> 1,500,000)` when it did not, `?` for a summary that says
/// solved without saying when.
pub(super) fn run_cell(summary: &Summary) -> String {
    let incomplete = summary.solved_episode.is_none() || summary.solved_steps.is_none();
    if summary.solved && incomplete {
        return "?".into();
    }
    let text = |steps| {
        let t = solve_time(summary, steps);
        quantile_text(Some(if t.censored {
            Quantile::Above(t.value)
        } else {
            Quantile::Value(t.value)
        }))
    };
    format!("{} ({})", text(false), text(true))
}

/// Episodes (steps) to solve of every finished run, one row per configuration and one
/// column per seed that any run has, so that per-seed figures can be read off rather
/// than copied. Two finished runs of one configuration and seed (folders made twice)
/// share their cell, joined by ` / `, as the solve table counts both.
pub(super) fn write_every_run(md: &mut String, groups: &[Group<'_>]) {
    let seeds: std::collections::BTreeSet<u64> = groups
        .iter()
        .flat_map(|g| &g.runs)
        .map(|r| r.seed())
        .collect();
    if seeds.is_empty() {
        return;
    }
    let machines = machines(groups);
    let _ = writeln!(md, "## Every run\n");
    let _ = writeln!(
        md,
        "Episodes to solve of each finished run, environment steps in brackets; `> n` is a \
         run that stopped at its limit unsolved (censored). `·`: no finished run of that seed.{}\n",
        if machines.len() > 1 {
            " `[A]`, `[B]`, …: the machine that made the run (see *Machines*)."
        } else {
            ""
        }
    );
    let header: String = seeds.iter().map(|s| format!(" seed {s} |")).collect();
    let rule: String = seeds.iter().map(|_| " --- |").collect();
    let _ = writeln!(md, "| configuration | config |{header}");
    let _ = writeln!(md, "| --- | --- |{rule}");
    for g in groups {
        let cells: String = seeds
            .iter()
            .map(|&seed| {
                // Groups hold finished runs only, so every run here has its summary.
                let of_seed: Vec<String> = g
                    .runs
                    .iter()
                    .filter(|r| r.seed() == seed)
                    .filter_map(|r| {
                        let s = r.summary.as_ref()?;
                        Some(match machine_letter(&machines, s) {
                            Some(letter) => format!("{} [{letter}]", run_cell(s)),
                            None => run_cell(s),
                        })
                    })
                    .collect();
                let cell = if of_seed.is_empty() {
                    "·".to_string()
                } else {
                    of_seed.join(" / ")
                };
                format!(" {cell} |")
            })
            .collect();
        let _ = writeln!(md, "| {} | `{}` |{cells}", g.label(), g.hash);
    }
    md.push('\n');
}
