//! `perch rollout` end to end: runs the real binary and checks its output against the
//! library's environment (bit for bit, so the printed floats round-trip): the reset line
//! first, then one line per step; and its error paths (message on stderr, non-zero exit
//! status, nothing on stdout), bounded input and the note on clamped actions.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use perch_tasks::make_env;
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

/// The first line: the reset observation, `t` null, no reward or flags.
#[derive(Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct ResetLine {
    t: Option<usize>,
    obs: Vec<f64>,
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

/// The reset observation and the step lines of a successful run.
fn reset_and_lines(out: &Output) -> (Vec<f64>, Vec<Line>) {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    let mut it = text.lines();
    let first = it.next().expect("a reset line");
    let reset: ResetLine = serde_json::from_str(first).expect("a JSON reset line");
    assert_eq!(reset.t, None, "{first}");
    let steps = it
        .map(|l| serde_json::from_str(l).expect("a JSON step line"))
        .collect();
    (reset.obs, steps)
}

/// The step lines of a successful run (after its reset line).
fn lines(out: &Output) -> Vec<Line> {
    reset_and_lines(out).1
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
    let (reset, got) = reset_and_lines(&out);

    let mut env = make_env("inverted-pendulum", 3).unwrap();
    assert_eq!(reset, env.reset(Some(3)));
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
    // The exact output format of the reset line and of a step line.
    let text = String::from_utf8(out.stdout).unwrap();
    let mut text_lines = text.lines();
    let reset_line = text_lines.next().unwrap();
    assert!(
        reset_line.starts_with(r#"{"t":null,"obs":["#),
        "{reset_line}"
    );
    assert!(reset_line.ends_with("]}"), "{reset_line}");
    let first = text_lines.next().unwrap();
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
    let (reset, got) = reset_and_lines(&perch(&args, None));
    assert_eq!(got.len(), 4);
    // The reset line shows the exact start: the observation is qpos then qvel.
    assert_eq!(reset, [0.1, -0.05, -0.2, 0.3]);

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
    let out = perch(&["rollout", "--task", "walker2d", "--seed", "0"], None);
    assert_fails(
        &out,
        1,
        "unknown task `walker2d`; known tasks: inverted-pendulum",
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

/// An unstable step is named by its action's line, once: the simulator's error counts
/// the step itself.
#[test]
fn an_unstable_step_names_its_action_line_once() {
    let path = temp_file("one-action.txt", "0\n");
    let out = perch(
        &[
            "rollout",
            "--task",
            "inverted-pendulum",
            "--qpos",
            "0,0",
            "--qvel",
            "1e300,0",
            "--actions",
            path.to_str().unwrap(),
        ],
        None,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let want = format!(
        "action 1 of {}: the simulation became unstable at step 1",
        path.display()
    );
    assert!(stderr.contains(&want), "{stderr}");
    assert!(!stderr.contains("step 0"), "{stderr}");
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

/// Runs `perch` with stdin from `stdin`, killing it (and failing) after `limit`.
fn perch_within(args: &[&str], stdin: Stdio, limit: Duration) -> Output {
    let mut child: Child = Command::new(env!("CARGO_BIN_EXE_perch"))
        .args(args)
        .stdin(stdin)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("perch runs");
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
fn an_endless_actions_file_is_refused_at_its_bound() {
    let args = [
        "rollout",
        "--task",
        "inverted-pendulum",
        "--seed",
        "0",
        "--actions",
        "/dev/zero",
    ];
    let out = perch_within(&args, Stdio::null(), Duration::from_secs(20));
    assert_fails(&out, 1, "/dev/zero: larger than");
    assert_fails(&out, 1, " bytes");
}

#[test]
fn endless_stdin_is_refused_at_the_same_bound() {
    let args = [
        "rollout",
        "--task",
        "inverted-pendulum",
        "--seed",
        "0",
        "--actions",
        "-",
    ];
    let zero = std::fs::File::open("/dev/zero").unwrap();
    let out = perch_within(&args, Stdio::from(zero), Duration::from_secs(20));
    assert_fails(&out, 1, "stdin: larger than");
}

#[test]
fn an_empty_actions_file_is_an_error() {
    let path = temp_file("empty.txt", "");
    let args = [
        "rollout",
        "--task",
        "inverted-pendulum",
        "--seed",
        "0",
        "--actions",
        path.to_str().unwrap(),
    ];
    assert_fails(&perch(&args, None), 1, "no actions");
    let stdin_args = [
        "rollout",
        "--task",
        "inverted-pendulum",
        "--seed",
        "0",
        "--actions",
        "-",
    ];
    assert_fails(&perch(&stdin_args, Some("")), 1, "in stdin: no actions");
}

#[test]
fn clamped_actions_are_noted_once_on_stderr() {
    let note = "action entries outside [-3, 3] were clamped by the simulator";
    // The pendulum from rest, stepped with the actions of file `name` holding `text`.
    let from_rest = |name: &str, text: &str| {
        let path = temp_file(name, text);
        let path = path.to_str().unwrap();
        let args = [
            "rollout",
            "--task",
            "inverted-pendulum",
            "--qpos",
            "0,0",
            "--qvel",
            "0,0",
            "--actions",
            path,
        ];
        perch(&args, None)
    };
    // Two out-of-range actions (one each way): one note. The steps are still printed.
    let out = from_rest("clamped.txt", "0.5\n4\n-7\n0\n");
    assert_eq!(lines(&out).len(), 4);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.matches(note).count(), 1, "{stderr}");
    // In-range actions (the bounds included): no note.
    let out = from_rest("in_range.txt", "3\n-3\n0\n");
    assert_eq!(lines(&out).len(), 3);
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
