//! `perch report` and `perch plot` on awkward folders, through the binary: outputs that
//! would land inside a run folder, symbolic links (loops, a second path to a run), two
//! folders of one configuration and seed, short runs (`best_avg100: null`) and broken or
//! incomplete runs. The runs are copies of kept records from `docs/runs/paper`, so no
//! training is needed.
//!
//! Contract checked: nothing a user has is replaced, every run counts once, and a run
//! that cannot be read is skipped with a warning naming it and counted as skipped, never
//! silently dropped or allowed to block the others.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const EXE: &str = env!("CARGO_BIN_EXE_perch");
const PAPER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/runs/paper");
const PER_MAIN: &str = "inverted-pendulum__rank__main__49b0ad5a__0";
const UNIFORM_MAIN: &str = "inverted-pendulum__uniform__main__a8285264__0";

/// Runs `perch args`, killing it (and failing) if it takes longer than a minute.
fn perch(args: &[&Path]) -> Output {
    let mut child = Command::new(EXE)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("perch {args:?} hung");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn ok(args: &[&Path]) -> (String, String) {
    let out = perch(args);
    let (so, se) = (text(&out.stdout), text(&out.stderr));
    assert!(out.status.success(), "perch {args:?} failed: {se}");
    (so, se)
}

fn fails(args: &[&Path]) -> String {
    let out = perch(args);
    assert!(!out.status.success(), "perch {args:?} succeeded");
    text(&out.stderr)
}

/// A fresh folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("perch-report-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Copies the kept run `name` of the paper grid to `to`.
fn copy_run(name: &str, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for f in [
        "config.json",
        "episodes.csv",
        "sampling.csv",
        "summary.json",
    ] {
        std::fs::copy(Path::new(PAPER).join(name).join(f), to.join(f)).unwrap();
    }
    // Runs evaluated as they trained have their evaluations too (summary.json names the
    // last one).
    let evals = Path::new(PAPER).join(name).join("evals.csv");
    if evals.is_file() {
        std::fs::copy(evals, to.join("evals.csv")).unwrap();
    }
}

/// Every file under `dir` with its bytes, sorted.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn a_line<'a>(md: &'a str, prefix: &str) -> &'a str {
    md.lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("no line {prefix}… in\n{md}"))
}

#[test]
fn report_refuses_an_out_inside_a_run_folder() {
    let root = scratch("out-inside");
    let (a, b) = (root.join("a"), root.join("b"));
    copy_run(PER_MAIN, &a);
    copy_run(UNIFORM_MAIN, &b);
    let before = snapshot(&root);
    // The page on a run's file, in a run folder, deeper in one, the folder itself, and a
    // page whose figures/ folder would be a run folder (here one named `figures`).
    let figures_run = root.join("figures");
    let cases: Vec<(PathBuf, &Path)> = vec![
        (a.join("episodes.csv"), &a),
        (a.join("results.md"), &a),
        (b.join("sub/deeper/results.md"), &b),
        (a.clone(), &a),
        (a.join("../a/summary.json"), &a),
    ];
    for (out, run) in &cases {
        let err = fails(&[Path::new("report"), &root, Path::new("--out"), out]);
        let name = run.file_name().unwrap().to_str().unwrap();
        assert!(
            err.contains(&run.display().to_string()) || err.contains(name),
            "{out:?}: {err}"
        );
        assert_eq!(snapshot(&root), before, "{out:?} wrote something");
    }
    // DIR itself a run, the page given inside it (its default is elsewhere:
    // `a_report_of_one_run_folder_defaults_to_the_current_folder`).
    let err = fails(&[
        Path::new("report"),
        &a,
        Path::new("--out"),
        &a.join("results.md"),
    ]);
    assert!(err.contains("--out"), "{err}");
    assert_eq!(snapshot(&root), before);
    // A run folder where the figures would go.
    copy_run(PER_MAIN, &figures_run);
    let before = snapshot(&root);
    let err = fails(&[
        Path::new("report"),
        &root,
        Path::new("--out"),
        &root.join("results.md"),
    ]);
    assert!(err.contains("figures"), "{err}");
    assert_eq!(snapshot(&root), before);
    std::fs::remove_dir_all(&figures_run).unwrap();
    // Outside every run folder: written.
    let page = root.join("results.md");
    ok(&[Path::new("report"), &root, Path::new("--out"), &page]);
    assert!(page.is_file() && root.join("figures/fig2-main.svg").is_file());
    let _ = std::fs::remove_dir_all(root);
}

