//! The *Learning curves* section: one figure per paper figure ([`FIGURES`]) that has at
//! least two configurations among the runs, each curve the mean over seeds with a band
//! of its Student-t 95 % confidence interval.

use super::groups::Group;
use super::runs::RunData;
use super::text::thousands;
use crate::error::Error;
use crate::lab::paper::{FIGURES, PaperFigure};
use crate::lab::plot::{Figure, Series};
use perch_core::replay::ReplayKind;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Episodes averaged by the learning curves' trailing mean.
pub const CURVE_SMOOTHING: usize = 10;

/// Most points per drawn curve (longer curves are thinned evenly).
const MAX_POINTS: usize = 600;

/// A learning curve across seeds.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Curve {
    /// `(episode, mean over runs)`.
    pub mean: Vec<(f64, f64)>,
    /// `(episode, mean - h, mean + h)`, `h = t(0.975, runs − 1) · SE`: the Student-t 95 %
    /// confidence interval of the mean over runs (SE = sample standard deviation /
    /// √runs; zero width for one run).
    pub band: Vec<(f64, f64, f64)>,
}

/// The learning curve of a set of runs: per episode, the mean over runs of each run's
/// trailing mean return over [`CURVE_SMOOTHING`] episodes, with a band of the Student-t
/// 95 % confidence interval of that mean. A run that has ended (solved, or out of budget) counts from then
/// on with its final 100-episode average.
pub fn learning_curve(runs: &[&RunData]) -> Curve {
    let longest = runs.iter().map(|r| r.episodes.len()).max().unwrap_or(0);
    let step = longest.div_ceil(MAX_POINTS).max(1);
    let smoothed: Vec<Vec<f64>> = runs.iter().map(|r| trailing_means(r)).collect();
    let (mut mean, mut band) = (Vec::new(), Vec::new());
    let mut i = 0;
    while i < longest {
        let ys: Vec<f64> = runs
            .iter()
            .zip(&smoothed)
            .filter_map(|(r, s)| {
                s.get(i)
                    .copied()
                    .or_else(|| r.episodes.last().map(|e| e.avg100))
            })
            .filter(|y| y.is_finite())
            .collect();
        if !ys.is_empty() {
            let x = (i + 1) as f64;
            let (m, se) = mean_and_se(&ys);
            let h = if ys.len() < 2 {
                0.0
            } else {
                super::intervals::t_975(ys.len() - 1) * se
            };
            mean.push((x, m));
            band.push((x, m - h, m + h));
        }
        i = if i + step >= longest && i + 1 < longest {
            longest - 1
        } else {
            i + step
        };
    }
    Curve { mean, band }
}

/// Each episode's trailing mean return over the last (up to) [`CURVE_SMOOTHING`]
/// episodes of `run`.
pub(super) fn trailing_means(run: &RunData) -> Vec<f64> {
    let mut sum = 0.0;
    run.episodes
        .iter()
        .enumerate()
        .map(|(i, e)| {
            sum += e.episode_return;
            if i >= CURVE_SMOOTHING {
                sum -= run.episodes[i - CURVE_SMOOTHING].episode_return;
            }
            sum / (i + 1).min(CURVE_SMOOTHING) as f64
        })
        .collect()
}

/// The mean of non-empty data and its standard error (sample standard deviation over
/// √n; 0 for one value).
pub(super) fn mean_and_se(ys: &[f64]) -> (f64, f64) {
    let n = ys.len() as f64;
    let mean = ys.iter().sum::<f64>() / n;
    if ys.len() < 2 {
        return (mean, 0.0);
    }
    let var = ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

impl PaperFigure {
    /// The groups the figure holds: of its replay (or both), differing from the main
    /// configuration in its swept setting only (or not at all).
    pub(super) fn members<'g, 'a>(&self, groups: &'g [Group<'a>]) -> Vec<&'g Group<'a>> {
        groups
            .iter()
            .filter(|g| match self.replay {
                Some(r) => g.replay == Some(r),
                None => g.replay.is_none_or(|r| ReplayKind::ALL.contains(&r)),
            })
            .filter(|g| match self.sweep {
                None => g.diffs.is_empty(),
                Some(key) => g.diffs.iter().all(|(k, _)| k == key),
            })
            .collect()
    }
}

fn curves_figure(title: &str, members: &[&Group<'_>], by_replay: bool) -> Figure {
    let series = members
        .iter()
        .enumerate()
        .map(|(i, g)| {
            let Curve { mean: points, band } = learning_curve(&g.runs);
            Series {
                label: format!(
                    "{} ({} runs)",
                    if by_replay {
                        g.label()
                    } else {
                        g.point_label()
                    },
                    g.runs.len()
                ),
                points,
                band,
                dashed: false,
                color: if by_replay {
                    usize::from(!g.is_per())
                } else {
                    i
                },
            }
        })
        .collect();
    let threshold = members.first().and_then(|g| g.number("solve_threshold"));
    Figure {
        title: title.to_string(),
        x_label: "episode".into(),
        y_label: format!("return (mean of {CURVE_SMOOTHING} episodes)"),
        series,
        reference: threshold.map(|t| (t, format!("solved: 100-episode mean {}", thousands(t)))),
        ..Figure::default()
    }
}

/// The section: how the curves are made, then each paper figure the runs can fill
/// (written as SVG and PNG into `fig_dir`, their paths added to `figures`).
pub(super) fn write_curves(
    md: &mut String,
    groups: &[Group<'_>],
    fig_dir: &Path,
    figures: &mut Vec<PathBuf>,
) -> Result<(), Error> {
    let _ = writeln!(md, "## Learning curves\n");
    let _ = writeln!(
        md,
        "Return per episode, averaged over each run's last {CURVE_SMOOTHING} episodes, then the \
         mean across seeds (line) with the Student-t 95% confidence interval of that mean \
         (band: t(0.975, seeds − 1) times the sample standard deviation across seeds over \
         √seeds; wide with few seeds: 12.7 standard errors each way for two, 4.3 for three, \
         2.26 for ten). A run that \
         has ended (solved, or out of budget) counts from then on with its final 100-episode \
         average, so the curves do not drop when the best runs stop. Dashed: the solve \
         threshold. Each figure is also there as PNG (same name).\n"
    );
    if matches!(crate::lab::plot::font(), Ok(None)) {
        let _ = writeln!(md, "**Note:** {}.\n", crate::lab::plot::NO_FONT);
    }
    for spec in &FIGURES {
        let members = spec.members(groups);
        if members.len() < 2 {
            let _ = writeln!(
                md,
                "- {}: not enough configurations among the runs.\n",
                spec.title
            );
            continue;
        }
        let fig = curves_figure(spec.title, &members, spec.sweep.is_none());
        figures.extend(fig.write_svg_and_png(&fig_dir.join(spec.stem))?);
        let _ = writeln!(
            md,
            "### {}\n\n![{}](figures/{}.svg)\n",
            spec.title, spec.title, spec.stem
        );
    }
    Ok(())
}
