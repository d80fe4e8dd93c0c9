//! `perch report` and `perch plot`: run folders in, `results.md` and figures out.
//!
//! One module per section of the page, in page order: `solve` (the criterion and the
//! table of times to solve), `comparison` (PER vs uniform), `after_solve` (PER vs
//! uniform paired by seed; then, after `ablation`'s table of PER's parts one at a time,
//! the stability measure after the first solve), `noise_free` (the evaluations without
//! exploration noise), `every_run`, `machines`,
//! `after_solve`'s compute, `curves` (learning curves), `sampling` (ranks and ages of sampled
//! transitions), `falls` (terminal transitions in the buffers) and `configurations`
//! (the main configuration); the unfinished and skipped runs close it. Below them:
//! `runs` reads run folders, `groups` groups them by configuration and places each
//! group in the paper's grid, `stats` holds the censored quantiles and the rank test,
//! `intervals` the bootstrap and Student-t 95 % intervals, `text` the number formats. `plot_runs` is `perch plot`. Runs of the tasks beyond the
//! paper's pendulum make a page of their own, `task_page` (one section per task), from
//! the same pieces; the paper's page is made from the pendulum runs alone, so task runs
//! beside them change none of its bytes.
//!
//! Contracts:
//! - Only finished runs (with `summary.json`) enter tables and figures; unfinished ones
//!   are listed. A run that did not solve counts as censored at the episodes (steps) it
//!   ran; see `stats` for what that means for medians and the test.
//! - A run folder that cannot be read whole is skipped, never an error for the others:
//!   it is warned about ([`Written::warnings`]), counted in the page's header and listed
//!   with its reason (`runs` says what is read, and how each run is visited once).
//! - Nothing a user has is replaced: the page and its `figures/` folder must lie outside
//!   every run folder found (links resolved), else [`report`] fails before writing
//!   anything ([`Error::OutputInRun`]); so it does when a page would replace a folder
//!   ([`Error::OutputIsFolder`]).
//! - A page always has a run behind it: with no readable run under the folder, [`report`]
//!   writes nothing and says what it skipped ([`Error::NoRuns`]).
//! - The page is a pure function of the run folders (and of whether a font is found):
//!   the same folders make the same bytes.

mod ablation;
mod after_solve;
mod comparison;
mod configurations;
mod curves;
mod every_run;
mod falls;
mod groups;
mod intervals;
mod machines;
mod noise_free;
mod plot_runs;
mod runs;
mod sampling;
mod solve;
mod stats;
mod task_page;
mod text;

pub use plot_runs::{Metric, Plotted, XAxis, plot_runs};
pub(crate) use stats::{Obs, one_run_could_flip};

/// A finished run's episodes to solve (censored at the episodes it ran if it never
/// solved), read as the page reads it; `None` if `dir` holds no finished run that the
/// page would count (unfinished, unreadable, or a summary its logs contradict).
pub(crate) fn episodes_to_solve(dir: &Path) -> Option<Obs> {
    let run = runs::load_run(dir).ok()?;
    run.summary.as_ref().map(|s| groups::solve_time(s, false))
}

use crate::error::Error;
use groups::group_runs;
use runs::{Loaded, RunData};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What [`report`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// The results page.
    pub results: PathBuf,
    /// Every figure file.
    pub figures: Vec<PathBuf>,
    /// The task page, when there were runs of tasks other than the pendulum: `results`
    /// itself if there were no pendulum runs, else `{stem}-tasks.md` beside it.
    pub task_page: Option<PathBuf>,
    /// Configurations in the tables (of both pages).
    pub configurations: usize,
    /// Finished runs read.
    pub finished: usize,
    /// Unfinished runs listed.
    pub unfinished: usize,
    /// Run folders skipped (unreadable or incomplete), listed with their reasons.
    pub skipped: usize,
    /// What the user should know (skipped runs, unsearchable folders, roots without
    /// runs, two folders of one configuration and seed), one line each.
    pub warnings: Vec<String>,
}

