//! The same run, bit for bit, on every kernel path this machine has (`PERCH_ISA`:
//! `portable` always, `x86-64-v3` / `x86-64-v4` where the CPU has them) and every
//! `--threads` tried, including a run resumed on another path and thread count; and the
//! bad values refused before any work.
//!
//! "The same run": `episodes.csv` without its wall-clock column, `sampling.csv`,
//! `policy.perch` and `best.perch`, byte for byte.

use perch_trainer::nn::isa::Isa;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("perch-same-bits-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// `perch train` with `flags` (and `--out dir`) on the path `isa` with `threads`.
fn train(isa: Isa, threads: usize, flags: &[&str], dir: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_perch"));
    cmd.env("PERCH_ISA", isa.name())
        .arg("train")
        .args(flags)
        .args(["--threads", &threads.to_string(), "--log-every", "100000"])
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::null());
    cmd
}

fn run(isa: Isa, threads: usize, flags: &[&str], dir: &Path) {
    let status = train(isa, threads, flags, dir).status().unwrap();
    assert!(status.success(), "{isa}, {threads} threads: {status}");
}

/// What must be the same, file by file.
fn outcome(dir: &Path) -> Vec<(&'static str, Vec<u8>)> {
    let episodes: String = std::fs::read_to_string(dir.join("episodes.csv"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut cols: Vec<&str> = l.split(',').collect();
            cols.remove(5); // wall_s
            cols.join(",") + "\n"
        })
        .collect();
    let mut out = vec![("episodes.csv", episodes.into_bytes())];
    for f in ["sampling.csv", "policy.perch", "best.perch"] {
        out.push((f, std::fs::read(dir.join(f)).unwrap()));
    }
    out
}

fn assert_same(want: &[(&str, Vec<u8>)], dir: &Path, what: &str) {
    for ((name, w), (_, g)) in want.iter().zip(outcome(dir)) {
        assert!(*w == g, "{what}: {name} differs");
    }
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Every path and 1 or 2 threads: a few thousand steps of the 64-64 networks (2,000
/// updates, the small-matrix shapes) give the same files; summary.json names the path
/// and the thread count each run used.
#[test]
fn every_kernel_path_and_thread_count_trains_the_same_bits() {
    let flags = [
        "--seed",
        "4",
        "--hidden",
        "64,64",
        "--max-steps",
        "3000",
        "--learning-starts",
        "1000",
        "--actor-delay",
        "300",
    ];
    let mut want = None;
    for isa in Isa::available() {
        for threads in [1, 2] {
            let dir = scratch(&format!("small-{isa}-{threads}"));
            run(isa, threads, &flags, &dir);
            let s = summary(&dir);
            assert_eq!(s["isa"], isa.name());
            assert_eq!(s["threads"], threads);
            assert_eq!(s["updates"], 2001);
            match &want {
                None => want = Some(outcome(&dir)),
                Some(w) => assert_same(w, &dir, &format!("{isa}, {threads} threads")),
            }
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// The paper's 400-300 networks (4→400, 400→300, 401→300, 300→1 at minibatch 32) for
/// 50 updates: the same files on every path and thread count.
#[test]
fn the_paper_networks_train_the_same_bits_on_every_path() {
    let flags = [
        "--seed",
        "1",
        "--max-steps",
        "1050",
        "--learning-starts",
        "1000",
        "--actor-delay",
        "20",
    ];
    let mut want = None;
    for isa in Isa::available() {
        for threads in [1, 2] {
            let dir = scratch(&format!("paper-{isa}-{threads}"));
            run(isa, threads, &flags, &dir);
            match &want {
                None => want = Some(outcome(&dir)),
                Some(w) => assert_same(w, &dir, &format!("{isa}, {threads} threads")),
            }
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// Started on the portable path with two threads, killed after a checkpoint, resumed on
/// the widest path with one: the run ends as the uninterrupted one does.
#[test]
fn a_run_resumed_on_another_path_and_thread_count_continues_bit_identically() {
    let flags = [
        "--seed",
        "6",
        "--hidden",
        "16,16",
        "--max-steps",
        "8000",
        "--learning-starts",
        "500",
        "--buffer-size",
        "5000",
        "--checkpoint-every",
        "5",
    ];
    let whole = scratch("whole");
    run(Isa::widest(), 1, &flags, &whole);
    let killed = scratch("killed");
    let mut child = train(Isa::Portable, 2, &flags, &killed).spawn().unwrap();
    let checkpoint = killed.join("checkpoint.bin");
    let deadline = Instant::now() + Duration::from_secs(120);
    while !checkpoint.exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(checkpoint.exists(), "the run wrote no checkpoint");
    assert!(
        !killed.join("summary.json").exists(),
        "the run finished before it was killed"
    );
    let status = Command::new(env!("CARGO_BIN_EXE_perch"))
        .env("PERCH_ISA", Isa::widest().name())
        .args(["train", "--threads", "1", "--resume"])
        .arg(&killed)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    assert_same(&outcome(&whole), &killed, "resumed");
    assert_eq!(summary(&killed)["threads"], 1);
    let _ = std::fs::remove_dir_all(whole);
    let _ = std::fs::remove_dir_all(killed);
}

/// An unknown `PERCH_ISA`, one the CPU lacks, `--threads 0` and more threads than four
/// per core stop `perch train` with a message naming the problem, before it writes
/// anything.
#[test]
fn bad_kernel_paths_and_thread_counts_are_refused_before_any_work() {
    let dir = scratch("refused");
    let too_many = (perch_trainer::nn::pool::max_threads() + 1).to_string();
    let mut cases: Vec<(String, String, &str)> = vec![
        (
            "avx9".into(),
            "1".into(),
            "PERCH_ISA=avx9: unknown instruction set",
        ),
        ("portable".into(), "0".into(), "--threads: must be 1 to"),
        ("portable".into(), too_many, "--threads: must be 1 to"),
    ];
    if let Some(missing) = Isa::ALL.into_iter().find(|i| !i.is_available()) {
        cases.push((missing.name().into(), "1".into(), "this CPU lacks it"));
    }
    for (isa, threads, message) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_perch"))
            .env("PERCH_ISA", &isa)
            .args(["train", "--threads", &threads, "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{isa} {threads}");
        assert!(stderr.contains(message), "{isa} {threads}: {stderr}");
        assert!(!dir.exists(), "{isa} {threads}: the run folder was made");
    }
}