#[cfg(unix)]
#[test]
fn links_never_loop_and_a_linked_run_counts_once() {
    use std::os::unix::fs::symlink;
    let root = scratch("links");
    let runs = root.join("runs");
    copy_run(PER_MAIN, &runs.join("per"));
    copy_run(UNIFORM_MAIN, &runs.join("uniform"));
    // A link back to the folder itself, two links forming a loop, and a second path to
    // a run.
    symlink(&runs, runs.join("self")).unwrap();
    std::fs::create_dir_all(runs.join("x")).unwrap();
    std::fs::create_dir_all(runs.join("y")).unwrap();
    symlink(runs.join("y"), runs.join("x/to-y")).unwrap();
    symlink(runs.join("x"), runs.join("y/to-x")).unwrap();
    symlink(runs.join("per"), runs.join("per-again")).unwrap();
    // A link that sorts before the folder it points to: the folder's own name is kept.
    symlink(runs.join("per"), runs.join("0-per")).unwrap();
    let page = root.join("results.md");
    let (said, _) = ok(&[Path::new("report"), &runs, Path::new("--out"), &page]);
    assert!(said.contains("from 2 finished runs"), "{said}");
    let md = std::fs::read_to_string(&page).unwrap();
    assert!(md.contains("from 2 run folders"), "{md}");
    let per = a_line(&md, "| PER, main |");
    assert!(per.contains("| 1 / 1 |"), "{per}");
    let plot = root.join("all.svg");
    let (said, _) = ok(&[Path::new("plot"), &runs, Path::new("--out"), &plot]);
    assert!(said.contains(": 2 runs"), "{said}");
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(
        !svg.contains("0-per") && !svg.contains("per-again"),
        "{svg}"
    );
    // The same run named twice on the command line is drawn once.
    let (said, _) = ok(&[
        Path::new("plot"),
        &runs.join("per"),
        &runs.join("per-again"),
        Path::new("--out"),
        &plot,
    ]);
    assert!(said.contains(": 1 run,"), "{said}");
    let _ = std::fs::remove_dir_all(root);
}

/// `perch report RUN_DIR` without `--out` writes `./results.md`: its other default,
/// inside the run folder, is refused.
#[test]
fn a_report_of_one_run_folder_defaults_to_the_current_folder() {
    let root = scratch("one");
    copy_run(PER_MAIN, &root.join("run"));
    let out = Command::new(EXE)
        .args(["report", "run"])
        .current_dir(&root)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let md = std::fs::read_to_string(root.join("results.md")).unwrap();
    assert!(md.contains("from 1 run folder under"), "{md}");
    assert!(!root.join("run/results.md").exists());
    // A page already there (another report's, say) is not replaced by the default.
    let before = snapshot(&root);
    let out = Command::new(EXE)
        .args(["report", "run"])
        .current_dir(&root)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("give --out"),
        "{}",
        text(&out.stderr)
    );
    assert_eq!(snapshot(&root), before);
    let _ = std::fs::remove_dir_all(root);
}

/// `perch plot --out` takes the extension in either case and makes a missing folder, as
/// `perch report --out` does.
#[test]
fn a_plot_goes_into_a_new_folder_and_takes_an_upper_case_extension() {
    let root = scratch("plot-out");
    copy_run(PER_MAIN, &root.join("run"));
    let figure = root.join("new/deeper/CURVES.SVG");
    ok(&[
        Path::new("plot"),
        &root.join("run"),
        Path::new("--out"),
        &figure,
    ]);
    let svg = std::fs::read_to_string(&figure).unwrap();
    assert!(svg.starts_with("<svg"), "{svg}");
    let _ = std::fs::remove_dir_all(root);
}

