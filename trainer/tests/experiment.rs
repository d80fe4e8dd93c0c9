//! `perch experiment paper --quick` → `perch report` → `perch plot`, end to end through
//! the binary: the grid's run folders, skipping and resuming on a rerun, the lock that
//! keeps a second experiment off a busy run, `--print-commands` giving the same folders
//! as the experiment (run by a shell and by the Slurm array script of docs/cluster.md),
//! and the report's files and table against the runs' summaries.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const EXE: &str = env!("CARGO_BIN_EXE_perch");

/// The Slurm job-array script of docs/cluster.md.
const SLURM_SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/slurm/perch-array.sh");

fn perch(args: &[&str]) -> Output {
    let out = Command::new(EXE).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "perch {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn stdout(out: &Output) -> String {
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// Run folders under `dir`, by name.
fn run_folders(dir: &Path) -> BTreeMap<String, PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("config.json").is_file())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), p))
        .collect()
}

/// `episodes.csv` without its wall-clock column.
fn episodes_without_wall(dir: &Path) -> Vec<String> {
    let csv = std::fs::read_to_string(dir.join("episodes.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let wall = header.iter().position(|c| *c == "wall_s").unwrap();
    csv.lines()
        .map(|l| {
            let mut cols: Vec<&str> = l.split(',').collect();
            cols.remove(wall);
            cols.join(",")
        })
        .collect()
}

/// `config.json` without the folder it names.
fn config_without_out(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("config.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v.as_object_mut().unwrap().remove("out");
    v
}

fn assert_same_run(a: &Path, b: &Path) {
    assert_eq!(
        episodes_without_wall(a),
        episodes_without_wall(b),
        "{}",
        a.display()
    );
    assert_eq!(config_without_out(a), config_without_out(b));
    for f in ["policy.perch", "best.perch", "sampling.csv"] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} of {}",
            a.display()
        );
    }
}

/// `(solved, total)` per configuration hash, from the summaries and the folder names
/// (`{task}__{replay}__{label}__{hash}__{seed}`).
fn counts_from_summaries(runs: &BTreeMap<String, PathBuf>) -> BTreeMap<String, (usize, usize)> {
    let mut counts = BTreeMap::new();
    for (name, dir) in runs {
        let hash = name.split("__").nth(3).unwrap().to_string();
        let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
        let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
        let entry = counts.entry(hash).or_insert((0, 0));
        entry.0 += usize::from(summary["solved"].as_bool().unwrap());
        entry.1 += 1;
    }
    counts
}

/// The rows of the markdown table that follows `heading`, split into cells.
fn table_rows(md: &str, heading: &str) -> Vec<Vec<String>> {
    let start = md.find(heading).unwrap_or_else(|| panic!("no {heading}"));
    md[start..]
        .lines()
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2) // header and rule
        .map(|l| {
            l.trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_string())
                .collect()
        })
        .collect()
}

