//! `perch report` and `perch plot`: run folders in, `results.md` and figures out.
//!
//! - [`runs`] reads run folders; [`stats`] holds the censored quantiles and the rank
//!   test; [`sampling`] the ranks-and-ages analysis of `sampling.csv`; [`falls`] the
//!   terminal transitions the buffers held, from `episodes.csv`.
//! - Runs are grouped by configuration: `config.json` without seed and folder, never the
//!   folder's name. A group's `config` column is the same hash the experiment puts in its
//!   folder names ([`crate::experiment::key_hash`]).
//! - The grid is read off the groups, not assumed: the *reference* configuration is the
//!   most common setting of everything but the replay, replay size, minibatch and τ, with
//!   each of those three at its most common value among that family's configurations
//!   (the centre of the paper's one-at-a-time sweeps). Each group is labelled by its
//!   replay and by what differs from the reference; a paper figure holds the groups
//!   that differ in its one setting only.
//! - Only finished runs (with `summary.json`) enter tables and figures; unfinished ones
//!   are listed. A run that did not solve counts as censored at the episodes (steps) it
//!   ran; see [`stats`] for what that means for medians and the test.
//! - A run folder that cannot be read whole is skipped, never an error for the others:
//!   it is warned about ([`Written::warnings`]), counted in the page's header and listed
//!   with its reason ([`runs`] says what is read, and how each run is visited once).
//! - Nothing a user has is replaced: the page and its `figures/` folder must lie outside
//!   every run folder found (links resolved), else [`report`] fails before writing
//!   anything ([`Error::OutputInRun`]).
//! - `perch plot` draws only runs with episodes: runs it cannot read are warned about
//!   and counted, and if none is left it fails ([`Error::NoUsableRuns`]) instead of
//!   drawing an empty figure.

pub mod falls;
pub mod runs;
pub mod sampling;
pub mod stats;

use crate::error::Error;
use crate::machine::Machine;
use crate::plot::{Figure, Series};
use runs::RunData;
use serde_json::{Map, Value};
use stats::{Obs, Quantile};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The settings the paper sweeps one at a time, with how the report names them.
pub const SWEPT: [(&str, &str); 3] = [
    ("buffer_size", "replay"),
    ("batch_size", "minibatch"),
    ("tau", "τ"),
];

/// Episodes averaged by the learning curves' trailing mean.
pub const CURVE_SMOOTHING: usize = 10;

/// Most points per drawn line (longer curves are thinned evenly).
const MAX_POINTS: usize = 600;

/// The runs of one configuration.
#[derive(Debug, Clone)]
pub struct Group<'a> {
    /// The configuration without seed and folder.
    pub config: Map<String, Value>,
    /// [`crate::experiment::key_hash`] of `config`.
    pub hash: String,
    /// Its finished runs, by seed.
    pub runs: Vec<&'a RunData>,
    /// `rank` or `uniform`.
    pub replay: String,
    /// The settings that differ from the reference configuration (replay aside), swept
    /// settings first.
    pub diffs: Vec<(String, Value)>,
}

impl Group<'_> {
    /// `PER` or `uniform`.
    pub fn replay_name(&self) -> &'static str {
        if self.replay == "rank" {
            "PER"
        } else {
            "uniform"
        }
    }

    /// E.g. `PER, main` or `uniform, replay 10^5`.
    pub fn label(&self) -> String {
        format!("{}, {}", self.replay_name(), self.point_label())
    }

    /// The grid point without the replay: `main` or the differing settings.
    pub fn point_label(&self) -> String {
        if self.diffs.is_empty() {
            return "main".into();
        }
        self.diffs
            .iter()
            .map(|(k, v)| setting_label(k, v))
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn number(&self, key: &str) -> Option<f64> {
        self.config.get(key).and_then(Value::as_f64)
    }

    /// Times to solve of the runs, in episodes (`steps == false`) or environment steps.
    pub fn times(&self, steps: bool) -> Vec<Obs> {
        self.runs
            .iter()
            .filter_map(|r| r.summary.as_ref())
            .map(|s| solve_time(s, steps))
            .collect()
    }

    /// Runs that solved.
    pub fn solved(&self) -> usize {
        self.runs
            .iter()
            .filter(|r| r.summary.as_ref().is_some_and(|s| s.solved))
            .count()
    }
}

/// A run's time to solve, in episodes (`steps == false`) or environment steps: censored
/// at what it ran unless its summary says it solved and when.
fn solve_time(s: &crate::runlog::Summary, steps: bool) -> Obs {
    let (solved, ran) = if steps {
        (s.solved_steps, s.total_steps)
    } else {
        (s.solved_episode, s.episodes)
    };
    match solved {
        Some(v) if s.solved => Obs::solved(v as f64),
        _ => Obs::censored(ran as f64),
    }
}

/// `replay 10^5`, `minibatch 16`, `τ 0.05`, or `key value`.
fn setting_label(key: &str, value: &Value) -> String {
    let name = SWEPT
        .iter()
        .find(|(k, _)| *k == key)
        .map_or(key, |(_, n)| *n);
    let v = match value.as_u64() {
        Some(n) if n >= 1000 && is_power_of_ten(n) => format!("10^{}", n.ilog10()),
        _ => match value {
            Value::String(s) => s.clone(),
            other => other.to_string(),
        },
    };
    format!("{name} {v}")
}

fn is_power_of_ten(n: u64) -> bool {
    n > 0 && 10u64.pow(n.ilog10()) == n
}

