//! What PER replays: the ranks and ages of sampled transitions (`sampling.csv`), beside
//! what the samplers imply by construction.
//!
//! Facts the analysis rests on:
//! - perch-core's rank sampler draws rank `r` with `P(r) = r^-alpha / sum_{k<=n} k^-alpha`
//!   over the fill `n`, *whatever the priorities are*: learning decides which transitions
//!   hold the ranks, not how often each rank is drawn. So the expected share of any rank
//!   range is a function of `(n, alpha)` alone ([`RankLaw`]; a test holds it to the
//!   probabilities perch-core's sampler reports).
//! - The uniform sampler picks slots uniformly and a slot's rank is a bijection of slots,
//!   so its ranks are uniform on `1..=n`; its ages, from a full buffer, are uniform on
//!   `0..n`. PER's ages depend on the priorities: they are the measurement.
//! - `sampling.csv` bins are powers of two: bin `b` holds `[2^b, 2^(b+1))` (age 0 counts
//!   in bin 0). A window is *full* when the buffer was full at its first update: it ended
//!   `total_steps` steps in with `updates` updates, one per step, so the pushes before it
//!   are `total_steps - updates`.
//! - The expected bins of a window average the law over the fills of its updates: the
//!   `k`-th of them ran after `total_steps - updates + k` pushes (capped at the capacity).

use super::groups::Group;
use super::runs::RunData;
use super::text::{plural, thousands};
use crate::error::Error;
use crate::lab::paper::SEGMENTS;
use crate::lab::plot::{Figure, Series};
use crate::runlog::{LOG2_BINS, SamplingWindow};
use perch_core::replay::ReplayKind;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The rank law `P(r) ∝ r^-alpha` for every fill up to a maximum.
#[derive(Debug, Clone)]
pub struct RankLaw {
    /// `prefix[i] = sum_{k <= i + 1} k^-alpha`, as perch-core's table.
    prefix: Vec<f64>,
}

impl RankLaw {
    /// The law at `alpha` (as the replay stores it, in `f32`) for fills up to `max_fill`.
    pub fn new(max_fill: usize, alpha: f64) -> Self {
        Self::new_exact(max_fill, f64::from(alpha as f32))
    }

    /// As [`RankLaw::new`] but with `alpha` in full `f64` precision.
    fn new_exact(max_fill: usize, alpha: f64) -> Self {
        let mut prefix = Vec::with_capacity(max_fill);
        let mut sum = 0.0;
        for r in 1..=max_fill.max(1) {
            sum += libm::pow(r as f64, -alpha);
            prefix.push(sum);
        }
        Self { prefix }
    }

    /// `P(rank <= r)` at fill `n` (`r` clamped to `0..=n`).
    pub fn cdf(&self, n: usize, r: usize) -> f64 {
        let n = n.clamp(1, self.prefix.len());
        match r.min(n) {
            0 => 0.0,
            r => self.prefix[r - 1] / self.prefix[n - 1],
        }
    }

    /// `P(first <= rank <= last)` at fill `n`.
    pub fn share(&self, n: usize, first: usize, last: usize) -> f64 {
        (self.cdf(n, last) - self.cdf(n, first.saturating_sub(1))).max(0.0)
    }

    /// The last rank of the equal-probability segment that ends at cumulative `mass`: the
    /// smallest `r` with `P(rank <= r) >= mass`.
    pub fn boundary(&self, n: usize, mass: f64) -> usize {
        let n = n.clamp(1, self.prefix.len());
        let total = self.prefix[n - 1];
        self.prefix[..n].partition_point(|&p| p / total < mass) + 1
    }

    /// Expected share of each power-of-two rank bin at fill `n`.
    pub fn bins(&self, n: usize) -> Vec<f64> {
        bin_shares(|first, last| self.share(n, first, last))
    }
}

/// The shares of the power-of-two bins, from the share of a value range `first..=last`
/// (values from 1; the last bin is open).
fn bin_shares(share: impl Fn(usize, usize) -> f64) -> Vec<f64> {
    (0..LOG2_BINS)
        .map(|b| {
            let first = 1usize << b;
            let last = if b + 1 == LOG2_BINS {
                usize::MAX
            } else {
                (1usize << (b + 1)) - 1
            };
            share(first, last)
        })
        .collect()
}

/// Uniform ranks `1..=n`: expected share per bin.
pub fn uniform_rank_bins(n: usize) -> Vec<f64> {
    let n = n.max(1);
    bin_shares(|first, last| (last.min(n) + 1).saturating_sub(first) as f64 / n as f64)
}

/// Uniform ages `0..n` (a full buffer sampled uniformly): expected share per bin.
pub fn uniform_age_bins(n: usize) -> Vec<f64> {
    let n = n.max(1);
    // Age a counts in bin floor(log2(max(a, 1))): age 0 joins bin 0 with age 1.
    let mut bins = bin_shares(|first, last| (last.min(n - 1) + 1).saturating_sub(first) as f64);
    bins[0] += 1.0;
    bins.iter().map(|c| c / n as f64).collect()
}

/// Whether the buffer was full for the whole window (see the module doc).
pub fn is_full(w: &SamplingWindow, capacity: u64) -> bool {
    w.total_steps.saturating_sub(w.updates) + 1 >= capacity
}

