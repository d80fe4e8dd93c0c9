//! Runs grouped by configuration, and each group placed in the paper's grid.
//!
//! - A group is the finished runs of one configuration: `config.json` without seed and
//!   folder and without settings at their neutral value (what runs made before the
//!   setting existed did, [`crate::lab::experiment::without_neutral`]), never the
//!   folder's name. Its hash is the one the experiment puts in its folder names
//!   ([`crate::lab::experiment::key_hash`]).
//! - The grid is read off the groups, not assumed: the *reference* configuration is the
//!   most common setting of everything but the replay and the swept settings
//!   ([`SWEEPS`]; ties: the one with fewer settings, so DDPG before TD3), with each swept setting at its most common value among that family's
//!   configurations (the centre of the paper's one-at-a-time sweeps). Each group is
//!   labelled by its replay and by what differs from the reference.
//! - Settings *derived* from the swept ones (a default `perch train` computes from the
//!   replay size) are part of their grid point, not a difference of their own; one that
//!   `perch train` computes from them (`rebalance_every`) set apart from its computed
//!   value is a difference (an ablation), judged against that value. `beta_steps`, a
//!   fixed horizon per task, is an ordinary setting.
//! - Groups come sorted: the main configuration, then each sweep by value, then the rest;
//!   PER, then proportional PER, then uniform at each point.

use super::runs::RunData;
use super::stats::Obs;
use crate::lab::ablations::{SETTING_NAMES, VALUE_NAMES};
use crate::lab::paper::SWEEPS;
use crate::runlog::Summary;
use perch_core::replay::ReplayKind;
use serde_json::{Map, Value};

/// The runs of one configuration.
#[derive(Debug, Clone)]
pub struct Group<'a> {
    /// The configuration without seed and folder.
    pub config: Map<String, Value>,
    /// [`crate::lab::experiment::key_hash`] of `config`.
    pub hash: String,
    /// Its finished runs, by seed.
    pub runs: Vec<&'a RunData>,
    /// The replay `config.json` names; `None` when it names none that perch knows.
    pub replay: Option<ReplayKind>,
    /// The settings that differ from the reference configuration (replay aside), swept
    /// settings first.
    pub diffs: Vec<(String, Value)>,
}