/// Groups finished runs by configuration and labels them against the reference.
pub fn group_runs(runs: &[RunData]) -> Vec<Group<'_>> {
    let mut groups: Vec<Group<'_>> = Vec::new();
    for run in runs.iter().filter(|r| r.summary.is_some()) {
        let mut config = run.config.clone();
        config.remove("seed");
        match groups.iter_mut().find(|g| g.config == config) {
            Some(g) => g.runs.push(run),
            None => groups.push(Group {
                hash: crate::experiment::key_hash(&config),
                replay: config
                    .get("replay")
                    .and_then(Value::as_str)
                    .unwrap_or("?")
                    .to_string(),
                config,
                runs: vec![run],
                diffs: Vec::new(),
            }),
        }
    }
    for g in &mut groups {
        g.runs.sort_by_key(|r| r.seed());
    }
    let derived = derived_keys(&groups);
    let reference = reference_config(&groups, &derived);
    for g in &mut groups {
        g.diffs = differences(&reference, &g.config, &derived);
    }
    groups.sort_by(|a, b| {
        sort_key(a)
            .partial_cmp(&sort_key(b))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    groups
}

/// Table order: main first, then each sweep by value, then anything else; PER first.
fn sort_key(g: &Group<'_>) -> (usize, String, f64, bool, String) {
    let replay_last = g.replay != "rank";
    match g.diffs.as_slice() {
        [] => (0, String::new(), 0.0, replay_last, String::new()),
        [(k, v)] if SWEPT.iter().any(|(s, _)| s == k) => {
            let sweep = SWEPT.iter().position(|(s, _)| s == k).unwrap_or(0);
            (
                1 + sweep,
                String::new(),
                v.as_f64().unwrap_or(0.0),
                replay_last,
                String::new(),
            )
        }
        _ => (9, g.point_label(), 0.0, replay_last, g.hash.clone()),
    }
}

/// The settings apart from replay, the swept ones and those `derived` from them, as a
/// comparable string.
fn family(config: &Map<String, Value>, derived: &[String]) -> String {
    let mut rest = config.clone();
    rest.remove("replay");
    for (k, _) in SWEPT {
        rest.remove(k);
    }
    for k in derived {
        rest.remove(k);
    }
    Value::Object(rest).to_string()
}

/// The settings that follow the swept ones: not swept themselves, different between
/// some groups, but equal in every two groups that agree on the swept settings (e.g. a
/// default that `perch train` derives from the replay size). They are read as part of
/// their grid point, not as a difference of their own.
pub fn derived_keys(groups: &[Group<'_>]) -> Vec<String> {
    fn swept<'g>(g: &'g Group<'_>) -> Vec<Option<&'g Value>> {
        SWEPT.iter().map(|(k, _)| g.config.get(*k)).collect()
    }
    let mut keys: Vec<&String> = groups.iter().flat_map(|g| g.config.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| *k != "replay" && *k != "seed" && !SWEPT.iter().any(|(s, _)| s == k))
        .filter(|k| {
            let varies = groups
                .iter()
                .any(|g| g.config.get(*k) != groups[0].config.get(*k));
            let follows = groups.iter().enumerate().all(|(i, g)| {
                groups[i + 1..]
                    .iter()
                    .filter(|h| swept(h) == swept(g))
                    .all(|h| h.config.get(*k) == g.config.get(*k))
            });
            varies && follows
        })
        .cloned()
        .collect()
}

/// The reference configuration (without replay); see the module doc.
fn reference_config(groups: &[Group<'_>], derived: &[String]) -> Map<String, Value> {
    // The family with the most runs (ties: the smallest, for determinism).
    let mut families: Vec<(String, usize)> = Vec::new();
    for g in groups {
        let f = family(&g.config, derived);
        match families.iter_mut().find(|(k, _)| *k == f) {
            Some((_, n)) => *n += g.runs.len(),
            None => families.push((f, g.runs.len())),
        }
    }
    families.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    let Some((main, _)) = families.first() else {
        return Map::new();
    };
    let members: Vec<&Group<'_>> = groups
        .iter()
        .filter(|g| family(&g.config, derived) == *main)
        .collect();
    let mut reference = members[0].config.clone();
    reference.remove("replay");
    for (key, _) in SWEPT {
        // The most common value among the family's configurations (ties: the smallest).
        let mut counts: Vec<(Value, usize)> = Vec::new();
        for g in &members {
            if let Some(v) = g.config.get(key) {
                match counts.iter_mut().find(|(c, _)| c == v) {
                    Some((_, n)) => *n += 1,
                    None => counts.push((v.clone(), 1)),
                }
            }
        }
        counts.sort_by(|a, b| {
            b.1.cmp(&a.1).then_with(|| {
                let (x, y) = (a.0.as_f64().unwrap_or(0.0), b.0.as_f64().unwrap_or(0.0));
                x.partial_cmp(&y).unwrap_or(std::cmp::Ordering::Equal)
            })
        });
        if let Some((v, _)) = counts.into_iter().next() {
            reference.insert(key.to_string(), v);
        }
    }
    reference
}

/// What `config` sets differently from `reference` (the replay and the `derived`
/// settings aside), swept settings first, then by name; a setting missing on one side
/// counts as different.
fn differences(
    reference: &Map<String, Value>,
    config: &Map<String, Value>,
    derived: &[String],
) -> Vec<(String, Value)> {
    let mut keys: Vec<&String> = reference.keys().chain(config.keys()).collect();
    keys.sort_by_key(|k| {
        (
            SWEPT
                .iter()
                .position(|(s, _)| s == k)
                .unwrap_or(SWEPT.len()),
            *k,
        )
    });
    keys.dedup();
    keys.into_iter()
        .filter(|k| *k != "replay" && *k != "seed" && !derived.contains(k))
        .filter(|k| reference.get(*k) != config.get(*k))
        .map(|k| (k.clone(), config.get(k).cloned().unwrap_or(Value::Null)))
        .collect()
}

/// The paper's reported episodes to solve for a grid point (Hou et al. 2017), as text.
pub fn paper_value(g: &Group<'_>) -> &'static str {
    let per = g.replay == "rank";
    match g.diffs.as_slice() {
        [] if per => "≈ 700 (Gym leaderboard best ≈ 850)",
        [] => "≈ 1,300",
        [(k, v)] if k == "buffer_size" => match (per, v.as_u64()) {
            (true, Some(10_000 | 100_000 | 1_000_000)) => "≈ 700",
            (false, Some(10_000)) => "≈ 1,300",
            (false, Some(100_000)) => "1,300–1,400",
            (false, Some(1_000_000)) => "≈ 1,400",
            _ => "—",
        },
        [(k, v)] if k == "tau" && v.as_f64() == Some(0.1) => {
            if per {
                "≈ 600"
            } else {
                "≈ 1,000"
            }
        }
        _ => "—",
    }
}

/// `1234.4` → `1,234`.
pub fn thousands(v: f64) -> String {
    let n = v.round() as i64;
    let digits = n.unsigned_abs().to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    if n < 0 { format!("-{out}") } else { out }
}

fn quantile_text(q: Option<Quantile>) -> String {
    match q {
        None => "—".into(),
        Some(Quantile::Value(v)) => thousands(v),
        Some(Quantile::Above(v)) => format!("> {}", thousands(v)),
    }
}

/// `median [q1–q3]` of censored times.
pub fn median_iqr(obs: &[Obs]) -> String {
    if obs.is_empty() {
        return "—".into();
    }
    format!(
        "{} [{} – {}]",
        quantile_text(stats::quantile(obs, 0.5)),
        quantile_text(stats::quantile(obs, 0.25)),
        quantile_text(stats::quantile(obs, 0.75))
    )
}

/// A learning curve across seeds.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Curve {
    /// `(episode, mean over runs)`.
    pub mean: Vec<(f64, f64)>,
    /// `(episode, mean - SE, mean + SE)`: one standard error of the mean over runs
    /// (sample standard deviation / √runs; zero width for one run).
    pub band: Vec<(f64, f64, f64)>,
}

/// The learning curve of a set of runs: per episode, the mean over runs of each run's
/// trailing mean return over [`CURVE_SMOOTHING`] episodes, with a band of one standard
/// error of that mean. A run that has ended (solved, or out of budget) counts from then
/// on with its final 100-episode average.
pub fn learning_curve(runs: &[&RunData]) -> Curve {
    let longest = runs.iter().map(|r| r.episodes.len()).max().unwrap_or(0);
    let step = longest.div_ceil(MAX_POINTS).max(1);
    let smoothed: Vec<Vec<f64>> = runs
        .iter()
        .map(|r| {
            let mut sum = 0.0;
            r.episodes
                .iter()
                .enumerate()
                .map(|(i, e)| {
                    sum += e.episode_return;
                    if i >= CURVE_SMOOTHING {
                        sum -= r.episodes[i - CURVE_SMOOTHING].episode_return;
                    }
                    sum / (i + 1).min(CURVE_SMOOTHING) as f64
                })
                .collect()
        })
        .collect();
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
            mean.push((x, m));
            band.push((x, m - se, m + se));
        }
        i = if i + step >= longest && i + 1 < longest {
            longest - 1
        } else {
            i + step
        };
    }
    Curve { mean, band }
}

/// The mean of non-empty data and its standard error (sample standard deviation over
/// √n; 0 for one value).
fn mean_and_se(ys: &[f64]) -> (f64, f64) {
    let n = ys.len() as f64;
    let mean = ys.iter().sum::<f64>() / n;
    if ys.len() < 2 {
        return (mean, 0.0);
    }
    let var = ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// What [`report`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// The results page.
    pub results: PathBuf,
    /// Every figure file.
    pub figures: Vec<PathBuf>,
    /// Configurations in the table.
    pub configurations: usize,
    /// Finished runs read.
    pub finished: usize,
    /// Unfinished runs listed.
    pub unfinished: usize,
    /// Run folders skipped (unreadable or incomplete), listed with their reasons.
    pub skipped: usize,
    /// What the user should know (see [`runs::Loaded::warnings`]), one line each.
    pub warnings: Vec<String>,
}

/// One paper figure: which groups it holds.
struct PaperFigure {
    stem: &'static str,
    title: &'static str,
    replay: Option<&'static str>,
    sweep: Option<&'static str>,
}

const PAPER_FIGURES: [PaperFigure; 7] = [
    PaperFigure {
        stem: "fig2-main",
        title: "Fig. 2: PER vs uniform replay",
        replay: None,
        sweep: None,
    },
    PaperFigure {
        stem: "fig3-replay-size-per",
        title: "Fig. 3: PER, replay size",
        replay: Some("rank"),
        sweep: Some("buffer_size"),
    },
    PaperFigure {
        stem: "fig4-replay-size-uniform",
        title: "Fig. 4: uniform, replay size",
        replay: Some("uniform"),
        sweep: Some("buffer_size"),
    },
    PaperFigure {
        stem: "fig5-minibatch-per",
        title: "Fig. 5: PER, minibatch size",
        replay: Some("rank"),
        sweep: Some("batch_size"),
    },
    PaperFigure {
        stem: "fig6-minibatch-uniform",
        title: "Fig. 6: uniform, minibatch size",
        replay: Some("uniform"),
        sweep: Some("batch_size"),
    },
    PaperFigure {
        stem: "fig7-tau-per",
        title: "Fig. 7: PER, soft target update τ",
        replay: Some("rank"),
        sweep: Some("tau"),
    },
    PaperFigure {
        stem: "fig8-tau-uniform",
        title: "Fig. 8: uniform, soft target update τ",
        replay: Some("uniform"),
        sweep: Some("tau"),
    },
];

impl PaperFigure {
    fn members<'g, 'a>(&self, groups: &'g [Group<'a>]) -> Vec<&'g Group<'a>> {
        groups
            .iter()
            .filter(|g| self.replay.is_none_or(|r| g.replay == r))
            .filter(|g| match self.sweep {
                None => g.diffs.is_empty(),
                Some(key) => g.diffs.iter().all(|(k, _)| k == key),
            })
            .collect()
    }
}