/// The expected share per rank bin over the window's updates (see the module doc);
/// `law` is `None` for uniform replay.
pub fn window_expectation(w: &SamplingWindow, capacity: u64, law: Option<&RankLaw>) -> Vec<f64> {
    let bins = |n: usize| match law {
        Some(law) => law.bins(n),
        None => uniform_rank_bins(n),
    };
    let start = w.total_steps.saturating_sub(w.updates);
    if is_full(w, capacity) || w.updates == 0 {
        return bins(start.saturating_add(w.updates).clamp(1, capacity.max(1)) as usize);
    }
    let mut mean = vec![0.0; LOG2_BINS];
    for k in 1..=w.updates {
        let n = (start + k).clamp(1, capacity.max(1)) as usize;
        for (m, b) in mean.iter_mut().zip(bins(n)) {
            *m += b;
        }
    }
    mean.iter_mut().for_each(|m| *m /= w.updates as f64);
    mean
}

/// Sampled ranks and ages pooled over windows, with the expected rank bins.
#[derive(Debug, Clone, PartialEq)]
pub struct Pool {
    /// Samples per rank bin.
    pub rank: Vec<u64>,
    /// Samples per age bin.
    pub age: Vec<u64>,
    /// Expected share per rank bin ([`window_expectation`], weighted by samples).
    pub expected_rank: Vec<f64>,
    /// Windows pooled.
    pub windows: usize,
}

impl Pool {
    /// Pools the windows of `runs` that `keep` accepts; `law` is `None` for uniform replay.
    pub fn collect(
        runs: &[&RunData],
        capacity: u64,
        law: Option<&RankLaw>,
        keep: impl Fn(&SamplingWindow) -> bool,
    ) -> Self {
        let mut pool = Pool {
            rank: vec![0; LOG2_BINS],
            age: vec![0; LOG2_BINS],
            expected_rank: vec![0.0; LOG2_BINS],
            windows: 0,
        };
        for w in runs.iter().flat_map(|r| &r.sampling).filter(|w| keep(w)) {
            pool.windows += 1;
            let samples: u64 = w.rank_bins.iter().sum();
            let expected = window_expectation(w, capacity, law);
            for (sum, c) in pool.rank.iter_mut().zip(&w.rank_bins) {
                *sum += c;
            }
            for (sum, c) in pool.age.iter_mut().zip(&w.age_bins) {
                *sum += c;
            }
            for (sum, e) in pool.expected_rank.iter_mut().zip(expected) {
                *sum += e * samples as f64;
            }
        }
        let total = pool.samples().max(1) as f64;
        pool.expected_rank.iter_mut().for_each(|e| *e /= total);
        pool
    }

    /// Samples pooled.
    pub fn samples(&self) -> u64 {
        self.rank.iter().sum()
    }

    /// Share of the samples in rank bins `bins`.
    pub fn rank_share(&self, bins: std::ops::Range<usize>) -> f64 {
        share_of(&self.rank, bins)
    }

    /// Share of the samples in age bins `bins`.
    pub fn age_share(&self, bins: std::ops::Range<usize>) -> f64 {
        share_of(&self.age, bins)
    }

    /// Measured rank-bin shares.
    pub fn rank_shares(&self) -> Vec<f64> {
        shares(&self.rank)
    }

    /// Measured age-bin shares.
    pub fn age_shares(&self) -> Vec<f64> {
        shares(&self.age)
    }
}

fn shares(counts: &[u64]) -> Vec<f64> {
    let total = counts.iter().sum::<u64>().max(1) as f64;
    counts.iter().map(|&c| c as f64 / total).collect()
}

fn share_of(counts: &[u64], bins: std::ops::Range<usize>) -> f64 {
    let total = counts.iter().sum::<u64>();
    if total == 0 {
        return f64::NAN;
    }
    counts[bins.start.min(counts.len())..bins.end.min(counts.len())]
        .iter()
        .sum::<u64>() as f64
        / total as f64
}

/// The median of binned ages, interpolated log-uniformly inside its bin (`None` if empty).
pub fn binned_median(shares: &[f64]) -> Option<f64> {
    let mut below = 0.0;
    for (b, &s) in shares.iter().enumerate() {
        if s > 0.0 && below + s >= 0.5 {
            let frac = (0.5 - below) / s;
            return Some(2f64.powf(b as f64 + frac));
        }
        below += s;
    }
    None
}

/// Total variation distance `½ Σ |p - q|`.
pub fn total_variation(p: &[f64], q: &[f64]) -> f64 {
    0.5 * p.iter().zip(q).map(|(a, b)| (a - b).abs()).sum::<f64>()
}

