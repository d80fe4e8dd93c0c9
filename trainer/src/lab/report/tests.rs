//! Tests of the page's grouping, tables and curves on a synthetic grid of runs.

use super::curves::{Curve, learning_curve, mean_and_se};
use super::every_run::write_every_run;
use super::groups::{Group, derived_keys, group_runs};
use super::machines::{letter, write_machines};
use super::runs::RunData;
use super::solve::paper_value;
use super::text::{median_iqr, p_text, smallest_p_text, thousands};
use crate::lab::paper::FIGURES as PAPER_FIGURES;
use crate::runlog::{Machine, Summary};
use serde_json::{Value, json};
use std::path::PathBuf;

fn run(config: Value, seed: u64, solved: Option<u64>, episodes: u64) -> RunData {
    let mut config = config.as_object().unwrap().clone();
    config.insert("seed".into(), json!(seed));
    RunData {
        dir: PathBuf::from(format!("r{seed}")),
        config,
        summary: Some(Summary {
            solved: solved.is_some(),
            solved_episode: solved,
            solved_steps: solved.map(|e| e * 500),
            final_avg100: 0.0,
            episodes,
            total_steps: episodes * 500,
            updates: 0,
            wall_s: 1.0,
            steps_per_s: 1.0,
            best_avg100: 0.0,
            best_eval: None,
            final_eval: None,
            unstable_episodes: 0,
            machine: None,
            isa: None,
            threads: None,
        }),
        episodes: (1..=episodes)
            .map(|e| crate::runlog::Episode {
                episode: e,
                episode_return: e as f64,
                avg100: e as f64,
                total_steps: e * 500,
                terminated: None,
            })
            .collect(),
        sampling: Vec::new(),
        evals: Vec::new(),
    }
}

/// The cells of the markdown table row of `md` whose first cell is `label`, trimmed.
fn table_row(md: &str, label: &str) -> Vec<String> {
    md.lines()
        .find(|l| l.starts_with(&format!("| {label} |")))
        .unwrap_or_else(|| panic!("no row {label} in {md}"))
        .trim_matches('|')
        .split('|')
        .map(|c| c.trim().to_string())
        .collect()
}

fn config(replay: &str, buffer: u64, batch: u64, tau: f64) -> Value {
    json!({"replay": replay, "buffer_size": buffer, "batch_size": batch, "tau": tau,
           "gamma": 0.99, "solve_threshold": 950.0, "solve_window": 100})
}

fn grid() -> Vec<RunData> {
    let mut runs = Vec::new();
    for replay in ["rank", "uniform"] {
        let mut points = vec![config(replay, 10_000, 32, 0.01)];
        points.push(config(replay, 100_000, 32, 0.01));
        points.push(config(replay, 1_000_000, 32, 0.01));
        points.push(config(replay, 10_000, 16, 0.01));
        points.push(config(replay, 10_000, 32, 0.1));
        for mut p in points {
            // A default derived from the replay size, as perch train's rebalance_every.
            let rebalance = (p["buffer_size"].as_u64().unwrap() / 32).max(1000);
            p["rebalance_every"] = json!(rebalance);
            for seed in 0..2 {
                let solved = (replay == "rank").then_some(700 + 10 * seed);
                runs.push(run(p.clone(), seed, solved, 900));
            }
        }
    }
    // A stray run of another family shows up labelled by what differs.
    let mut stray = config("rank", 10_000, 32, 0.01);
    stray["gamma"] = json!(0.9);
    stray["rebalance_every"] = json!(1000);
    runs.push(run(stray, 0, None, 50));
    runs
}