impl Group<'_> {
    /// `PER` (rank-based), `PER (proportional)` or `uniform`.
    pub fn replay_name(&self) -> &'static str {
        match self.replay {
            Some(ReplayKind::Rank) => "PER",
            Some(ReplayKind::Proportional) => "PER (proportional)",
            _ => "uniform",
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

    /// Whether the runs use rank-based prioritized replay.
    pub fn is_per(&self) -> bool {
        self.replay == Some(ReplayKind::Rank)
    }

    /// A number of the configuration.
    pub fn number(&self, key: &str) -> Option<f64> {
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

/// The group's solve threshold, or the task's when its `config.json` has none.
pub(super) fn threshold(g: &Group<'_>, task: &str) -> f64 {
    g.number("solve_threshold").unwrap_or_else(|| {
        perch_tasks::Task::find(task).map_or(f64::INFINITY, |t| t.spec().solve_threshold)
    })
}

/// When `run`'s deterministic evaluations first reached `threshold`: the training steps
/// at the first evaluation whose mean return is at or above it (a NaN mean never is),
/// else censored at its last evaluation (at the steps it ran, if it has none), the last
/// point at which it is known not to have reached it.
pub(super) fn reach_time(run: &RunData, threshold: f64) -> Obs {
    match run.evals.iter().find(|e| e.mean_return >= threshold) {
        Some(e) => Obs::solved(e.total_steps as f64),
        None => Obs::censored(run.evals.last().map_or_else(
            || run.summary.as_ref().map_or(0, |s| s.total_steps),
            |e| e.total_steps,
        ) as f64),
    }
}

/// A run's time to solve, in episodes (`steps == false`) or environment steps: censored
/// at what it ran unless its summary says it solved and when.
pub(super) fn solve_time(s: &Summary, steps: bool) -> Obs {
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

/// The position of `key` in [`SWEEPS`], if it is a swept setting.
fn sweep_index(key: &str) -> Option<usize> {
    SWEEPS.iter().position(|s| s.key == key)
}

/// `replay 10^5`, `minibatch 16`, `τ 0.05`, `α 0.4`, `no IS weights`, `insertion at own
/// TD error` (the ablations' names, [`SETTING_NAMES`] and [`VALUE_NAMES`]), or
/// `key value`.
fn setting_label(key: &str, value: &Value) -> String {
    let ablation = SETTING_NAMES
        .iter()
        .find(|(k, _)| *k == key)
        .map(|(_, n)| *n);
    let name = sweep_index(key).map_or(ablation.unwrap_or(key), |i| SWEEPS[i].name);
    let v = match (value.as_u64(), value) {
        (Some(n), _) if n >= 1000 && is_power_of_ten(n) => format!("10^{}", n.ilog10()),
        (_, Value::Bool(on)) if ablation.is_some() => {
            return if *on {
                name.to_string()
            } else {
                format!("no {name}")
            };
        }
        (_, Value::String(s)) => VALUE_NAMES
            .iter()
            .find(|(k, v, _)| *k == key && v == s)
            .map_or_else(|| s.clone(), |(_, _, n)| n.to_string()),
        (_, other) => other.to_string(),
    };
    format!("{name} {v}")
}

fn is_power_of_ten(n: u64) -> bool {
    n > 0 && 10u64.pow(n.ilog10()) == n
}

/// Groups finished runs by configuration and labels them against the reference.
pub fn group_runs(runs: &[RunData]) -> Vec<Group<'_>> {
    group_runs_around(runs, &[])
}

/// [`group_runs`], with the reference taken from the family of the first `preferred`
/// configuration (a `config.json` without seed, folder and neutral settings) that some
/// group belongs to, before counting runs: e.g. the task grid's main configuration, so
/// that each variant is labelled by what it changes.
pub fn group_runs_around<'a>(
    runs: &'a [RunData],
    preferred: &[Map<String, Value>],
) -> Vec<Group<'a>> {
    let mut groups: Vec<Group<'_>> = Vec::new();
    for run in runs.iter().filter(|r| r.summary.is_some()) {
        let mut config = crate::lab::experiment::without_neutral(&run.config);
        config.remove("seed");
        match groups.iter_mut().find(|g| g.config == config) {
            Some(g) => g.runs.push(run),
            None => groups.push(Group {
                hash: crate::lab::experiment::key_hash(&config),
                replay: config
                    .get("replay")
                    .and_then(Value::as_str)
                    .and_then(|name| name.parse().ok()),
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
    let reference = reference_config(&groups, &derived, preferred);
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

/// Table order: main first, then each sweep by value, then anything else; PER first,
/// then proportional PER, then uniform.
fn sort_key(g: &Group<'_>) -> (usize, String, f64, u8, String) {
    let replay_last = match g.replay {
        Some(ReplayKind::Rank) => 0,
        Some(ReplayKind::Proportional) => 1,
        _ => 2,
    };
    match g.diffs.as_slice() {
        [] => (0, String::new(), 0.0, replay_last, String::new()),
        [(k, v)] if sweep_index(k).is_some() => {
            let sweep = sweep_index(k).unwrap_or(0);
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

/// The settings apart from replay, the swept ones and those `derived` from them (at
/// their computed default, for those that have one), as a comparable string.
fn family(config: &Map<String, Value>, derived: &[String]) -> String {
    let mut rest = config.clone();
    rest.remove("replay");
    for sweep in &SWEEPS {
        rest.remove(sweep.key);
    }
    for k in derived {
        if at_computed_default(k, config) != Some(false) {
            rest.remove(k);
        }
    }
    Value::Object(rest).to_string()
}

/// For a setting whose default `perch train` computes from other settings
/// (`rebalance_every` from the replay and minibatch sizes): whether `config` has it at
/// that default. `None` for other settings, or when
/// `config` lacks what the default needs.
pub(super) fn at_computed_default(key: &str, config: &Map<String, Value>) -> Option<bool> {
    let number = |k: &str| config.get(k).and_then(Value::as_u64);
    let value = number(key)?;
    let default = match key {
        "rebalance_every" => crate::config::default_rebalance_every(
            usize::try_from(number("buffer_size")?).ok()?,
            usize::try_from(number("batch_size")?).ok()?,
        ),
        _ => return None,
    };
    Some(value == default)
}

/// The settings that follow the swept ones: not swept themselves, different between
/// some groups, but equal in every two groups that agree on the swept settings (e.g. a
/// default that `perch train` derives from the replay size). They are read as part of
/// their grid point, not as a difference of their own.
pub fn derived_keys(groups: &[Group<'_>]) -> Vec<String> {
    fn swept<'g>(g: &'g Group<'_>) -> Vec<Option<&'g Value>> {
        SWEEPS.iter().map(|s| g.config.get(s.key)).collect()
    }
    let mut keys: Vec<&String> = groups.iter().flat_map(|g| g.config.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| *k != "replay" && *k != "seed" && sweep_index(k).is_none())
        .filter(|k| {
            // A setting with a computed default is judged on the groups that have it
            // there: one set apart from it (an ablation) is a difference of its own.
            let judged: Vec<&Group<'_>> = groups
                .iter()
                .filter(|g| at_computed_default(k, &g.config) != Some(false))
                .collect();
            let Some(first) = judged.first() else {
                return false;
            };
            let varies = judged
                .iter()
                .any(|g| g.config.get(*k) != first.config.get(*k));
            let follows = judged.iter().enumerate().all(|(i, g)| {
                judged[i + 1..]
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
fn reference_config(
    groups: &[Group<'_>],
    derived: &[String],
    preferred: &[Map<String, Value>],
) -> Map<String, Value> {
    // The family with the most runs (ties: the one with fewer settings, then the
    // smallest, for determinism).
    let mut families: Vec<(String, usize, usize)> = Vec::new();
    for g in groups {
        let f = family(&g.config, derived);
        match families.iter_mut().find(|(k, _, _)| *k == f) {
            Some((_, n, _)) => *n += g.runs.len(),
            None => families.push((f, g.runs.len(), g.config.len())),
        }
    }
    families.sort_by(|a, b| {
        (b.1.cmp(&a.1))
            .then_with(|| a.2.cmp(&b.2))
            .then_with(|| a.0.cmp(&b.0))
    });
    let chosen = preferred.iter().find_map(|p| {
        let f = family(p, derived);
        families.iter().find(|(k, _, _)| *k == f)
    });
    let Some((main, _, _)) = chosen.or(families.first()) else {
        return Map::new();
    };
    let members: Vec<&Group<'_>> = groups
        .iter()
        .filter(|g| family(&g.config, derived) == *main)
        .collect();
    let mut reference = members[0].config.clone();
    reference.remove("replay");
    for key in SWEEPS.map(|s| s.key) {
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
/// settings aside, unless set apart from their computed default), swept settings
/// first, then by name; a setting missing on one side counts as different.
fn differences(
    reference: &Map<String, Value>,
    config: &Map<String, Value>,
    derived: &[String],
) -> Vec<(String, Value)> {
    let mut keys: Vec<&String> = reference.keys().chain(config.keys()).collect();
    keys.sort_by_key(|k| (sweep_index(k).unwrap_or(SWEEPS.len()), *k));
    keys.dedup();
    keys.into_iter()
        .filter(|k| *k != "replay" && *k != "seed")
        .filter(|k| match at_computed_default(k, config) {
            // Set apart from its computed default: a difference whatever the reference.
            Some(at_default) if derived.contains(k) => !at_default,
            _ => !derived.contains(k) && reference.get(*k) != config.get(*k),
        })
        .map(|k| (k.clone(), config.get(k).cloned().unwrap_or(Value::Null)))
        .collect()
}