/// Reads every run folder under `dir` and writes the results page `out` with its figures
/// in `figures/` beside it; refuses (writing nothing) if either would lie inside a run
/// folder, if `out` is a folder, or if no run under `dir` can be read. Runs of the
/// paper's pendulum make the paper's page; runs of other tasks make
/// the task page ([`Written::task_page`]): at `out` when there are no pendulum runs,
/// else beside it as `{stem}-tasks.md`. Skipped folders are listed on the page at `out`.
pub fn report(dir: &Path, out: &Path) -> Result<Written, Error> {
    let loaded = runs::load_runs(&[dir.to_path_buf()])?;
    if loaded.runs.is_empty() {
        let skipped = loaded.skipped.into_iter().map(|s| (s.dir, s.why)).collect();
        let dir = dir.to_path_buf();
        return Err(Error::NoRuns { dir, skipped });
    }
    let base = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let fig_dir = base.join("figures");
    let (warnings, folders) = (loaded.warnings.clone(), loaded.folders.clone());
    let (paper, tasks) = split_by_task(loaded);
    let task_out = tasks.as_ref().map(|_| match paper {
        Some(_) => tasks_path(out),
        None => out.to_path_buf(),
    });
    let outputs: Vec<&Path> = [out, &fig_dir]
        .into_iter()
        .chain(task_out.as_deref())
        .collect();
    outside_runs(&outputs, &folders)?;
    let pages = [out].into_iter().chain(task_out.as_deref());
    if let Some(folder) = pages.into_iter().find(|p| p.is_dir()) {
        return Err(Error::OutputIsFolder(folder.to_path_buf()));
    }
    std::fs::create_dir_all(&fig_dir).map_err(Error::io(&fig_dir))?;
    let mut written = Written {
        results: out.to_path_buf(),
        figures: Vec::new(),
        task_page: task_out.clone(),
        configurations: 0,
        finished: 0,
        unfinished: 0,
        skipped: 0,
        warnings,
    };
    if let Some(paper) = &paper {
        let md = paper_page(dir, paper, &fig_dir, &mut written)?;
        crate::atomic::write(out, md.as_bytes()).map_err(Error::io(out))?;
    }
    if let (Some(tasks), Some(page)) = (&tasks, &task_out) {
        let md = tasks_page(dir, tasks, &fig_dir, &mut written)?;
        crate::atomic::write(page, md.as_bytes()).map_err(Error::io(page))?;
    }
    Ok(written)
}

/// The runs of the paper's pendulum and those of other tasks, each with what its page
/// lists: the paper's when there are pendulum runs, the tasks' when there are task runs
/// ([`report`] refuses a folder with neither). The
/// skipped folders go with the page written at `out`: the paper's if there is one.
fn split_by_task(loaded: Loaded) -> (Option<Loaded>, Option<Loaded>) {
    let (pendulum, others): (Vec<RunData>, Vec<RunData>) = loaded
        .runs
        .into_iter()
        .partition(|r| r.task() == perch_tasks::Task::InvertedPendulum.name());
    let has_paper = !pendulum.is_empty();
    let skipped = loaded.skipped;
    let page = |runs: Vec<RunData>, at_out: bool| Loaded {
        runs,
        skipped: if at_out { skipped.clone() } else { Vec::new() },
        folders: Vec::new(),
        warnings: Vec::new(),
    };
    let tasks = (!others.is_empty()).then(|| page(others, !has_paper));
    (has_paper.then(|| page(pendulum, true)), tasks)
}

/// `{stem}-tasks.md` beside `out`.
fn tasks_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map_or("results".into(), |s| s.to_string_lossy());
    out.with_file_name(format!("{stem}-tasks.md"))
}

/// Adds a page's run counts to `written`.
fn count(written: &mut Written, loaded: &Loaded, configurations: usize) {
    let unfinished = loaded.runs.iter().filter(|r| r.summary.is_none()).count();
    written.configurations += configurations;
    written.finished += loaded.runs.len() - unfinished;
    written.unfinished += unfinished;
    written.skipped += loaded.skipped.len();
}