#[test]
fn groups_follow_config_json_and_are_labelled_against_the_grid_centre() {
    let runs = grid();
    let groups = group_runs(&runs);
    let labels: Vec<String> = groups.iter().map(Group::label).collect();
    assert_eq!(
        labels,
        [
            "PER, main",
            "uniform, main",
            "PER, replay 10^5",
            "uniform, replay 10^5",
            "PER, replay 10^6",
            "uniform, replay 10^6",
            "PER, minibatch 16",
            "uniform, minibatch 16",
            "PER, τ 0.1",
            "uniform, τ 0.1",
            "PER, gamma 0.9",
        ]
    );
    assert!(groups[..10].iter().all(|g| g.runs.len() == 2));
    assert_eq!(derived_keys(&groups), ["rebalance_every"]);
    // A setting that differs at one grid point only is not derived from the sweep.
    let mut odd = grid();
    odd[0].config.insert("ou_sigma".into(), json!(0.3));
    assert_eq!(derived_keys(&group_runs(&odd)), ["rebalance_every"]);
    assert_eq!(group_runs(&odd).len(), groups.len() + 1);
    assert_eq!(
        paper_value(&groups[0]),
        "≈ 700 (Gym leaderboard best ≈ 850)"
    );
    assert_eq!(paper_value(&groups[5]), "≈ 1,400");
    assert_eq!(paper_value(&groups[9]), "≈ 1,000");
    let fig3 = PAPER_FIGURES[1].members(&groups);
    assert_eq!(fig3.len(), 3);
    assert_eq!(PAPER_FIGURES[0].members(&groups).len(), 2);
}

#[test]
fn the_table_reports_censored_medians_as_bounds() {
    let runs = grid();
    let groups = group_runs(&runs);
    assert_eq!(median_iqr(&groups[0].times(false)), "705 [703 – 708]");
    assert_eq!(median_iqr(&groups[1].times(false)), "> 900 [> 900 – > 900]");
    assert_eq!(thousands(1_234_567.0), "1,234,567");
    // A p-value never prints as zero: 10 runs against 10 can reach 2 / C(20, 10).
    let tiny = super::stats::smallest_p(10, 10);
    assert_eq!(smallest_p_text(tiny), "1.1e-5");
    assert_eq!(p_text(tiny), "< 0.001");
    assert_eq!(p_text(0.0005), "0.001");
    assert_eq!(p_text(0.1), "0.100");
    assert_eq!(smallest_p_text(2.0 / 252.0), "0.008");
    assert_eq!(smallest_p_text(super::stats::smallest_p(7, 7)), "5.8e-4");
    assert_eq!(thousands(-950.0), "-950");
}

#[test]
fn every_run_has_its_cell_by_seed() {
    let mut runs = grid();
    // Seed 1 of PER main is missing; seed 7 exists only for uniform main, twice.
    runs.remove(1);
    for solved in [Some(1_234), None] {
        runs.push(run(config("uniform", 10_000, 32, 0.01), 7, solved, 1_300));
        let last = runs.last_mut().unwrap();
        last.config.insert("rebalance_every".into(), json!(1000));
    }
    // A summary that says solved without saying when.
    let odd = runs
        .iter_mut()
        .find(|r| r.number("batch_size") == Some(16.0))
        .unwrap();
    odd.summary.as_mut().unwrap().solved_episode = None;
    let groups = group_runs(&runs);
    let mut md = String::new();
    write_every_run(&mut md, &groups);
    let lines: Vec<&str> = md.lines().collect();
    let header = lines
        .iter()
        .position(|l| l.starts_with("| configuration"))
        .unwrap();
    // Only the seeds that occur get a column.
    assert_eq!(
        lines[header],
        "| configuration | config | seed 0 | seed 1 | seed 7 |"
    );
    let row = |label: &str| {
        let g = groups.iter().find(|g| g.label() == label).unwrap();
        let prefix = format!("| {label} | `{}` |", g.hash);
        let line = lines.iter().find(|l| l.starts_with(&prefix)).unwrap();
        line[prefix.len()..].to_string()
    };
    assert_eq!(row("PER, main"), " 700 (350,000) | · | · |");
    assert_eq!(
        row("uniform, main"),
        " > 900 (> 450,000) | > 900 (> 450,000) | 1,234 (617,000) / > 1,300 (> 650,000) |"
    );
    assert_eq!(row("PER, minibatch 16"), " ? | 710 (355,000) | · |");
    assert_eq!(
        lines.iter().filter(|l| l.starts_with("| ")).count(),
        2 + groups.len()
    );
    let mut empty = String::new();
    write_every_run(&mut empty, &[]);
    assert!(empty.is_empty());
}