/// The `alpha` at which the rank range `1..=rank` of a fill `n` holds `mass` (bisection;
/// the share of a leading range grows with `alpha`).
pub fn alpha_for(n: usize, rank: usize, mass: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        let share = RankLaw::new_exact(n, mid).cdf(n, rank);
        if share < mass {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The runs of one replay that the section reads, with the settings it needs.
#[derive(Debug, Clone)]
pub struct ReplaySet<'a> {
    /// How the tables name the configuration.
    pub label: String,
    /// Its finished runs.
    pub runs: Vec<&'a RunData>,
    /// Replay capacity.
    pub capacity: u64,
    /// Rank exponent α.
    pub alpha: f64,
    /// Updates between exact sorts of the heap.
    pub rebalance_every: u64,
}

/// A replay set's pooled windows: the full ones, or all if none is full.
struct Pooled<'s, 'a> {
    set: &'s ReplaySet<'a>,
    pool: Pool,
    /// Whether `pool` holds only windows with a full buffer.
    full: bool,
    law: Option<RankLaw>,
}

impl<'s, 'a> Pooled<'s, 'a> {
    fn new(set: &'s ReplaySet<'a>, rank_based: bool) -> Self {
        let cap = set.capacity.max(1);
        let law = rank_based.then(|| RankLaw::new(cap as usize, set.alpha));
        let pool = Pool::collect(&set.runs, cap, law.as_ref(), |w| is_full(w, cap));
        if pool.windows > 0 {
            return Self {
                set,
                pool,
                full: true,
                law,
            };
        }
        let pool = Pool::collect(&set.runs, cap, law.as_ref(), |_| true);
        Self {
            set,
            pool,
            full: false,
            law,
        }
    }

    fn describe(&self) -> String {
        format!(
            "{} ({} run{}; {} window{}{}, {} samples)",
            self.set.label,
            self.set.runs.len(),
            plural(self.set.runs.len()),
            self.pool.windows,
            plural(self.pool.windows),
            if self.full {
                " with a full buffer"
            } else {
                ", none with a full buffer yet"
            },
            thousands(self.pool.samples() as f64)
        )
    }
}

/// Largest total variation distance between measured and expected rank bins that still
/// reads as agreement (sampling noise over 10^5 samples is about a tenth of it).
const LAW_TOLERANCE: f64 = 0.01;

fn pct(v: f64) -> String {
    if v.is_finite() {
        format!("{:.1}%", 100.0 * v)
    } else {
        "—".into()
    }
}

fn pct_range(lo: f64, hi: f64) -> String {
    format!("{} – {}", pct(lo), pct(hi))
}

/// The highest power-of-two bin that holds a value `<= n`.
fn top_bin(n: u64) -> usize {
    (n.max(1).ilog2() as usize).min(LOG2_BINS - 1)
}

/// Per replay, the runs the sampling analysis reads: the configuration with the paper's
/// analysis buffer ([`SEGMENTS`]) among the replay-size sweep, else the main one.
fn sampling_runs<'g, 'a>(groups: &'g [Group<'a>], replay: ReplayKind) -> Option<&'g Group<'a>> {
    let sweep: Vec<&Group<'a>> = groups
        .iter()
        .filter(|g| g.replay == Some(replay) && g.diffs.iter().all(|(k, _)| k == "buffer_size"))
        .collect();
    sweep
        .iter()
        .find(|g| g.number("buffer_size") == Some(SEGMENTS.buffer as f64))
        .or_else(|| sweep.iter().find(|g| g.diffs.is_empty()))
        .copied()
}

/// The section of the results page, from the groups (see [`section`]).
pub(super) fn write_sampling(
    md: &mut String,
    groups: &[Group<'_>],
    fig_dir: &Path,
    figures: &mut Vec<PathBuf>,
) -> Result<(), Error> {
    let set = |replay: ReplayKind| {
        sampling_runs(groups, replay).map(|g| ReplaySet {
            label: g.label(),
            runs: g.runs.clone(),
            capacity: g.number("buffer_size").unwrap_or(0.0) as u64,
            alpha: g.number("alpha").unwrap_or(0.7),
            rebalance_every: g.number("rebalance_every").unwrap_or(0.0) as u64,
        })
    };
    let (per, uniform) = (set(ReplayKind::Rank), set(ReplayKind::Uniform));
    md.push_str(&section(per.as_ref(), uniform.as_ref(), fig_dir, figures)?);
    Ok(())
}

/// The "ranks and ages" section of the results page, with its figures (`ranks`, `ages`,
/// `sampling-over-training`, each as SVG and PNG, in `fig_dir`).
pub fn section(
    per: Option<&ReplaySet<'_>>,
    uniform: Option<&ReplaySet<'_>>,
    fig_dir: &Path,
    figures: &mut Vec<PathBuf>,
) -> Result<String, Error> {
    let mut md = String::from("## What PER replays: ranks and ages of sampled transitions\n\n");
    let has_windows = |s: &Option<&ReplaySet<'_>>| {
        s.is_some_and(|s| s.runs.iter().any(|r| !r.sampling.is_empty()))
    };
    if !has_windows(&per) && !has_windows(&uniform) {
        md.push_str("No run has a `sampling.csv` window yet (a window is 5,000 updates).\n\n");
        return Ok(md);
    }
    let per = per
        .filter(|_| has_windows(&per))
        .map(|s| Pooled::new(s, true));
    let uniform = uniform
        .filter(|_| has_windows(&uniform))
        .map(|s| Pooled::new(s, false));
    let (per, uniform) = (per.as_ref(), uniform.as_ref());
    let _ = writeln!(
        md,
        "The trainer counts the rank (1 = highest priority) and the age (transitions stored \
         since; 0 = the newest) of every sampled transition, in power-of-two bins per 5,000 \
         updates (`sampling.csv`). Pooled here: {}.\n",
        [per, uniform]
            .iter()
            .flatten()
            .map(|p| p.describe())
            .collect::<Vec<_>>()
            .join("; ")
    );
    let _ = writeln!(md, "### Ranks\n");
    if let Some(p) = per {
        write_rank_law(&mut md, p, uniform);
    }
    let (rank_fig, age_fig) = bin_figures(per, uniform);
    figures.extend(rank_fig.write_svg_and_png(&fig_dir.join("ranks"))?);
    let _ = writeln!(md, "![Sampled ranks](figures/ranks.svg)\n");
    write_ages(&mut md, per, uniform);
    figures.extend(age_fig.write_svg_and_png(&fig_dir.join("ages"))?);
    let _ = writeln!(md, "![Sampled ages](figures/ages.svg)\n");
    let fig = over_training_figure(per, uniform);
    figures.extend(fig.write_svg_and_png(&fig_dir.join("sampling-over-training"))?);
    let _ = writeln!(
        md,
        "Over training (mean over runs, window by window; the expected share changes only while \
         the buffer fills):\n\n![Ranks and ages over training](figures/sampling-over-training.svg)\n"
    );
    Ok(md)
}

