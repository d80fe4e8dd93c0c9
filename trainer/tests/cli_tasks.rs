//! `perch tasks` lists every registered task, each with its sizes and its time limit as
//! the registry defines them.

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
    }
}