#[test]
fn runs_from_several_machines_are_marked_by_machine() {
    let mut runs = grid();
    let groups = group_runs(&runs);
    // One machine (here: none recorded): no marks, one sentence.
    let (mut every, mut md) = (String::new(), String::new());
    write_every_run(&mut every, &groups);
    write_machines(&mut md, &groups);
    assert!(!every.contains(" [A]"));
    assert!(md.contains(&format!("All {} finished runs: not recorded", runs.len())));
    let machine = |cpu: &str| Machine {
        cpu: cpu.into(),
        isa: "x86-64-v3".into(),
        caches: String::new(),
    };
    // Seed 1 of every configuration from machine "Z", PER main seed 0 from "Y".
    for r in &mut runs {
        if r.seed() == 1 {
            r.summary.as_mut().unwrap().machine = Some(machine("Z"));
        }
    }
    let per_main = runs
        .iter_mut()
        .find(|r| r.seed() == 0 && r.config["replay"] == "rank" && r.config["tau"] == 0.01)
        .filter(|r| r.config["buffer_size"] == 10_000 && r.config["batch_size"] == 32)
        .unwrap();
    per_main.summary.as_mut().unwrap().machine = Some(machine("Y"));
    let groups = group_runs(&runs);
    let (mut every, mut md) = (String::new(), String::new());
    write_every_run(&mut every, &groups);
    write_machines(&mut md, &groups);
    let g = groups.iter().find(|g| g.label() == "PER, main").unwrap();
    let prefix = format!("| PER, main | `{}` |", g.hash);
    let row = every.lines().find(|l| l.starts_with(&prefix)).unwrap();
    assert_eq!(
        &row[prefix.len()..],
        " 700 (350,000) [A] | 710 (355,000) [B] |"
    );
    assert!(md.contains("come from 3 machines"));
    let n = runs.len();
    let half = n / 2;
    assert!(md.contains("| A | `Y, x86-64-v3` | 1 |"), "{md}");
    assert!(
        md.contains(&format!("| B | `Z, x86-64-v3` | {half} |")),
        "{md}"
    );
    assert!(
        md.contains(&format!(
            "| C | not recorded (the run's summary predates perch's machine record) | {} |",
            n - half - 1
        )),
        "{md}"
    );
    assert_eq!(letter(25), "Z");
    assert_eq!(letter(26), "M27");
}

#[test]
fn curves_hold_ended_runs_at_their_final_average() {
    let a = run(config("rank", 1, 1, 0.1), 0, None, 20);
    let b = run(config("rank", 1, 1, 0.1), 1, None, 10);
    let Curve { mean, band } = learning_curve(&[&a, &b]);
    assert_eq!(mean.len(), 20);
    // Episode 20: a's trailing mean of 11..=20 is 15.5; b holds its avg100 of 10.
    // With two runs the band is the mean ± t(0.975, 1) = 12.706 standard errors, and one
    // SE spans exactly the two values (half their distance).
    assert_eq!(mean[19], (20.0, 12.75));
    let h = 12.706 * 2.75;
    assert_eq!(band[19], (20.0, 12.75 - h, 12.75 + h));
    // Early on, the trailing mean covers the episodes so far: (1 + 2) / 2 for both.
    assert_eq!((mean[1], band[1]), ((2.0, 1.5), (2.0, 1.5, 1.5)));
    let (m, se) = mean_and_se(&[1.0, 2.0, 3.0, 4.0]);
    assert_eq!(m, 2.5);
    assert!((se - (5.0f64 / 3.0 / 4.0).sqrt()).abs() < 1e-12);
    assert_eq!(mean_and_se(&[7.0]), (7.0, 0.0));
}