/// The rank law of PER's sampler, and the measured ranks against it: beside the paper's
/// segments ([`SEGMENTS`]) when the runs had the paper's buffer full for whole windows.
fn write_rank_law(md: &mut String, p: &Pooled<'_, '_>, uniform: Option<&Pooled<'_, '_>>) {
    let n = p.set.capacity as usize;
    let _ = writeln!(
        md,
        "perch's rank sampler draws rank *r* with probability *r*^−α / Σ_{{k≤n}} *k*^−α \
         (α = {}, *n* = the fill), **whatever the priorities are**: learning decides \
         which transitions hold the high ranks, not how often each rank is drawn. The share \
         of samples in any rank range is therefore fixed by α and the fill.\n",
        p.set.alpha
    );
    match &p.law {
        Some(law) if p.full && n == SEGMENTS.buffer => {
            write_segment_table(md, p, law);
            write_segment_notes(md, p, law, uniform);
            write_segment_verdict(md, n, law);
        }
        _ => {
            let _ = writeln!(
                md,
                "The paper's segment table needs PER runs with a {} buffer that was full for whole \
                 windows; these runs have {} (capacity {}), so only the bins are shown. Measured vs \
                 the law: total variation distance {:.4}.\n",
                size_text(SEGMENTS.buffer),
                if p.full {
                    "full windows"
                } else {
                    "no full window"
                },
                thousands(n as f64),
                total_variation(&p.pool.rank_shares(), &p.pool.expected_rank)
            );
        }
    }
}

/// `10^4` for a power of ten from 1,000 on, else the number with thousands separators.
fn size_text(n: usize) -> String {
    match n.checked_ilog10() {
        Some(k) if n >= 1_000 && 10usize.pow(k) == n => format!("10^{k}"),
        _ => thousands(n as f64),
    }
}

/// The ranks of the paper's three segment ranges ([`SEGMENTS`]): high, medium, low.
struct SegmentRanges {
    high: (usize, usize),
    medium: (usize, usize),
    low: (usize, usize),
}

impl SegmentRanges {
    fn of_paper(n: usize) -> Self {
        let s = SEGMENTS;
        Self {
            high: (1, s.high_last_rank),
            medium: (s.high_last_rank + 1, s.low_first_rank - 1),
            low: (s.low_first_rank, n),
        }
    }
}

/// `a/b = p%` of the paper's segments, e.g. `8/32 = 25.0%`.
fn segment_share(count: usize) -> String {
    let total = SEGMENTS.segments;
    format!(
        "{count}/{total} = {:.1}%",
        100.0 * count as f64 / total as f64
    )
}

/// The table: each of the paper's rank ranges, its share by the paper's construction,
/// by perch's law and as measured (within the bounds the power-of-two bins allow).
fn write_segment_table(md: &mut String, p: &Pooled<'_, '_>, law: &RankLaw) {
    let (s, n, pool) = (SEGMENTS, p.set.capacity as usize, &p.pool);
    let r = SegmentRanges::of_paper(n);
    let medium = s.segments - s.high - s.low;
    // The bins wholly inside a range give the lower bound, those touching it the upper.
    let inside_high = (s.high_last_rank + 1).ilog2() as usize;
    let touching_high = s.high_last_rank.ilog2() as usize + 1;
    let inside_low = (s.low_first_rank - 1).ilog2() as usize + 1;
    let touching_low = s.low_first_rank.ilog2() as usize;
    let (high_lo, high_hi) = (
        pool.rank_share(0..inside_high),
        pool.rank_share(0..touching_high),
    );
    let (low_lo, low_hi) = (
        pool.rank_share(inside_low..LOG2_BINS),
        pool.rank_share(touching_low..LOG2_BINS),
    );
    let range = |(a, b): (usize, usize)| format!("{}–{}", thousands(a as f64), thousands(b as f64));
    let _ = writeln!(
        md,
        "| ranks of a full {} buffer | paper: {} equal-probability segments | perch's sampler at α = {} (exact) | measured, {} (bounds the bins allow) |\n\
         | --- | --- | --- | --- |\n\
         | {} (\"high\", segments 1–{}) | {} | {} | {} |\n\
         | {} (\"medium\", segments {}–{}) | {} | {} | {} |\n\
         | {} (\"low\", segments {}–{}) | {} | {} | {} |\n",
        size_text(s.buffer),
        s.segments,
        p.set.alpha,
        p.set.label,
        range(r.high),
        s.high,
        segment_share(s.high),
        pct(law.share(n, r.high.0, r.high.1)),
        pct_range(high_lo, high_hi),
        range(r.medium),
        s.high + 1,
        s.segments - s.low,
        segment_share(medium),
        pct(law.share(n, r.medium.0, r.medium.1)),
        pct_range(1.0 - high_hi - low_hi, 1.0 - high_lo - low_lo),
        range(r.low),
        s.segments - s.low + 1,
        s.segments,
        segment_share(s.low),
        pct(law.share(n, r.low.0, r.low.1)),
        pct_range(low_lo, low_hi),
    );
}