#[test]
fn quick_grid_then_report_then_plot() {
    let root = std::env::temp_dir().join(format!("perch-experiment-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let grid = root.join("grid");
    let grid_s = grid.display().to_string();

    // The grid: every run finishes in its own folder.
    let first = stdout(&perch(&[
        "experiment",
        "paper",
        "--quick",
        "--jobs",
        "2",
        "--out",
        &grid_s,
    ]));
    let runs = run_folders(&grid);
    assert_eq!(runs.len(), 28, "{first}");
    assert!(runs.values().all(|d| d.join("summary.json").is_file()));
    assert!(first.contains("28 runs of 14 configurations"), "{first}");

    // What --print-commands prints is what each child ran (its log's first line).
    let printed = stdout(&perch(&[
        "experiment",
        "paper",
        "--quick",
        "--out",
        &grid_s,
        "--print-commands",
    ]));
    let printed: Vec<&str> = printed.lines().collect();
    assert_eq!(printed.len(), 28);
    for name in runs.keys() {
        let log = std::fs::read_to_string(grid.join("logs").join(format!("{name}.log"))).unwrap();
        let ran = log.lines().next().unwrap().trim_start_matches("# ");
        assert!(
            printed.contains(&ran),
            "{name} ran `{ran}`, which was not printed"
        );
    }

    // Rerun: a finished run is skipped; one with a checkpoint and no summary is resumed,
    // unless another process holds its lock.
    let (victim, victim_dir) = runs.iter().nth(5).unwrap();
    let summary = std::fs::read(victim_dir.join("summary.json")).unwrap();
    std::fs::remove_file(victim_dir.join("summary.json")).unwrap();
    let lock = std::fs::File::open(grid.join("logs").join(format!("{victim}.log"))).unwrap();
    lock.lock().unwrap();
    let busy = stdout(&perch(&[
        "experiment",
        "paper",
        "--quick",
        "--out",
        &grid_s,
    ]));
    assert!(
        busy.contains("27 finished, 1 to resume, 0 to start"),
        "{busy}"
    );
    assert!(busy.contains("1 busy in another process"), "{busy}");
    assert!(!victim_dir.join("summary.json").exists());
    drop(lock);
    let resumed = stdout(&perch(&[
        "experiment",
        "paper",
        "--quick",
        "--out",
        &grid_s,
    ]));
    assert!(resumed.contains("(1 trained now)"), "{resumed}");
    let again: serde_json::Value =
        serde_json::from_slice(&std::fs::read(victim_dir.join("summary.json")).unwrap()).unwrap();
    let before: serde_json::Value = serde_json::from_slice(&summary).unwrap();
    assert_eq!(again["episodes"], before["episodes"]);
    assert_eq!(again["total_steps"], before["total_steps"]);

    // The printed commands, run into another folder by a shell (the first two) or as
    // Slurm array tasks through docs/slurm/perch-array.sh (the others), give the same run
    // folders (a sample of four: both replays, the largest replay, a τ point, both seeds).
    let elsewhere = root.join("printed");
    let elsewhere_s = elsewhere.display().to_string();
    let printed = stdout(&perch(&[
        "experiment",
        "paper",
        "--quick",
        "--out",
        &elsewhere_s,
        "--print-commands",
    ]));
    let commands = root.join("commands.txt");
    std::fs::write(&commands, &printed).unwrap();
    let array_task = |line_no: usize| {
        let out = Command::new("bash")
            .arg(SLURM_SCRIPT)
            .arg(&commands)
            .env("SLURM_ARRAY_TASK_ID", line_no.to_string())
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "task {line_no}: {said} {}",
            String::from_utf8_lossy(&out.stderr)
        );
        said
    };
    let picks = [
        "rank__main__",
        "uniform__main__",
        "rank__buffer-size-1000000__",
        "uniform__tau-0.1__",
    ];
    let mut last = (0, String::new());
    for (k, pick) in picks.iter().enumerate() {
        let seed = format!("__{}", k % 2);
        let (i, line) = printed
            .lines()
            .enumerate()
            .find(|(_, l)| l.contains(pick) && l.ends_with(&seed))
            .unwrap_or_else(|| panic!("no printed command for {pick}{seed}"));
        if k < 2 {
            let status = Command::new("sh")
                .args(["-c", &format!("{line} > /dev/null")])
                .status()
                .unwrap();
            assert!(status.success(), "{line}");
        } else {
            assert!(array_task(i + 1).contains(" train "));
        }
        let name = line.rsplit('/').next().unwrap();
        assert_same_run(&runs[name], &elsewhere.join(name));
        last = (i + 1, name.to_string());
    }
    // An array task skips a finished run and a busy one, and resumes an interrupted one.
    let (task, name) = last;
    let dir = elsewhere.join(&name);
    assert!(array_task(task).contains("is finished"));
    std::fs::remove_file(dir.join("summary.json")).unwrap();
    let lock = std::fs::File::open(elsewhere.join("logs").join(format!("{name}.log"))).unwrap();
    lock.lock().unwrap();
    assert!(array_task(task).contains("another process"));
    assert!(!dir.join("summary.json").exists());
    drop(lock);
    assert!(array_task(task).contains("train --resume"));
    assert_same_run(&runs[&name], &dir);
    assert!(dir.join("summary.json").is_file());

    // The report: files, and a table that agrees with the summaries.
    let said = stdout(&perch(&["report", &grid_s]));
    assert!(
        said.contains("14 configurations from 28 finished runs"),
        "{said}"
    );
    let md = std::fs::read_to_string(grid.join("results.md")).unwrap();
    let figures = grid.join("figures");
    for stem in [
        "fig2-main",
        "fig3-replay-size-per",
        "fig4-replay-size-uniform",
        "fig5-minibatch-per",
        "fig6-minibatch-uniform",
        "fig7-tau-per",
        "fig8-tau-uniform",
        "ranks",
        "ages",
        "sampling-over-training",
    ] {
        let svg = std::fs::read_to_string(figures.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{stem}.svg");
        let png = std::fs::read(figures.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}.png");
        assert!(
            md.contains(&format!("(figures/{stem}.svg)")),
            "{stem} not linked"
        );
    }
    let rows = table_rows(&md, "## Episodes and steps to solve");
    let expected = counts_from_summaries(&runs);
    assert_eq!(rows.len(), expected.len(), "one row per configuration");
    for row in &rows {
        let hash = row[1].trim_matches('`');
        let (solved, total) = expected[hash];
        assert_eq!(row[2], format!("{solved} / {total}"), "row {}", row[0]);
        // A median over unsolved runs only is a lower bound; over solved ones a value.
        for times in [&row[3], &row[4]] {
            if solved == 0 {
                assert!(times.starts_with("> "), "row {}: {times}", row[0]);
            } else if solved == total {
                assert!(!times.contains('>'), "row {}: {times}", row[0]);
            }
        }
    }
    // Each row is labelled by its grid point alone (a default that perch train derives
    // from a swept setting, like rebalance_every from the replay size, is part of it).
    let labels: Vec<&str> = rows.iter().map(|r| r[0].as_str()).collect();
    let mut expected_labels = Vec::new();
    for point in [
        "main",
        "replay 10^5",
        "replay 10^6",
        "minibatch 16",
        "minibatch 64",
        "τ 0.05",
        "τ 0.1",
    ] {
        expected_labels.push(format!("PER, {point}"));
        expected_labels.push(format!("uniform, {point}"));
    }
    assert_eq!(labels, expected_labels);
    let comparison = table_rows(&md, "## PER vs uniform");
    assert_eq!(comparison.len(), 7, "one row per grid point");
    assert!(md.contains("## What PER replays: ranks and ages"));
    // Every finished run has its cell, seeds 0 and 1 of each configuration.
    let every = table_rows(&md, "## Every run");
    assert_eq!(every.len(), expected.len());
    assert!(
        every
            .iter()
            .all(|r| r.len() == 4 && !r.contains(&"·".to_string()))
    );
    // Each cell is its run's summary: `episodes (steps)` solved, `> n (> m)` not.
    for row in &every {
        let hash = row[1].trim_matches('`');
        for (seed, cell) in row[2..].iter().enumerate() {
            let dir = runs
                .iter()
                .find(|(name, _)| name.ends_with(&format!("__{hash}__{seed}")))
                .map(|(_, dir)| dir)
                .unwrap();
            let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
            let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
            let solved = summary["solved"] == true;
            let (episodes, steps) = if solved {
                (&summary["solved_episode"], &summary["solved_steps"])
            } else {
                (&summary["episodes"], &summary["total_steps"])
            };
            let digits = |c: &str| c.chars().filter(char::is_ascii_digit).collect::<String>();
            let (e, s) = cell.split_once(" (").unwrap();
            assert_eq!(
                digits(e),
                episodes.to_string(),
                "{hash} seed {seed}: {cell}"
            );
            assert_eq!(digits(s), steps.to_string(), "{hash} seed {seed}: {cell}");
            assert_eq!(cell.starts_with("> "), !solved, "{cell}");
        }
    }

    // The kept records (scripts/keep-runs.sh) are enough to remake the same page.
    let kept = root.join("kept");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/keep-runs.sh");
    let status = Command::new("bash")
        .arg(&script)
        .args([&grid, &kept])
        .status()
        .unwrap();
    assert!(status.success());
    for dir in run_folders(&kept).values() {
        let mut files: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        files.sort();
        assert_eq!(
            files,
            [
                "config.json",
                "episodes.csv",
                "evals.csv", // the grid's runs evaluate on their budget
                "sampling.csv",
                "summary.json"
            ]
        );
    }
    assert_eq!(run_folders(&kept).len(), runs.len());
    let kept_md_path = kept.join("results.md");
    perch(&[
        "report",
        kept.to_str().unwrap(),
        "--out",
        kept_md_path.to_str().unwrap(),
    ]);
    let kept_md = std::fs::read_to_string(&kept_md_path).unwrap();
    let body = |text: &str| {
        let lines = text
            .lines()
            .filter(|l| !l.starts_with("Made by `perch report`"));
        lines.collect::<Vec<_>>().join("\n")
    };
    assert_eq!(
        body(&kept_md),
        body(&md),
        "the kept records make another page"
    );

    // perch plot: any runs on one figure.
    let a = runs.values().next().unwrap().display().to_string();
    let b = runs.values().last().unwrap().display().to_string();
    let plot = root.join("two.svg").display().to_string();
    assert!(stdout(&perch(&["plot", &a, &b, "--out", &plot])).contains("2 runs"));
    assert!(std::fs::read_to_string(&plot).unwrap().contains("<svg"));

    // A machine without fonts still gets figures, without text, and a warning.
    for ext in ["svg", "png"] {
        let bare = root.join(format!("bare.{ext}"));
        let out = Command::new(EXE)
            .args(["plot", &a, &b, "--out", bare.to_str().unwrap()])
            .env("PERCH_FONT", "none")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stderr).contains("no TrueType font"));
        let bytes = std::fs::read(&bare).unwrap();
        if ext == "svg" {
            let svg = String::from_utf8(bytes).unwrap();
            assert!(svg.starts_with("<svg") && !svg.contains("<text"), "{svg}");
        } else {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        }
    }

    let _ = std::fs::remove_dir_all(root);
}

