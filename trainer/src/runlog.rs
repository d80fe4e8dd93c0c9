//! What a training run leaves in its folder, besides blobs and the checkpoint:
//! `config.json`, `episodes.csv`, `sampling.csv` and `summary.json`, and the progress
//! line on the terminal.
//!
//! Invariants: `episodes.csv` is rewritten whole (atomically) from the episode history,
//! so after a resume it holds exactly the episodes of the checkpoint plus those run
//! since, never a torn or duplicated row. Every column but `wall_s` is a pure function of
//! the seed and configuration. `summary.json`'s float fields are written as serde_json
//! writes `f64`, so a NaN (no value yet, e.g. `best_avg100` of a run shorter than its
//! solve window) is `null`; [`Summary`] reads `null` back as NaN.

use crate::atomic;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::io::{IsTerminal, Write};
use std::path::Path;
use std::time::Duration;

/// One finished episode, as `episodes.csv` records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Episode number, from 1.
    pub episode: u64,
    /// Environment steps in the episode.
    pub steps: u64,
    /// Undiscounted return.
    pub episode_return: f64,
    /// Mean return of the last (up to) `solve_window` episodes, this one included.
    pub avg100: f64,
    /// Environment steps since the start of the run.
    pub total_steps: u64,
    /// Wall-clock seconds since the start of the run (the only non-deterministic column).
    pub wall_s: f64,
    /// Mean critic loss over the episode's updates (NaN before learning starts).
    pub critic_loss: f64,
    /// Mean actor loss −Q(s, μ(s)) over the episode's updates (NaN before learning starts).
    pub actor_loss: f64,
    /// Mean |δ| of the sampled transitions over the episode's updates.
    pub mean_abs_td: f64,
    /// The episode ended by termination (a fall), not by the time limit, a simulator
    /// instability or the run's step limit.
    pub terminated: bool,
}

/// One evaluation during training, as `evals.csv` records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// Environment steps of training when it was made.
    pub total_steps: u64,
    /// Training episodes finished by then.
    pub episode: u64,
    /// Mean return of its episodes.
    pub mean_return: f64,
    /// Population standard deviation of their returns.
    pub std_return: f64,
    /// Lowest return.
    pub min_return: f64,
    /// Highest return.
    pub max_return: f64,
    /// Mean episode length in steps.
    pub mean_length: f64,
}

/// The `evals.csv` header.
pub const EVALS_HEADER: &str =
    "total_steps,episode,mean_return,std_return,min_return,max_return,mean_length";

/// Renders the evaluations as CSV (floats in shortest round-trip form).
pub fn evals_csv(rows: &[EvalRow]) -> String {
    let mut out = String::from(EVALS_HEADER);
    out.push('\n');
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{}",
            r.total_steps,
            r.episode,
            r.mean_return,
            r.std_return,
            r.min_return,
            r.max_return,
            r.mean_length
        );
    }
    out
}

/// The `episodes.csv` header.
pub const EPISODES_HEADER: &str =
    "episode,steps,return,avg100,total_steps,wall_s,critic_loss,actor_loss,mean_abs_td,terminated";

/// Renders the episode history as CSV (floats in shortest round-trip form).
pub fn episodes_csv(rows: &[EpisodeRow]) -> String {
    let mut out = String::with_capacity(64 * (rows.len() + 1));
    out.push_str(EPISODES_HEADER);
    out.push('\n');
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{:.3},{},{},{},{}",
            r.episode,
            r.steps,
            r.episode_return,
            r.avg100,
            r.total_steps,
            r.wall_s,
            r.critic_loss,
            r.actor_loss,
            r.mean_abs_td,
            u8::from(r.terminated)
        );
    }
    out
}

/// Number of power-of-two bins for ranks and ages: bin `b` holds values in
/// `[2^b, 2^(b+1))`, the last bin everything above.
pub const LOG2_BINS: usize = 24;

/// Histograms of the sampled ranks and ages over one window of updates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SamplingWindow {
    /// Environment steps at the end of the window.
    pub total_steps: u64,
    /// Updates in the window.
    pub updates: u64,
    /// Replay fill at the end of the window.
    pub fill: u64,
    /// Sampled ranks (1 = highest priority) per power-of-two bin.
    pub rank_bins: Vec<u64>,
    /// Sampled ages (transitions pushed since insertion) per power-of-two bin; age 0 is
    /// counted in bin 0 with age 1.
    pub age_bins: Vec<u64>,
    /// The ranks of the sampled transitions that were terminal (falls), per bin as
    /// `rank_bins`; empty when the window was not recorded with them (windows of runs
    /// begun before checkpoint format 4, including the one in progress at the resume).
    pub fall_rank_bins: Vec<u64>,
}

