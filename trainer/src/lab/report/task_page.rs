//! The task page: what `perch report` writes for runs of the tasks beyond the paper's
//! pendulum (the task grid, [`crate::lab::tasks`]), one section per task in `perch tasks`
//! order (tasks perch does not know last, by name), each with PER vs uniform, every run,
//! what the runs cost and the learning curves.
//!
//! Contracts:
//! - A task is judged by its deterministic evaluations (`evals.csv`). A run *reaches* the
//!   threshold (the run's `solve_threshold`, Gymnasium's `reward_threshold`) at the first
//!   evaluation whose mean return is at least it; its time is the training steps at that
//!   evaluation. A run that never does is censored at its last evaluation (at the steps
//!   it ran, without evaluations). Those times go through the pendulum page's censored
//!   quantiles and Gehan test (`stats`, `comparison`), beside the training average's
//!   first solve (`groups`' solve times).
//! - Returns at the end of the budget are compared too: the final evaluations' mean ±
//!   sample standard deviation per replay and the Mann–Whitney test on them, for tasks
//!   where no run reaches the threshold (the time-to-reach test then has nothing to say).
//! - Curves are drawn on environment steps: per step, the median over a group's runs and
//!   a band from the 25th to the 75th percentile over them (R's type 7), since with 3-5
//!   seeds a standard error would claim a spread the runs do not show. A run counts at a
//!   step from its first point to its last, holding its latest value between points
//!   (no run is extended past its end).
//! - Every cell of the run list is its run's own record: best and final evaluation are
//!   `summary.json`'s, to 0.1.

use super::comparison::{pairs, test_cells, write_smallest_p};
use super::curves::{mean_and_se, trailing_means};
use super::every_run::run_cell;
use super::groups::{Group, group_runs_around, reach_time, threshold};
use super::runs::RunData;
use super::stats::{Obs, Quantile, quantile};
use super::text::{median_iqr, quantile_text, thousands};
use crate::error::Error;
use crate::lab::plot::{Figure, Series};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Points per drawn training curve.
const CURVE_POINTS: usize = 300;

/// Writes every task's section of the task page; `runs` are of tasks other than the
/// pendulum. Returns the configurations found.
pub(super) fn write_tasks(
    md: &mut String,
    runs: &[RunData],
    fig_dir: &Path,
    figures: &mut Vec<PathBuf>,
) -> Result<usize, Error> {
    let mut names: Vec<&str> = runs.iter().map(RunData::task).collect();
    let order = |n: &str| perch_tasks::Task::NAMES.iter().position(|k| *k == n);
    names.sort_by_key(|n| (order(n).unwrap_or(usize::MAX), *n));
    names.dedup();
    let mut configurations = 0;
    for name in names {
        let of_task: Vec<RunData> = runs.iter().filter(|r| r.task() == name).cloned().collect();
        let groups = group_runs_around(&of_task, &main_configs(name));
        configurations += groups.len();
        write_task(md, name, &groups, fig_dir, figures)?;
    }
    Ok(configurations)
}

/// The task grid's main configurations of `task` (full, then `--quick`), in the form
/// the groups compare: the reference its variants are labelled against.
fn main_configs(task: &str) -> Vec<serde_json::Map<String, serde_json::Value>> {
    use crate::lab::experiment::{TasksOptions, config_key, tasks_grid, without_neutral};
    [false, true]
        .into_iter()
        .filter_map(|quick| {
            let plan = tasks_grid(&TasksOptions {
                tasks: vec![task.to_string()],
                seeds: Some(1),
                quick,
                train_flags: Vec::new(),
                out: PathBuf::new(),
            })
            .ok()?;
            let main = plan.points.first()?;
            Some(without_neutral(&config_key(&main.config, false)))
        })
        .collect()
}

