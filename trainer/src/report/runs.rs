//! Reading run folders: `config.json`, `summary.json`, `episodes.csv` and `sampling.csv`
//! as the trainer writes them (see [`crate::runlog`]).
//!
//! Invariants: a configuration is kept as the JSON object `config.json` holds (minus
//! `perch_version` and `out`), so folders written by other perch versions still load and
//! group; CSV columns are found by their header names, not positions; a folder without
//! `summary.json` is an unfinished run ([`RunData::summary`] is `None`).

use crate::error::Error;
use crate::runlog::{LOG2_BINS, SamplingWindow, Summary};
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};

/// One episode of `episodes.csv`, the columns the report uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode {
    /// Episode number, from 1.
    pub episode: u64,
    /// Undiscounted return.
    pub episode_return: f64,
    /// Mean return of the last `solve_window` episodes.
    pub avg100: f64,
    /// Environment steps since the start of the run.
    pub total_steps: u64,
}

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

    /// The folder's last path component.
    pub fn name(&self) -> String {
        self.dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| self.dir.display().to_string())
    }
}

/// Every folder at or below `root` that holds a `config.json`, sorted. Folders named
/// `logs` and hidden folders are not searched.
pub fn find_runs(root: &Path) -> Result<Vec<PathBuf>, Error> {
    let mut out = Vec::new();
    walk(root, &mut out)?;
    out.sort();
    Ok(out)
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), Error> {
    if dir.join("config.json").is_file() {
        out.push(dir.to_path_buf());
        return Ok(());
    }
    let entries = std::fs::read_dir(dir).map_err(Error::io(dir))?;
    for entry in entries {
        let path = entry.map_err(Error::io(dir))?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        let skip = name.is_none_or(|n| n.starts_with('.') || n == "logs");
        if path.is_dir() && !skip {
            walk(&path, out)?;
        }
    }
    Ok(())
}

/// Reads one run folder.
pub fn load_run(dir: &Path) -> Result<RunData, Error> {
    let path = dir.join("config.json");
    let text = std::fs::read_to_string(&path).map_err(Error::io(&path))?;
    let mut config: Map<String, Value> =
        serde_json::from_str(&text).map_err(|e| bad(&path, e.to_string()))?;
    config.remove("perch_version");
    config.remove("out");

    let path = dir.join("summary.json");
    let summary = match std::fs::read_to_string(&path) {
        Ok(text) => Some(serde_json::from_str(&text).map_err(|e| bad(&path, e.to_string()))?),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(Error::io(&path)(e)),
    };
    let episodes = match read_optional(&dir.join("episodes.csv"))? {
        Some(text) => parse_episodes(&text).map_err(|why| bad(&dir.join("episodes.csv"), why))?,
        None => Vec::new(),
    };
    let sampling = match read_optional(&dir.join("sampling.csv"))? {
        Some(text) => parse_sampling(&text).map_err(|why| bad(&dir.join("sampling.csv"), why))?,
        None => Vec::new(),
    };
    Ok(RunData {
        dir: dir.to_path_buf(),
        config,
        summary,
        episodes,
        sampling,
    })
}

fn read_optional(path: &Path) -> Result<Option<String>, Error> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(text)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(Error::io(path)(e)),
    }
}

/// A CSV header's column positions by name.
struct Columns<'a>(Vec<&'a str>);

impl Columns<'_> {
    fn index(&self, name: &str) -> Result<usize, String> {
        self.0
            .iter()
            .position(|c| *c == name)
            .ok_or_else(|| format!("no `{name}` column"))
    }
}

fn field<T: std::str::FromStr>(cells: &[&str], i: usize, line: usize) -> Result<T, String> {
    cells
        .get(i)
        .and_then(|c| c.trim().parse().ok())
        .ok_or_else(|| format!("line {line}: column {} is not a number", i + 1))
}

/// Parses `episodes.csv`.
pub fn parse_episodes(text: &str) -> Result<Vec<Episode>, String> {
    let mut lines = text.lines();
    let header = Columns(lines.next().ok_or("empty file")?.split(',').collect());
    let (e, r, a, t) = (
        header.index("episode")?,
        header.index("return")?,
        header.index("avg100")?,
        header.index("total_steps")?,
    );
    lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let cells: Vec<&str> = l.split(',').collect();
            Ok(Episode {
                episode: field(&cells, e, i + 2)?,
                episode_return: field(&cells, r, i + 2)?,
                avg100: field(&cells, a, i + 2)?,
                total_steps: field(&cells, t, i + 2)?,
            })
        })
        .collect()
}