/// A constructed curve: solved at episode 3, then the average falls back twice
/// (episodes 5 and 8), spends 3 of the 7 episodes after the solve below the threshold,
/// at worst 150 under it; the evaluation before the solve is left out.
#[test]
fn the_stability_measure_of_a_constructed_curve() {
    use super::after_solve::after_solve;
    let avgs = [
        500.0, 900.0, 950.0, 970.0, 940.0, 960.0, 980.0, 800.0, 930.0, 990.0,
    ];
    let curve = |solved: u64, avgs: &[f64], evals: &[(u64, f64)]| {
        let mut r = run(json!({}), 0, Some(solved), avgs.len() as u64);
        for (e, &a) in r.episodes.iter_mut().zip(avgs) {
            e.avg100 = a;
        }
        r.evals = evals
            .iter()
            .map(|&(total_steps, mean_return)| crate::runlog::EvalRow {
                total_steps,
                episode: 0,
                mean_return,
                std_return: 0.0,
                min_return: mean_return,
                max_return: mean_return,
                mean_length: 0.0,
            })
            .collect();
        r
    };
    // Episodes are 500 steps each: the solve at episode 3 is at step 1,500.
    let evals = [(1_000, 10.0), (1_500, 1_000.0), (3_500, 600.0)];
    let a = after_solve(&curve(3, &avgs, &evals), 950.0).unwrap();
    assert_eq!(a.episodes, 7);
    assert_eq!(a.fall_backs, 2);
    assert!((a.share_below - 3.0 / 7.0).abs() < 1e-12);
    assert_eq!(a.deepest, 150.0);
    assert_eq!(a.evals, Some((800.0, 600.0)));
    // Solved on the last episode: nothing after it.
    assert_eq!(after_solve(&curve(10, &avgs, &[]), 950.0), None);
    // Never below after the solve.
    let steady = after_solve(&curve(1, &[960.0, 970.0, 955.0], &[]), 950.0).unwrap();
    assert_eq!(
        (steady.fall_backs, steady.deepest, steady.evals),
        (0, 0.0, None)
    );
    // The table: medians over runs, with the lowest run mean and the lowest evaluation of
    // any run beside them (three runs: lows 600, 900, 950; means 800, 950, 975).
    let runs: Vec<RunData> = [
        (0, [(1_500, 1_000.0), (3_500, 600.0)]),
        (1, [(1_500, 1_000.0), (3_500, 900.0)]),
        (2, [(1_500, 1_000.0), (3_500, 950.0)]),
    ]
    .into_iter()
    .map(|(seed, evals)| {
        let mut r = curve(3, &avgs, &evals);
        r.config.insert("seed".into(), json!(seed));
        r.config.insert("replay".into(), json!("rank"));
        r
    })
    .collect();
    let mut md = String::new();
    super::after_solve::write_after_solve(&mut md, &group_runs(&runs));
    let row = md.lines().find(|l| l.starts_with("| PER, main |")).unwrap();
    assert!(row.ends_with("| 950 [800] | 900 [600] |"), "{row}");
}

/// The ablation table on constructed runs: the paired-by-seed column counts each seed
/// against the same seed of the reference, and proportional PER is read against PER's
/// main configuration.
#[test]
fn ablation_rows_are_paired_by_seed_against_their_reference() {
    let mut runs = Vec::new();
    let main = |replay: &str| {
        let mut c = config(replay, 10_000, 32, 0.01);
        c["alpha"] = json!(0.7);
        c["is_weights"] = json!(true);
        c
    };
    for seed in 0..4 {
        let mut per = run(main("rank"), seed, Some(500 + seed), 900);
        if let Some(s) = per.summary.as_mut() {
            s.best_avg100 = 900.0 + seed as f64;
        }
        runs.push(per);
        runs.push(run(main("uniform"), seed, None, 900));
        // IS weights off: sooner than PER's main in seeds 0 and 1, later in 2, and
        // unsolved in 3 (later than a solved run).
        let mut off = main("rank");
        off["is_weights"] = json!(false);
        let solved = [Some(400), Some(499), Some(600), None][seed as usize];
        runs.push(run(off, seed, solved, 900));
    }
    let mut proportional = main("proportional");
    proportional["alpha"] = json!(0.6);
    runs.push(run(proportional, 0, Some(450), 900));
    let groups = group_runs(&runs);
    let mut md = String::new();
    super::ablation::write_ablations(&mut md, &groups);
    let row = |label: &str| table_row(&md, label);
    let off = row("PER, no IS weights");
    assert_eq!(off[4], "PER, main");
    assert_eq!(off[7], "2 / 2 / 0 (1.000)");
    let prop = row("PER (proportional), α 0.6");
    assert_eq!(prop[4], "PER, main");
    assert_eq!(prop[7], "1 / 0 / 0 (1.000)");
    assert_eq!(row("PER, main")[7], "—");
    // Best averages: the constructed runs' are 900 + seed (PER main), median 901.5.
    assert_eq!(row("PER, main")[3], "901.5 [900.0 – 903.0]");
    // A seed run twice (two folders) is no pair: seed 3 of IS weights off again, solved
    // sooner this time, leaves the pairs of seeds 0–2 (2 sooner, 1 later).
    let mut off = main("rank");
    off["is_weights"] = json!(false);
    runs.push(run(off, 3, Some(300), 900));
    let groups = group_runs(&runs);
    let mut twice = String::new();
    super::ablation::write_ablations(&mut twice, &groups);
    let line = twice
        .lines()
        .find(|l| l.starts_with("| PER, no IS weights |"))
        .unwrap();
    assert_eq!(line.split('|').nth(8).unwrap().trim(), "2 / 1 / 0 (1.000)");
}

