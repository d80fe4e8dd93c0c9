//! `perch rollout` end to end: runs the real binary and checks its output against the
//! library's environment (bit for bit, so the printed floats round-trip), and its error
//! paths (message on stderr, non-zero exit status, nothing on stdout).

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use perch_trainer::env::make_env;
use serde::Deserialize;

#[derive(Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct Line {
    t: usize,
    obs: Vec<f64>,
    reward: f64,
    terminated: bool,
    truncated: bool,
}

fn perch(args: &[&str], stdin: Option<&str>) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_perch"))
        .args(args)
        .stdin(if stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("perch runs");
    if let Some(text) = stdin {
        child
            .stdin
            .take()
            .unwrap()
            .write_all(text.as_bytes())
            .unwrap();
    }
    child.wait_with_output().unwrap()
}

fn lines(out: &Output) -> Vec<Line> {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    text.lines()
        .map(|l| serde_json::from_str(l).expect("a JSON step line"))
        .collect()
}

/// A file under the target directory, unique per test.
fn temp_file(name: &str, contents: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli_rollout");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

/// Asserts a failed run: the exit status, nothing on stdout, and `needle` on stderr.
fn assert_fails(out: &Output, code: i32, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "stderr: {stderr}");
    assert!(
        out.stdout.is_empty(),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(
        stderr.contains(needle),
        "`{needle}` not in stderr: {stderr}"
    );
}

#[test]
fn seeded_zero_action_rollout_matches_the_library_bit_for_bit() {
    let out = perch(
        &["rollout", "--task", "inverted-pendulum", "--seed", "3"],
        None,
    );
    let got = lines(&out);

    let mut env = make_env("inverted-pendulum", 3).unwrap();
    env.reset(Some(3));
    let mut expected = Vec::new();
    for t in 0.. {
        let step = env.step(&[0.0]).unwrap();
        let done = step.done();
        expected.push(Line {
            t,
            obs: step.obs,
            reward: step.reward,
            terminated: step.terminated,
            truncated: step.truncated,
        });
        if done {
            break;
        }
    }
    assert_eq!(got, expected);
    // Zero action lets the pole fall: the last line is the terminating one, paid 0.
    let last = got.last().unwrap();
    assert!(last.terminated && !last.truncated && last.reward == 0.0);
    assert!(
        got[..got.len() - 1]
            .iter()
            .all(|l| !l.terminated && l.reward == 1.0)
    );
    // The exact output format of a step line.
    let text = String::from_utf8(out.stdout).unwrap();
    let first = text.lines().next().unwrap();
    assert!(first.starts_with(r#"{"t":0,"obs":["#), "{first}");
    assert!(first.ends_with(r#"],"reward":1.0,"terminated":false,"truncated":false}"#));
}

#[test]
fn exact_start_and_actions_file_stop_when_actions_run_out() {
    // Bare numbers and arrays mixed, out-of-range actions included.
    let file = temp_file("four.txt", "0.5\n[-5]\n 3.0 \n1e-3\n");
    let path = file.to_str().unwrap();
    let args = [
        "rollout",
        "--task",
        "inverted-pendulum",
        "--qpos",
        "0.1,-0.05",
        "--qvel",
        "-0.2,0.3",
        "--actions",
        path,
    ];
    let got = lines(&perch(&args, None));
    assert_eq!(got.len(), 4);

    let mut env = make_env("inverted-pendulum", 0).unwrap();
    env.reset(Some(0));
    env.set_state(&[0.1, -0.05], &[-0.2, 0.3]).unwrap();
    for (line, action) in got.iter().zip([0.5, -5.0, 3.0, 1e-3]) {
        let step = env.step(&[action]).unwrap();
        assert_eq!(line.obs, step.obs, "t = {}", line.t);
        assert!(!line.terminated && !line.truncated);
    }
    assert_eq!(got.iter().map(|l| l.t).collect::<Vec<_>>(), [0, 1, 2, 3]);
}

#[test]
fn actions_from_stdin_stop_at_termination() {
    // Pushing hard one way tips the pole within a few steps; later actions are ignored.
    let actions = "3\n".repeat(50);
    let args = [
        "rollout",
        "--task",
        "inverted-pendulum",
        "--seed",
        "1",
        "--actions",
        "-",
    ];
    let got = lines(&perch(&args, Some(&actions)));
    assert!(got.len() < 50, "{} steps", got.len());
    assert!(got.last().unwrap().terminated);
}

#[test]
fn bad_stdin_is_reported_as_stdin() {
    let args = [
        "rollout",
        "--task",
        "inverted-pendulum",
        "--seed",
        "1",
        "--actions",
        "-",
    ];
    let out = perch(&args, Some("0.5\ninf\n"));
    assert_fails(
        &out,
        1,
        "in stdin: line 2: `inf`: action entry inf is not finite",
    );
}

#[test]
fn unknown_task_lists_the_known_ones() {
    let out = perch(&["rollout", "--task", "hopper", "--seed", "0"], None);
    assert_fails(
        &out,
        1,
        "unknown task `hopper`; known tasks: inverted-pendulum",
    );
}

#[test]
fn wrong_state_lengths_are_reported() {
    let base = ["rollout", "--task", "inverted-pendulum"];
    let out = perch(
        &[&base[..], &["--qpos", "0.1", "--qvel", "0,0"]].concat(),
        None,
    );
    assert_fails(&out, 1, "qpos must have 2 entries, got 1");
    let out = perch(
        &[&base[..], &["--qpos", "0,0", "--qvel", "0,0,0"]].concat(),
        None,
    );
    assert_fails(&out, 1, "qvel must have 2 entries, got 3");
    let out = perch(
        &[&base[..], &["--qpos", "NaN,0", "--qvel", "0,0"]].concat(),
        None,
    );
    assert_fails(&out, 1, "qpos[0] is NaN");
}

#[test]
fn bad_action_lines_are_reported_with_their_line_number() {
    for (name, contents, needle) in [
        (
            "nan.txt",
            "0\nNaN\n",
            "line 2: `NaN`: action entry NaN is not finite",
        ),
        ("word.txt", "0\n1\nleft\n", "line 3: `left` is not a number"),
        ("blank.txt", "0\n\n1\n", "line 2: blank line"),
        (
            "pair.txt",
            "[1, 2]\n",
            "line 1: `[1, 2]` has 2 entries; the task takes 1",
        ),
    ] {
        let path = temp_file(name, contents);
        let args = [
            "rollout",
            "--task",
            "inverted-pendulum",
            "--seed",
            "0",
            "--actions",
            path.to_str().unwrap(),
        ];
        assert_fails(&perch(&args, None), 1, needle);
    }
}

#[test]
fn unreadable_actions_file_is_reported() {
    let missing = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("no/such/actions.txt");
    let args = [
        "rollout",
        "--task",
        "inverted-pendulum",
        "--seed",
        "0",
        "--actions",
        missing.to_str().unwrap(),
    ];
    assert_fails(&perch(&args, None), 1, "cannot read actions file");
}

#[test]
fn usage_errors_exit_with_status_2() {
    // Neither a seed nor a state; both a seed and a state; a state without velocities.
    let out = perch(&["rollout", "--task", "inverted-pendulum"], None);
    assert_fails(&out, 2, "--seed");
    let out = perch(
        &[
            "rollout",
            "--task",
            "inverted-pendulum",
            "--seed",
            "1",
            "--qpos",
            "0,0",
            "--qvel",
            "0,0",
        ],
        None,
    );
    assert_fails(&out, 2, "cannot be used with");
    let out = perch(
        &["rollout", "--task", "inverted-pendulum", "--qpos", "0,0"],
        None,
    );
    assert_fails(&out, 2, "--qvel");
    let out = perch(
        &[
            "rollout",
            "--task",
            "inverted-pendulum",
            "--seed",
            "minus-one",
        ],
        None,
    );
    assert_fails(&out, 2, "invalid value");
}
