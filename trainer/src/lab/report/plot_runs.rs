//! `perch plot`: one line per run, from run folders, into one SVG or PNG figure.
//!
//! Runs it cannot read are warned about and counted, and if none is left it fails
//! ([`Error::NoUsableRuns`]) instead of drawing an empty figure.

use super::runs;
use super::text::thousands;
use crate::error::Error;
use crate::lab::plot::{Figure, Series};
use crate::runlog::Episode;
use std::path::{Path, PathBuf};

/// Most points per drawn line (longer runs are thinned evenly).
const MAX_POINTS: usize = 600;

/// What `perch plot` draws on the y axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Metric {
    /// The trainer's 100-episode average (`avg100`).
    Avg100,
    /// The return of each episode.
    Return,
}

/// What `perch plot` draws on the x axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum XAxis {
    /// Episode number.
    Episode,
    /// Environment steps.
    Steps,
}

impl Metric {
    /// The episode's value.
    fn of(self, e: &Episode) -> f64 {
        match self {
            Metric::Avg100 => e.avg100,
            Metric::Return => e.episode_return,
        }
    }

    /// The axis label.
    fn label(self) -> &'static str {
        match self {
            Metric::Avg100 => "return (100-episode mean)",
            Metric::Return => "return",
        }
    }
}

impl XAxis {
    /// Where the episode lies on the axis.
    fn of(self, e: &Episode) -> f64 {
        match self {
            XAxis::Episode => e.episode as f64,
            XAxis::Steps => e.total_steps as f64,
        }
    }

    /// The axis label.
    fn label(self) -> &'static str {
        match self {
            XAxis::Episode => "episode",
            XAxis::Steps => "environment steps",
        }
    }
}

/// What [`plot_runs`] drew.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plotted {
    /// Runs drawn, one line each.
    pub runs: usize,
    /// Run folders skipped (unreadable, or without episodes).
    pub skipped: usize,
    /// What the user should know (skipped runs, unsearchable folders, roots without
    /// runs, two folders of one configuration and seed), one line each.
    pub warnings: Vec<String>,
}

/// `perch plot`: one line per run (folders under a given folder that is not a run are
/// taken too; each run once), into `out` (`.svg` or `.png`). Runs that cannot be read
/// are skipped with a warning; if no run is left, nothing is drawn and the error names
/// every skipped run and why.
pub fn plot_runs(
    dirs: &[PathBuf],
    out: &Path,
    metric: Metric,
    x: XAxis,
    title: Option<&str>,
) -> Result<Plotted, Error> {
    let loaded = runs::load_runs(dirs)?;
    let all = &loaded.runs;
    if all.is_empty() && !loaded.skipped.is_empty() {
        return Err(Error::NoUsableRuns {
            skipped: loaded
                .skipped
                .iter()
                .map(|s| (s.dir.clone(), s.why.clone()))
                .collect(),
        });
    }
    if all.is_empty() {
        return Err(Error::Plot {
            path: out.to_path_buf(),
            why: "no run folder (with a config.json) among the arguments".into(),
        });
    }
    let series = all
        .iter()
        .enumerate()
        .map(|(i, r)| Series {
            label: r.name(),
            points: thin(&r.episodes).map(|e| (x.of(e), metric.of(e))).collect(),
            color: i,
            ..Series::default()
        })
        .collect();
    // One solve line, where every run has the same threshold (runs of several tasks or
    // thresholds get none, and a warning).
    let mut warnings = loaded.warnings.clone();
    let thresholds: Vec<Option<f64>> = all.iter().map(|r| r.number("solve_threshold")).collect();
    let threshold = match thresholds.split_first() {
        Some((first, rest)) if rest.iter().all(|t| t == first) => *first,
        _ => {
            let mut seen: Vec<String> = all
                .iter()
                .zip(&thresholds)
                .map(|(r, t)| {
                    let t = t.map_or_else(|| "none".to_string(), thousands);
                    format!("{t} for {}", r.task())
                })
                .collect();
            seen.sort();
            seen.dedup();
            warnings.push(format!(
                "the runs have different solve thresholds ({}); no solve line is drawn",
                seen.join(", ")
            ));
            None
        }
    };
    let fig = Figure {
        title: title.map_or_else(
            || match all.len() {
                1 => "1 run".to_string(),
                n => format!("{n} runs"),
            },
            str::to_string,
        ),
        x_label: x.label().into(),
        y_label: metric.label().into(),
        series,
        reference: threshold.map(|t| (t, format!("solved: {}", thousands(t)))),
        ..Figure::default()
    };
    // As `perch report` does for its page: the figure's folder is made if missing.
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(Error::io(parent))?;
    }
    fig.write(out)?;
    Ok(Plotted {
        runs: all.len(),
        skipped: loaded.skipped.len(),
        warnings,
    })
}

/// Every episode of a short run, evenly thinned to about [`MAX_POINTS`] (keeping the last).
fn thin(episodes: &[Episode]) -> impl Iterator<Item = &Episode> {
    let step = episodes.len().div_ceil(MAX_POINTS).max(1);
    let last = episodes.len().saturating_sub(1);
    episodes
        .iter()
        .enumerate()
        .filter(move |(i, _)| i % step == 0 || *i == last)
        .map(|(_, e)| e)
}
