//! `perch export --quantize int8` end to end: runs the real binary on float blobs written
//! here with perch-core and checks the int8 blob it writes (its data type, that `perch
//! eval` runs it through the int8 actor with the float policy's return) and its refusals
//! (an int8 input, a calibration whose ranges are all zero, an existing `--out`), each
//! leaving no file behind; and `perch train --quantize int8`, whose int8 blobs are the
//! exports of its float ones.

use std::path::PathBuf;
use std::process::{Command, Output};

use perch_core::blob::{self, DataType, Meta, encode_actor, max_encoded_len};
use perch_core::mlp::Actor;

type Small = Actor<4, 16, 16, 1>;

/// A 4-16-16-1 pendulum controller `a = 3 · tanh(K · obs)` through two ReLU units per
/// layer (`K` as perch-deploy's demo gains); with `zero` every weight is zero instead.
fn blob(zero: bool) -> Vec<u8> {
    let mut a = Small::zeroed();
    a.action_scale = [3.0];
    if !zero {
        let k = [1.0, 12.0, 1.0, 1.0];
        a.layer1.weights[0] = k;
        a.layer1.weights[1] = k.map(|v: f32| -v);
        a.layer2.weights[0][0] = 1.0;
        a.layer2.weights[1][1] = 1.0;
        a.layer3.weights[0][0] = 1.0;
        a.layer3.weights[0][1] = -1.0;
    }
    let meta = Meta::new("inverted-pendulum", 3, 777).unwrap();
    let mut buf = vec![0u8; max_encoded_len(Small::SHAPE)];
    let n = encode_actor(&a, &meta, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

fn dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli_export");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn perch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_perch"))
        .args(args)
        .output()
        .expect("perch runs")
}