/// A rank bin as text: `64–127`.
fn bin_text(rank: usize) -> String {
    let b = rank.ilog2();
    format!(
        "{}–{}",
        thousands((1u64 << b) as f64),
        thousands(((1u64 << (b + 1)) - 1) as f64)
    )
}

/// What the table means: the paper's shares by construction, the measurement against
/// the law, and what a rank is between two sorts of the heap.
fn write_segment_notes(
    md: &mut String,
    p: &Pooled<'_, '_>,
    law: &RankLaw,
    uniform: Option<&Pooled<'_, '_>>,
) {
    let (s, n) = (SEGMENTS, p.set.capacity as usize);
    let share = |count: usize| format!("{:.0}%", 100.0 * count as f64 / s.segments as f64);
    let high_mass = s.high as f64 / s.segments as f64;
    let low_start_mass = (s.segments - s.low) as f64 / s.segments as f64;
    let medium = s.segments - s.high - s.low;
    let tv = total_variation(&p.pool.rank_shares(), &p.pool.expected_rank);
    let _ = writeln!(
        md,
        "- **By construction.** The paper samples one transition from each of {} \
         equal-probability segments, so every minibatch holds exactly {} high, {} medium and \
         {} low samples: {} / {} / {}, whatever the TD errors. Its boundaries (ranks {} \
         and {}) are those of α ≈ {:.2}; at perch's α = {} the same \
         segments end at ranks {} and {} instead, so the paper's rank ranges hold the \
         shares of the third column.\n\
         - **{}** The bins cannot split at rank {} (bin \
         {}) or {} (bin {}), so the last column gives the bounds the bins \
         allow; over all bins the measured shares differ from the law's by a total \
         variation distance of {:.4}{}.\n\
         - *Rank* is the heap position plus one: the exact sorted order right after each \
         rebalance (every {} updates), heap order in between. \"Ranks 1–{}\" are the top \
         {} heap positions: high priorities, not exactly the {} highest.\n",
        s.segments,
        s.high,
        medium,
        s.low,
        share(s.high),
        share(medium),
        share(s.low),
        s.high_last_rank,
        thousands(s.low_first_rank as f64),
        alpha_for(n, s.high_last_rank, high_mass),
        p.set.alpha,
        thousands(law.boundary(n, high_mass) as f64),
        thousands((law.boundary(n, low_start_mass) + 1) as f64),
        law_verdict(tv),
        s.high_last_rank,
        bin_text(s.high_last_rank),
        thousands(s.low_first_rank as f64),
        bin_text(s.low_first_rank),
        tv,
        uniform_distance(uniform),
        thousands(p.set.rebalance_every as f64),
        s.high_last_rank,
        s.high_last_rank,
        s.high_last_rank,
    );
}

/// Whether the measured ranks agree with the law the sampler guarantees.
fn law_verdict(tv: f64) -> &'static str {
    if tv < LAW_TOLERANCE {
        "The measurement confirms the law."
    } else {
        "The measurement departs from the law, which the sampler guarantees: \
         something is wrong in the sampler or in the logging."
    }
}

/// Uniform replay's distance from its own law, as a parenthesis (empty without it).
fn uniform_distance(uniform: Option<&Pooled<'_, '_>>) -> String {
    match uniform {
        Some(u) => format!(
            " (uniform replay, whose ranks are uniform on 1–{}: {:.4})",
            thousands(u.set.capacity as f64),
            total_variation(&u.pool.rank_shares(), &u.pool.expected_rank)
        ),
        None => String::new(),
    }
}

/// What the paper's observation about PER's ranks amounts to.
fn write_segment_verdict(md: &mut String, n: usize, law: &RankLaw) {
    let s = SEGMENTS;
    let share = |count: usize| format!("{:.0}%", 100.0 * count as f64 / s.segments as f64);
    let _ = writeln!(
        md,
        "So the paper's observation that PER \"draws mostly high and medium ranks and still \
         some low ones\" is a property of the sampler, true by construction ({} high or \
         medium, {} low with its segments; {} and {} with perch's α), not a finding about \
         learning.\n",
        share(s.segments - s.low),
        share(s.low),
        pct(law.share(n, 1, s.low_first_rank - 1)),
        pct(law.share(n, s.low_first_rank, n))
    );
}

/// The rank and age figures: measured shares per bin beside the law (ranks) or, for
/// uniform replay from a full buffer, the shares by construction (ages).
fn bin_figures(per: Option<&Pooled<'_, '_>>, uniform: Option<&Pooled<'_, '_>>) -> (Figure, Figure) {
    let (rank_series, age_series) = bin_series(per, uniform);
    (
        bins_figure(
            "Sampled ranks (power-of-two bins)",
            "bin b: ranks 2^b to 2^(b+1) - 1",
            rank_series,
        ),
        bins_figure(
            "Sampled ages (power-of-two bins)",
            "bin b: ages 2^b to 2^(b+1) - 1 (bin 0 also holds age 0)",
            age_series,
        ),
    )
}

