//! Output paths of the `perch` subcommands: a path that cannot be what the command writes
//! there (a file where a folder of runs goes) is refused in words, before anything is
//! written, and what is there is left alone.

use std::path::PathBuf;
use std::process::Command;

#[test]
fn experiment_out_at_an_existing_file_is_refused_in_words() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli_outputs");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("notes.txt");
    std::fs::write(&file, "the user's notes").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_perch"))
        .args([
            "experiment",
            "paper",
            "--quick",
            "--seeds",
            "1",
            "--sensitivity-seeds",
            "0",
            "--jobs",
            "1",
            "--out",
        ])
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--out") && err.contains("is a file, not a folder"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "the user's notes");
}
