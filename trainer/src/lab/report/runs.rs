//! Reading run folders: `config.json`, `summary.json`, `episodes.csv`, `sampling.csv` and
//! `evals.csv` as the trainer writes them ([`crate::runlog`] writes them and parses its CSV files
//! back). Nothing here writes.
//!
//! Invariants:
//! - A configuration is kept as the JSON object `config.json` holds (minus
//!   `perch_version` and `out`), so folders written by other perch versions still load
//!   and group.
//! - The search ([`find_runs`]) follows symbolic links but enters each folder once, by
//!   its canonical path: a link loop ends, and a second path to a run adds nothing.
//!   Within a folder, its subfolders are entered before its links, so a run reached
//!   both ways keeps its own path. Folders named `logs` and hidden folders are not
//!   searched; runs are listed by path.
//! - A *run folder* holds `config.json` or, without it, another file a run leaves
//!   ([`RUN_FILES`]). A run folder that cannot be read whole (no or a broken
//!   `config.json`, a broken `summary.json`, `sampling.csv` or `evals.csv`, no
//!   `episodes.csv`, a broken one or one without episodes, or a `summary.json` its logs
//!   disagree with: another episode count, or another final evaluation) is *skipped*
//!   with its reason ([`Loaded::skipped`]); it never stops the others from loading. A
//!   run that loads has a configuration object and at least one episode; without
//!   `summary.json` it is unfinished ([`RunData::summary`] is `None`).

use crate::error::Error;
use crate::runlog::{
    Episode, EvalRow, SamplingWindow, Summary, parse_episodes, parse_evals, parse_sampling,
};
use serde_json::{Map, Value};
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// The files that make a folder a run folder (any one of them).
pub const RUN_FILES: [&str; 5] = [
    "config.json",
    "summary.json",
    "episodes.csv",
    "sampling.csv",
    crate::train::CHECKPOINT,
];

/// Everything the report reads from one run folder.
#[derive(Debug, Clone, PartialEq)]
pub struct RunData {
    /// The folder.
    pub dir: PathBuf,
    /// `config.json` without `perch_version` and `out` (the seed is still in it).
    pub config: Map<String, Value>,
    /// `summary.json`, if the run finished.
    pub summary: Option<Summary>,
    /// `episodes.csv`.
    pub episodes: Vec<Episode>,
    /// `sampling.csv`.
    pub sampling: Vec<SamplingWindow>,
    /// `evals.csv` (empty for a run without evaluations).
    pub evals: Vec<EvalRow>,
}

impl RunData {
    /// The run's seed.
    pub fn seed(&self) -> u64 {
        self.config.get("seed").and_then(Value::as_u64).unwrap_or(0)
    }

    /// A number of the configuration.
    pub fn number(&self, key: &str) -> Option<f64> {
        self.config.get(key).and_then(Value::as_f64)
    }

    /// The run's task; `inverted-pendulum` for a `config.json` written before perch knew
    /// other tasks (it names none).
    pub fn task(&self) -> &str {
        self.config
            .get("task")
            .and_then(Value::as_str)
            .unwrap_or("inverted-pendulum")
    }

    /// The folder's last path component.
    pub fn name(&self) -> String {
        folder_name(&self.dir)
    }
}

/// A folder's last path component (the whole path if it has none).
pub fn folder_name(dir: &Path) -> String {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string())
}

/// A run folder the search found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    /// The folder, as reached from the root it was found under.
    pub dir: PathBuf,
    /// Its canonical path (links resolved).
    pub canonical: PathBuf,
}

/// What [`find_runs`] found.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Search {
    /// The run folders, each once, sorted by [`Found::dir`].
    pub runs: Vec<Found>,
    /// Folders that could not be searched, and roots with no run folder under them.
    pub warnings: Vec<String>,
}