impl SamplingWindow {
    /// An empty window.
    pub fn new() -> Self {
        Self {
            total_steps: 0,
            updates: 0,
            fill: 0,
            rank_bins: vec![0; LOG2_BINS],
            age_bins: vec![0; LOG2_BINS],
            fall_rank_bins: vec![0; LOG2_BINS],
        }
    }

    /// Counts one sampled transition; `terminal` when it ended its episode by a fall
    /// (counted only if this window records falls, see [`SamplingWindow::fall_rank_bins`]).
    pub fn record(&mut self, rank: u64, age: u64, terminal: bool) {
        bump_bin(&mut self.rank_bins, rank);
        bump_bin(&mut self.age_bins, age);
        if terminal {
            bump_bin(&mut self.fall_rank_bins, rank);
        }
    }
}

impl Default for SamplingWindow {
    fn default() -> Self {
        Self::new()
    }
}

fn bump_bin(bins: &mut [u64], value: u64) {
    let b = (63 - value.max(1).leading_zeros()) as usize;
    if let Some(slot) = bins.get_mut(b.min(LOG2_BINS - 1)) {
        *slot += 1;
    }
}

/// Renders the sampling windows as CSV:
/// `total_steps,updates,fill,rank_b0..,age_b0..,fall_rank_b0..`, the fall columns empty
/// for a window that did not record them.
pub fn sampling_csv(windows: &[SamplingWindow]) -> String {
    let mut out = String::from("total_steps,updates,fill");
    for prefix in ["rank", "age", "fall_rank"] {
        for b in 0..LOG2_BINS {
            let _ = write!(out, ",{prefix}_2^{b}");
        }
    }
    out.push('\n');
    for w in windows {
        let _ = write!(out, "{},{},{}", w.total_steps, w.updates, w.fill);
        for v in w.rank_bins.iter().chain(&w.age_bins) {
            let _ = write!(out, ",{v}");
        }
        if w.fall_rank_bins.is_empty() {
            out.push_str(&",".repeat(LOG2_BINS));
        }
        for v in &w.fall_rank_bins {
            let _ = write!(out, ",{v}");
        }
        out.push('\n');
    }
    out
}

/// `summary.json`: how the run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Whether the solve criterion was reached.
    pub solved: bool,
    /// Episode at which the average first reached the threshold.
    pub solved_episode: Option<u64>,
    /// Environment steps at that episode's end.
    pub solved_steps: Option<u64>,
    /// Average of the last `solve_window` returns at the end of the run.
    #[serde(deserialize_with = "nan_if_null")]
    pub final_avg100: f64,
    /// Episodes run.
    pub episodes: u64,
    /// Environment steps run.
    pub total_steps: u64,
    /// Updates done.
    pub updates: u64,
    /// Wall-clock seconds of training (summed over resumed segments).
    #[serde(deserialize_with = "nan_if_null")]
    pub wall_s: f64,
    /// Environment steps per wall-clock second.
    #[serde(deserialize_with = "nan_if_null")]
    pub steps_per_s: f64,
    /// Best average return seen, the one `best.perch` holds.
    #[serde(deserialize_with = "nan_if_null")]
    pub best_avg100: f64,
    /// The best evaluation's mean return (`--eval-every`), the one `best.perch` holds;
    /// absent without evaluations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_eval: Option<f64>,
    /// The last evaluation's mean return; absent without evaluations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_eval: Option<f64>,
    /// Episodes that a simulator instability ended (each logged on stderr as it
    /// happened); absent when there were none.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub unstable_episodes: u64,
    /// The machine that finished the run; absent in summaries written before perch
    /// recorded it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub machine: Option<crate::machine::Machine>,
    /// The kernel path the run's last segment used (`PERCH_ISA`, e.g. `x86-64-v3`);
    /// absent in summaries written before perch recorded it. No result depends on it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub isa: Option<String>,
    /// The threads (`--threads`) the run's last segment used; absent in summaries
    /// written before perch recorded it. No result depends on it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub threads: Option<usize>,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// Reads a number that may be `null`: serde_json writes a NaN `f64` (e.g. the
/// 100-episode average of a run shorter than 100 episodes) as `null`, which reads back
/// as NaN, "no value". Anything else but a number is still an error.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Writes `value` as pretty JSON to `dir/name`, atomically.
pub fn write_json<T: Serialize>(dir: &Path, name: &str, value: &T) -> std::io::Result<()> {
    let mut text = serde_json::to_string_pretty(value).map_err(std::io::Error::other)?;
    text.push('\n');
    atomic::write(&dir.join(name), text.as_bytes())
}

/// Prints progress: a live line redrawn in place on a terminal, plain lines every
/// `every` episodes otherwise.
pub struct Progress {
    live: bool,
    every: u64,
}