/// The paper's page of the pendulum runs in `loaded`.
fn paper_page(
    dir: &Path,
    loaded: &Loaded,
    fig_dir: &Path,
    written: &mut Written,
) -> Result<String, Error> {
    let groups = group_runs(&loaded.runs);
    let unfinished: Vec<&RunData> = loaded.runs.iter().filter(|r| r.summary.is_none()).collect();
    let figures = &mut written.figures;
    let mut md = String::new();
    write_header(&mut md, PAPER_TITLE, dir, loaded, groups.len());
    solve::write_criterion(&mut md, &groups);
    solve::write_solve_table(&mut md, &groups);
    comparison::write_comparison(&mut md, &groups);
    after_solve::write_paired(&mut md, &groups);
    ablation::write_ablations(&mut md, &groups);
    after_solve::write_after_solve(&mut md, &groups);
    noise_free::write_noise_free(&mut md, &groups);
    every_run::write_every_run(&mut md, &groups);
    machines::write_machines(&mut md, &groups);
    after_solve::write_compute(&mut md, "## Compute", &groups);
    curves::write_curves(&mut md, &groups, fig_dir, figures)?;
    sampling::write_sampling(&mut md, &groups, fig_dir, figures)?;
    falls::write_falls(&mut md, &groups);
    configurations::write_configurations(&mut md, &groups);
    write_unfinished(&mut md, &unfinished);
    write_skipped(&mut md, dir, loaded);
    count(written, loaded, groups.len());
    Ok(md)
}

/// The task page of the runs of other tasks in `loaded` (see `task_page`).
fn tasks_page(
    dir: &Path,
    loaded: &Loaded,
    fig_dir: &Path,
    written: &mut Written,
) -> Result<String, Error> {
    let mut body = String::new();
    let configurations =
        task_page::write_tasks(&mut body, &loaded.runs, fig_dir, &mut written.figures)?;
    let unfinished: Vec<&RunData> = loaded.runs.iter().filter(|r| r.summary.is_none()).collect();
    let mut md = String::new();
    write_header(&mut md, TASKS_TITLE, dir, loaded, configurations);
    md.push_str(&body);
    write_unfinished(&mut md, &unfinished);
    write_skipped(&mut md, dir, loaded);
    count(written, loaded, configurations);
    Ok(md)
}

/// The paper's page's title.
const PAPER_TITLE: &str = "perch: DDPG with prioritized vs uniform replay — results";

/// The task page's title.
const TASKS_TITLE: &str = "perch: prioritized vs uniform replay on the MuJoCo tasks — results";

/// The title and the line that says what the page was made from.
fn write_header(md: &mut String, title: &str, dir: &Path, loaded: &Loaded, configurations: usize) {
    let all = &loaded.runs;
    let unfinished = all.iter().filter(|r| r.summary.is_none()).count();
    let folders = all.len() + loaded.skipped.len();
    let _ = writeln!(md, "# {title}\n");
    let _ = writeln!(
        md,
        "Made by `perch report` from {folders} run folder{} under `{}`: {} finished, {} \
         unfinished, {} skipped, in {configurations} configuration{}. Every number and figure \
         below comes from those folders.\n",
        text::plural(folders),
        dir.display(),
        all.len() - unfinished,
        unfinished,
        loaded.skipped.len(),
        text::plural(configurations),
    );
}

/// The runs without `summary.json`, each with the episodes it has so far.
fn write_unfinished(md: &mut String, unfinished: &[&RunData]) {
    if unfinished.is_empty() {
        return;
    }
    let _ = writeln!(md, "## Unfinished runs (not counted)\n");
    for r in unfinished {
        let _ = writeln!(
            md,
            "- `{}` ({} episodes so far)",
            r.name(),
            r.episodes.len()
        );
    }
    md.push('\n');
}

/// The run folders that could not be read, each with why, by path below `dir`.
fn write_skipped(md: &mut String, dir: &Path, loaded: &Loaded) {
    if loaded.skipped.is_empty() {
        return;
    }
    let _ = writeln!(md, "## Skipped run folders (not counted)\n");
    for s in &loaded.skipped {
        let name = s.dir.strip_prefix(dir).unwrap_or(&s.dir);
        let _ = writeln!(md, "- `{}`: {}", name.display(), s.why);
    }
    md.push('\n');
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

#[cfg(test)]
mod tests;
