//! The `perch-deploy` binary end to end: `demo-blob` writes a blob, `sim` runs it and
//! reports, two runs log the same rows, and bad blobs fail with a clear message; input is
//! read up to a bound, the task comes from the blob, and output paths that would lose
//! something (a folder, an existing blob) are refused in words.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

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
        .args(["demo-blob", "--force", "--hidden", "32,32"])
        .arg(&blob)
        .output()
        .unwrap());
    let mut logs = Vec::new();
    for run in 0..2 {
        let log = scratch(&format!("run{run}.csv"));
        // An existing log is replaced with --force: a leftover of an earlier run.
        std::fs::write(&log, "stale").unwrap();
        let text = ok(bin()
            .arg("sim")
            .arg(&blob)
            .args([
                "--force",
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
            "upright 4.00 s",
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

/// A valid 4-16-16-1 blob naming `task`.
fn blob_of_task(task: &str) -> Vec<u8> {
    use perch_core::blob::{Meta, encode_actor, max_encoded_len};
    type Small = perch_core::mlp::Actor<4, 16, 16, 1>;
    let mut a = Small::zeroed();
    a.action_scale = [3.0];
    let meta = Meta::new(task, 0, 7).unwrap();
    let mut buf = vec![0u8; max_encoded_len(Small::SHAPE)];
    let n = encode_actor(&a, &meta, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

/// Fails with status 1 and returns stderr.
fn failure(out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{err}");
    err
}

fn wait_at_most(mut child: Child, limit: Duration) -> Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn an_endless_blob_file_is_refused_at_the_bound() {
    let child = bin()
        .args(["sim", "/dev/zero", "--seconds", "1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = failure(&wait_at_most(child, Duration::from_secs(10)));
    let bound = perch_tasks::blob::max_blob_len();
    assert!(
        err.contains("/dev/zero") && err.contains(&format!("larger than {bound} bytes")),
        "{err}"
    );
}

#[test]
fn the_task_comes_from_the_blob_and_another_is_refused() {
    let hopper = scratch("walker2d.blob");
    std::fs::write(&hopper, blob_of_task("walker2d")).unwrap();
    let out = bin()
        .arg("sim")
        .arg(&hopper)
        .args(["--seconds", "1"])
        .output()
        .unwrap();
    assert!(failure(&out).contains("walker2d"));
    let out = bin()
        .arg("sim")
        .arg(&hopper)
        .args(["--seconds", "1", "--task", "inverted-pendulum"])
        .output()
        .unwrap();
    let err = failure(&out);
    assert!(
        err.contains("`walker2d`") && err.contains("`inverted-pendulum`"),
        "{err}"
    );
    // A pendulum blob runs without --task, and its task is reported.
    let pendulum = scratch("pendulum16.blob");
    std::fs::write(&pendulum, blob_of_task("inverted-pendulum")).unwrap();
    let text = ok(bin()
        .arg("sim")
        .arg(&pendulum)
        .args(["--seconds", "1"])
        .output()
        .unwrap());
    assert!(text.contains("inverted-pendulum"), "{text}");
}

#[test]
fn output_paths_that_would_lose_something_are_refused_in_words() {
    let pendulum = scratch("pendulum16b.blob");
    std::fs::write(&pendulum, blob_of_task("inverted-pendulum")).unwrap();
    let folder = scratch("a-folder");
    std::fs::create_dir_all(&folder).unwrap();
    for flag in ["--log", "--obs-out"] {
        let out = bin()
            .arg("sim")
            .arg(&pendulum)
            .args(["--seconds", "1", flag])
            .arg(&folder)
            .output()
            .unwrap();
        let err = failure(&out);
        assert!(err.contains(flag) && err.contains("is a folder"), "{err}");
    }
    // Neither sim's outputs nor demo-blob overwrite an existing file without --force (it
    // may be a trained policy).
    let policy = scratch("policy.perch");
    std::fs::write(&policy, b"a trained policy").unwrap();
    for flag in ["--log", "--obs-out"] {
        let out = bin()
            .arg("sim")
            .arg(&pendulum)
            .args(["--seconds", "1", flag])
            .arg(&policy)
            .output()
            .unwrap();
        let err = failure(&out);
        assert!(
            err.contains(flag) && err.contains("already exists") && err.contains("--force"),
            "{err}"
        );
        assert_eq!(std::fs::read(&policy).unwrap(), b"a trained policy");
    }
    let out = bin().arg("demo-blob").arg(&policy).output().unwrap();
    let err = failure(&out);
    assert!(
        err.contains("already exists") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read(&policy).unwrap(), b"a trained policy");
    let out = bin().arg("demo-blob").arg(&folder).output().unwrap();
    assert!(failure(&out).contains("is a folder"));
    // A bad --noise is blamed on --noise, a bad size on --hidden; no file either way.
    let fresh = scratch("never-written.perch");
    let _ = std::fs::remove_file(&fresh);
    for (args, flag, not) in [
        (["--noise", "nan"], "--noise", "--hidden"),
        (["--hidden", "48,48"], "--hidden", "--noise"),
    ] {
        let out = bin()
            .arg("demo-blob")
            .arg(&fresh)
            .args(args)
            .output()
            .unwrap();
        let err = failure(&out);
        assert!(err.contains(flag) && !err.contains(not), "{err}");
        assert!(!fresh.exists());
    }
    ok(bin()
        .args(["demo-blob", "--force"])
        .arg(&policy)
        .output()
        .unwrap());
    assert_ne!(std::fs::read(&policy).unwrap(), b"a trained policy");
}

#[test]
fn a_huge_duration_runs_instead_of_crashing() {
    let pendulum = scratch("pendulum16c.blob");
    std::fs::write(&pendulum, blob_of_task("inverted-pendulum")).unwrap();
    let mut child = bin()
        .arg("sim")
        .arg(&pendulum)
        .args(["--seconds", "1e12"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // It runs (a very long simulation) instead of failing to allocate at the start.
    std::thread::sleep(Duration::from_secs(2));
    let status = child.try_wait().unwrap();
    let _ = child.kill();
    let out = child.wait_with_output().unwrap();
    assert!(
        status.is_none(),
        "exited with {status:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn an_output_path_naming_the_blob_or_the_other_output_is_refused() {
    let pendulum = scratch("pendulum16d.blob");
    let bytes = blob_of_task("inverted-pendulum");
    std::fs::write(&pendulum, &bytes).unwrap();
    for flag in ["--log", "--obs-out"] {
        let out = bin()
            .arg("sim")
            .arg(&pendulum)
            .args(["--seconds", "1", flag])
            .arg(&pendulum)
            .output()
            .unwrap();
        let err = failure(&out);
        assert!(err.contains(flag) && err.contains("is the blob"), "{err}");
        assert_eq!(
            std::fs::read(&pendulum).unwrap(),
            bytes,
            "the blob is intact"
        );
    }
    let same = scratch("both.out");
    let out = bin()
        .arg("sim")
        .arg(&pendulum)
        .args(["--seconds", "1", "--log"])
        .arg(&same)
        .arg("--obs-out")
        .arg(&same)
        .output()
        .unwrap();
    assert!(failure(&out).contains("the same file"));
}

/// The double pendulum runs with its own period (50 ms) and guards; a zero actor lets
/// it fall, which the report counts. A blob of the pendulum's shape that names the double
/// pendulum is refused for its shape.
#[test]
fn the_double_pendulum_runs_with_its_own_period_and_a_wrong_shape_is_refused() {
    use perch_core::blob::{Meta, encode_actor, max_encoded_len};
    type Small = perch_core::mlp::Actor<9, 16, 16, 1>;
    let mut a = Small::zeroed();
    a.action_scale = [1.0];
    let meta = Meta::new("inverted-double-pendulum", 0, 7).unwrap();
    let mut buf = vec![0u8; max_encoded_len(Small::SHAPE)];
    let n = encode_actor(&a, &meta, &mut buf).unwrap();
    let blob = scratch("double16.blob");
    std::fs::write(&blob, &buf[..n]).unwrap();
    let text = ok(bin()
        .arg("sim")
        .arg(&blob)
        .args(["--seconds", "5"])
        .output()
        .unwrap());
    assert!(text.contains("task inverted-double-pendulum"), "{text}");
    assert!(text.contains("ticks of 50 ms"), "{text}");
    assert!(
        !text.contains(" 0 falls"),
        "a zero action lets the poles fall: {text}"
    );

    let wrong = scratch("double-as-pendulum.blob");
    std::fs::write(&wrong, blob_of_task("inverted-double-pendulum")).unwrap();
    let out = bin()
        .arg("sim")
        .arg(&wrong)
        .args(["--seconds", "1"])
        .output()
        .unwrap();
    let err = failure(&out);
    assert!(
        err.contains("4-16-16-1") && err.contains("9 observations"),
        "{err}"
    );
}

/// CRC-32 (ISO-HDLC, the blob's checksum), bit by bit.
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for b in bytes {
        crc ^= u32::from(*b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// An int8 blob runs through the int8 actor (the output says so) and balances as its
/// float source does; a blob whose data-type byte this build does not know is refused
/// with perch-core's typed error, naming the byte.
#[test]
fn an_int8_blob_runs_through_the_int8_actor_and_an_unknown_data_type_is_refused() {
    let float = perch_deploy::demo::pendulum_blob(32, 32, 1e-3, 1).unwrap();
    // Calibration: a spread of upright-ish pendulum states.
    let obs: Vec<[f32; 4]> = (0..200)
        .map(|k| {
            let t = k as f32 / 200.0 - 0.5;
            [0.4 * t, 0.2 * t, -t, 0.5 * t]
        })
        .collect();
    let int8 = perch_core::shipped::quantize_blob::<4, 1>(&float, &obs).unwrap();
    assert_eq!(
        perch_core::blob::decode_any_header(&int8)
            .unwrap()
            .data_type,
        perch_core::blob::DataType::Int8
    );
    let path = scratch("demo32-int8.blob");
    std::fs::write(&path, &int8).unwrap();
    let log = scratch("int8.csv");
    // Left by an earlier run of this test; sim does not replace a file without --force.
    let _ = std::fs::remove_file(&log);
    let text = ok(bin()
        .arg("sim")
        .arg(&path)
        .args(["--seconds", "4", "--seed", "5", "--log"])
        .arg(&log)
        .output()
        .unwrap());
    assert!(
        text.contains("actor 4-32-32-1 int8 (task inverted-pendulum"),
        "{text}"
    );
    for needle in ["upright 4.00 s", "0 falls", "faults 0"] {
        assert!(text.contains(needle), "missing {needle:?} in:\n{text}");
    }
    assert_eq!(rows_without_overrun(&log).len(), 101, "header + 100 ticks");
    let fpath = scratch("demo32-f32.blob");
    std::fs::write(&fpath, &float).unwrap();
    let text = ok(bin()
        .arg("sim")
        .arg(&fpath)
        .args(["--seconds", "1"])
        .output()
        .unwrap());
    assert!(text.contains("actor 4-32-32-1 f32 (task"), "{text}");

    // Data type byte 7 (after the magic and the version), CRC made valid again.
    let mut odd = int8.clone();
    assert_eq!(odd[6], 1, "the int8 data-type byte");
    odd[6] = 7;
    let n = odd.len() - 4;
    let crc = crc32(&odd[..n]).to_le_bytes();
    odd[n..].copy_from_slice(&crc);
    let bad = scratch("type7.blob");
    std::fs::write(&bad, &odd).unwrap();
    let out = bin().arg("sim").arg(&bad).output().unwrap();
    let err = failure(&out);
    assert!(err.contains("data type 7 unsupported"), "{err}");
}

/// A user's mistake is one line on stderr, also with RUST_BACKTRACE set (anyhow's debug
/// form, what a `main` returning the error printed, adds a stack backtrace then).
#[test]
fn an_error_is_one_line_without_a_backtrace() {
    let empty = scratch("empty.blob");
    std::fs::write(&empty, b"").unwrap();
    let out = bin()
        .arg("sim")
        .arg(&empty)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    let err = failure(&out);
    assert!(err.starts_with("perch-deploy: error: "), "{err}");
    assert!(err.contains("truncated"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}