/// Reads every run folder under `dir` and writes the results page `out` with its figures
/// in `figures/` beside it; refuses (writing nothing) if either would lie inside a run
/// folder.
pub fn report(dir: &Path, out: &Path) -> Result<Written, Error> {
    let loaded = runs::load_runs(&[dir.to_path_buf()])?;
    let base = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let fig_dir = base.join("figures");
    outside_runs(&[out, &fig_dir], &loaded.folders)?;
    let all = &loaded.runs;
    let skipped = &loaded.skipped;
    let groups = group_runs(all);
    let unfinished: Vec<&RunData> = all.iter().filter(|r| r.summary.is_none()).collect();
    std::fs::create_dir_all(&fig_dir).map_err(Error::io(&fig_dir))?;
    let mut figures = Vec::new();
    let mut md = String::new();
    let finished = all.len() - unfinished.len();

    let _ = writeln!(
        md,
        "# perch: DDPG with prioritized vs uniform replay — results\n"
    );
    let _ = writeln!(
        md,
        "Made by `perch report` from {} run folders under `{}`: {finished} finished, {} unfinished, \
         {} skipped, in {} configurations. Every number and figure below comes from those folders.\n",
        all.len() + skipped.len(),
        dir.display(),
        unfinished.len(),
        skipped.len(),
        groups.len()
    );
    write_criterion(&mut md, &groups);
    write_solve_table(&mut md, &groups);
    write_comparison(&mut md, &groups);
    write_every_run(&mut md, &groups);
    write_machines(&mut md, &groups);

    let _ = writeln!(md, "## Learning curves\n");
    let _ = writeln!(
        md,
        "Return per episode, averaged over each run's last {CURVE_SMOOTHING} episodes, then the \
         mean across seeds (line) ± one standard error of that mean (band: the sample standard \
         deviation across seeds over √seeds, about a 68% confidence interval; with two seeds \
         it spans exactly the two runs). A run that \
         has ended (solved, or out of budget) counts from then on with its final 100-episode \
         average, so the curves do not drop when the best runs stop. Dashed: the solve \
         threshold. Each figure is also there as PNG (same name).\n"
    );
    if matches!(crate::plot::font(), Ok(None)) {
        let _ = writeln!(md, "**Note:** {}.\n", crate::plot::NO_FONT);
    }
    for spec in &PAPER_FIGURES {
        let members = spec.members(&groups);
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

    let section = sampling_section(&groups, &fig_dir, &mut figures)?;
    md.push_str(&section);
    write_falls(&mut md, &groups);
    write_configurations(&mut md, &groups);
    if !unfinished.is_empty() {
        let _ = writeln!(md, "## Unfinished runs (not counted)\n");
        for r in &unfinished {
            let _ = writeln!(
                md,
                "- `{}` ({} episodes so far)",
                r.name(),
                r.episodes.len()
            );
        }
        md.push('\n');
    }
    if !skipped.is_empty() {
        let _ = writeln!(md, "## Skipped run folders (not counted)\n");
        for s in skipped {
            let name = s.dir.strip_prefix(dir).unwrap_or(&s.dir);
            let _ = writeln!(md, "- `{}`: {}", name.display(), s.why);
        }
        md.push('\n');
    }
    crate::atomic::write(out, md.as_bytes()).map_err(Error::io(out))?;
    Ok(Written {
        results: out.to_path_buf(),
        figures,
        configurations: groups.len(),
        finished,
        unfinished: unfinished.len(),
        skipped: skipped.len(),
        warnings: loaded.warnings.clone(),
    })
}

/// Fails with [`Error::OutputInRun`] if any of `outputs` lies at or below one of the
/// run `folders` (by canonical path, so `..` and links do not hide it).
fn outside_runs(outputs: &[&Path], folders: &[runs::Found]) -> Result<(), Error> {
    for out in outputs {
        let at = resolved(out);
        if let Some(f) = folders.iter().find(|f| at.starts_with(&f.canonical)) {
            return Err(Error::OutputInRun {
                out: out.to_path_buf(),
                run: f.dir.clone(),
            });
        }
    }
    Ok(())
}

/// Where `path` would be written: its longest existing ancestor canonicalised (links
/// and `..` resolved), the rest of it appended (`..` there taken lexically, as no link
/// can hide in folders that do not exist yet).
fn resolved(path: &Path) -> PathBuf {
    use std::path::Component;
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let parts: Vec<Component<'_>> = absolute.components().collect();
    for existing in (1..=parts.len()).rev() {
        let prefix: PathBuf = parts[..existing].iter().collect();
        let Ok(mut at) = std::fs::canonicalize(&prefix) else {
            continue;
        };
        for part in &parts[existing..] {
            match part {
                Component::ParentDir => {
                    at.pop();
                }
                Component::Normal(name) => at.push(name),
                _ => {}
            }
        }
        return at;
    }
    absolute
}

fn write_criterion(md: &mut String, groups: &[Group<'_>]) {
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

fn write_solve_table(md: &mut String, groups: &[Group<'_>]) {
    let _ = writeln!(md, "## Episodes and steps to solve\n");
    let _ = writeln!(
        md,
        "| configuration | config | solved / runs | episodes to solve: median [IQR] | env steps to solve: median [IQR] | paper: episodes to solve |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- |");
    for g in groups {
        let _ = writeln!(
            md,
            "| {} | `{}` | {} / {} | {} | {} | {} |",
            g.label(),
            g.hash,
            g.solved(),
            g.runs.len(),
            median_iqr(&g.times(false)),
            median_iqr(&g.times(true)),
            paper_value(g)
        );
    }
    let _ = writeln!(
        md,
        "\n`config` is the hash of the configuration that the experiment's run-folder names carry \
         (`{{task}}__{{replay}}__{{label}}__{{config}}__{{seed}}`). Paper values: Hou et al. (2017), \
         read off their text and figures; the paper gives none for the minibatch sweep or τ = 0.05, \
         and for uniform replay only the trend from about 1,300 episodes at 10^4 to about 1,400 at \
         10^6 (the 10^5 entry is that range, not a value of theirs).\n"
    );
}

/// One run's time to solve as a table cell: `559 (118,358)` when it solved, the
/// censored bound `> 2,474 (> 1,500,000)` when it did not, `?` for a summary that says
/// solved without saying when.
fn run_cell(summary: &crate::runlog::Summary) -> String {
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
fn write_every_run(md: &mut String, groups: &[Group<'_>]) {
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

/// The distinct machines of the finished runs, as their summaries record them: recorded
/// ones by label, then `None` (summaries written before perch recorded the machine) if
/// any run lacks a record.
fn machines<'a>(groups: &[Group<'a>]) -> Vec<Option<&'a Machine>> {
    let mut seen: Vec<Option<&Machine>> = summaries(groups).map(|s| s.machine.as_ref()).collect();
    seen.sort_by_key(|m| (m.is_none(), *m));
    seen.dedup();
    seen
}

/// The summaries of the groups' runs (groups hold finished runs only).
fn summaries<'a>(groups: &[Group<'a>]) -> impl Iterator<Item = &'a crate::runlog::Summary> {
    groups
        .iter()
        .flat_map(|g| g.runs.iter().copied())
        .filter_map(|r| r.summary.as_ref())
}

/// The letter (`A`, `B`, …, by position in `machines`) of a run's machine, when the runs
/// come from more than one.
fn machine_letter(machines: &[Option<&Machine>], s: &crate::runlog::Summary) -> Option<String> {
    if machines.len() < 2 {
        return None;
    }
    let i = machines.iter().position(|m| *m == s.machine.as_ref())?;
    Some(letter(i))
}

/// `A` … `Z`, then `M27`, `M28`, ….
fn letter(i: usize) -> String {
    match u8::try_from(i) {
        Ok(n) if n < 26 => char::from(b'A' + n).to_string(),
        _ => format!("M{}", i + 1),
    }
}

/// Which machines made the finished runs, and how many runs each.
fn write_machines(md: &mut String, groups: &[Group<'_>]) {
    let machines = machines(groups);
    let runs: Vec<&crate::runlog::Summary> = summaries(groups).collect();
    if runs.is_empty() {
        return;
    }
    let _ = writeln!(md, "## Machines\n");
    let unrecorded = "not recorded (the run's summary predates perch's machine record)";
    if let [only] = machines.as_slice() {
        let _ = writeln!(
            md,
            "All {} finished runs: {}. On one machine the same seed and configuration make the \
             same run bit for bit.\n",
            runs.len(),
            only.map_or(unrecorded.to_string(), |m| format!("`{}`", m.label()))
        );
        return;
    }
    let _ = writeln!(
        md,
        "The finished runs come from {} machines (as each run's `summary.json` records it). \
         The same seed makes a different run on CPUs that differ in instruction set, so a \
         seed's run is reproducible only on its own kind of machine; each run is still a fair \
         sample of its configuration.\n",
        machines.len()
    );
    let _ = writeln!(md, "| | machine | finished runs |");
    let _ = writeln!(md, "| --- | --- | --- |");
    for (i, m) in machines.iter().enumerate() {
        let count = runs.iter().filter(|s| s.machine.as_ref() == *m).count();
        let name = m.map_or(unrecorded.to_string(), |m| format!("`{}`", m.label()));
        let _ = writeln!(md, "| {} | {name} | {count} |", letter(i));
    }
    md.push('\n');
}

fn write_comparison(md: &mut String, groups: &[Group<'_>]) {
    let pairs: Vec<(&Group<'_>, &Group<'_>)> = groups
        .iter()
        .filter(|g| g.replay == "rank")
        .filter_map(|per| {
            groups
                .iter()
                .find(|u| u.replay == "uniform" && u.diffs == per.diffs)
                .map(|u| (per, u))
        })
        .collect();
    let _ = writeln!(md, "## PER vs uniform\n");
    if pairs.is_empty() {
        let _ = writeln!(md, "No grid point has finished runs of both replays.\n");
        return;
    }
    let _ = writeln!(
        md,
        "At each grid point that has runs of both replays: Gehan's generalisation of the \
         Mann–Whitney U test to censored times, two-sided. *P(PER sooner)* is the chance that a \
         PER run solves sooner than a uniform run, ties and undecidable pairs (both unsolved) \
         counted half: 0.5 means no difference, 1 means every PER run is sooner. *p* is exact \
         (all splits of the pooled runs enumerated) for small samples, else from the normal \
         approximation with tie correction.\n"
    );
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
            .map(|&(a, b)| format!("{:.3} for {a} against {b} runs", stats::smallest_p(a, b)))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        md,
        "| grid point | PER solved | uniform solved | episodes: P(PER sooner) | episodes: p | env steps: P(PER sooner) | env steps: p |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- |");
    for (per, uni) in pairs {
        let test = |steps: bool| match stats::gehan(&per.times(steps), &uni.times(steps)) {
            Some(t) => (
                format!("{:.2}", t.sooner),
                format!("{:.3} ({})", t.p, if t.exact { "exact" } else { "normal" }),
            ),
            None => ("—".into(), "—".into()),
        };
        let (se, pe) = test(false);
        let (ss, ps) = test(true);
        let _ = writeln!(
            md,
            "| {} | {} / {} | {} / {} | {se} | {pe} | {ss} | {ps} |",
            per.point_label(),
            per.solved(),
            per.runs.len(),
            uni.solved(),
            uni.runs.len()
        );
    }
    md.push('\n');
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
                    usize::from(g.replay != "rank")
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

fn write_configurations(md: &mut String, groups: &[Group<'_>]) {
    let Some(main) = groups.iter().find(|g| g.diffs.is_empty()) else {
        return;
    };
    let _ = writeln!(md, "## The main configuration\n");
    let _ = writeln!(
        md,
        "Every setting of the main configuration (PER's; uniform differs only in `replay`), as \
         `config.json` records it; each other row of the tables differs in what its label says.\n"
    );
    let _ = writeln!(md, "| setting | value |\n| --- | --- |");
    for (k, v) in &main.config {
        if k != "replay" {
            let _ = writeln!(md, "| `{k}` | `{v}` |");
        }
    }
    md.push('\n');
    for key in derived_keys(groups) {
        let mut values: Vec<String> = Vec::new();
        for g in groups.iter().filter(|g| g.replay == main.replay) {
            let v = g.config.get(&key).map_or("—".into(), Value::to_string);
            values.push(format!("{v} ({})", g.point_label()));
        }
        let _ = writeln!(
            md,
            "`{key}` follows the swept settings (`perch train` derives its default from them), so \
             it is part of each grid point rather than a difference of its own: {}.\n",
            values.join(", ")
        );
    }
}

/// The falls section: per configuration, the terminal transitions its buffers held once
/// the runs balanced a full-length episode ([`falls`]), and the samplers' replay chances.
fn write_falls(md: &mut String, groups: &[Group<'_>]) {
    struct Row {
        label: String,
        late: Vec<falls::Falls>,
        sampled: Vec<falls::SampledFalls>,
    }
    let rows: Vec<Row> = groups
        .iter()
        .filter_map(|g| {
            let task = g.config.get("task").and_then(Value::as_str)?;
            let rule = falls::EpisodeRule::of(crate::env::Task::from_name(task).ok()?);
            let capacity = g.number("buffer_size")? as u64;
            let (mut late, mut sampled) = (Vec::new(), Vec::new());
            for r in &g.runs {
                let Some(f) = falls::falls(r, capacity, rule) else {
                    continue;
                };
                sampled.extend(falls::sampled_falls(r, capacity, rule, f.start));
                late.push(f);
            }
            (!late.is_empty()).then(|| Row {
                label: g.label(),
                late,
                sampled,
            })
        })
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(md, "## Falls in the replay buffer\n");
    let _ = writeln!(
        md,
        "Once a run has balanced its first full-length episode (the *late phase*), how many \
         terminal transitions (falls) its replay buffer holds, averaged over every step of \
         the phase, and the share of those steps at which it holds none: the mean over the \
         configuration's runs, the range across runs in brackets. From `episodes.csv`: \
         every step stores one transition, and an episode ended in a fall when its return \
         falls one step short of its length (the pendulum pays nothing for the terminating \
         step; a fall on the last allowed step counts, a run cut off by its step limit \
         does not). Runs stop when they solve, so a slower configuration has a longer \
         late phase, and its averages cover later training.\n\n\
         *Sampled* (runs from checkpoint format 4 on, which count the falls they sample per \
         `sampling.csv` window): over the whole windows that began in the late phase (up to \
         one window's steps after its start are left out, so these columns cover less than \
         the ones to their left), falls per \
         1,000 sampled transitions, beside falls per 1,000 transitions of the buffer they \
         were drawn from over the same updates (what uniform replay draws in expectation), \
         pooled over the configuration's runs; their ratio is how much more often than \
         their share the sampler drew falls (1 for uniform replay, by construction).\n"
    );
    let _ = writeln!(
        md,
        "| configuration | runs | late-phase steps (mean) | falls in the buffer (mean) | share of steps with none | sampled: runs, windows | falls per 1,000 sampled | per 1,000 in the buffer | ratio |"
    );
    let _ = writeln!(
        md,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    for Row {
        label,
        late,
        sampled,
    } in &rows
    {
        let n = late.len() as f64;
        let mean = |f: fn(&falls::Falls) -> f64| late.iter().map(f).sum::<f64>() / n;
        let range = |f: fn(&falls::Falls) -> f64| {
            late.iter()
                .map(f)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                    (a.min(x), b.max(x))
                })
        };
        let (b_lo, b_hi) = range(|f| f.mean_in_buffer);
        let (z_lo, z_hi) = range(|f| f.share_none);
        let sampled_cells = if sampled.is_empty() {
            "— | — | — | —".to_string()
        } else {
            let samples: u64 = sampled.iter().map(|s| s.samples).sum();
            let drawn = sampled.iter().map(|s| s.falls).sum::<u64>() as f64 / samples.max(1) as f64;
            // The buffer share weighted by each run's samples, so both sides pool alike.
            let held = sampled
                .iter()
                .map(|s| s.buffer_share * s.samples as f64)
                .sum::<f64>()
                / samples.max(1) as f64;
            let windows: usize = sampled.iter().map(|s| s.windows).sum();
            let ratio = if held > 0.0 {
                format!("{:.1}", drawn / held)
            } else {
                "—".into()
            };
            format!(
                "{}, {windows} | {:.2} | {:.2} | {ratio}",
                sampled.len(),
                1000.0 * drawn,
                1000.0 * held
            )
        };
        let _ = writeln!(
            md,
            "| {label} | {} | {} | {:.2} [{b_lo:.2} – {b_hi:.2}] | {:.0}% [{:.0}% – {:.0}%] | {sampled_cells} |",
            late.len(),
            thousands(mean(|f| f.late_steps as f64)),
            mean(|f| f.mean_in_buffer),
            100.0 * mean(|f| f.share_none),
            100.0 * z_lo,
            100.0 * z_hi
        );
    }
    if let Some(main) = groups.iter().find(|g| g.diffs.is_empty()) {
        let capacity = main.number("buffer_size").unwrap_or(0.0) as u64;
        let batch = main.number("batch_size").unwrap_or(0.0) as u64;
        let alpha = main.number("alpha").unwrap_or(0.7);
        let _ = writeln!(
            md,
            "\nHow often a single transition is replayed, by construction, in the main \
             configuration (buffer {}, minibatch {batch}, α = {alpha}): uniform replay \
             puts a given transition into {:.2}% of its minibatches; PER puts the \
             transition ranked 1 into {:.1}% of them (the first of its {batch} equal-mass \
             strata holds rank 1 with probability {batch}·P(1)).\n",
            thousands(capacity as f64),
            100.0 * falls::replay_chance(capacity, batch, alpha, false),
            100.0 * falls::replay_chance(capacity, batch, alpha, true),
        );
    }
}

/// Per replay, the runs the sampling analysis reads: the configuration with a 10^4 buffer
/// among the replay-size sweep (the paper's analysis buffer), else the main one.
fn sampling_runs<'g, 'a>(groups: &'g [Group<'a>], replay: &str) -> Option<&'g Group<'a>> {
    let sweep: Vec<&Group<'a>> = groups
        .iter()
        .filter(|g| g.replay == replay && g.diffs.iter().all(|(k, _)| k == "buffer_size"))
        .collect();
    sweep
        .iter()
        .find(|g| g.number("buffer_size") == Some(10_000.0))
        .or_else(|| sweep.iter().find(|g| g.diffs.is_empty()))
        .copied()
}

fn sampling_section(
    groups: &[Group<'_>],
    fig_dir: &Path,
    figures: &mut Vec<PathBuf>,
) -> Result<String, Error> {
    let set = |replay: &str| {
        sampling_runs(groups, replay).map(|g| sampling::ReplaySet {
            label: g.label(),
            runs: g.runs.clone(),
            capacity: g.number("buffer_size").unwrap_or(0.0) as u64,
            alpha: g.number("alpha").unwrap_or(0.7),
            rebalance_every: g.number("rebalance_every").unwrap_or(0.0) as u64,
        })
    };
    sampling::section(
        set("rank").as_ref(),
        set("uniform").as_ref(),
        fig_dir,
        figures,
    )
}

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

/// What [`plot_runs`] drew.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plotted {
    /// Runs drawn, one line each.
    pub runs: usize,
    /// Run folders skipped (unreadable, or without episodes).
    pub skipped: usize,
    /// What the user should know (see [`runs::Loaded::warnings`]), one line each.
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
            points: thin(&r.episodes)
                .map(|e| {
                    let xv = match x {
                        XAxis::Episode => e.episode as f64,
                        XAxis::Steps => e.total_steps as f64,
                    };
                    let yv = match metric {
                        Metric::Avg100 => e.avg100,
                        Metric::Return => e.episode_return,
                    };
                    (xv, yv)
                })
                .collect(),
            color: i,
            ..Series::default()
        })
        .collect();
    let threshold = all.first().and_then(|r| r.number("solve_threshold"));
    let fig = Figure {
        title: title.map_or_else(|| format!("{} runs", all.len()), str::to_string),
        x_label: match x {
            XAxis::Episode => "episode".into(),
            XAxis::Steps => "environment steps".into(),
        },
        y_label: match metric {
            Metric::Avg100 => "return (100-episode mean)".into(),
            Metric::Return => "return".into(),
        },
        series,
        reference: threshold.map(|t| (t, format!("solved: {}", thousands(t)))),
        ..Figure::default()
    };
    fig.write(out)?;
    Ok(Plotted {
        runs: all.len(),
        skipped: loaded.skipped.len(),
        warnings: loaded.warnings.clone(),
    })
}

/// Every episode of a short run, evenly thinned to about [`MAX_POINTS`] (keeping the last).
fn thin(episodes: &[runs::Episode]) -> impl Iterator<Item = &runs::Episode> {
    let step = episodes.len().div_ceil(MAX_POINTS).max(1);
    let last = episodes.len().saturating_sub(1);
    episodes
        .iter()
        .enumerate()
        .filter(move |(i, _)| i % step == 0 || *i == last)
        .map(|(_, e)| e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runlog::Summary;
    use serde_json::json;

    fn run(config: Value, seed: u64, solved: Option<u64>, episodes: u64) -> RunData {
        let mut config = config.as_object().unwrap().clone();
        config.insert("seed".into(), json!(seed));
        RunData {
            dir: PathBuf::from(format!("r{seed}")),
            config,
            summary: Some(Summary {
                solved: solved.is_some(),
                solved_episode: solved,
                solved_steps: solved.map(|e| e * 500),
                final_avg100: 0.0,
                episodes,
                total_steps: episodes * 500,
                updates: 0,
                wall_s: 1.0,
                steps_per_s: 1.0,
                best_avg100: 0.0,
                best_eval: None,
                final_eval: None,
                unstable_episodes: 0,
                machine: None,
                isa: None,
                threads: None,
            }),
            episodes: (1..=episodes)
                .map(|e| runs::Episode {
                    episode: e,
                    episode_return: e as f64,
                    avg100: e as f64,
                    total_steps: e * 500,
                    terminated: None,
                })
                .collect(),
            sampling: Vec::new(),
        }
    }

    fn config(replay: &str, buffer: u64, batch: u64, tau: f64) -> Value {
        json!({"replay": replay, "buffer_size": buffer, "batch_size": batch, "tau": tau,
               "gamma": 0.99, "solve_threshold": 950.0, "solve_window": 100})
    }

    fn grid() -> Vec<RunData> {
        let mut runs = Vec::new();
        for replay in ["rank", "uniform"] {
            let mut points = vec![config(replay, 10_000, 32, 0.01)];
            points.push(config(replay, 100_000, 32, 0.01));
            points.push(config(replay, 1_000_000, 32, 0.01));
            points.push(config(replay, 10_000, 16, 0.01));
            points.push(config(replay, 10_000, 32, 0.1));
            for mut p in points {
                // A default derived from the replay size, as perch train's rebalance_every.
                let rebalance = (p["buffer_size"].as_u64().unwrap() / 32).max(1000);
                p["rebalance_every"] = json!(rebalance);
                for seed in 0..2 {
                    let solved = (replay == "rank").then_some(700 + 10 * seed);
                    runs.push(run(p.clone(), seed, solved, 900));
                }
            }
        }
        // A stray run of another family shows up labelled by what differs.
        let mut stray = config("rank", 10_000, 32, 0.01);
        stray["gamma"] = json!(0.9);
        stray["rebalance_every"] = json!(1000);
        runs.push(run(stray, 0, None, 50));
        runs
    }

    #[test]
    fn groups_follow_config_json_and_are_labelled_against_the_grid_centre() {
        let runs = grid();
        let groups = group_runs(&runs);
        let labels: Vec<String> = groups.iter().map(Group::label).collect();
        assert_eq!(
            labels,
            [
                "PER, main",
                "uniform, main",
                "PER, replay 10^5",
                "uniform, replay 10^5",
                "PER, replay 10^6",
                "uniform, replay 10^6",
                "PER, minibatch 16",
                "uniform, minibatch 16",
                "PER, τ 0.1",
                "uniform, τ 0.1",
                "PER, gamma 0.9",
            ]
        );
        assert!(groups[..10].iter().all(|g| g.runs.len() == 2));
        assert_eq!(derived_keys(&groups), ["rebalance_every"]);
        // A setting that differs at one grid point only is not derived from the sweep.
        let mut odd = grid();
        odd[0].config.insert("ou_sigma".into(), json!(0.3));
        assert_eq!(derived_keys(&group_runs(&odd)), ["rebalance_every"]);
        assert_eq!(group_runs(&odd).len(), groups.len() + 1);
        assert_eq!(
            paper_value(&groups[0]),
            "≈ 700 (Gym leaderboard best ≈ 850)"
        );
        assert_eq!(paper_value(&groups[5]), "≈ 1,400");
        assert_eq!(paper_value(&groups[9]), "≈ 1,000");
        let fig3 = PAPER_FIGURES[1].members(&groups);
        assert_eq!(fig3.len(), 3);
        assert_eq!(PAPER_FIGURES[0].members(&groups).len(), 2);
    }

    #[test]
    fn the_table_reports_censored_medians_as_bounds() {
        let runs = grid();
        let groups = group_runs(&runs);
        assert_eq!(median_iqr(&groups[0].times(false)), "705 [703 – 708]");
        assert_eq!(median_iqr(&groups[1].times(false)), "> 900 [> 900 – > 900]");
        assert_eq!(thousands(1_234_567.0), "1,234,567");
        assert_eq!(thousands(-950.0), "-950");
    }

    #[test]
    fn every_run_has_its_cell_by_seed() {
        let mut runs = grid();
        // Seed 1 of PER main is missing; seed 7 exists only for uniform main, twice.
        runs.remove(1);
        for solved in [Some(1_234), None] {
            runs.push(run(config("uniform", 10_000, 32, 0.01), 7, solved, 1_300));
            let last = runs.last_mut().unwrap();
            last.config.insert("rebalance_every".into(), json!(1000));
        }
        // A summary that says solved without saying when.
        let odd = runs
            .iter_mut()
            .find(|r| r.number("batch_size") == Some(16.0))
            .unwrap();
        odd.summary.as_mut().unwrap().solved_episode = None;
        let groups = group_runs(&runs);
        let mut md = String::new();
        write_every_run(&mut md, &groups);
        let lines: Vec<&str> = md.lines().collect();
        let header = lines
            .iter()
            .position(|l| l.starts_with("| configuration"))
            .unwrap();
        // Only the seeds that occur get a column.
        assert_eq!(
            lines[header],
            "| configuration | config | seed 0 | seed 1 | seed 7 |"
        );
        let row = |label: &str| {
            let g = groups.iter().find(|g| g.label() == label).unwrap();
            let prefix = format!("| {label} | `{}` |", g.hash);
            let line = lines.iter().find(|l| l.starts_with(&prefix)).unwrap();
            line[prefix.len()..].to_string()
        };
        assert_eq!(row("PER, main"), " 700 (350,000) | · | · |");
        assert_eq!(
            row("uniform, main"),
            " > 900 (> 450,000) | > 900 (> 450,000) | 1,234 (617,000) / > 1,300 (> 650,000) |"
        );
        assert_eq!(row("PER, minibatch 16"), " ? | 710 (355,000) | · |");
        assert_eq!(
            lines.iter().filter(|l| l.starts_with("| ")).count(),
            2 + groups.len()
        );
        let mut empty = String::new();
        write_every_run(&mut empty, &[]);
        assert!(empty.is_empty());
    }

    #[test]
    fn runs_from_several_machines_are_marked_by_machine() {
        let mut runs = grid();
        let groups = group_runs(&runs);
        // One machine (here: none recorded): no marks, one sentence.
        let (mut every, mut md) = (String::new(), String::new());
        write_every_run(&mut every, &groups);
        write_machines(&mut md, &groups);
        assert!(!every.contains(" [A]"));
        assert!(md.contains(&format!("All {} finished runs: not recorded", runs.len())));
        let machine = |cpu: &str| Machine {
            cpu: cpu.into(),
            isa: "x86-64-v3".into(),
            caches: String::new(),
        };
        // Seed 1 of every configuration from machine "Z", PER main seed 0 from "Y".
        for r in &mut runs {
            if r.seed() == 1 {
                r.summary.as_mut().unwrap().machine = Some(machine("Z"));
            }
        }
        let per_main = runs
            .iter_mut()
            .find(|r| r.seed() == 0 && r.config["replay"] == "rank" && r.config["tau"] == 0.01)
            .filter(|r| r.config["buffer_size"] == 10_000 && r.config["batch_size"] == 32)
            .unwrap();
        per_main.summary.as_mut().unwrap().machine = Some(machine("Y"));
        let groups = group_runs(&runs);
        let (mut every, mut md) = (String::new(), String::new());
        write_every_run(&mut every, &groups);
        write_machines(&mut md, &groups);
        let g = groups.iter().find(|g| g.label() == "PER, main").unwrap();
        let prefix = format!("| PER, main | `{}` |", g.hash);
        let row = every.lines().find(|l| l.starts_with(&prefix)).unwrap();
        assert_eq!(
            &row[prefix.len()..],
            " 700 (350,000) [A] | 710 (355,000) [B] |"
        );
        assert!(md.contains("come from 3 machines"));
        let n = runs.len();
        let half = n / 2;
        assert!(md.contains("| A | `Y, x86-64-v3` | 1 |"), "{md}");
        assert!(
            md.contains(&format!("| B | `Z, x86-64-v3` | {half} |")),
            "{md}"
        );
        assert!(
            md.contains(&format!(
                "| C | not recorded (the run's summary predates perch's machine record) | {} |",
                n - half - 1
            )),
            "{md}"
        );
        assert_eq!(letter(25), "Z");
        assert_eq!(letter(26), "M27");
    }

    #[test]
    fn curves_hold_ended_runs_at_their_final_average() {
        let a = run(config("rank", 1, 1, 0.1), 0, None, 20);
        let b = run(config("rank", 1, 1, 0.1), 1, None, 10);
        let Curve { mean, band } = learning_curve(&[&a, &b]);
        assert_eq!(mean.len(), 20);
        // Episode 20: a's trailing mean of 11..=20 is 15.5; b holds its avg100 of 10.
        // With two runs, mean ± SE spans exactly the two values.
        assert_eq!(mean[19], (20.0, 12.75));
        assert_eq!(band[19], (20.0, 10.0, 15.5));
        // Early on, the trailing mean covers the episodes so far: (1 + 2) / 2 for both.
        assert_eq!((mean[1], band[1]), ((2.0, 1.5), (2.0, 1.5, 1.5)));
        let (m, se) = mean_and_se(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((se - (5.0f64 / 3.0 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_and_se(&[7.0]), (7.0, 0.0));
    }
}