/// Runs of tasks with different solve thresholds get no solve line (one task's line over
/// another's curves would mislead) and a warning naming the tasks; runs of one task get
/// their threshold's line.
#[test]
fn a_plot_of_several_tasks_draws_no_single_solve_line() {
    let root = scratch("tasks");
    copy_run(PER_MAIN, &root.join("pendulum"));
    let hopper = root.join("hopper");
    std::fs::create_dir_all(&hopper).unwrap();
    let kept = Path::new(PAPER).join("../tasks/hopper__rank__main__ee3abc6f__0");
    for f in ["config.json", "episodes.csv", "evals.csv", "summary.json"] {
        std::fs::copy(kept.join(f), hopper.join(f)).unwrap();
    }
    let plot = root.join("mixed.svg");
    let (_, warned) = ok(&[Path::new("plot"), &root, Path::new("--out"), &plot]);
    assert!(
        warned.contains("different solve thresholds (3,800 for hopper, 950 for inverted-pendulum)"),
        "{warned}"
    );
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(!svg.contains("solved:"), "a solve line was drawn");
    let (_, warned) = ok(&[
        Path::new("plot"),
        &root.join("pendulum"),
        Path::new("--out"),
        &plot,
    ]);
    assert!(!warned.contains("solve thresholds"), "{warned}");
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains("solved: 950"), "no solve line");
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn two_folders_of_one_configuration_and_seed_are_warned_about() {
    let root = scratch("twice");
    let (first, second) = (root.join("first"), root.join("second"));
    copy_run(PER_MAIN, &first);
    copy_run(PER_MAIN, &second);
    copy_run(UNIFORM_MAIN, &root.join("uniform"));
    // As `perch train` would write it: `out` names the folder.
    let config = second.join("config.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&config).unwrap()).unwrap();
    v["out"] = serde_json::json!(second.display().to_string());
    std::fs::write(&config, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let page = root.join("page/results.md");
    let (_, warned) = ok(&[Path::new("report"), &root, Path::new("--out"), &page]);
    let line = warned
        .lines()
        .find(|l| l.contains("same configuration and seed"))
        .unwrap_or_else(|| panic!("no warning in {warned}"));
    assert!(
        line.contains("first") && line.contains("second"),
        "{warned}"
    );
    // The uniform run has no twin.
    assert!(!line.contains("uniform"), "{line}");
    // A third copy: still one warning, naming all three.
    copy_run(PER_MAIN, &root.join("third"));
    let (_, warned) = ok(&[Path::new("report"), &root, Path::new("--out"), &page]);
    let lines: Vec<&str> = warned
        .lines()
        .filter(|l| l.contains("same configuration and seed"))
        .collect();
    assert_eq!(lines.len(), 1, "{warned}");
    for name in ["first", "second", "third"] {
        assert!(lines[0].contains(name), "{name}: {warned}");
    }
    std::fs::remove_dir_all(root.join("third")).unwrap();
    let (_, warned) = ok(&[
        Path::new("plot"),
        &root,
        Path::new("--out"),
        &root.join("p.svg"),
    ]);
    assert!(warned.contains("same configuration and seed"), "{warned}");
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn a_short_run_whose_summary_has_null_averages_is_reported() {
    let root = scratch("short");
    let short = root.join("short");
    copy_run(UNIFORM_MAIN, &short);
    copy_run(PER_MAIN, &root.join("per"));
    // What `perch train` writes for a run of fewer episodes than the solve window.
    let csv = std::fs::read_to_string(short.join("episodes.csv")).unwrap();
    let head: Vec<&str> = csv.lines().take(51).collect();
    std::fs::write(short.join("episodes.csv"), head.join("\n") + "\n").unwrap();
    // Learning had not started: no sampling window.
    let sampling = std::fs::read_to_string(short.join("sampling.csv")).unwrap();
    let header = sampling.lines().next().unwrap().to_string();
    std::fs::write(short.join("sampling.csv"), header + "\n").unwrap();
    std::fs::write(
        short.join("summary.json"),
        r#"{
  "solved": false,
  "solved_episode": null,
  "solved_steps": null,
  "final_avg100": 11.5,
  "episodes": 50,
  "total_steps": 575,
  "updates": 0,
  "wall_s": 0.2,
  "steps_per_s": 2875.0,
  "best_avg100": null
}
"#,
    )
    .unwrap();
    let page = root.join("out/results.md");
    let (said, warned) = ok(&[Path::new("report"), &root, Path::new("--out"), &page]);
    assert!(said.contains("from 2 finished runs"), "{said} {warned}");
    let md = std::fs::read_to_string(&page).unwrap();
    assert!(md.contains("> 50 (> 575)"), "{md}");
    let (said, _) = ok(&[
        Path::new("plot"),
        &short,
        Path::new("--out"),
        &root.join("short.svg"),
    ]);
    assert!(said.contains(": 1 run,"), "{said}");
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn broken_runs_are_skipped_with_a_warning_and_counted() {
    let root = scratch("broken");
    copy_run(PER_MAIN, &root.join("good-per"));
    copy_run(UNIFORM_MAIN, &root.join("good-uniform"));
    let broken = |name: &str| {
        let dir = root.join(name);
        copy_run(PER_MAIN, &dir);
        dir
    };
    std::fs::write(
        broken("bad-summary").join("summary.json"),
        "{\"solved\": tr",
    )
    .unwrap();
    std::fs::remove_file(broken("no-episodes").join("episodes.csv")).unwrap();
    std::fs::write(
        broken("header-only").join("episodes.csv"),
        "episode,steps,return,avg100,total_steps,wall_s,critic_loss,actor_loss,mean_abs_td\n",
    )
    .unwrap();
    std::fs::remove_file(broken("no-config").join("config.json")).unwrap();
    std::fs::write(broken("bad-config").join("config.json"), "[1, 2]").unwrap();
    let bad = [
        ("bad-summary", "summary.json"),
        ("no-episodes", "episodes.csv"),
        ("header-only", "episodes.csv"),
        ("no-config", "config.json"),
        ("bad-config", "config.json"),
    ];
    let page = root.join("page/results.md");
    let (said, warned) = ok(&[Path::new("report"), &root, Path::new("--out"), &page]);
    for (name, file) in bad {
        let line = warned
            .lines()
            .find(|l| l.contains(name))
            .unwrap_or_else(|| panic!("no warning naming {name}: {warned}"));
        assert!(
            line.starts_with("warning:") && line.contains(file),
            "{line}"
        );
    }
    assert!(!warned.contains("good-"), "{warned}");
    assert!(said.contains("from 2 finished runs"), "{said}");
    assert!(said.contains("5 skipped"), "{said}");
    let md = std::fs::read_to_string(&page).unwrap();
    let header = a_line(&md, "Made by `perch report`");
    assert!(
        header.contains("2 finished, 0 unfinished, 5 skipped"),
        "{header}"
    );
    assert!(a_line(&md, "| PER, main |").contains("| 1 / 1 |"));
    for (name, _) in bad {
        assert!(md.contains(&format!("- `{name}`: ")), "{name} not listed");
    }
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn a_summary_its_logs_disagree_with_is_skipped() {
    let root = scratch("disagree");
    copy_run(PER_MAIN, &root.join("good"));
    // episodes.csv cut short: summary.json counts episodes it no longer holds.
    let short = root.join("short-episodes");
    copy_run(PER_MAIN, &short);
    let episodes = std::fs::read_to_string(short.join("episodes.csv")).unwrap();
    let kept: Vec<&str> = episodes.lines().collect();
    let cut = kept[..kept.len() - 3].join("\n") + "\n";
    std::fs::write(short.join("episodes.csv"), cut).unwrap();
    // evals.csv of another run: its last mean is not summary.json's final_eval.
    let other = root.join("other-eval");
    copy_run(PER_MAIN, &other); // it was evaluated as it trained: it has evals.csv
    let text = std::fs::read_to_string(other.join("evals.csv")).unwrap();
    let (head, last) = text.trim_end().rsplit_once('\n').unwrap();
    let last = last.replace(",1000,0,", ",999.5,0.5,");
    std::fs::write(other.join("evals.csv"), format!("{head}\n{last}\n")).unwrap();
    let gone = root.join("no-evals");
    copy_run(PER_MAIN, &gone);
    std::fs::remove_file(gone.join("evals.csv")).unwrap();
    let page = root.join("page/results.md");
    let (said, warned) = ok(&[Path::new("report"), &root, Path::new("--out"), &page]);
    for (name, file) in [
        ("short-episodes", "episodes.csv"),
        ("other-eval", "evals.csv"),
        ("no-evals", "evals.csv"),
    ] {
        let line = warned
            .lines()
            .find(|l| l.contains(name))
            .unwrap_or_else(|| panic!("no warning naming {name}: {warned}"));
        assert!(
            line.contains(file) && line.contains("summary.json"),
            "{line}"
        );
    }
    assert!(
        said.contains("from 1 finished runs") && said.contains("3 skipped"),
        "{said}"
    );
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn report_without_a_readable_run_or_onto_a_folder_writes_nothing() {
    let root = scratch("nothing");
    let empty = root.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let err = fails(&[Path::new("report"), &empty]);
    assert!(err.contains("no run folder under"), "{err}");
    assert!(snapshot(&root).is_empty() && !empty.join("figures").exists());
    // Only broken runs: refused, naming each.
    let broken = root.join("broken");
    copy_run(PER_MAIN, &broken.join("a"));
    std::fs::remove_file(broken.join("a/episodes.csv")).unwrap();
    copy_run(PER_MAIN, &broken.join("b"));
    std::fs::write(broken.join("b/config.json"), "{").unwrap();
    let before = snapshot(&root);
    let page = root.join("page.md");
    let err = fails(&[Path::new("report"), &broken, Path::new("--out"), &page]);
    assert!(
        err.contains("could be read")
            && err.contains("episodes.csv")
            && err.contains("config.json"),
        "{err}"
    );
    assert_eq!(snapshot(&root), before);
    assert!(!root.join("figures").exists());
    // --out an existing folder: refused before figures/ is made beside it.
    let good = root.join("good");
    copy_run(PER_MAIN, &good.join("run"));
    let folder = root.join("pages");
    std::fs::create_dir_all(&folder).unwrap();
    let before = snapshot(&root);
    let err = fails(&[Path::new("report"), &good, Path::new("--out"), &folder]);
    assert!(err.contains("is a folder"), "{err}");
    assert_eq!(snapshot(&root), before);
    assert!(!root.join("figures").exists());
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn plot_of_unusable_runs_fails_and_skips_them_beside_good_ones() {
    let root = scratch("plot-broken");
    let good = root.join("good");
    copy_run(PER_MAIN, &good);
    let none = root.join("no-episodes");
    copy_run(PER_MAIN, &none);
    std::fs::remove_file(none.join("episodes.csv")).unwrap();
    let header_only = root.join("header-only");
    copy_run(PER_MAIN, &header_only);
    std::fs::write(
        header_only.join("episodes.csv"),
        "episode,steps,return,avg100,total_steps,wall_s,critic_loss,actor_loss,mean_abs_td\n",
    )
    .unwrap();
    let no_config = root.join("no-config");
    copy_run(PER_MAIN, &no_config);
    std::fs::remove_file(no_config.join("config.json")).unwrap();
    let figure = root.join("fig.svg");
    for dir in [&none, &header_only, &no_config] {
        let err = fails(&[Path::new("plot"), dir, Path::new("--out"), &figure]);
        let name = dir.file_name().unwrap().to_str().unwrap();
        assert!(err.contains(name), "{err}");
        assert!(!figure.exists(), "an empty figure for {name}");
    }
    let err = fails(&[
        Path::new("plot"),
        &none,
        &header_only,
        Path::new("--out"),
        &figure,
    ]);
    assert!(
        err.contains("no-episodes") && err.contains("header-only"),
        "{err}"
    );
    assert!(!figure.exists());
    let (said, warned) = ok(&[
        Path::new("plot"),
        &good,
        &none,
        &no_config,
        Path::new("--out"),
        &figure,
    ]);
    assert!(said.contains(": 1 run, 2 skipped"), "{said}");
    for name in ["no-episodes", "no-config"] {
        assert!(
            warned
                .lines()
                .any(|l| l.starts_with("warning:") && l.contains(name)),
            "{warned}"
        );
    }
    assert!(figure.is_file());
    let _ = std::fs::remove_dir_all(root);
}