fn stderr_of_failure(out: &Output) -> String {
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn eval_json(path: &str) -> serde_json::Value {
    let out = perch(&["eval", path, "--episodes", "20", "--json"]);
    assert!(out.status.success(), "{out:?}");
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn an_int8_export_evaluates_through_the_int8_actor_like_the_float_one() {
    let d = dir();
    let float = d.join("float.perch");
    std::fs::write(&float, blob(false)).unwrap();
    let q = d.join("q.perch");
    let _ = std::fs::remove_file(&q);
    let (f, qs) = (float.to_str().unwrap(), q.to_str().unwrap());
    let out = perch(&["export", f, "--quantize", "int8", "--out", qs]);
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("calibrated on") && text.contains("from seed 1000"),
        "{text}"
    );

    let bytes = std::fs::read(&q).unwrap();
    let h = blob::decode_any_header(&bytes).unwrap();
    assert_eq!(
        (h.data_type, h.version),
        (DataType::Int8, blob::VERSION_TYPED)
    );
    assert_eq!((h.meta.seed, h.meta.training_steps), (3, 777));
    // 16-16 is dominated by the 4-byte per-row values; the weights shrink fourfold.
    assert!(10 * bytes.len() < 6 * blob(false).len(), "{}", bytes.len());

    let (fv, qv) = (eval_json(f), eval_json(qs));
    assert_eq!(
        (fv["data_type"].as_str(), qv["data_type"].as_str()),
        (Some("f32"), Some("int8"))
    );
    let (fr, qr) = (
        fv["mean_return"].as_f64().unwrap(),
        qv["mean_return"].as_f64().unwrap(),
    );
    assert!(fr > 900.0, "the float controller balances: {fv}");
    assert!((qr - fr).abs() <= 0.01 * fr, "int8 {qr} vs f32 {fr}");

    // The same inputs give the same bytes.
    let again = d.join("q2.perch");
    let _ = std::fs::remove_file(&again);
    let out = perch(&[
        "export",
        f,
        "--quantize",
        "int8",
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{out:?}");
    assert_eq!(std::fs::read(&again).unwrap(), bytes);

    // An existing --out is refused without --force; an int8 input is refused.
    let err = stderr_of_failure(&perch(&["export", f, "--quantize", "int8", "--out", qs]));
    assert!(err.contains("exists"), "{err}");
    let q3 = d.join("q3.perch");
    let err = stderr_of_failure(&perch(&[
        "export",
        qs,
        "--quantize",
        "int8",
        "--out",
        q3.to_str().unwrap(),
    ]));
    assert!(
        err.contains(&format!(
            "{qs} is already an int8 blob; export converts float blobs"
        )),
        "{err}"
    );
    assert!(!q3.exists());
}

#[test]
fn a_calibration_with_all_zero_ranges_is_refused_and_writes_nothing() {
    let d = dir();
    let float = d.join("zero.perch");
    std::fs::write(&float, blob(true)).unwrap();
    let q = d.join("zero-q.perch");
    let _ = std::fs::remove_file(&q);
    let err = stderr_of_failure(&perch(&[
        "export",
        float.to_str().unwrap(),
        "--quantize",
        "int8",
        "--out",
        q.to_str().unwrap(),
    ]));
    assert!(
        err.contains("layer 1 output range[0] is a zero-width range"),
        "{err}"
    );
    assert!(!q.exists());
    let err = stderr_of_failure(&perch(&[
        "export",
        float.to_str().unwrap(),
        "--quantize",
        "int8",
        "--out",
        q.to_str().unwrap(),
        "--calibration-episodes",
        "0",
    ]));
    assert!(err.contains("--calibration-episodes"), "{err}");
}

/// `perch train --quantize int8` with a calibration it cannot use fails before training:
/// no run folder is made (the check used to come after the whole run).
#[test]
fn train_with_quantize_checks_the_calibration_before_training() {
    let run = dir().join("train-quantize-bad-calibration");
    let _ = std::fs::remove_dir_all(&run);
    let err = stderr_of_failure(&perch(&[
        "train",
        "--hidden",
        "16,16",
        "--max-steps",
        "300",
        "--quantize",
        "int8",
        "--calibration-episodes",
        "0",
        "--out",
        run.to_str().unwrap(),
    ]));
    assert!(err.contains("--calibration-episodes"), "{err}");
    assert!(!run.exists(), "nothing written");
}

/// `perch train --quantize int8` writes `policy-int8.perch` (and, with evaluations,
/// `best-int8.perch`) beside the float blobs: byte for byte what `perch export
/// --quantize int8` makes of each with the same calibration flags.
#[test]
fn train_with_quantize_writes_the_exports_of_its_blobs() {
    let base = dir();
    for eval in [true, false] {
        let run = base.join(format!("train-quantize-{eval}"));
        let _ = std::fs::remove_dir_all(&run);
        let mut args = vec![
            "train",
            "--seed",
            "3",
            "--hidden",
            "16,16",
            "--max-steps",
            "1500",
            "--learning-starts",
            "300",
            "--buffer-size",
            "1000",
            "--log-every",
            "100000",
            "--quantize",
            "int8",
            "--calibration-episodes",
            "2",
            "--calibration-seed",
            "9",
        ];
        if eval {
            args.extend(["--eval-every", "500", "--eval-episodes", "2"]);
        }
        let run_s = run.to_str().unwrap();
        args.extend(["--out", run_s]);
        let out = perch(&args);
        assert!(out.status.success(), "{out:?}");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let pairs = [
            ("policy.perch", "policy-int8.perch"),
            ("best.perch", "best-int8.perch"),
        ];
        for (float, int8) in pairs {
            let q = run.join(int8);
            if int8 == "best-int8.perch" && !eval {
                assert!(!q.exists(), "no evaluations: no best-int8.perch");
                continue;
            }
            assert!(stdout.contains(q.to_str().unwrap()), "{stdout}");
            let got = std::fs::read(&q).unwrap();
            assert_eq!(
                blob::decode_any_header(&got).unwrap().data_type,
                DataType::Int8
            );
            let again = run.join(format!("again-{int8}"));
            let f = run.join(float);
            let exported = perch(&[
                "export",
                f.to_str().unwrap(),
                "--quantize",
                "int8",
                "--calibration-episodes",
                "2",
                "--calibration-seed",
                "9",
                "--out",
                again.to_str().unwrap(),
            ]);
            assert!(exported.status.success(), "{exported:?}");
            assert_eq!(std::fs::read(&again).unwrap(), got, "{int8}");
        }
        // A new run refuses a folder holding only the int8 blob: a record of a run too.
        for entry in std::fs::read_dir(&run).unwrap() {
            let path = entry.unwrap().path();
            if !path.ends_with("policy-int8.perch") {
                std::fs::remove_file(path).unwrap();
            }
        }
        let again = perch(&["train", "--max-steps", "10", "--out", run_s]);
        assert!(
            stderr_of_failure(&again).contains("policy-int8.perch"),
            "{again:?}"
        );
        let _ = std::fs::remove_dir_all(&run);
    }
    // --calibration-episodes without --quantize is a usage error.
    let out = perch(&[
        "train",
        "--calibration-episodes",
        "3",
        "--out",
        base.join("x").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
}

/// `--out` at the blob being converted is refused even with `--force` (it would replace
/// the float weights), and a folder as `--out` is refused in words, without the advice
/// to force what cannot work; the input is left as it was.
#[test]
fn export_onto_its_own_input_or_a_folder_is_refused() {
    let d = dir().join("own-input");
    std::fs::create_dir_all(&d).unwrap();
    let input = d.join("policy.perch");
    std::fs::write(&input, blob(false)).unwrap();
    let path = input.to_str().unwrap();
    for args in [
        vec![
            "export",
            path,
            "--quantize",
            "int8",
            "--out",
            path,
            "--force",
        ],
        vec!["export", path, "--quantize", "int8", "--out", path],
    ] {
        let err = stderr_of_failure(&perch(&args));
        assert!(err.contains("is the blob being converted"), "{err}");
    }
    let folder = d.to_str().unwrap();
    for force in [false, true] {
        let mut args = vec!["export", path, "--quantize", "int8", "--out", folder];
        if force {
            args.push("--force");
        }
        let err = stderr_of_failure(&perch(&args));
        assert!(err.contains("is a folder"), "{err}");
        assert!(!err.contains("--force"), "{err}");
    }
    assert_eq!(std::fs::read(&input).unwrap(), blob(false));
}
