//! The training loop end to end on small networks: validation before any work,
//! determinism, resume from a checkpoint (after one kill, and after up to five at random
//! points), export parity with perch-core's actor, a non-finite update stopping the run.

use perch_trainer::config::TrainConfig;
use perch_trainer::nn::{ActorWorkspace, HiddenSizes};
use perch_trainer::{Error, train};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("perch-training-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn small(out: &Path, seed: u64) -> TrainConfig {
    TrainConfig {
        out: Some(out.to_path_buf()),
        seed,
        hidden: HiddenSizes { h1: 16, h2: 16 },
        max_steps: Some(1_500),
        learning_starts: 300,
        buffer_size: 1_000,
        checkpoint_every: 10,
        ..TrainConfig::default()
    }
}

/// `episodes.csv` without its wall-clock column.
fn deterministic_columns(dir: &Path) -> Vec<String> {
    let csv = std::fs::read_to_string(dir.join("episodes.csv")).unwrap();
    csv.lines()
        .map(|l| {
            let mut cols: Vec<&str> = l.split(',').collect();
            cols.remove(5); // wall_s
            cols.join(",")
        })
        .collect()
}

/// A flag and how to spoil it.
type Spoiler = (&'static str, Box<dyn Fn(&mut TrainConfig)>);

#[test]
fn invalid_settings_are_rejected_before_any_file_is_written() {
    let dir = scratch("invalid");
    let cases: Vec<Spoiler> = vec![
        ("--tau", Box::new(|c| c.tau = 0.0)),
        ("--tau", Box::new(|c| c.tau = 1.5)),
        ("--gamma", Box::new(|c| c.gamma = 1.0)),
        ("--actor-lr", Box::new(|c| c.actor_lr = Some(0.0))),
        ("--critic-lr", Box::new(|c| c.critic_lr = Some(-1e-3))),
        ("--alpha", Box::new(|c| c.alpha = -0.1)),
        ("--beta0", Box::new(|c| c.beta0 = 1.5)),
        ("--batch-size", Box::new(|c| c.batch_size = 2_000)),
        // More than the replay holds: learning would never start.
        ("--learning-starts", Box::new(|c| c.learning_starts = 1_001)),
        ("--max-steps", Box::new(|c| c.max_steps = Some(0))),
        ("--max-episodes", Box::new(|c| c.max_episodes = Some(0))),
        ("--buffer-size", Box::new(|c| c.buffer_size = 1 << 40)),
        ("--threads", Box::new(|c| c.threads = 0)),
        (
            "--threads",
            Box::new(|c| c.threads = perch_trainer::nn::pool::max_threads() + 1),
        ),
        (
            "--hidden",
            Box::new(|c| c.hidden = HiddenSizes { h1: 100, h2: 7 }),
        ),
    ];
    for (flag, set) in cases {
        let mut c = small(&dir, 0);
        set(&mut c);
        match train::train(c, None) {
            Err(Error::InvalidConfig { flag: f, .. }) => assert_eq!(f, flag),
            other => panic!("{flag}: expected InvalidConfig, got {other:?}"),
        }
    }
    let mut c = small(&dir, 0);
    c.task = "walker2d".into();
    assert!(matches!(
        train::train(c, None),
        Err(Error::Task(perch_tasks::Error::UnknownTask { .. }))
    ));
    assert!(
        !dir.exists(),
        "nothing may be written for an invalid configuration"
    );
}

#[test]
fn same_seed_gives_the_same_episodes_and_blob() {
    let a = scratch("det-a");
    let b = scratch("det-b");
    let (_, sa) = train::train(small(&a, 7), None).unwrap();
    let (_, sb) = train::train(small(&b, 7), None).unwrap();
    assert!(sa.updates > 0, "the run must reach the learning phase");
    assert_eq!(deterministic_columns(&a), deterministic_columns(&b));
    assert_eq!(
        std::fs::read(a.join("policy.perch")).unwrap(),
        std::fs::read(b.join("policy.perch")).unwrap()
    );
    assert_eq!(
        (sa.episodes, sa.total_steps, sa.updates),
        (sb.episodes, sb.total_steps, sb.updates)
    );

    // A different seed gives a different run.
    let c = scratch("det-c");
    train::train(small(&c, 8), None).unwrap();
    assert_ne!(deterministic_columns(&a), deterministic_columns(&c));

    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// Trains `small(dir, 4)` with a critic rate of 1e38, checkpointing every
/// `checkpoint_every` episodes, and asserts that it stops at update 1 as non-finite,
/// with (`checkpoint`) or without a checkpoint in the folder; returns the error.
fn first_update_non_finite(dir: &Path, checkpoint_every: u64, checkpoint: bool) -> Error {
    let config = TrainConfig {
        // Adam moves every weight by about the learning rate on its first step, so the
        // first update's weights reach 1e38 and the next product overflows.
        critic_lr: Some(1e38),
        checkpoint_every,
        ..small(dir, 4)
    };
    let err = train::train(config, None).unwrap_err();
    let want = matches!(err, Error::NonFinite { update: 1, checkpoint: c } if c == checkpoint);
    assert!(
        want,
        "expected update 1 non-finite (checkpoint {checkpoint}), got {err}"
    );
    err
}

/// A run that fails before its first checkpoint says so (it has nothing to resume from)
/// instead of claiming to keep a checkpoint.
#[test]
fn a_non_finite_update_before_the_first_checkpoint_says_there_is_none() {
    let dir = scratch("non-finite-early");
    let err = first_update_non_finite(&dir, 1_000, false);
    assert!(err.to_string().contains("no checkpoint"), "{err}");
    assert!(!dir.join(train::CHECKPOINT).exists());
}

/// An update that makes the networks non-finite stops the run with an error naming
/// it, and what is on disk is the last good state: a blob perch-core decodes, with
/// finite actions, and a checkpoint whose networks are finite.
#[test]
fn a_non_finite_update_stops_the_run_and_keeps_the_last_good_files() {
    use perch_core::shipped::decode_boxed;
    let dir = scratch("non-finite");
    first_update_non_finite(&dir, small(&dir, 4).checkpoint_every, true);
    let bytes = std::fs::read(dir.join("policy.perch")).unwrap();
    let actor = decode_boxed::<4, 1>(&bytes).unwrap();
    assert!(actor.forward(&[0.01, -0.02, 0.0, 0.03])[0].is_finite());
    let (nets, _) = train::load_networks(&dir).unwrap();
    assert!(nets.actor.is_finite() && nets.critic.is_finite());
    assert!(nets.actor_target.is_finite() && nets.critic_target.is_finite());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn exported_blob_matches_the_trainer_actor_through_perch_core() {
    use perch_core::shipped::decode_boxed;
    use rand::{Rng, SeedableRng};
    let dir = scratch("parity");
    let config = TrainConfig {
        obs_norm: true,
        ..small(&dir, 3)
    };
    train::train(config, None).unwrap();
    let bytes = std::fs::read(dir.join("policy.perch")).unwrap();
    let deployed = decode_boxed::<4, 1>(&bytes).unwrap();
    let (nets, norm) = train::load_networks(&dir).unwrap();
    let norm = norm.expect("the run normalised its observations");
    let mut ws = ActorWorkspace::new();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
    for _ in 0..500 {
        let obs: [f32; 4] = std::array::from_fn(|_| rng.random_range(-1.0f32..1.0));
        let x: Vec<f32> = obs
            .iter()
            .zip(&norm.mean)
            .zip(&norm.std)
            .map(|((x, m), s)| (x - m) / s)
            .collect();
        let host = nets.actor.forward(&x, &mut ws)[0];
        let core = deployed.forward(&obs)[0];
        let tol = 1e-5 * host.abs().max(1e-2);
        assert!(
            (host - core).abs() <= tol,
            "host {host} vs perch-core {core} for {obs:?}"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// The `perch train` flags of a small run that takes a few seconds.
fn small_flags(out: &Path) -> Vec<String> {
    [
        "train",
        "--seed",
        "5",
        "--hidden",
        "16,16",
        "--max-steps",
        "12000",
        "--learning-starts",
        "500",
        "--buffer-size",
        "5000",
        "--checkpoint-every",
        "5",
        "--log-every",
        "1000",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

/// `perch train` (or `perch train --resume`) with `args`, output discarded.
fn perch(args: &[String]) -> std::process::Child {
    std::process::Command::new(env!("CARGO_BIN_EXE_perch"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

/// The arguments of `perch train --resume dir`.
fn resume_flags(dir: &Path) -> Vec<String> {
    ["train", "--resume", &dir.display().to_string()]
        .map(String::from)
        .to_vec()
}

/// Waits (two minutes at most) until `path` exists; returns whether it does.
fn wait_for(path: &Path) -> bool {
    let deadline = Instant::now() + Duration::from_secs(120);
    while !path.exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    path.exists()
}

/// The folder of one uninterrupted run with [`small_flags`] and how long it took, made
/// once per test binary and shared by the tests that kill runs (left in the temporary
/// folder, as the tests run in parallel).
fn uninterrupted() -> &'static (PathBuf, Duration) {
    static RUN: OnceLock<(PathBuf, Duration)> = OnceLock::new();
    RUN.get_or_init(|| {
        let whole = scratch("whole");
        let started = Instant::now();
        assert!(perch(&small_flags(&whole)).wait().unwrap().success());
        (whole, started.elapsed())
    })
}

/// Asserts that `dir` ends exactly as the uninterrupted run: the same episodes (but for
/// their wall-clock times), the same blobs and sampling log, byte for byte.
fn assert_same_as_uninterrupted(dir: &Path) {
    let (whole, _) = uninterrupted();
    assert_eq!(deterministic_columns(whole), deterministic_columns(dir));
    for f in ["policy.perch", "best.perch", "sampling.csv"] {
        assert_eq!(
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(dir.join(f)).unwrap(),
            "{f}"
        );
    }
}

/// Starts `perch` with `args` writing to `dir` and kills it (SIGKILL) once it has
/// written a checkpoint, before it finishes.
fn kill_after_a_checkpoint(args: &[String], dir: &Path) {
    let mut child = perch(args);
    let ck = wait_for(&dir.join(train::CHECKPOINT));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(ck, "the run wrote no checkpoint");
    assert!(
        !dir.join("summary.json").exists(),
        "the run finished before it was killed"
    );
}

#[test]
fn a_run_killed_after_a_checkpoint_resumes_to_the_uninterrupted_result() {
    uninterrupted();
    let killed = scratch("killed");
    kill_after_a_checkpoint(&small_flags(&killed), &killed);
    assert!(perch(&resume_flags(&killed)).wait().unwrap().success());
    assert_same_as_uninterrupted(&killed);
    let _ = std::fs::remove_dir_all(killed);
}

#[test]
fn a_run_killed_up_to_five_times_at_random_points_resumes_to_the_uninterrupted_result() {
    use perch_core::shipped::decode_boxed;
    use rand::{Rng, SeedableRng};
    let (_, whole_took) = uninterrupted();
    let dir = scratch("killed-5");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(2);
    let mut child = perch(&small_flags(&dir));
    assert!(
        wait_for(&dir.join(train::CHECKPOINT)),
        "no first checkpoint"
    );
    let mut kills = 0;
    for kill in 1..=5 {
        // A seeded point within the next tenth of an uninterrupted run's time: while
        // it trains, checkpoints, writes a blob or log, or is still starting up. The
        // uninterrupted run's time is only an estimate (it shared the cores with other
        // tests), so a resumed run may finish first: then there is nothing left to kill.
        std::thread::sleep(whole_took.mul_f64(rng.random_range(0.0..0.1)));
        if child.try_wait().unwrap().is_some() {
            break;
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        kills += 1;
        // What a resume reads is whole: the checkpoint, and the last exported blob.
        train::load_networks(&dir).unwrap_or_else(|e| panic!("after kill {kill}: {e}"));
        let blob = std::fs::read(dir.join("policy.perch")).unwrap();
        decode_boxed::<4, 1>(&blob).unwrap_or_else(|e| panic!("after kill {kill}: {e}"));
        child = perch(&resume_flags(&dir));
    }
    assert!(kills >= 1, "the run ended before the first kill");
    assert!(child.wait().unwrap().success());
    assert_same_as_uninterrupted(&dir);
    let _ = std::fs::remove_dir_all(dir);
}

/// `perch train` with `args`, its stderr captured.
fn perch_capturing(args: &[String]) -> std::process::Child {
    std::process::Command::new(env!("CARGO_BIN_EXE_perch"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// SIGINT (Ctrl-C) stops `perch train` at an episode's end with exit status 130 and the
/// exact command that continues it; that command then ends as the uninterrupted run.
#[test]
fn ctrl_c_saves_the_run_and_names_the_resume_command() {
    uninterrupted();
    let dir = scratch("sigint");
    let child = perch_capturing(&small_flags(&dir));
    assert!(
        wait_for(&dir.join(train::CHECKPOINT)),
        "no first checkpoint"
    );
    let status = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        !dir.join("summary.json").exists(),
        "the run finished before the signal"
    );
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    let resume = format!("perch train --resume {}", dir.display());
    assert!(stderr.contains(&resume), "{stderr}");
    assert!(stdout.contains("stopped after episode"), "{stdout}");
    assert!(
        stdout.contains(&format!("training in {}", dir.display())),
        "{stdout}"
    );
    assert!(perch(&resume_flags(&dir)).wait().unwrap().success());
    assert_same_as_uninterrupted(&dir);
    let _ = std::fs::remove_dir_all(dir);
}

/// The command an interrupt prints repeats the flags that act beside the configuration,
/// which a resume would otherwise drop without a word (`--quantize int8` and its
/// calibration flags, `--threads`).
#[test]
fn the_resume_command_after_ctrl_c_repeats_quantize_and_threads() {
    let dir = scratch("sigint-quantize");
    let mut args = small_flags(&dir);
    args.extend(
        [
            "--threads",
            "1",
            "--quantize",
            "int8",
            "--calibration-episodes",
            "2",
        ]
        .map(String::from),
    );
    let child = perch_capturing(&args);
    assert!(
        wait_for(&dir.join(train::CHECKPOINT)),
        "no first checkpoint"
    );
    signal(&child, "-INT");
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    let resume = format!(
        "`perch train --resume {} --threads 1 --quantize int8 --calibration-episodes 2`",
        dir.display()
    );
    assert!(stderr.contains(&resume), "{stderr}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A second signal stops at once and says so. The first arrives during an evaluation
/// far longer than the test (a million episodes), which it waits for, so the second
/// surely finds the run still going.
#[test]
fn a_second_signal_stops_at_once_and_says_what_is_left() {
    let dir = scratch("sigint-twice");
    let mut args = small_flags(&dir);
    // An evaluation after every episode's step count (every step): the first episode
    // ends in one, whenever the first signal comes once the handler is set (before
    // config.json is written), so the second finds the run in it.
    args.extend(["--eval-every", "1", "--eval-episodes", "1000000"].map(String::from));
    let child = KillOnDrop(Some(perch_capturing(&args)));
    assert!(wait_for(&dir.join("config.json")), "the run did not start");
    std::thread::sleep(Duration::from_secs(1));
    signal(child.get(), "-INT");
    std::thread::sleep(Duration::from_millis(300));
    signal(child.get(), "-INT");
    let out = child.take().wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(
        stderr.contains("stopping at the end of this episode"),
        "{stderr}"
    );
    assert!(stderr.contains("stopped at once"), "{stderr}");
    assert!(!dir.join("summary.json").exists());
    let _ = std::fs::remove_dir_all(dir);
}

/// Settings that can never act within the run's limits are warned about before the run,
/// and a run folder that cannot be created is named as that.
#[test]
fn settings_beyond_the_limits_are_warned_about_and_an_uncreatable_folder_named() {
    let dir = scratch("unreachable");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_perch"))
        .args([
            "train",
            "--hidden",
            "16,16",
            "--max-steps",
            "300",
            "--eval-every",
            "5000",
        ])
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains(
            "warning: --eval-every 5000 is beyond --max-steps 300: no evaluation will run"
        ),
        "{stderr}"
    );
    assert!(
        stderr.contains("warning: --learning-starts 1000 and --batch-size 32 need 1000"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_perch"))
        .args([
            "train",
            "--max-steps",
            "10",
            "--out",
            "/proc/perch-no-such/run",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("/proc/perch-no-such/run: cannot create the run folder"),
        "{stderr}"
    );
}

/// A child that is killed if the test fails before waiting for it.
struct KillOnDrop(Option<std::process::Child>);

impl KillOnDrop {
    fn get(&self) -> &std::process::Child {
        self.0.as_ref().unwrap()
    }

    fn take(mut self) -> std::process::Child {
        self.0.take().unwrap()
    }
}

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Some(child) = self.0.as_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Sends `kill SIG` to `child`.
fn signal(child: &std::process::Child, sig: &str) {
    let status = std::process::Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

/// Flags given with `--resume` and keys of an edited `config.json` are named as
/// ignored; the checkpoint's configuration is what the run continues with, and what its
/// `config.json` says again afterwards (edited or deleted).
#[test]
fn a_resume_warns_about_every_setting_it_ignores() {
    let (whole, _) = uninterrupted();
    let dir = scratch("resume-warn");
    std::fs::create_dir_all(&dir).unwrap();
    for f in std::fs::read_dir(whole).unwrap() {
        let f = f.unwrap();
        std::fs::copy(f.path(), dir.join(f.file_name())).unwrap();
    }
    let config = dir.join("config.json");
    let text = std::fs::read_to_string(&config).unwrap();
    std::fs::write(&config, text.replace("\"tau\": 0.01", "\"tau\": 0.5")).unwrap();
    let mut args = resume_flags(&dir);
    args.extend(["--gamma", "0.5", "--seed", "3"].map(String::from));
    let out = perch_capturing(&args).wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("warning: --gamma ignored"), "{stderr}");
    assert!(stderr.contains("warning: --seed ignored"), "{stderr}");
    assert!(
        stderr.contains("sets `tau` to 0.5, the checkpoint 0.01"),
        "{stderr}"
    );
    assert!(!stderr.contains("`gamma`"), "{stderr}");
    assert_same_as_uninterrupted(&dir);
    let original = std::fs::read(whole.join("config.json")).unwrap();
    assert_eq!(
        std::fs::read(&config).unwrap(),
        original,
        "config.json restored"
    );
    std::fs::remove_file(&config).unwrap();
    let out = perch_capturing(&resume_flags(&dir))
        .wait_with_output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("cannot be read"), "{stderr}");
    assert_eq!(
        std::fs::read(&config).unwrap(),
        original,
        "config.json made again"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn prioritized_replay_flags_with_uniform_replay_are_refused_before_any_file_is_written() {
    let dir = scratch("uniform-alpha");
    for (flag, value) in [
        ("--alpha", "0.5"),
        ("--beta0", "0.4"),
        ("--beta-steps", "1000"),
        ("--is-weights", "false"),
        ("--is-norm", "buffer"),
        ("--priority-eps", "0.01"),
        ("--rebalance-every", "100"),
    ] {
        let mut args = small_flags(&dir);
        args.extend(["--replay", "uniform", flag, value].map(String::from));
        let out = perch_capturing(&args).wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{flag}: {stderr}");
        assert!(
            stderr.contains(flag) && stderr.contains("--replay uniform"),
            "{flag}: {stderr}"
        );
        assert!(!dir.exists(), "{flag} wrote {}", dir.display());
        // The same flag with prioritized replay is taken: a short run finishes.
        let short = [
            "train",
            "--hidden",
            "16,16",
            "--max-steps",
            "400",
            "--learning-starts",
            "300",
            "--buffer-size",
            "1000",
            "--replay",
            "rank",
            flag,
            value,
            "--out",
        ];
        let mut args: Vec<String> = short.map(String::from).to_vec();
        args.push(dir.display().to_string());
        let out = perch_capturing(&args).wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{flag} with rank: {stderr}");
        assert!(dir.join("summary.json").is_file(), "{flag}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn returns_rise_well_above_a_random_policy_on_small_networks() {
    let dir = scratch("learn");
    let config = TrainConfig {
        out: Some(dir.clone()),
        seed: 0,
        hidden: HiddenSizes { h1: 64, h2: 64 },
        preset: Some(perch_trainer::config::Preset::Lillicrap),
        max_steps: Some(9_000),
        // β over the run's own steps, as when the thresholds here were measured.
        beta_steps: Some(9_000),
        learning_starts: 2_000,
        checkpoint_every: 0,
        ..TrainConfig::default()
    };
    train::train(config, None).unwrap();
    let csv = std::fs::read_to_string(dir.join("episodes.csv")).unwrap();
    let returns: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    // The first episodes act uniformly at random (--random-start) before learning starts.
    let first: f64 = returns[..20].iter().sum::<f64>() / 20.0;
    let last: f64 = returns[returns.len() - 20..].iter().sum::<f64>() / 20.0;
    assert!(
        first < 15.0,
        "random actions keep the pole up only a few steps, got {first}"
    );
    assert!(
        last > 60.0 && last > 5.0 * first,
        "last-20 average {last} vs random {first}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// The mean returns of zero actions and of actions uniform on the action bounds over five
/// episodes of `task`: what a policy that learned nothing earns.
fn zero_and_random_returns(task: perch_tasks::Task) -> (f64, f64) {
    use rand::{Rng, SeedableRng};
    let mut env = task.make(0).unwrap();
    let bounds = env.action_bounds();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
    let mut means = [0.0; 2];
    for (mean, random) in means.iter_mut().zip([false, true]) {
        let mut total = 0.0;
        for e in 0..5 {
            env.reset(Some(e));
            loop {
                let a: Vec<f64> = bounds
                    .low
                    .iter()
                    .zip(&bounds.high)
                    .map(|(lo, hi)| {
                        if random {
                            rng.random_range(*lo..*hi)
                        } else {
                            0.0
                        }
                    })
                    .collect();
                let step = env.step(&a).unwrap();
                total += step.reward;
                if step.done() {
                    break;
                }
            }
        }
        *mean = total / 5.0;
    }
    (means[0], means[1])
}

/// Trains `task` for 20,000 steps on 64-64 networks with the Lillicrap preset (actor 1e-4,
/// critic 1e-3 with L2), evaluating every 5,000, once per seed of `seeds`, and asserts
/// that the median of the final noise-free evaluations returns more than `factor` times
/// what random actions earn, and more than zero actions earn.
fn learns_well_above_random(task_name: &str, seeds: &[u64], factor: f64) {
    let task = perch_tasks::Task::from_name(task_name).unwrap();
    let (zero, random) = zero_and_random_returns(task);
    assert!(random > 0.0, "{task_name}: random actions return {random}");
    let mut finals: Vec<f64> = seeds
        .iter()
        .map(|&seed| {
            let dir = scratch(&format!("learn-{task_name}-{seed}"));
            let config = TrainConfig {
                out: Some(dir.clone()),
                task: task.name().into(),
                seed,
                hidden: HiddenSizes { h1: 64, h2: 64 },
                preset: Some(perch_trainer::config::Preset::Lillicrap),
                max_steps: Some(20_000),
                // β over the run's own steps, as when the figures here were measured.
                beta_steps: Some(20_000),
                eval_every: 5_000,
                eval_episodes: 5,
                checkpoint_every: 0,
                ..TrainConfig::default()
            };
            let (_, summary) = train::train(config, None).unwrap();
            let _ = std::fs::remove_dir_all(dir);
            summary.final_eval.unwrap()
        })
        .collect();
    finals.sort_by(f64::total_cmp);
    let median = finals[finals.len() / 2];
    eprintln!("{task_name}: evaluations {finals:?}; random actions {random}, zero actions {zero}");
    assert!(
        median > factor * random && median > zero,
        "{task_name}: median evaluation {median} of {finals:?} after 20,000 steps vs {random} \
         for random actions, {zero} for zero actions"
    );
}

/// The double pendulum learns on small networks: random actions earn about 56 and zero
/// actions about 89 (both let the poles fall within a few steps); 20,000 steps of seed 0
/// evaluate near 900.
#[test]
fn the_double_pendulum_learns_well_above_random_actions() {
    learns_well_above_random("inverted-double-pendulum", &[0], 3.0);
}

/// The hopper learns on small networks: random actions topple it within about 30 steps
/// (a return near 15); zero actions let it stand for about 140 (near 125). After 20,000
/// steps seeds 1 and 2 evaluate near 190, more than either, though far from hopping;
/// seed 0 falls at once (37), so the test takes the median of three seeds.
#[test]
fn the_hopper_learns_well_above_random_actions() {
    learns_well_above_random("hopper", &[0, 1, 2], 5.0);
}

#[test]
fn proportional_replay_trains_deterministically_and_differs_from_the_others() {
    use perch_core::replay::ReplayKind;
    let run = |name: &str, replay: ReplayKind| {
        let dir = scratch(name);
        let config = TrainConfig {
            replay,
            max_steps: Some(3_000),
            ..small(&dir, 5)
        };
        let (_, summary) = train::train(config, None).unwrap();
        assert!(
            summary.updates > 2_000,
            "{name}: {} updates",
            summary.updates
        );
        let columns = deterministic_columns(&dir);
        let _ = std::fs::remove_dir_all(&dir);
        columns
    };
    let a = run("prop-a", ReplayKind::Proportional);
    let b = run("prop-b", ReplayKind::Proportional);
    assert!(a.len() > 2, "episodes were recorded");
    assert_eq!(a, b, "same seed, same proportional run");
    // The sum tree, not the heap's ranks or a uniform draw, chose the minibatches.
    assert_ne!(a, run("prop-rank", ReplayKind::Rank));
    assert_ne!(a, run("prop-uniform", ReplayKind::Uniform));
}

#[test]
fn a_killed_proportional_run_resumes_to_the_uninterrupted_result() {
    // The checkpoint keeps the heap's priorities; the resume rebuilds the sum tree from
    // them, and the rest of the run samples exactly as without the kill.
    let whole = killed_run_resumes_exactly("prop", &["--replay", "proportional"]);
    let _ = std::fs::remove_dir_all(whole);
}

#[test]
fn a_killed_batch_norm_run_resumes_to_the_uninterrupted_result() {
    // The checkpoint keeps every normalisation's running statistics (online and target).
    let whole = killed_run_resumes_exactly("bn", &["--batch-norm"]);
    // Normalisation changed the run: its policy is not the plain one's.
    assert_ne!(
        std::fs::read(whole.join("policy.perch")).unwrap(),
        std::fs::read(uninterrupted().0.join("policy.perch")).unwrap()
    );
    let _ = std::fs::remove_dir_all(whole);
}

/// A run with [`small_flags`] and `extra`, killed after a checkpoint and resumed, ends
/// as the same run uninterrupted: episodes, policy and sampling log. Returns the
/// uninterrupted run's folder.
fn killed_run_resumes_exactly(tag: &str, extra: &[&str]) -> PathBuf {
    let flags = |dir: &Path| {
        let mut f = small_flags(dir);
        f.extend(extra.iter().map(|s| s.to_string()));
        f
    };
    let whole = scratch(&format!("{tag}-whole"));
    assert!(perch(&flags(&whole)).wait().unwrap().success());
    let killed = scratch(&format!("{tag}-killed"));
    kill_after_a_checkpoint(&flags(&killed), &killed);
    assert!(perch(&resume_flags(&killed)).wait().unwrap().success());
    assert_eq!(
        deterministic_columns(&whole),
        deterministic_columns(&killed)
    );
    for f in ["policy.perch", "sampling.csv"] {
        assert_eq!(
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(killed.join(f)).unwrap(),
            "{f}"
        );
    }
    let _ = std::fs::remove_dir_all(killed);
    whole
}