/// Every run folder at or below the `roots` (see the module doc). A root that cannot
/// be read is an error; a folder below one that cannot be read is a warning.
pub fn find_runs(roots: &[PathBuf]) -> Result<Search, Error> {
    let mut seen = HashSet::new();
    let mut search = Search::default();
    for root in roots {
        let canonical = std::fs::canonicalize(root).map_err(Error::io(root))?;
        if seen.contains(&canonical) {
            continue; // named twice, or below a root already searched
        }
        let before = search.runs.len();
        if !has_run_file(root) {
            std::fs::read_dir(root).map_err(Error::io(root))?;
        }
        walk(root, canonical, &mut seen, &mut search);
        if search.runs.len() == before {
            search
                .warnings
                .push(format!("no run folder under {}", root.display()));
        }
    }
    search.runs.sort_by(|a, b| a.dir.cmp(&b.dir));
    Ok(search)
}

fn has_run_file(dir: &Path) -> bool {
    RUN_FILES.iter().any(|f| dir.join(f).is_file())
}

fn walk(dir: &Path, canonical: PathBuf, seen: &mut HashSet<PathBuf>, search: &mut Search) {
    if !seen.insert(canonical.clone()) {
        return;
    }
    if has_run_file(dir) {
        search.runs.push(Found {
            dir: dir.to_path_buf(),
            canonical,
        });
        return;
    }
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) => {
            let warning = format!("{} was not searched: {e}", dir.display());
            search.warnings.push(warning);
            return;
        }
    };
    let mut paths = Vec::new();
    for entry in entries {
        match entry {
            Ok(entry) => paths.push(entry.path()),
            Err(e) => {
                let warning = format!("{} was not searched whole: {e}", dir.display());
                search.warnings.push(warning);
            }
        }
    }
    // Folders before links, so a run reached both ways keeps its own path.
    paths.sort_by_key(|p| (p.is_symlink(), p.clone()));
    for path in paths {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        if name.is_none_or(|n| n.starts_with('.') || n == "logs") || !path.is_dir() {
            continue;
        }
        match std::fs::canonicalize(&path) {
            Ok(canonical) => walk(&path, canonical, seen, search),
            Err(e) => {
                let warning = format!("{} was not searched: {e}", path.display());
                search.warnings.push(warning);
            }
        }
    }
}

/// A run folder that was not read, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skipped {
    /// The folder.
    pub dir: PathBuf,
    /// What is wrong, naming the file (e.g. `episodes.csv: no episodes`).
    pub why: String,
}

/// What [`load_runs`] read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Loaded {
    /// The runs read, sorted by folder.
    pub runs: Vec<RunData>,
    /// The run folders that were not.
    pub skipped: Vec<Skipped>,
    /// Every run folder found, read or skipped ([`Found::canonical`] beside it): what an
    /// output must stay out of.
    pub folders: Vec<Found>,
    /// What the user should know: each skipped run, folders that could not be searched,
    /// roots without runs, and two folders of one configuration and seed.
    pub warnings: Vec<String>,
}

/// Finds ([`find_runs`]) and reads ([`load_run`]) the runs at or below `roots`.
pub fn load_runs(roots: &[PathBuf]) -> Result<Loaded, Error> {
    let search = find_runs(roots)?;
    let mut loaded = Loaded {
        warnings: search.warnings,
        ..Loaded::default()
    };
    for found in search.runs {
        match load_run(&found.dir) {
            Ok(run) => loaded.runs.push(run),
            Err(why) => {
                loaded
                    .warnings
                    .push(format!("skipping the run {}: {why}", found.dir.display()));
                loaded.skipped.push(Skipped {
                    dir: found.dir.clone(),
                    why,
                });
            }
        }
        loaded.folders.push(found);
    }
    // One warning per configuration and seed held by several folders, naming them all.
    for (i, a) in loaded.runs.iter().enumerate() {
        if loaded.runs[..i].iter().any(|b| b.config == a.config) {
            continue; // named with the first folder of its configuration
        }
        let twins: Vec<String> = loaded.runs[i..]
            .iter()
            .filter(|b| b.config == a.config)
            .map(|b| b.dir.display().to_string())
            .collect();
        if let [first @ .., last] = twins.as_slice()
            && !first.is_empty()
        {
            loaded.warnings.push(format!(
                "{} and {last} hold runs of the same configuration and seed ({}); all are \
                 counted, but the seed is left out of the paired-by-seed counts",
                first.join(", "),
                a.seed()
            ));
        }
    }
    Ok(loaded)
}

