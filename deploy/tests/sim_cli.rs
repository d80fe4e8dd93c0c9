//! The `perch-deploy` binary end to end: `demo-blob` writes a blob, `sim` runs it and
//! reports, two runs log the same rows, and bad blobs fail with a clear message.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_perch-deploy"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("sim_cli");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn ok(out: Output) -> String {
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// The log without its last column (`overrun`: a wall-clock stall over 40 ms may set it).
fn rows_without_overrun(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

#[test]
fn demo_blob_then_sim_twice_gives_the_same_log() {
    let blob = scratch("demo32.blob");
    ok(bin()
        .args(["demo-blob", "--hidden", "32,32"])
        .arg(&blob)
        .output()
        .unwrap());
    let mut logs = Vec::new();
    for run in 0..2 {
        let log = scratch(&format!("run{run}.csv"));
        let text = ok(bin()
            .arg("sim")
            .arg(&blob)
            .args([
                "--task",
                "inverted-pendulum",
                "--seconds",
                "4",
                "--seed",
                "5",
                "--log",
            ])
            .arg(&log)
            .output()
            .unwrap());
        for needle in [
            "balanced 4.00 s",
            "0 falls",
            "faults 0",
            "overruns",
            "p50",
            "p99",
            "max",
        ] {
            assert!(text.contains(needle), "missing {needle:?} in:\n{text}");
        }
        logs.push(rows_without_overrun(&log));
    }
    assert_eq!(logs[0].len(), 101, "header + 100 ticks");
    assert_eq!(logs[0], logs[1]);
}

#[test]
fn unshipped_and_corrupt_blobs_fail_with_a_message() {
    // A valid blob of an unshipped size: the message lists the shipped ones.
    let mut a = Box::new(perch_core::mlp::Actor::<4, 8, 8, 1>::zeroed());
    a.action_scale = [3.0];
    let bytes = perch_deploy::demo::encode(&*a, 0).unwrap();
    let odd = scratch("odd.blob");
    std::fs::write(&odd, &bytes).unwrap();
    let out = bin().arg("sim").arg(&odd).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("4-8-8-1") && err.contains("4-400-300-1") && err.contains("4-16-16-1"),
        "{err}"
    );
    let mut broken = bytes.clone();
    broken[12] ^= 1;
    let bad = scratch("bad.blob");
    std::fs::write(&bad, &broken).unwrap();
    let out = bin().arg("sim").arg(&bad).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("CRC"));
}