/// One task's section.
fn write_task(
    md: &mut String,
    task: &str,
    groups: &[Group<'_>],
    fig_dir: &Path,
    figures: &mut Vec<PathBuf>,
) -> Result<(), Error> {
    let gym = perch_tasks::Task::find(task).map_or(String::new(), |t| {
        format!(" (Gymnasium's {})", t.gymnasium_id())
    });
    let _ = writeln!(md, "## {task}{gym}\n");
    let Some(first) = groups.first() else {
        let _ = writeln!(md, "No finished runs.\n");
        return Ok(());
    };
    let threshold = threshold(first, task);
    let _ = writeln!(
        md,
        "**Reached** means a deterministic evaluation (every {} env steps, mean return over {} \
         episodes) first reaches {}; *env steps to reach* is the training steps at that \
         evaluation. A run that never reached it is **censored** at its last evaluation (`> n`). \
         The *training average* is the mean of the last {} training episodes; its column gives \
         the episode (env steps) at which it first reached the threshold, as the pendulum \
         page's solve does.\n",
        thousands(first.number("eval_every").unwrap_or(0.0)),
        thousands(first.number("eval_episodes").unwrap_or(0.0)),
        thousands(threshold),
        thousands(first.number("solve_window").unwrap_or(100.0)),
    );
    write_table(md, groups, threshold);
    write_test(md, groups, threshold);
    write_final_test(md, groups);
    write_runs(md, groups, threshold);
    super::after_solve::write_compute(md, &format!("### {task}: compute"), groups);
    write_curves(md, task, groups, threshold, fig_dir, figures)
}

fn reach_times(g: &Group<'_>, threshold: f64) -> Vec<Obs> {
    g.runs.iter().map(|r| reach_time(r, threshold)).collect()
}

/// `median [IQR]` of the summaries' values `pick` gives (runs without one left out).
fn summary_median(g: &Group<'_>, pick: fn(&crate::runlog::Summary) -> Option<f64>) -> String {
    let values: Vec<Obs> = g
        .runs
        .iter()
        .filter_map(|r| r.summary.as_ref().and_then(pick))
        .map(Obs::solved)
        .collect();
    median_iqr(&values)
}

/// One row per configuration.
fn write_table(md: &mut String, groups: &[Group<'_>], threshold: f64) {
    let t = thousands(threshold);
    let _ = writeln!(
        md,
        "| configuration | config | reached / runs | env steps to evaluation ≥ {t}: median [IQR] | best evaluation: median [IQR] | final evaluation: median [IQR] | training average ≥ {t}, env steps: median [IQR] |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- |");
    for g in groups {
        let times = reach_times(g, threshold);
        let _ = writeln!(
            md,
            "| {} | `{}` | {} / {} | {} | {} | {} | {} |",
            g.label(),
            g.hash,
            times.iter().filter(|o| !o.censored).count(),
            g.runs.len(),
            median_iqr(&times),
            summary_median(g, |s| s.best_eval),
            summary_median(g, |s| s.final_eval),
            median_iqr(&g.times(true)),
        );
    }
    md.push('\n');
}

/// PER against uniform at each configuration with both: Gehan's test on the env steps to
/// reach the threshold in evaluation, and on the training average's.
fn write_test(md: &mut String, groups: &[Group<'_>], threshold: f64) {
    let pairs = pairs(groups);
    if pairs.is_empty() {
        let _ = writeln!(md, "No configuration has finished runs of both replays.\n");
        return;
    }
    let _ = writeln!(
        md,
        "PER vs uniform: Gehan's censored rank test on the env steps to reach, two-sided, as on \
         the pendulum page; *P(PER sooner)* is the chance that a PER run reaches the threshold \
         sooner than a uniform run (ties and pairs of two censored runs counted half).\n"
    );
    write_smallest_p(md, &pairs);
    let _ = writeln!(
        md,
        "| configuration | evaluation: P(PER sooner) | evaluation: p | training average: P(PER sooner) | training average: p |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- |");
    for (per, uni) in pairs {
        let (es, ep) = test_cells(&reach_times(per, threshold), &reach_times(uni, threshold));
        let (ts, tp) = test_cells(&per.times(true), &uni.times(true));
        let _ = writeln!(md, "| {} | {es} | {ep} | {ts} | {tp} |", per.point_label());
    }
    md.push('\n');
}

/// PER against uniform at each configuration with both on the final evaluation return
/// (every run of a configuration ends at the same budget): mean ± sample standard
/// deviation per replay and the Mann–Whitney U test (Gehan's test with nothing censored,
/// on the returns negated so that "sooner" reads "higher").
fn write_final_test(md: &mut String, groups: &[Group<'_>]) {
    let pairs = pairs(groups);
    if pairs.is_empty() {
        return;
    }
    let _ = writeln!(
        md,
        "PER vs uniform on the final evaluation (each run's last evaluation, at the end of its \
         budget; the figures a paper's table at a fixed number of steps gives): mean ± sample \
         standard deviation over the runs, and the Mann–Whitney U test, two-sided; *P(PER \
         higher)* is the chance that a PER run ends higher than a uniform run (ties counted \
         half). The smallest possible p is the one stated above.\n"
    );
    let _ = writeln!(
        md,
        "| configuration | PER: final evaluation, mean ± sd (runs) | uniform: final evaluation, mean ± sd (runs) | P(PER higher) | p |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- |");
    for (per, uni) in pairs {
        let (p, u) = (final_evals(per), final_evals(uni));
        let negated = |v: &[f64]| v.iter().map(|x| Obs::solved(-x)).collect::<Vec<_>>();
        let (higher, pv) = test_cells(&negated(&p), &negated(&u));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {higher} | {pv} |",
            per.point_label(),
            mean_sd(&p),
            mean_sd(&u)
        );
    }
    md.push('\n');
}

/// The final evaluations of a group's runs that have one.
fn final_evals(g: &Group<'_>) -> Vec<f64> {
    let finals = g.runs.iter().filter_map(|r| r.summary.as_ref()?.final_eval);
    finals.filter(|v| v.is_finite()).collect()
}

/// `mean ± sd (n)`, the sample standard deviation (`—` for no values, no `± sd` for one).
fn mean_sd(v: &[f64]) -> String {
    match v.len() {
        0 => "—".into(),
        1 => format!("{} (1)", thousands(v[0])),
        n => {
            let (mean, se) = mean_and_se(v);
            let sd = se * (n as f64).sqrt();
            format!("{} ± {} ({n})", thousands(mean), thousands(sd))
        }
    }
}

/// Every finished run, one row each.
fn write_runs(md: &mut String, groups: &[Group<'_>], threshold: f64) {
    let _ = writeln!(
        md,
        "Every run: env steps to reach in evaluation; best and final evaluation (summary.json); \
         the training average's first solve, episodes (env steps); what it ran.\n"
    );
    let _ = writeln!(
        md,
        "| run | configuration | seed | env steps to reach | best evaluation | final evaluation | training average solved | env steps run | wall |"
    );
    let _ = writeln!(
        md,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let one = |v: Option<f64>| v.map_or("—".into(), |v| format!("{v:.1}"));
    for g in groups {
        for r in &g.runs {
            let Some(s) = r.summary.as_ref() else {
                continue; // groups hold finished runs only
            };
            let reach = reach_time(r, threshold);
            let reach = quantile_text(Some(if reach.censored {
                Quantile::Above(reach.value)
            } else {
                Quantile::Value(reach.value)
            }));
            let _ = writeln!(
                md,
                "| `{}` | {} | {} | {reach} | {} | {} | {} | {} | {} |",
                r.name(),
                g.label(),
                r.seed(),
                one(s.best_eval),
                one(s.final_eval),
                run_cell(s),
                thousands(s.total_steps as f64),
                crate::lab::experiment::format_duration(s.wall_s),
            );
        }
    }
    md.push('\n');
}

/// A run's points `(env steps, value)` for one figure.
type Points = fn(&RunData) -> Vec<(f64, f64)>;

/// Each episode's trailing mean return at its end.
fn training_points(r: &RunData) -> Vec<(f64, f64)> {
    let xs = r.episodes.iter().map(|e| e.total_steps as f64);
    xs.zip(trailing_means(r)).collect()
}

/// Each evaluation's mean return.
fn evaluation_points(r: &RunData) -> Vec<(f64, f64)> {
    let rows = r.evals.iter();
    rows.map(|e| (e.total_steps as f64, e.mean_return))
        .collect()
}

/// The training-return and the evaluation-return figures of a task.
fn write_curves(
    md: &mut String,
    task: &str,
    groups: &[Group<'_>],
    threshold: f64,
    fig_dir: &Path,
    figures: &mut Vec<PathBuf>,
) -> Result<(), Error> {
    let smoothing = super::curves::CURVE_SMOOTHING;
    let _ = writeln!(
        md,
        "Learning curves on env steps: the median over each configuration's runs (line) and \
         their 25th to 75th percentile (band). Training: each run's return averaged over its \
         last {smoothing} episodes. Evaluation: each run's evaluation mean return. Dashed: the \
         threshold. Each figure is also there as PNG (same name).\n"
    );
    let smoothed = format!("training return (mean of {smoothing} episodes)");
    let kinds: [(&str, &str, Points); 2] = [
        ("training", &smoothed, training_points),
        (
            "evaluation",
            "evaluation return (deterministic)",
            evaluation_points,
        ),
    ];
    for (kind, y_label, points) in kinds {
        let series: Vec<Series> = groups
            .iter()
            .map(|g| group_series(g, points, color_of(groups, g)))
            .filter(|s| !s.points.is_empty())
            .collect();
        let title = format!("{task}: {kind} return, PER vs uniform");
        if series.is_empty() {
            let _ = writeln!(md, "- {title}: no points among the runs.\n");
            continue;
        }
        let stem = format!("{task}-{kind}");
        let fig = Figure {
            title: title.clone(),
            x_label: "environment steps".into(),
            y_label: y_label.into(),
            series,
            reference: Some((threshold, format!("threshold {}", thousands(threshold)))),
            ..Figure::default()
        };
        figures.extend(fig.write_svg_and_png(&fig_dir.join(&stem))?);
        let _ = writeln!(md, "### {title}\n\n![{title}](figures/{stem}.svg)\n");
    }
    Ok(())
}

/// A group's palette colour: a pair per configuration in table order (PER, then
/// uniform), so the main configuration's are 0 and 1 as on the pendulum page.
fn color_of(groups: &[Group<'_>], g: &Group<'_>) -> usize {
    let mut points: Vec<String> = groups.iter().map(Group::point_label).collect();
    points.dedup();
    let label = g.point_label();
    let k = points.iter().position(|p| *p == label).unwrap_or(0);
    2 * k + usize::from(!g.is_per())
}

/// A group's median curve with its interquartile band, from each run's points, in
/// palette colour `color`.
fn group_series(g: &Group<'_>, points_of: Points, color: usize) -> Series {
    let runs: Vec<Vec<(f64, f64)>> = g.runs.iter().map(|r| points_of(r)).collect();
    let xs = grid(&runs);
    let mut series = Series {
        label: format!("{} ({} runs)", g.label(), g.runs.len()),
        color,
        ..Series::default()
    };
    for x in xs {
        let values: Vec<Obs> = runs
            .iter()
            .filter_map(|points| value_at(points, x))
            .map(Obs::solved)
            .collect();
        let at = |p: f64| match quantile(&values, p) {
            Some(Quantile::Value(v) | Quantile::Above(v)) => Some(v),
            None => None,
        };
        if let (Some(lo), Some(mid), Some(hi)) = (at(0.25), at(0.5), at(0.75)) {
            series.points.push((x, mid));
            series.band.push((x, lo, hi));
        }
    }
    series
}

/// Where the curve is drawn: every x of the runs when they are few (evaluations), else
/// [`CURVE_POINTS`] evenly over their span.
fn grid(runs: &[Vec<(f64, f64)>]) -> Vec<f64> {
    let mut xs: Vec<f64> = runs.iter().flatten().map(|p| p.0).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let (Some(&lo), Some(&hi)) = (xs.first(), xs.last()) else {
        return xs;
    };
    if xs.len() <= CURVE_POINTS {
        return xs;
    }
    let step = (hi - lo) / (CURVE_POINTS - 1) as f64;
    (0..CURVE_POINTS).map(|i| lo + step * i as f64).collect()
}

/// A run's value at `x`: its latest point at or before `x`, within its span.
fn value_at(points: &[(f64, f64)], x: f64) -> Option<f64> {
    let last = points.last()?;
    if x > last.0 {
        return None;
    }
    let after = points.partition_point(|p| p.0 <= x);
    after
        .checked_sub(1)
        .map(|i| points[i].1)
        .filter(|v| v.is_finite())
}