impl Progress {
    /// Progress on stdout; `every` is the plain-line period.
    pub fn new(every: u64) -> Self {
        Self {
            live: std::io::stdout().is_terminal(),
            every: every.max(1),
        }
    }

    /// Reports an episode that just ended.
    pub fn episode(&mut self, row: &EpisodeRow, elapsed: Duration, steps_per_s: f64) {
        let line = format!(
            "episode {:>5}  steps {:>8}  return {:>7.1}  avg100 {:>7.1}  {:>6.0} steps/s  {:>7.1}s",
            row.episode,
            row.total_steps,
            row.episode_return,
            row.avg100,
            steps_per_s,
            elapsed.as_secs_f64()
        );
        let mut out = std::io::stdout().lock();
        if self.live {
            let _ = write!(out, "\r\x1b[K{line}");
            let _ = out.flush();
        } else if row.episode.is_multiple_of(self.every) {
            let _ = writeln!(out, "{line}");
        }
    }

    /// Prints a message on its own line, in place of the live line if one is drawn.
    pub fn note(&mut self, message: &str) {
        let mut out = std::io::stdout().lock();
        if self.live {
            let _ = write!(out, "\r\x1b[K");
        }
        let _ = writeln!(out, "{message}");
    }

    /// Prints a final message on its own line.
    pub fn finish(&mut self, message: &str) {
        let mut out = std::io::stdout().lock();
        if self.live {
            let _ = writeln!(out);
        }
        let _ = writeln!(out, "{message}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_are_powers_of_two_and_saturate() {
        let mut w = SamplingWindow::new();
        for v in [0, 1, 2, 3, 4, 7, 8, u64::MAX] {
            w.record(v, v, v % 2 == 1);
        }
        assert_eq!(&w.rank_bins[..4], &[2, 2, 2, 1]);
        assert_eq!(w.rank_bins[LOG2_BINS - 1], 1);
        assert_eq!(w.rank_bins, w.age_bins);
        // The terminal ones (1, 3, 7, u64::MAX) in their rank bins.
        assert_eq!(&w.fall_rank_bins[..4], &[1, 1, 1, 0]);
        assert_eq!(w.fall_rank_bins[LOG2_BINS - 1], 1);
        assert_eq!(w.fall_rank_bins.iter().sum::<u64>(), 4);
        // A window without fall bins (read from an old checkpoint) records none.
        let mut old = SamplingWindow {
            fall_rank_bins: Vec::new(),
            ..SamplingWindow::new()
        };
        old.record(1, 1, true);
        assert!(old.fall_rank_bins.is_empty());
    }

    #[test]
    fn a_summary_with_nan_averages_reads_back() {
        // A run shorter than its solve window has no 100-episode average: NaN, which
        // serde_json writes as null.
        let summary = Summary {
            solved: false,
            solved_episode: None,
            solved_steps: None,
            final_avg100: f64::NAN,
            episodes: 40,
            total_steps: 500,
            updates: 0,
            wall_s: 0.5,
            steps_per_s: f64::NAN,
            best_avg100: f64::NAN,
            best_eval: None,
            final_eval: None,
            unstable_episodes: 0,
            machine: None,
            isa: None,
            threads: None,
        };
        let text = serde_json::to_string(&summary).unwrap();
        assert!(text.contains("\"best_avg100\":null"), "{text}");
        let back: Summary = serde_json::from_str(&text).unwrap();
        assert!(back.best_avg100.is_nan() && back.final_avg100.is_nan());
        assert!(back.steps_per_s.is_nan());
        assert_eq!((back.episodes, back.wall_s), (40, 0.5));
        // Numbers still read as numbers, and a wrong type is still an error.
        let number = text.replace("\"best_avg100\":null", "\"best_avg100\":1.5");
        let back: Summary = serde_json::from_str(&number).unwrap();
        assert_eq!(back.best_avg100, 1.5);
        assert!(
            serde_json::from_str::<Summary>(
                &text.replace("\"best_avg100\":null", "\"best_avg100\":\"x\"")
            )
            .is_err()
        );
    }

    #[test]
    fn csv_has_one_row_per_episode_with_round_trip_floats() {
        let row = EpisodeRow {
            episode: 1,
            steps: 12,
            episode_return: 11.0,
            avg100: 11.0,
            total_steps: 12,
            wall_s: 0.5,
            critic_loss: 0.1 + 0.2,
            actor_loss: f64::NAN,
            mean_abs_td: 1.5,
            terminated: true,
        };
        let csv = episodes_csv(&[row]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], EPISODES_HEADER);
        assert_eq!(
            lines[1],
            "1,12,11,11,12,0.500,0.30000000000000004,NaN,1.5,1"
        );
        assert_eq!(lines.len(), 2);
    }
}