/// A figure of shares per power-of-two bin.
fn bins_figure(title: &str, x_label: &str, series: Vec<Series>) -> Figure {
    Figure {
        title: title.into(),
        x_label: x_label.into(),
        y_label: "share of samples".into(),
        series,
        reference: None,
        x_range: None,
        y_range: None,
    }
}

/// The rank and the age lines of both replays, up to the largest capacity's top bin.
fn bin_series(
    per: Option<&Pooled<'_, '_>>,
    uniform: Option<&Pooled<'_, '_>>,
) -> (Vec<Series>, Vec<Series>) {
    let cap = [per, uniform]
        .iter()
        .flatten()
        .map(|p| p.set.capacity)
        .max()
        .unwrap_or(1);
    let bins_x = |v: &[f64]| -> Vec<(f64, f64)> {
        v.iter()
            .take(top_bin(cap) + 1)
            .enumerate()
            .map(|(b, &y)| (b as f64, y))
            .collect()
    };
    let (mut ranks, mut ages) = (Vec::new(), Vec::new());
    for (i, p) in [per, uniform].iter().enumerate() {
        let Some(p) = p else { continue };
        let name = if i == 0 { "PER" } else { "uniform" };
        let line = |label: String, shares: &[f64], dashed: bool| Series {
            label,
            points: bins_x(shares),
            color: i,
            dashed,
            ..Series::default()
        };
        ranks.push(line(
            format!("{name}, measured"),
            &p.pool.rank_shares(),
            false,
        ));
        ranks.push(line(
            format!("{name}, the sampler's law"),
            &p.pool.expected_rank,
            true,
        ));
        ages.push(line(
            format!("{name}, measured"),
            &p.pool.age_shares(),
            false,
        ));
        if i == 1 && p.full {
            ages.push(line(
                "uniform, by construction (full buffer)".into(),
                &uniform_age_bins(p.set.capacity as usize),
                true,
            ));
        }
    }
    (ranks, ages)
}

/// The ages subsection's text: the table of sampled ages and, with both replays, which
/// replays the more recent transitions.
fn write_ages(md: &mut String, per: Option<&Pooled<'_, '_>>, uniform: Option<&Pooled<'_, '_>>) {
    let _ = writeln!(md, "### Ages\n");
    let _ = writeln!(
        md,
        "Unlike ranks, ages are not fixed by the sampler: they show which transitions the \
         priorities put at the top. A new transition enters with the maximum priority (rank 1).\n"
    );
    write_age_table(md, per, uniform);
    if let (Some(p), Some(u)) = (per, uniform) {
        write_age_verdict(md, p, u);
    }
}

/// Sampled ages per replay beside uniform replay's by construction (full buffer).
fn write_age_table(
    md: &mut String,
    per: Option<&Pooled<'_, '_>>,
    uniform: Option<&Pooled<'_, '_>>,
) {
    let row = |name: &str, f: &dyn Fn(&Pool) -> String, theory: &dyn Fn(u64) -> String| {
        let cell = |p: Option<&Pooled<'_, '_>>| p.map_or("—".into(), |p| f(&p.pool));
        let th = uniform
            .filter(|u| u.full)
            .map_or("—".into(), |u| theory(u.set.capacity));
        format!("| {name} | {} | {} | {th} |\n", cell(per), cell(uniform))
    };
    let age_under = |bins: usize| move |p: &Pool| pct(p.age_share(0..bins));
    let theory_under =
        |bins: usize| move |n: u64| pct(uniform_age_bins(n as usize)[..bins].iter().sum());
    md.push_str("| sample age | PER | uniform | uniform, by construction (full buffer) |\n| --- | --- | --- | --- |\n");
    md.push_str(&row(
        "median (≈, log-interpolated in its bin)",
        &|p| binned_median(&p.age_shares()).map_or("—".into(), |m| format!("≈ {}", thousands(m))),
        &|n| thousands(n as f64 / 2.0),
    ));
    md.push_str(&row("younger than 128", &age_under(7), &theory_under(7)));
    md.push_str(&row(
        "younger than 1,024",
        &age_under(10),
        &theory_under(10),
    ));
    md.push_str(&row(
        "4,096 or older",
        &|p| pct(p.age_share(12..LOG2_BINS)),
        &|n| pct(uniform_age_bins(n as usize)[12..].iter().sum()),
    ));
    md.push('\n');
}

/// Whether PER replays younger, older or the same transitions as uniform replay.
fn write_age_verdict(md: &mut String, p: &Pooled<'_, '_>, u: &Pooled<'_, '_>) {
    let (mp, mu) = (
        binned_median(&p.pool.age_shares()),
        binned_median(&u.pool.age_shares()),
    );
    let (Some(mp), Some(mu)) = (mp, mu) else {
        return;
    };
    let verdict = if mp < 0.8 * mu {
        "PER replays markedly more recent transitions than uniform replay, as the paper says it does"
    } else if mp > 1.25 * mu {
        "PER replays *older* transitions than uniform replay, the opposite of the paper's \"prefers recent experiences\""
    } else {
        "PER and uniform replay draw transitions of about the same age: the paper's \"prefers recent experiences\" does not show here"
    };
    let _ = writeln!(
        md,
        "{verdict} (median age ≈ {} vs ≈ {}; younger than 1,024 steps: {} vs {}).\n",
        thousands(mp),
        thousands(mu),
        pct(p.pool.age_share(0..10)),
        pct(u.pool.age_share(0..10))
    );
}