/// Parses `sampling.csv` (`total_steps,updates,fill,rank_2^0..,age_2^0..`, then
/// `fall_rank_2^0..` in files of checkpoint format 4 and later). A window whose fall
/// cells are empty, or a file without those columns, reads with no fall ranks.
pub fn parse_sampling(text: &str) -> Result<Vec<SamplingWindow>, String> {
    let mut lines = text.lines();
    let header = Columns(lines.next().ok_or("empty file")?.split(',').collect());
    let (t, u, f) = (
        header.index("total_steps")?,
        header.index("updates")?,
        header.index("fill")?,
    );
    let bins = |prefix: &str| -> Result<Vec<usize>, String> {
        (0..LOG2_BINS)
            .map(|b| header.index(&format!("{prefix}_2^{b}")))
            .collect()
    };
    let (rank_cols, age_cols) = (bins("rank")?, bins("age")?);
    let fall_cols = bins("fall_rank").ok();
    lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let cells: Vec<&str> = l.split(',').collect();
            let read = |cols: &[usize]| -> Result<Vec<u64>, String> {
                cols.iter().map(|&c| field(&cells, c, i + 2)).collect()
            };
            let fall_rank_bins = match &fall_cols {
                Some(cols)
                    if cols
                        .iter()
                        .any(|&c| cells.get(c).is_some_and(|v| !v.is_empty())) =>
                {
                    read(cols)?
                }
                _ => Vec::new(),
            };
            Ok(SamplingWindow {
                total_steps: field(&cells, t, i + 2)?,
                updates: field(&cells, u, i + 2)?,
                fill: field(&cells, f, i + 2)?,
                rank_bins: read(&rank_cols)?,
                age_bins: read(&age_cols)?,
                fall_rank_bins,
            })
        })
        .collect()
}

fn bad(path: &Path, why: String) -> Error {
    Error::RunFile {
        path: path.to_path_buf(),
        why,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runlog::{EpisodeRow, episodes_csv, sampling_csv};

    #[test]
    fn reads_back_what_the_trainer_writes() {
        let rows: Vec<EpisodeRow> = (1..=3)
            .map(|e| EpisodeRow {
                episode: e,
                steps: 10 * e,
                episode_return: 10.0 * e as f64 + 0.25,
                avg100: 5.0 * e as f64,
                total_steps: 60 * e,
                wall_s: 0.1,
                critic_loss: f64::NAN,
                actor_loss: 0.5,
                mean_abs_td: 0.1,
            })
            .collect();
        let episodes = parse_episodes(&episodes_csv(&rows)).unwrap();
        assert_eq!(episodes.len(), 3);
        assert_eq!(
            episodes[2],
            Episode {
                episode: 3,
                episode_return: 30.25,
                avg100: 15.0,
                total_steps: 180
            }
        );
        let mut w = SamplingWindow::new();
        w.total_steps = 6000;
        w.updates = 5000;
        w.fill = 6000;
        w.record(1, 0, true);
        w.record(100, 4096, false);
        let unrecorded = SamplingWindow {
            fall_rank_bins: Vec::new(),
            ..w.clone()
        };
        let windows = vec![unrecorded, w];
        let back = parse_sampling(&sampling_csv(&windows)).unwrap();
        assert_eq!(back, windows);
        // A file written before the fall columns existed reads with no fall ranks.
        let csv = sampling_csv(&windows);
        let old: String = csv
            .lines()
            .map(|l| {
                l.split(',')
                    .take(3 + 2 * LOG2_BINS)
                    .collect::<Vec<_>>()
                    .join(",")
                    + "\n"
            })
            .collect();
        let back = parse_sampling(&old).unwrap();
        assert!(back.iter().all(|w| w.fall_rank_bins.is_empty()));
        assert_eq!(back[1].rank_bins, windows[1].rank_bins);
    }

    #[test]
    fn missing_columns_and_bad_numbers_are_named() {
        assert_eq!(
            parse_episodes("episode,return\n1,2\n").unwrap_err(),
            "no `avg100` column"
        );
        let err = parse_episodes("episode,return,avg100,total_steps\n1,x,2,3\n").unwrap_err();
        assert_eq!(err, "line 2: column 2 is not a number");
    }
}
