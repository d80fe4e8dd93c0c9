//! The *main configuration* section: every setting of the main configuration as
//! `config.json` records it, and the settings that follow the swept ones.

use super::groups::{Group, at_computed_default, derived_keys};
use serde_json::Value;
use std::fmt::Write as _;

/// The section, when the runs have a main configuration (a group without differences).
pub(super) fn write_configurations(md: &mut String, groups: &[Group<'_>]) {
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
        let at_default = |g: &&Group<'_>| at_computed_default(&key, &g.config) != Some(false);
        for g in groups
            .iter()
            .filter(|g| g.replay == main.replay)
            .filter(at_default)
        {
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
