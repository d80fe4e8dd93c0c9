//! `perch tasks` lists every registered task, each with its sizes and its time limit as
//! the registry defines them, and the training defaults `perch train` resolves for it.

use std::process::Command;

#[test]
fn perch_tasks_lists_every_registered_task_with_its_sizes() {
    let out = Command::new(env!("CARGO_BIN_EXE_perch"))
        .arg("tasks")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split_whitespace().collect())
        .collect();
    assert_eq!(rows.len(), perch_tasks::Task::ALL.len(), "{text}");
    for (row, task) in rows.iter().zip(perch_tasks::Task::ALL) {
        let spec = task.spec();
        assert_eq!(row[0], spec.name);
        assert_eq!(row[1], spec.gymnasium_id);
        assert_eq!(row[2], spec.obs_dim.to_string());
        assert_eq!(row[3], spec.action_dim.to_string());
        assert_eq!(row[6], spec.time_limit.to_string());
        assert_eq!(row[8], spec.default_max_steps.to_string());
        assert_eq!(row[9], spec.default_beta_steps.to_string());
    }
    // The training defaults: the preset and the rates `perch train --task T` resolves to,
    // the double pendulum's actor at its own 1e-5.
    let rates: Vec<(&str, f64, f64)> = rows
        .iter()
        .map(|r| (r[10], r[11].parse().unwrap(), r[12].parse().unwrap()))
        .collect();
    assert_eq!(
        rates,
        [
            ("paper", 1e-3, 1e-4),
            ("lillicrap", 1e-5, 1e-3),
            ("lillicrap", 1e-4, 1e-3)
        ]
    );
}