/// The evaluations without noise on constructed runs: a run's time is the step of its
/// first evaluation at the threshold (censored at its last evaluation when none is), its
/// share the fraction there (a NaN mean below); a run never evaluated is left out; PER is
/// compared with uniform by those times; a page of runs without evaluations has no such
/// section.
#[test]
fn noise_free_evaluations_are_timed_by_the_first_at_the_threshold() {
    use super::noise_free::{noise_free, write_noise_free};
    let evaluated = |replay: &str, seed: u64, returns: &[f64]| {
        let mut r = run(config(replay, 10_000, 32, 0.01), seed, None, 900);
        r.evals = returns
            .iter()
            .enumerate()
            .map(|(i, &mean_return)| crate::runlog::EvalRow {
                total_steps: 20_000 * (i as u64 + 1),
                episode: 0,
                mean_return,
                std_return: 0.0,
                min_return: mean_return,
                max_return: mean_return,
                mean_length: 0.0,
            })
            .collect();
        r
    };
    let late = evaluated("rank", 0, &[100.0, 949.9, 950.0, 400.0]);
    let (time, share) = noise_free(&late, 950.0).unwrap();
    assert_eq!((time.value, time.censored, share), (60_000.0, false, 0.25));
    // Never at the threshold: censored at its last evaluation, 80,000.
    let never = evaluated("rank", 1, &[100.0, 200.0, 300.0, 400.0]);
    let (time, share) = noise_free(&never, 950.0).unwrap();
    assert_eq!((time.value, time.censored, share), (80_000.0, true, 0.0));
    // Not evaluated, or not finished: no record.
    assert_eq!(noise_free(&evaluated("rank", 2, &[]), 950.0), None);
    let mut unfinished = evaluated("rank", 3, &[1000.0]);
    unfinished.summary = None;
    assert_eq!(noise_free(&unfinished, 950.0), None);
    // A NaN mean is below the threshold and counts in the share.
    let (time, share) = noise_free(&evaluated("uniform", 1, &[990.0, f64::NAN]), 950.0).unwrap();
    assert_eq!((time.value, share), (20_000.0, 0.5));

    let runs = vec![
        late,
        never,
        evaluated("rank", 2, &[]),
        evaluated("uniform", 0, &[1000.0, 1000.0]),
        evaluated("uniform", 1, &[990.0, f64::NAN]),
    ];
    let mut md = String::new();
    write_noise_free(&mut md, &group_runs(&runs));
    let cells = |label: &str| table_row(&md, label);
    let per = cells("PER, main");
    // Two of PER's three runs were evaluated.
    assert_eq!((per[1].as_str(), per[2].as_str()), ("2", "1 / 2"));
    // Type-7 quantiles between a time and a censored one are bounds (`stats`).
    assert_eq!(per[3], "> 70,000 [> 65,000 – > 75,000]");
    assert_eq!(per[5], "12.5% [0.0% – 25.0%]");
    // Neither evaluated run solved by its training average: censored at 450,000 steps.
    assert_eq!(per[6], "> 450,000");
    let uniform = cells("uniform, main");
    assert_eq!(uniform[2], "2 / 2");
    assert_eq!(uniform[3], "20,000 [20,000 – 20,000]");
    assert_eq!(uniform[4], "[20,000 – 20,000]");
    assert_eq!(uniform[5], "75.0% [50.0% – 100.0%]");
    // Both uniform runs first reach it at 20,000, before either PER run: P = 0, and with
    // 2 runs against 2 no p below 1/3.
    let main = cells("main");
    assert_eq!(main[1], "2, 2");
    assert_eq!(main[2], "0.00 [0.00 – 0.00]");
    assert_eq!(main[4], "0.333");
    assert_eq!((main[5].as_str(), main[6].as_str()), ("> 70,000", "20,000"));

    let mut none = String::new();
    write_noise_free(&mut none, &group_runs(&grid()));
    assert_eq!(none, "");
}