/// `--close-seeds`: once a sensitivity point's first runs have finished with a lean one
/// more run could change, the same call plans the grid again and runs the point's next
/// seeds of both replays. No quick run solves in 5,400 steps, so every sensitivity
/// point is a tie that one run could break; the main pair has no further seed.
#[test]
fn close_points_get_their_further_seeds_in_the_same_call() {
    let root = std::env::temp_dir().join(format!("perch-close-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let grid = root.join("grid");
    let grid_s = grid.display().to_string();
    let args = [
        "experiment",
        "paper",
        "--quick",
        "--seeds",
        "1",
        "--sensitivity-seeds",
        "1",
        "--close-seeds",
        "2",
        "--out",
        &grid_s,
    ];
    let said = stdout(&perch(&[&args[..], &["--jobs", "2"]].concat()));
    assert!(said.contains("14 runs of 14 configurations"), "{said}");
    assert!(said.contains("26 runs of 14 configurations"), "{said}");
    let runs = run_folders(&grid);
    assert_eq!(runs.len(), 26);
    assert!(runs.values().all(|d| summary(d)["solved"] == false));
    let seeds_of = |point: &str| {
        runs.keys()
            .filter(|n| n.contains(&format!("__{point}__")))
            .map(|n| n.rsplit("__").next().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(seeds_of("main"), ["0", "0"]);
    assert_eq!(seeds_of("tau-0.05"), ["0", "1", "0", "1"]);
    let printed = stdout(&perch(&[&args[..], &["--print-commands"]].concat()));
    assert_eq!(printed.lines().count(), 26);
    let again = stdout(&perch(&args));
    assert!(
        again.contains("26 finished, 0 to resume, 0 to start"),
        "{again}"
    );
    let _ = std::fs::remove_dir_all(root);
}

/// `perch experiment ablations --quick` → `perch report`: one folder per point and
/// seed, every run to its budget with evaluations, `--print-commands` names the same
/// folders, and the page's ablation table holds each point against the configuration it
/// changes, with the statistics sections beside it.
#[test]
fn quick_ablation_grid_then_report() {
    let root = std::env::temp_dir().join(format!("perch-ablations-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let grid = root.join("grid");
    let grid_s = grid.display().to_string();
    let args = [
        "experiment",
        "ablations",
        "--quick",
        "--seeds",
        "1",
        "--out",
        &grid_s,
    ];
    let said = stdout(&perch(&[&args[..], &["--jobs", "2"]].concat()));
    assert!(said.contains("19 runs of 19 configurations"), "{said}");
    let runs = run_folders(&grid);
    assert_eq!(runs.len(), 19);
    let printed = stdout(&perch(&[&args[..], &["--print-commands"]].concat()));
    assert_eq!(printed.lines().count(), 19);
    for (name, dir) in &runs {
        assert!(printed.contains(&format!("/{name} ")) || printed.contains(&format!("/{name}\n")));
        assert_eq!(
            summary(dir)["total_steps"],
            5400,
            "{name}: the whole budget"
        );
        assert!(dir.join("evals.csv").is_file(), "{name}");
    }
    let config = |label: &str| {
        let dir = runs
            .iter()
            .find(|(n, _)| n.contains(&format!("__{label}__")))
            .unwrap()
            .1;
        config_without_out(dir)
    };
    assert_eq!(config("is-weights-false")["is_weights"], false);
    assert_eq!(config("insert-priority-td")["insert_priority"], "td");
    assert_eq!(
        config("terminal-oversample-14.4")["terminal_oversample"],
        14.4
    );
    assert_eq!(
        config("cap-terminal-priority-median")["cap_terminal_priority"],
        "median"
    );
    assert_eq!(config("batch-norm")["batch_norm"], true);
    assert_eq!(config("actor-delay-0")["actor_delay"], 0);
    assert_eq!(config("clip-targets-false")["clip_targets"], false);
    assert_eq!(config("obs-norm")["obs_norm"], true);
    let proportional = config("alpha-0.6-beta0-0.4");
    assert_eq!(proportional["replay"], "proportional");
    assert_eq!(
        (
            proportional["alpha"].as_f64(),
            proportional["beta0"].as_f64()
        ),
        (Some(0.6), Some(0.4))
    );

    perch(&["report", &grid_s]);
    let md = std::fs::read_to_string(grid.join("results.md")).unwrap();
    let table = table_rows(&md, "## PER's parts, one at a time");
    let labels: Vec<&str> = table.iter().map(|r| r[0].as_str()).collect();
    for want in [
        "PER, main",
        "uniform, main",
        "PER, no IS weights",
        "PER, β over steps 10^5",
        "PER, α 0.4",
        "PER, α 1.0",
        "PER, insertion at own TD error",
        "PER, no TD-target clipping",
        "PER, batch norm",
        "uniform, batch norm",
        "PER, actor delay 0",
        "PER, obs. normalisation",
        "PER, replay 10^6",
        "PER, replay 10^6, sort every 10^3",
        "PER, falls capped at median",
        "uniform, falls drawn × 14.4",
        "PER, critic L2 0.01",
        "uniform, critic L2 0.01",
        "PER (proportional), α 0.6, β₀ 0.4",
    ] {
        assert!(labels.contains(&want), "{want} not in {labels:?}");
    }
    assert_eq!(table.len(), 19, "{labels:?}");
    let against = |label: &str| table.iter().find(|r| r[0] == label).unwrap()[4].clone();
    assert_eq!(
        against("PER, replay 10^6, sort every 10^3"),
        "PER, replay 10^6"
    );
    assert_eq!(against("uniform, falls drawn × 14.4"), "uniform, main");
    assert_eq!(against("PER, α 0.4"), "PER, main");
    assert_eq!(against("PER (proportional), α 0.6, β₀ 0.4"), "PER, main");
    for section in [
        "## PER vs uniform, paired by seed",
        "## After the first solve",
        "## Compute",
    ] {
        assert!(md.contains(section), "{section}");
    }
    let compute = table_rows(&md, "## Compute");
    assert_eq!(compute.len(), 20, "19 configurations and the total");
    assert_eq!(compute[19][1], "19");
    assert_eq!(compute[19][2], "102,600", "19 runs of 5,400 steps");
    let _ = std::fs::remove_dir_all(root);
}

/// A task grid's summary.json, by run folder.
fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap()
}

/// `perch experiment tasks --quick` → `perch report`: a folder per task, replay and seed
/// with its evaluations; a page with a section per task whose tables hold the runs' own
/// numbers and whose figures exist; the kept records remake the page; the pendulum's
/// page is not made from task runs.
#[test]
fn quick_task_grid_then_report() {
    let root = std::env::temp_dir().join(format!("perch-task-grid-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let grid = root.join("tasks");
    let grid_s = grid.display().to_string();
    let said = stdout(&perch(&[
        "experiment",
        "tasks",
        "--quick",
        "--jobs",
        "2",
        "--out",
        &grid_s,
    ]));
    // Both replays of each variant (double pendulum: DDPG, slow actor, TD3; hopper:
    // DDPG, TD3), 2 seeds each.
    assert!(said.contains("20 runs of 10 configurations"), "{said}");
    let runs = run_folders(&grid);
    assert_eq!(runs.len(), 20);
    for (name, dir) in &runs {
        let evals = std::fs::read_to_string(dir.join("evals.csv")).unwrap();
        assert_eq!(
            evals.lines().count(),
            1 + 3,
            "{name}: evaluations at 1k, 2k, 3k"
        );
        // Not stopped at the solve: every run ran its whole budget.
        assert_eq!(summary(dir)["total_steps"], 3000, "{name}");
    }

    let said = stdout(&perch(&["report", &grid_s]));
    assert!(
        said.contains("10 configurations from 20 finished runs"),
        "{said}"
    );
    let md = std::fs::read_to_string(grid.join("results.md")).unwrap();
    assert!(md.starts_with("# perch: prioritized vs uniform replay on the MuJoCo tasks"));
    assert!(
        !md.contains("## Episodes and steps to solve"),
        "not the pendulum's page"
    );
    let sections = ["## inverted-double-pendulum", "## hopper"];
    let at: Vec<usize> = sections.iter().map(|s| md.find(s).unwrap()).collect();
    assert!(at[0] < at[1], "in `perch tasks` order");
    for (task, section) in [
        ("inverted-double-pendulum", &md[at[0]..at[1]]),
        ("hopper", &md[at[1]..]),
    ] {
        for kind in ["training", "evaluation"] {
            let stem = format!("{task}-{kind}");
            let svg = std::fs::read_to_string(grid.join("figures").join(format!("{stem}.svg")));
            assert!(svg.unwrap().starts_with("<svg"), "{stem}");
            assert!(section.contains(&format!("(figures/{stem}.svg)")), "{stem}");
        }
        // Each variant labelled by what it changes against the grid's main (DDPG) one.
        // The double pendulum's variants run at the preset's actor rate, its main at the
        // task's own.
        let td3 = "algo td3, td3_delay 2, td3_noise 0.2, td3_noise_clip 0.5";
        let mut points = vec!["main".to_string()];
        if task == "inverted-double-pendulum" {
            points.push("actor_lr 0.0001".into());
            points.push(format!("actor_lr 0.0001, {td3}"));
        } else {
            points.push(td3.into());
        }
        let want: Vec<String> = points
            .iter()
            .flat_map(|p| [format!("PER, {p}"), format!("uniform, {p}")])
            .collect();
        let table = table_rows(section, "| configuration | config | reached");
        let labels: Vec<&str> = table.iter().map(|r| r[0].as_str()).collect();
        assert_eq!(labels, want, "{task}");
        let test = table_rows(section, "| configuration | evaluation: P(PER sooner)");
        assert_eq!(test.len(), points.len(), "{task}");
        // Final evaluations per replay: the mean over the configuration's own runs.
        let finals = table_rows(section, "| configuration | PER: final evaluation");
        assert_eq!(finals.len(), points.len(), "{task}");
        for (row, point) in finals.iter().zip(&points) {
            assert_eq!(&row[0], point, "{task}");
            for (cell, replay) in [(&row[1], "PER"), (&row[2], "uniform")] {
                let hash = &table[labels
                    .iter()
                    .position(|l| *l == format!("{replay}, {point}"))
                    .unwrap()][1];
                let of_point: Vec<f64> = runs
                    .iter()
                    .filter(|(name, _)| name.contains(&format!("__{}__", hash.trim_matches('`'))))
                    .map(|(_, dir)| summary(dir)["final_eval"].as_f64().unwrap())
                    .collect();
                assert_eq!(of_point.len(), 2, "{task} {point} {replay}");
                let mean = (of_point[0] + of_point[1]) / 2.0;
                let want = format!("{} ± ", mean.round() as i64);
                let mean_text = cell.split(" ± ").next().unwrap().replace(',', "");
                assert_eq!(
                    format!("{mean_text} ± "),
                    want,
                    "{task} {point} {replay}: {cell}"
                );
                assert!(cell.ends_with(" (2)"), "{cell}");
            }
            assert!(row[4].ends_with("(exact)"), "{row:?}");
        }
        // Every run listed with its own numbers.
        let listed = table_rows(section, "| run | configuration | seed");
        assert_eq!(listed.len(), 4 * points.len(), "{task}");
        for row in &listed {
            let name = row[0].trim_matches('`');
            let s = summary(&runs[name]);
            let one = |v: &serde_json::Value| format!("{:.1}", v.as_f64().unwrap());
            assert_eq!(row[4], one(&s["best_eval"]), "{name}");
            assert_eq!(row[5], one(&s["final_eval"]), "{name}");
            // Quick runs do not reach the threshold: censored at the last evaluation.
            assert_eq!(row[3], "> 3,000", "{name}");
            assert_eq!(row[7], "3,000", "{name}");
        }
        // What the task's runs cost: a row per configuration, then the total of the
        // task's runs (two seeds of each, 3,000 steps a run).
        let compute = table_rows(section, "| configuration | runs | env steps | CPU-hours");
        assert_eq!(compute.len(), want.len() + 1, "{task}");
        let steps = 4 * points.len() * 3_000;
        let total = compute.last().unwrap();
        assert_eq!(total[0], "**total**", "{task}");
        assert_eq!(total[1], (4 * points.len()).to_string(), "{task}");
        assert_eq!(total[2], format!("{},{:03}", steps / 1000, steps % 1000));
    }

    // The kept records (with evals.csv) remake the same page.
    let kept = root.join("kept");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/keep-runs.sh");
    let status = Command::new("bash")
        .arg(&script)
        .args([&grid, &kept])
        .status();
    assert!(status.unwrap().success());
    let kept_md = kept.join("page.md");
    perch(&[
        "report",
        kept.to_str().unwrap(),
        "--out",
        kept_md.to_str().unwrap(),
    ]);
    let body = |text: &str| text.lines().skip(3).collect::<Vec<_>>().join("\n");
    assert_eq!(body(&std::fs::read_to_string(&kept_md).unwrap()), body(&md));

    // Bad input: an unknown task names the known ones, and nothing is written.
    let nowhere = root.join("nowhere");
    let out = Command::new(EXE)
        .args(["experiment", "tasks", "--task", "cartpole", "--out"])
        .arg(&nowhere)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("cartpole") && err.contains("inverted-double-pendulum, hopper"),
        "{err}"
    );
    assert!(!nowhere.exists());
    let out = Command::new(EXE)
        .args(["experiment", "atari"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("paper, ablations, tasks"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(root);
}

/// A grid of no seed, or `--jobs 0`, is refused in words before anything is made (the
/// first printed nothing and exited 0; the second failed only once runs started).
/// `--sensitivity-seeds 0` stays a paper grid of the main comparison alone
/// (`cli_outputs` uses it).
#[test]
fn zero_seeds_or_jobs_are_refused_before_anything() {
    let out = std::env::temp_dir().join(format!("perch-zero-counts-{}", std::process::id()));
    let out_s = out.to_str().unwrap();
    for (grid, args) in [
        ("paper", vec!["--seeds", "0", "--print-commands"]),
        ("paper", vec!["--jobs", "0", "--quick"]),
        ("ablations", vec!["--seeds", "0", "--print-commands"]),
        ("tasks", vec!["--seeds", "0", "--print-commands"]),
        ("tasks", vec!["--jobs", "0", "--quick"]),
    ] {
        let result = Command::new(EXE)
            .args(["experiment", grid, "--out", out_s])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&result.stderr);
        assert!(!result.status.success(), "{grid} {args:?} succeeded");
        assert!(err.contains(args[0]) && err.contains("at least 1"), "{err}");
        assert!(!out.exists(), "{grid} {args:?} made {out_s}");
    }
}

/// A signal to `perch experiment` (as a terminal's Ctrl-C or `kill PID` sends it) stops
/// the grid: no further run starts, the runs training stop with their checkpoints
/// written, the experiment waits for them and exits 130 saying how to go on, so the same
/// command at once finishes the grid with no run busy. Before, the experiment died at
/// once and left its children training on, orphaned, holding their runs' locks.
#[test]
fn a_signal_stops_the_grid_and_its_runs_and_the_same_command_goes_on() {
    let root = std::env::temp_dir().join(format!("perch-experiment-signal-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let out = root.to_str().unwrap();
    let args = [
        "experiment",
        "tasks",
        "--quick",
        "--task",
        "inverted-double-pendulum",
        "--jobs",
        "2",
        "--out",
        out,
    ];
    let child = Command::new(EXE)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until a run trains (its log has its command line), then signal the
    // experiment alone.
    let logs = root.join("logs");
    let start = std::time::Instant::now();
    while !std::fs::read_dir(&logs).is_ok_and(|d| d.count() > 0) {
        assert!(start.elapsed().as_secs() < 60, "no run started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let pid = libc::pid_t::try_from(child.id()).unwrap();
    // SAFETY: kill(2) on our own child, not yet waited for.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    let stopped = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&stopped.stderr);
    assert_eq!(stopped.status.code(), Some(130), "{err}");
    assert!(err.contains("run the same command again"), "{err}");
    // Nothing trains on behind it: the same command finds no run busy and ends the grid.
    let again = perch(&args);
    let said = stdout(&again);
    assert!(again.status.success(), "{said}");
    assert!(said.contains("12 of 12 runs finished"), "{said}");
    assert!(!said.contains("busy"), "{said}");
    let _ = std::fs::remove_dir_all(&root);
}
