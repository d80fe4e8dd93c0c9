//! The machine this process runs on, as a run's `summary.json` records it
//! ([`Machine`], the record, belongs to the run folder: [`crate::runlog`]): the CPU's
//! model name, the instruction set the numeric kernels dispatch to and the cache sizes.
//!
//! Why it is recorded: perch's fixed-order kernels make the same run bit for bit on
//! every x86-64 CPU with FMA, so the record is what shows a grid's runs came from several
//! machines without differing; runs of earlier versions (gemm's kernels, picked by CPU)
//! did differ across instruction sets, and the record tells those apart.
//!
//! Invariant: [`Machine::this`] never fails. What cannot be read (no `/proc/cpuinfo`, no
//! cache entries in sysfs) is recorded as `unknown` or left out, never guessed.

use crate::runlog::Machine;

impl Machine {
    /// The machine this process runs on.
    pub fn this() -> Self {
        Self {
            cpu: cpu_model().unwrap_or_else(|| format!("unknown {}", std::env::consts::ARCH)),
            isa: crate::nn::simd::level().to_string(),
            caches: caches(),
        }
    }
}

fn cpu_model() -> Option<String> {
    let text = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    model_name(&text)
}

/// The first `model name` entry of a `/proc/cpuinfo` text, whitespace collapsed.
fn model_name(cpuinfo: &str) -> Option<String> {
    cpuinfo
        .lines()
        .find_map(|line| {
            let (key, value) = line.split_once(':')?;
            (key.trim() == "model name")
                .then(|| value.split_whitespace().collect::<Vec<_>>().join(" "))
        })
        .filter(|name| !name.is_empty())
}

fn caches() -> String {
    let base = std::path::Path::new("/sys/devices/system/cpu/cpu0/cache");
    let mut entries: Vec<(u32, String, String)> = Vec::new();
    for index in 0..8 {
        let dir = base.join(format!("index{index}"));
        let read = |name: &str| {
            std::fs::read_to_string(dir.join(name))
                .ok()
                .map(|s| s.trim().to_string())
        };
        let (Some(level), Some(kind), Some(size)) = (read("level"), read("type"), read("size"))
        else {
            continue;
        };
        let Ok(level) = level.parse::<u32>() else {
            continue;
        };
        if let Some(name) = cache_name(level, &kind) {
            entries.push((level, name, size));
        }
    }
    entries.sort();
    entries
        .into_iter()
        .map(|(_, name, size)| format!("{name} {size}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `L1d`, `L2`, …; instruction caches are left out (they do not shape gemm's blocking).
fn cache_name(level: u32, kind: &str) -> Option<String> {
    match kind {
        "Data" => Some(format!("L{level}d")),
        "Unified" => Some(format!("L{level}")),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_name_is_the_first_entry_with_whitespace_collapsed() {
        let text = "processor\t: 0\nvendor_id\t: X\nmodel name\t: Some   CPU  @ 2.0GHz\n\
                    processor\t: 1\nmodel name\t: Other\n";
        assert_eq!(model_name(text).as_deref(), Some("Some CPU @ 2.0GHz"));
        assert_eq!(model_name("processor : 0\n"), None);
        assert_eq!(model_name("model name :   \n"), None);
    }

    #[test]
    fn caches_are_named_by_level_and_kind() {
        assert_eq!(cache_name(1, "Data").as_deref(), Some("L1d"));
        assert_eq!(cache_name(1, "Instruction"), None);
        assert_eq!(cache_name(3, "Unified").as_deref(), Some("L3"));
    }

    #[test]
    fn this_machine_is_described_and_labelled() {
        let m = Machine::this();
        assert!(!m.cpu.is_empty());
        assert!(["x86-64-v4", "x86-64-v3", "baseline"].contains(&m.isa.as_str()));
        let label = m.label();
        assert!(label.starts_with(&m.cpu) && label.contains(&m.isa));
        let bare = Machine {
            caches: String::new(),
            ..m
        };
        assert_eq!(bare.label(), format!("{}, {}", bare.cpu, bare.isa));
    }

    #[test]
    fn old_summaries_without_a_machine_still_read() {
        let text = r#"{"solved":false,"solved_episode":null,"solved_steps":null,
            "final_avg100":1.0,"episodes":2,"total_steps":3,"updates":0,"wall_s":1.0,
            "steps_per_s":3.0,"best_avg100":1.0}"#;
        let s: crate::runlog::Summary = serde_json::from_str(text).unwrap();
        assert_eq!(s.machine, None);
        let with = crate::runlog::Summary {
            machine: Some(Machine::this()),
            ..s
        };
        let back: crate::runlog::Summary =
            serde_json::from_str(&serde_json::to_string(&with).unwrap()).unwrap();
        assert_eq!(back, with);
    }
}