/// Reads one run folder; the error says what is wrong, naming the file.
pub fn load_run(dir: &Path) -> Result<RunData, String> {
    let config = match read_optional(dir, "config.json")? {
        None => return Err("config.json: missing".into()),
        Some(text) => {
            serde_json::from_str::<Value>(&text).map_err(|e| format!("config.json: {e}"))?
        }
    };
    let Value::Object(mut config) = config else {
        return Err("config.json: not a JSON object".into());
    };
    config.remove("perch_version");
    config.remove("out");
    let summary = match read_optional(dir, "summary.json")? {
        Some(text) => Some(serde_json::from_str(&text).map_err(|e| format!("summary.json: {e}"))?),
        None => None,
    };
    let episodes = match read_optional(dir, "episodes.csv")? {
        Some(text) => parse_episodes(&text).map_err(|why| format!("episodes.csv: {why}"))?,
        None => return Err("episodes.csv: missing".into()),
    };
    if episodes.is_empty() {
        return Err("episodes.csv: no episodes (a header only)".into());
    }
    let sampling = match read_optional(dir, "sampling.csv")? {
        Some(text) => parse_sampling(&text).map_err(|why| format!("sampling.csv: {why}"))?,
        None => Vec::new(),
    };
    let evals = match read_optional(dir, "evals.csv")? {
        Some(text) => parse_evals(&text).map_err(|why| format!("evals.csv: {why}"))?,
        None => Vec::new(),
    };
    if let Some(summary) = &summary {
        agrees(summary, &episodes, &evals)?;
    }
    Ok(RunData {
        dir: dir.to_path_buf(),
        config,
        summary,
        episodes,
        sampling,
        evals,
    })
}

/// Whether `summary.json` describes the logs beside it: as many episodes as
/// `episodes.csv` holds (numbered to the last), none ending after the steps it counts,
/// and its final evaluation the last row of `evals.csv`. A summary that disagrees (a log
/// cut short, files from two runs) would put numbers on the page that no log backs.
fn agrees(summary: &Summary, episodes: &[Episode], evals: &[EvalRow]) -> Result<(), String> {
    let (rows, last) = (
        episodes.len() as u64,
        episodes.last().map_or(0, |e| e.episode),
    );
    if rows != summary.episodes || last != summary.episodes {
        return Err(format!(
            "episodes.csv: {rows} episodes (the last numbered {last}) where summary.json counts {}",
            summary.episodes
        ));
    }
    let steps = episodes.last().map_or(0, |e| e.total_steps);
    if steps > summary.total_steps {
        return Err(format!(
            "episodes.csv: ends at step {steps}, after the {} steps summary.json counts",
            summary.total_steps
        ));
    }
    match (summary.final_eval, evals.last()) {
        (Some(final_eval), Some(row)) if final_eval != row.mean_return => Err(format!(
            "evals.csv: the last evaluation's mean return is {}, summary.json's final_eval {final_eval}",
            row.mean_return
        )),
        (Some(_), None) => {
            Err("evals.csv: no evaluation, where summary.json has a final_eval".into())
        }
        _ => Ok(()),
    }
}

/// `dir/name`'s text; `None` if there is no such file.
fn read_optional(dir: &Path, name: &str) -> Result<Option<String>, String> {
    match std::fs::read_to_string(dir.join(name)) {
        Ok(text) => Ok(Some(text)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(format!("{name}: {e}")),
    }
}