/// Shares of high ranks and young ages, window by window, over training.
fn over_training_figure(per: Option<&Pooled<'_, '_>>, uniform: Option<&Pooled<'_, '_>>) -> Figure {
    let mut series = Vec::new();
    if let Some(p) = per {
        let cap = p.set.capacity.max(1);
        series.push(Series {
            label: "PER: ranks 1–127, measured".into(),
            points: over_training(&p.set.runs, |w| share_of(&w.rank_bins, 0..7)),
            color: 0,
            ..Series::default()
        });
        if let Some(law) = &p.law {
            series.push(Series {
                label: "PER: ranks 1–127, the sampler's law".into(),
                points: over_training(&p.set.runs, |w| {
                    window_expectation(w, cap, Some(law))[..7].iter().sum()
                }),
                color: 0,
                dashed: true,
                ..Series::default()
            });
        }
        series.push(Series {
            label: "PER: ages under 1,024".into(),
            points: over_training(&p.set.runs, |w| share_of(&w.age_bins, 0..10)),
            color: 2,
            ..Series::default()
        });
    }
    if let Some(u) = uniform {
        series.push(Series {
            label: "uniform: ages under 1,024".into(),
            points: over_training(&u.set.runs, |w| share_of(&w.age_bins, 0..10)),
            color: 1,
            ..Series::default()
        });
    }
    Figure {
        title: "Ranks and ages over training".into(),
        x_label: "environment steps (end of each 5,000-update window)".into(),
        y_label: "share of the window's samples".into(),
        series,
        reference: None,
        x_range: None,
        y_range: None,
    }
}

