//! The *Machines* section: which machines made the finished runs (as each
//! `summary.json` records it), and the letters that mark runs by machine when there are
//! several. Runs whose summary predates the record count as one machine, "not recorded".

use super::groups::Group;
use crate::runlog::{Machine, Summary};
use std::fmt::Write as _;

/// The distinct machines of the finished runs, as their summaries record them: recorded
/// ones by label, then `None` (summaries written before perch recorded the machine) if
/// any run lacks a record.
pub(super) fn machines<'a>(groups: &[Group<'a>]) -> Vec<Option<&'a Machine>> {
    let mut seen: Vec<Option<&Machine>> = summaries(groups).map(|s| s.machine.as_ref()).collect();
    seen.sort_by_key(|m| (m.is_none(), *m));
    seen.dedup();
    seen
}

/// The summaries of the groups' runs (groups hold finished runs only).
fn summaries<'a>(groups: &[Group<'a>]) -> impl Iterator<Item = &'a Summary> {
    groups
        .iter()
        .flat_map(|g| g.runs.iter().copied())
        .filter_map(|r| r.summary.as_ref())
}

/// The letter (`A`, `B`, …, by position in `machines`) of a run's machine, when the runs
/// come from more than one.
pub(super) fn machine_letter(machines: &[Option<&Machine>], s: &Summary) -> Option<String> {
    if machines.len() < 2 {
        return None;
    }
    let i = machines.iter().position(|m| *m == s.machine.as_ref())?;
    Some(letter(i))
}

/// `A` … `Z`, then `M27`, `M28`, ….
pub(super) fn letter(i: usize) -> String {
    match u8::try_from(i) {
        Ok(n) if n < 26 => char::from(b'A' + n).to_string(),
        _ => format!("M{}", i + 1),
    }
}

/// Which machines made the finished runs, and how many runs each.
pub(super) fn write_machines(md: &mut String, groups: &[Group<'_>]) {
    let machines = machines(groups);
    let runs: Vec<&Summary> = summaries(groups).collect();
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
         perch's fixed-order kernels make the same run bit for bit on every x86-64 CPU with \
         FMA, whatever its instruction set, so for their runs the machine is a record, not a \
         difference; runs of earlier versions (gemm's kernels, chosen by CPU) differ between \
         CPUs that differ in instruction set, each still a fair sample of its configuration.\n",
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
