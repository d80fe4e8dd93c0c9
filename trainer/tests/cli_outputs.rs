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

/// Standard output on a full disk (`/dev/full` answers every write with ENOSPC): the
/// command says so and exits with the machine's status, 75, instead of panicking (101),
/// so `perch experiment` can tell a full disk from a run's own failure.
#[test]
fn a_full_disk_under_standard_output_is_an_error_not_a_panic() {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    for args in [&["tasks"][..], &["experiment", "tasks", "--print-commands"]] {
        let out = Command::new(env!("CARGO_BIN_EXE_perch"))
            .args(args)
            .stdout(full.try_clone().unwrap())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(75), "perch {args:?}: {err}");
        assert!(err.contains("No space left on device"), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