/// Window by window, the mean over runs of `f`, at the mean step count of the window.
fn over_training(runs: &[&RunData], f: impl Fn(&SamplingWindow) -> f64) -> Vec<(f64, f64)> {
    let longest = runs.iter().map(|r| r.sampling.len()).max().unwrap_or(0);
    (0..longest)
        .filter_map(|i| {
            let ws: Vec<&SamplingWindow> = runs.iter().filter_map(|r| r.sampling.get(i)).collect();
            let ys: Vec<f64> = ws.iter().map(|w| f(w)).filter(|y| y.is_finite()).collect();
            if ys.is_empty() {
                return None;
            }
            let x = ws.iter().map(|w| w.total_steps as f64).sum::<f64>() / ws.len() as f64;
            Some((x, ys.iter().sum::<f64>() / ys.len() as f64))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use perch_core::replay::{HostReplay, ReplayKind, ReplayParams, Sample, Transition};
    use rand::SeedableRng;

    #[test]
    fn the_law_is_the_one_perch_core_samples_from() {
        let n = 3_000;
        let params = ReplayParams {
            kind: ReplayKind::Rank,
            alpha: 0.7,
            ..ReplayParams::DEFAULT
        };
        let mut replay = HostReplay::<1, 1>::with_capacity(params, n).unwrap();
        for _ in 0..n {
            replay.push(Transition::ZERO);
        }
        let law = RankLaw::new(n, 0.7);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let mut batch = [Sample::<1, 1>::EMPTY; 32];
        let mut high = 0;
        for _ in 0..500 {
            replay.sample(&mut rng, 0.5, &mut batch).unwrap();
            for s in &batch {
                let p = law.share(n, s.rank, s.rank);
                assert!((s.probability - p).abs() <= 1e-9 * p, "rank {}", s.rank);
                high += usize::from(s.rank <= 98);
            }
        }
        // The share of the top 98 ranks: 16,000 stratified draws land close to it.
        let measured = high as f64 / 16_000.0;
        assert!((measured - law.cdf(n, 98)).abs() < 0.01, "{measured}");
    }

    #[test]
    fn the_papers_segments_are_those_of_alpha_three_quarters() {
        // 32 equal-probability segments of a full 10^4 buffer: segments 1-8 end at rank 98
        // and 25-32 start at 3,544 when alpha = 0.75.
        let law = RankLaw::new_exact(10_000, 0.75);
        assert_eq!(law.boundary(10_000, 8.0 / 32.0), 98);
        assert_eq!(law.boundary(10_000, 24.0 / 32.0) + 1, 3_544);
        assert!((alpha_for(10_000, 98, 0.25) - 0.75).abs() < 0.002);
        let ours = RankLaw::new(10_000, 0.7);
        assert_eq!(ours.boundary(10_000, 0.25), 160);
        let sum: f64 = ours.bins(10_000).iter().sum();
        assert!((sum - 1.0).abs() < 1e-12);
    }

    #[test]
    fn uniform_bins_count_values_and_sum_to_one() {
        let r = uniform_rank_bins(10);
        assert_eq!(&r[..4], &[0.1, 0.2, 0.4, 0.3]);
        let a = uniform_age_bins(10); // ages 0..=9: {0,1}, {2,3}, {4..7}, {8,9}
        assert_eq!(&a[..4], &[0.2, 0.2, 0.4, 0.2]);
        assert!((uniform_age_bins(10_000).iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn windows_know_when_the_buffer_was_full() {
        let w = |total_steps, updates| SamplingWindow {
            total_steps,
            updates,
            ..SamplingWindow::new()
        };
        assert!(!is_full(&w(6_000, 5_000), 10_000));
        assert!(!is_full(&w(11_000, 5_000), 10_000));
        assert!(is_full(&w(16_000, 5_000), 10_000));
        // While filling, the expectation averages the fills 1_001..=6_000.
        let law = RankLaw::new(10_000, 0.7);
        let e = window_expectation(&w(6_000, 5_000), 10_000, Some(&law));
        let by_hand: f64 = (1_001..=6_000).map(|n| law.cdf(n, 1)).sum::<f64>() / 5_000.0;
        assert!((e[0] - by_hand).abs() < 1e-12);
        assert_eq!(window_expectation(&w(16_000, 5_000), 10_000, None)[0], 1e-4);
        assert_eq!(binned_median(&[0.0, 0.0, 1.0]), Some(4.0 * 2f64.sqrt()));
    }

    /// One window of 5,000 updates from a full 10^4 buffer, as the trainer logs it: one
    /// push and one 32-sample update per step, sampled transitions getting priorities
    /// below the maximum that new ones enter with, smaller for older ones.
    fn simulated_run(kind: ReplayKind, seed: u64) -> RunData {
        use rand::Rng;
        let (capacity, steps, updates) = (10_000, 15_000u64, 5_000u64);
        let params = ReplayParams {
            kind,
            alpha: 0.7,
            ..ReplayParams::DEFAULT
        };
        let mut replay = HostReplay::<1, 1>::with_capacity(params, capacity).unwrap();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let mut batch = [Sample::<1, 1>::EMPTY; 32];
        let mut window = SamplingWindow::new();
        for step in 1..=steps {
            replay.push(Transition::ZERO);
            if step <= steps - updates {
                continue;
            }
            replay.sample(&mut rng, 0.5, &mut batch).unwrap();
            let slots: Vec<usize> = batch.iter().map(|s| s.slot).collect();
            // |δ| that shrinks with age (older transitions have been learnt), with noise.
            let priorities: Vec<f32> = batch
                .iter()
                .map(|s| 0.9 * rng.random::<f32>() / (1.0 + s.age as f32 / 200.0))
                .collect();
            for s in &batch {
                window.record(s.rank as u64, s.age as u64, false);
            }
            replay.update_priorities(&slots, &priorities).unwrap();
            if step % 1_000 == 0 {
                replay.rebalance();
            }
        }
        window.total_steps = steps;
        window.updates = updates;
        window.fill = capacity as u64;
        RunData {
            dir: PathBuf::from(format!("sim-{seed}")),
            config: serde_json::Map::new(),
            summary: None,
            episodes: Vec::new(),
            sampling: vec![window],
            evals: Vec::new(),
        }
    }

    #[test]
    fn the_section_reads_a_full_buffer_against_the_papers_segments() {
        let per_runs = [
            simulated_run(ReplayKind::Rank, 1),
            simulated_run(ReplayKind::Rank, 2),
        ];
        let uni_runs = [simulated_run(ReplayKind::Uniform, 3)];
        fn set<'a>(label: &str, runs: Vec<&'a RunData>) -> ReplaySet<'a> {
            ReplaySet {
                label: label.into(),
                runs,
                capacity: 10_000,
                alpha: 0.7,
                rebalance_every: 1_000,
            }
        }
        let per = set("PER, main", per_runs.iter().collect());
        let uniform = set("uniform, main", uni_runs.iter().collect());
        let dir = std::env::temp_dir().join(format!("perch-sampling-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut figures = Vec::new();
        let md = section(Some(&per), Some(&uniform), &dir, &mut figures).unwrap();
        assert_eq!(figures.len(), 6);
        assert!(figures.iter().all(|f| f.is_file()));
        let _ = std::fs::remove_dir_all(&dir);

        // The window is full, so the paper's segment table is there, with the law's shares.
        let law = RankLaw::new(10_000, 0.7);
        assert!(
            md.contains("2 windows with a full buffer, 320,000 samples"),
            "{md}"
        );
        let high = format!(
            "| 1–98 (\"high\", segments 1–8) | 8/32 = 25.0% | {} |",
            pct(law.share(10_000, 1, 98))
        );
        assert!(md.contains(&high), "{md}");
        assert!(md.contains("segments end at ranks 160 and 4,063"), "{md}");
        assert!(md.contains("**The measurement confirms the law.**"), "{md}");
        assert!(
            md.contains("uniform, main (1 run; 1 window with a full buffer"),
            "{md}"
        );
        // The measured ranks follow the law (TV distance printed with 4 digits).
        let tv = md.split("total variation distance of ").nth(1).unwrap();
        let tv: f64 = tv[..6].parse().unwrap();
        assert!(tv < 0.01, "{tv}");
        // New transitions enter at the top, so PER replays younger ones than uniform.
        assert!(
            md.contains("PER replays markedly more recent transitions"),
            "{md}"
        );
        // Uniform's ages from a full buffer: half are under 5,000 by construction.
        assert!(md.contains("| median (≈, log-interpolated in its bin) |"));
        assert!(md.contains("| 5,000 |"), "{md}");

        // Uniform ranks passed off as PER's: the section says they depart from the law.
        let wrong = set("PER, main", uni_runs.iter().collect());
        let dir = std::env::temp_dir().join(format!("perch-sampling-w-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let md = section(Some(&wrong), None, &dir, &mut Vec::new()).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert!(
            md.contains("**The measurement departs from the law"),
            "{md}"
        );
    }
}
