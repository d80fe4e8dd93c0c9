//! `perch eval` end to end: runs the real binary on blobs written here with perch-core and
//! checks what it prints (the blob's task, shape and training steps; the spread labelled as
//! the standard deviation, the action noise when asked for), and its refusals (unbounded
//! input, a blob of another task, a truncated blob whose cause is printed once, bad noise
//! flags).

use std::io::Read;
use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use perch_core::blob::{Meta, encode_actor, max_encoded_len};
use perch_core::mlp::Actor;

type Small = Actor<4, 16, 16, 1>;

/// A valid 4-16-16-1 blob (zero weights: the action is always 0) naming `task`.
fn blob(task: &str, training_steps: u64) -> Vec<u8> {
    let mut actor = Small::zeroed();
    actor.action_scale = [3.0];
    let meta = Meta::new(task, 11, training_steps).unwrap();
    let mut buf = vec![0u8; max_encoded_len(Small::SHAPE)];
    let n = encode_actor(&actor, &meta, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

/// A file under the target directory, unique per test.
fn temp_file(name: &str, contents: &[u8]) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli_eval");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

/// Waits for `child` at most `limit`; kills it and fails the test if it runs longer.
fn wait_at_most(mut child: Child, limit: Duration) -> Output {
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_perch"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("perch runs")
}

fn perch(args: &[&str]) -> Output {
    wait_at_most(spawn(args), Duration::from_secs(60))
}

fn stdout_of(out: &Output) -> String {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// Asserts a failed run (status 1, nothing on stdout) and returns its stderr.
fn failure(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "stderr: {stderr}");
    assert!(
        out.stdout.is_empty(),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    stderr
}

#[test]
fn an_endless_blob_file_is_refused_at_the_largest_blobs_size() {
    let bound = perch_tasks::blob::max_blob_len();
    // The largest shipped shape of the largest task (11-400-300-3, the hopper) bounds
    // every blob, with room for its header.
    assert_eq!(
        bound,
        max_encoded_len(perch_core::mlp::Shape::new(11, 400, 300, 3)) as u64
    );
    let out = wait_at_most(spawn(&["eval", "/dev/zero"]), Duration::from_secs(10));
    let err = failure(&out);
    assert!(err.contains("/dev/zero"), "{err}");
    assert!(err.contains(&format!("{bound} bytes")), "{err}");
}

#[test]
fn a_blob_one_byte_over_the_bound_is_refused_and_one_at_it_is_read() {
    let bound = perch_tasks::blob::max_blob_len() as usize;
    let over = temp_file("over.perch", &vec![0u8; bound + 1]);
    let err = failure(&perch(&["eval", over.to_str().unwrap()]));
    assert!(err.contains(&format!("larger than {bound} bytes")), "{err}");
    // At the bound the file is read and decoded: the blob's own error, not the bound's.
    let at = temp_file("at.perch", &vec![0u8; bound]);
    let err = failure(&perch(&["eval", at.to_str().unwrap()]));
    assert!(err.contains("bad magic"), "{err}");
}

#[test]
fn a_folder_is_not_a_blob() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let err = failure(&perch(&["eval", dir.to_str().unwrap()]));
    assert!(err.contains("is a folder"), "{err}");
}

#[test]
fn the_task_comes_from_the_blob() {
    // A blob trained on another task is not evaluated on the pendulum.
    let other = temp_file("walker2d.perch", &blob("walker2d", 10));
    let err = failure(&perch(&[
        "eval",
        other.to_str().unwrap(),
        "--episodes",
        "1",
    ]));
    assert!(err.contains("walker2d"), "{err}");
    // Without --task, a pendulum blob is evaluated on the pendulum.
    let pendulum = temp_file("pendulum.perch", &blob("inverted-pendulum", 10));
    let text = stdout_of(&perch(&[
        "eval",
        pendulum.to_str().unwrap(),
        "--episodes",
        "1",
    ]));
    assert!(text.contains("inverted-pendulum"), "{text}");
}

#[test]
fn a_task_other_than_the_blobs_is_refused_naming_both() {
    let other = temp_file("walker2d2.perch", &blob("walker2d", 10));
    let out = perch(&[
        "eval",
        other.to_str().unwrap(),
        "--task",
        "inverted-pendulum",
        "--episodes",
        "1",
    ]);
    let err = failure(&out);
    assert!(
        err.contains("`walker2d`") && err.contains("`inverted-pendulum`"),
        "{err}"
    );
    // The same task given explicitly is fine.
    let pendulum = temp_file("pendulum2.perch", &blob("inverted-pendulum", 10));
    stdout_of(&perch(&[
        "eval",
        pendulum.to_str().unwrap(),
        "--task",
        "inverted-pendulum",
        "--episodes",
        "1",
    ]));
}

#[test]
fn a_truncated_blob_names_its_cause_once() {
    let full = blob("inverted-pendulum", 10);
    let cut = temp_file("cut.perch", &full[..7]);
    let err = failure(&perch(&["eval", cut.to_str().unwrap()]));
    assert_eq!(err.matches("truncated").count(), 1, "{err}");
    assert!(err.contains("cut.perch"), "{err}");
}

#[test]
fn text_and_json_show_the_blobs_task_shape_steps_and_the_std() {
    let path = temp_file("steps.perch", &blob("inverted-pendulum", 12_345));
    let path = path.to_str().unwrap();
    let text = stdout_of(&perch(&["eval", path, "--episodes", "3"]));
    for needle in [
        "inverted-pendulum",
        "4-16-16-1",
        "12345 training steps",
        "(std ",
        "min ",
    ] {
        assert!(text.contains(needle), "`{needle}` not in {text}");
    }
    assert!(!text.contains('±'), "{text}");

    let json = stdout_of(&perch(&["eval", path, "--episodes", "3", "--json"]));
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["task"], "inverted-pendulum");
    assert_eq!(v["shape"], "4-16-16-1");
    assert_eq!(v["training_steps"], 12_345);
    assert_eq!(v["episodes"], 3);
    // The zero action lets the pole fall within a few steps in every episode.
    let mean = v["mean_return"].as_f64().unwrap();
    assert!(mean > 0.0 && mean < 50.0, "{v}");
    assert!(v["std_return"].as_f64().unwrap() >= 0.0);
}

#[test]
fn a_huge_episode_count_does_not_crash() {
    let path = temp_file("huge.perch", &blob("inverted-pendulum", 1));
    let mut child = spawn(&[
        "eval",
        path.to_str().unwrap(),
        "--episodes",
        &u64::MAX.to_string(),
    ]);
    // It runs (a very long evaluation) instead of failing to allocate at the start.
    std::thread::sleep(Duration::from_secs(3));
    let status = child.try_wait().unwrap();
    let _ = child.kill();
    let _ = child.wait();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(status.is_none(), "exited with {status:?}: {err}");
}

/// `--ou-sigma` says the noise in the text and the JSON (null without it); its other
/// flags need it, and a bad value is refused naming its flag before the blob is read.
#[test]
fn noise_is_shown_when_asked_for_and_its_flags_are_checked() {
    let path = temp_file("noisy.perch", &blob("inverted-pendulum", 1));
    let path = path.to_str().unwrap();
    let text = stdout_of(&perch(&[
        "eval",
        path,
        "--episodes",
        "2",
        "--ou-sigma",
        "0.5",
    ]));
    assert!(
        text.contains("under OU noise σ 0.5 (θ 0.15, dt 1)"),
        "{text}"
    );
    let json = |extra: &[&str]| -> serde_json::Value {
        let args = [&["eval", path, "--episodes", "2", "--json"], extra].concat();
        serde_json::from_str(&stdout_of(&perch(&args))).unwrap()
    };
    assert_eq!(json(&[])["noise"], serde_json::Value::Null);
    let noisy = json(&["--ou-sigma", "0.5", "--ou-theta", "0.3"]);
    assert_eq!(noisy["noise"]["sigma"], 0.5);
    assert_eq!(noisy["noise"]["theta"], 0.3);
    // The same seed, the same noisy episodes.
    assert_eq!(noisy, json(&["--ou-sigma", "0.5", "--ou-theta", "0.3"]));

    let out = perch(&["eval", path, "--ou-theta", "0.3"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--ou-sigma"));
    let missing = "no-such-blob.perch";
    let err = failure(&perch(&["eval", missing, "--ou-sigma", "-1"]));
    assert!(err.contains("--ou-sigma: must be >= 0"), "{err}");
    let err = failure(&perch(&[
        "eval",
        path,
        "--ou-sigma",
        "0.2",
        "--ou-dt",
        "20",
    ]));
    assert!(err.contains("--ou-theta"), "{err}");
}
