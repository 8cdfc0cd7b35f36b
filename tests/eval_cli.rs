//! `crane-rl eval` as a user runs it: a small sweep with its swap test, a sweep killed and
//! rerun (finished seeds untouched, nothing trained twice), a corrupt run named while the
//! others are scored, `--run` on existing folders, and bad input.

mod common;
use common::{bin, text, tmp};

use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};

/// A tiny LunarLander config: 4 updates of 512 steps, validation every 1024.
fn tiny_config(dir: &Path) -> PathBuf {
    let p = dir.join("tiny.toml");
    std::fs::write(
        &p,
        "[env]\nid = \"lunar\"\n\n[policy]\ndistribution = \"gaussian\"\nactor_hidden = [16, 16]\n\
         critic_hidden = [16, 16]\n\n[ppo]\nn_envs = 4\nn_steps = 128\nbatch_size = 128\nn_epochs = 1\n\n\
         [train]\ntotal_timesteps = 2048\neval_freq = 1024\neval_episodes = 2\n\
         final_eval_episodes = 2\ncheckpoint_every = 1\n",
    )
    .unwrap();
    p
}

fn eval(cfg: &Path, out: &Path, extra: &[&str]) -> Output {
    bin()
        .args(["eval", "--no-progress", "--episodes", "3", "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

#[test]
fn a_sweep_trains_every_seed_and_scores_both_models_in_both_modes() {
    let dir = tmp("eval-sweep");
    let cfg = tiny_config(&dir);
    let out = dir.join("sw");
    let o = eval(&cfg, &out, &["--seeds", "3", "--swap", "beta"]);
    assert!(o.status.success(), "{}", text(&o));
    for v in ["base", "swap-beta"] {
        for s in 0..3 {
            let run = out.join(v).join(format!("seed{s}"));
            assert!(run.join("model.safetensors").exists(), "{}", run.display());
            let t = csv_rows(&run.join("test_episodes.csv"));
            // 2 models × 2 modes × 3 episodes, on the test seeds 2e9 + j.
            assert_eq!(t.len(), 1 + 12);
            assert!(t[1..].iter().all(|r| r[4].starts_with("200000000")));
            assert!(t[1..].iter().all(|r| r[2]
                == if r[1] == "stochastic" {
                    "sample"
                } else {
                    "mean"
                }));
            // The action histograms count every step of those episodes, per action dimension.
            let h = csv_rows(&run.join("test_actions.csv"));
            assert_eq!(h.len(), 1 + 2 * 2 * 2 * 40);
            let steps = |model: &str, mode: &str| -> u64 {
                t[1..]
                    .iter()
                    .filter(|r| r[0] == model && r[1] == mode)
                    .map(|r| r[6].parse::<u64>().unwrap())
                    .sum()
            };
            for (model, mode) in [("final", "deterministic"), ("best", "stochastic")] {
                for dim in ["0", "1"] {
                    let counted: u64 = h[1..]
                        .iter()
                        .filter(|r| r[0] == model && r[1] == mode && r[3] == dim)
                        .map(|r| r[7].parse::<u64>().unwrap())
                        .sum();
                    assert_eq!(counted, steps(model, mode));
                }
            }
        }
    }
    let swap_cfg = std::fs::read_to_string(out.join("swap-beta/seed1/config.toml")).unwrap();
    assert!(swap_cfg.contains("distribution = \"beta\"") && swap_cfg.contains("seed = 1"));
    // runs.csv: 2 variants × 3 seeds × 2 models × 2 modes; episodes.csv every episode.
    assert_eq!(csv_rows(&out.join("runs.csv")).len(), 1 + 24);
    assert_eq!(csv_rows(&out.join("episodes.csv")).len(), 1 + 72);
    // summary.csv: the mean of a metric over seeds is the mean of the runs' values.
    let runs = csv_rows(&out.join("runs.csv"));
    let col = |name: &str| runs[0].iter().position(|h| h == name).unwrap();
    let picked: Vec<f64> = runs[1..]
        .iter()
        .filter(|r| r[0] == "base" && r[4] == "final" && r[5] == "deterministic")
        .map(|r| r[col("return_mean")].parse().unwrap())
        .collect();
    assert_eq!(picked.len(), 3);
    let summary = csv_rows(&out.join("summary.csv"));
    let row = summary
        .iter()
        .find(|r| {
            r[0] == "base" && r[3] == "final" && r[4] == "deterministic" && r[6] == "return_mean"
        })
        .unwrap();
    let mean: f64 = row[8].parse().unwrap();
    assert!((mean - picked.iter().sum::<f64>() / 3.0).abs() < 1e-9);
    assert_eq!(row[7], "3");
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("swap-beta (beta, lunar): best model, stochastic actions (sample)"));
    report_renders_the_best_and_median_seeds(&out, &dir.join("report"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `report` on the real sweep replays the first test episode of the best and the median seed
/// of each variant: the replay is the very episode `eval` scored (same return and length).
fn report_renders_the_best_and_median_seeds(sweep: &Path, report: &Path) {
    let o = bin()
        .arg("report")
        .arg(sweep)
        .arg("--out")
        .arg(report)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let index = std::fs::read_to_string(report.join("index.md")).unwrap();
    assert!(report.join("figures/lunar-action-histograms.png").exists());
    for v in ["base", "swap-beta"] {
        let mut scored: Vec<(f64, u64)> = (0..3)
            .map(|s| {
                let t = csv_rows(&sweep.join(v).join(format!("seed{s}/test_episodes.csv")));
                let r: Vec<f64> = t[1..]
                    .iter()
                    .filter(|r| r[0] == "final" && r[1] == "deterministic")
                    .map(|r| r[5].parse().unwrap())
                    .collect();
                (r.iter().sum::<f64>() / r.len() as f64, s)
            })
            .collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
        for (which, seed) in [("best", scored[2].1), ("median", scored[1].1)] {
            let dist = if v == "base" { "gaussian" } else { "beta" };
            let gif = format!(
                "episodes/lunar-{}-{dist}-{v}-seed{seed}.gif",
                usize::from(v != "base")
            );
            let bytes = std::fs::read(report.join(&gif)).unwrap_or_else(|e| panic!("{gif}: {e}"));
            assert!(bytes.starts_with(b"GIF89a"), "{gif}");
            let t = csv_rows(&sweep.join(v).join(format!("seed{seed}/test_episodes.csv")));
            let first = t[1..]
                .iter()
                .find(|r| r[0] == "final" && r[1] == "deterministic" && r[3] == "0")
                .unwrap();
            let ret: f64 = first[5].parse().unwrap();
            let caption = index
                .lines()
                .find(|l| l.contains(&format!("{which} seed ({seed},")) && l.contains(dist))
                .unwrap_or_else(|| panic!("no caption for {v} {which} seed {seed}:\n{index}"));
            assert!(
                caption.contains(&format!("{} steps, return {ret:.1}", first[6])),
                "{caption} vs return {ret} length {}",
                first[6]
            );
        }
    }
}

fn modified(p: &Path) -> std::time::SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

#[test]
fn a_killed_sweep_resumes_without_retraining_finished_seeds() {
    let dir = tmp("eval-kill");
    let cfg = tiny_config(&dir);
    let out = dir.join("sw");
    let mut child = bin()
        .args([
            "eval",
            "--no-progress",
            "--episodes",
            "3",
            "--jobs",
            "1",
            "--seeds",
            "4",
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let first = out.join("base/seed0");
    let t0 = Instant::now();
    while !first.join("test_episodes.csv").exists() && t0.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    // Let the next seed get under way, then kill -9.
    std::thread::sleep(Duration::from_millis(300));
    child.kill().unwrap();
    child.wait().unwrap();
    let kept = [
        "model.safetensors",
        "progress.csv",
        "eval.csv",
        "test_episodes.csv",
    ]
    .map(|f| {
        let p = first.join(f);
        (std::fs::read(&p).unwrap(), modified(&p))
    });
    let o = eval(&cfg, &out, &["--seeds", "4"]);
    assert!(o.status.success(), "{}", text(&o));
    for (f, (bytes, time)) in [
        "model.safetensors",
        "progress.csv",
        "eval.csv",
        "test_episodes.csv",
    ]
    .iter()
    .zip(&kept)
    {
        let p = first.join(f);
        assert_eq!(&std::fs::read(&p).unwrap(), bytes, "{f} changed");
        assert_eq!(&modified(&p), time, "{f} rewritten");
    }
    // Every seed trained exactly once: 4 updates each, no doubled rows.
    for s in 0..4 {
        let p = out.join(format!("base/seed{s}/progress.csv"));
        assert_eq!(csv_rows(&p).len(), 1 + 4, "{}", p.display());
    }
    assert_eq!(csv_rows(&out.join("runs.csv")).len(), 1 + 16);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A damaged run folder is bad input: the others are still trained and scored, but the summary
/// files are left as they were (exit code 2) until it is fixed.
#[test]
fn a_corrupt_run_is_named_while_the_others_are_scored() {
    let dir = tmp("eval-corrupt");
    let cfg = tiny_config(&dir);
    let out = dir.join("sw");
    assert!(eval(&cfg, &out, &["--seeds", "1"]).status.success());
    // Seed 1 is "killed" with a damaged checkpoint.
    let bad = out.join("base/seed1");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::copy(out.join("base/seed0/config.toml"), bad.join("config.toml")).unwrap();
    let text1 = std::fs::read_to_string(bad.join("config.toml"))
        .unwrap()
        .replace("seed = 0", "seed = 1");
    std::fs::write(bad.join("config.toml"), text1).unwrap();
    std::fs::write(bad.join("checkpoint.safetensors"), b"not a checkpoint").unwrap();
    let summaries = || {
        ["runs.csv", "summary.csv", "summary.md", "episodes.csv"]
            .map(|name| std::fs::read(out.join(name)).unwrap())
    };
    let before = summaries();
    let o = eval(&cfg, &out, &["--seeds", "3"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    let last = err.lines().last().unwrap_or("");
    assert!(
        last.contains("1 of 3 runs were refused")
            && last.contains("seed1")
            && last.contains("not rewritten"),
        "{err}"
    );
    assert!(out.join("base/seed2/test_episodes.csv").exists());
    let after = summaries();
    assert!(before == after, "the summary files were rewritten");
    // Fixed (the damaged folder removed), the sweep trains seed 1 and sums up all three.
    std::fs::remove_dir_all(&bad).unwrap();
    let o = eval(&cfg, &out, &["--seeds", "3"]);
    assert!(o.status.success(), "{}", text(&o));
    let runs = csv_rows(&out.join("runs.csv"));
    let seeds: std::collections::BTreeSet<&str> = runs[1..].iter().map(|r| r[3].as_str()).collect();
    assert_eq!(seeds.into_iter().collect::<Vec<_>>(), ["0", "1", "2"]);
    // A log cell that is not a number is refused, not summed up as NaN.
    let progress = out.join("base/seed0/progress.csv");
    let log = std::fs::read_to_string(&progress).unwrap();
    let kl = log
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == "approx_kl");
    let damaged: Vec<String> = log
        .lines()
        .enumerate()
        .map(|(i, l)| {
            let mut cells: Vec<&str> = l.split(',').collect();
            if i == 1 {
                cells[kl.unwrap()] = "garbage";
            }
            cells.join(",")
        })
        .collect();
    std::fs::write(&progress, damaged.join("\n") + "\n").unwrap();
    let before = summaries();
    let o = eval(&cfg, &out, &["--seeds", "3"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("progress.csv: line 2: `approx_kl` is not a number"),
        "{err}"
    );
    let after = summaries();
    assert!(before == after, "the summary files were rewritten");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn existing_runs_are_scored_with_run() {
    let dir = tmp("eval-runs");
    let cfg = tiny_config(&dir);
    let out = dir.join("sw");
    assert!(eval(&cfg, &out, &["--seeds", "2"]).status.success());
    let scored = dir.join("scored");
    let o = bin()
        .args(["eval", "--no-progress", "--episodes", "2", "--run"])
        .arg(out.join("base/seed0"))
        .arg(out.join("base/seed1"))
        .arg("--out")
        .arg(&scored)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let runs = csv_rows(&scored.join("runs.csv"));
    assert_eq!(runs.len(), 1 + 8);
    assert!(runs[1..].iter().all(|r| r[0] == "gaussian"));
    // Another deterministic action rescores: the rows say which one was taken.
    let o = bin()
        .args([
            "eval",
            "--no-progress",
            "--episodes",
            "2",
            "--deterministic",
            "median",
        ])
        .arg("--run")
        .arg(out.join("base/seed0"))
        .arg("--out")
        .arg(&scored)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let runs = csv_rows(&scored.join("runs.csv"));
    let actions: std::collections::BTreeSet<&str> =
        runs[1..].iter().map(|r| r[6].as_str()).collect();
    assert_eq!(
        actions.into_iter().collect::<Vec<_>>(),
        ["median", "sample"]
    );
    let o = bin()
        .args(["eval", "--deterministic", "average", "--run"])
        .arg(out.join("base/seed0"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    // Refused with one line, nothing rewritten: a folder given twice (it would count as two
    // seeds), a --config sweep's folder as --out (its summary would be replaced), and flags
    // that only a --config sweep reads.
    let seed0 = out.join("base/seed0");
    let again = out.join("base/../base/seed0");
    let before = std::fs::read(out.join("runs.csv")).unwrap();
    let cases: [(Vec<&std::ffi::OsStr>, &str); 4] = [
        (vec![seed0.as_os_str(), again.as_os_str()], "given twice"),
        (
            vec![seed0.as_os_str(), "--out".as_ref(), out.as_os_str()],
            "sweep.toml",
        ),
        (
            vec![seed0.as_os_str(), "--swap".as_ref(), "beta".as_ref()],
            "--swap",
        ),
        (
            vec![
                seed0.as_os_str(),
                "--set".as_ref(),
                "ppo.gamma=0.9".as_ref(),
            ],
            "--set",
        ),
    ];
    for (args, needle) in cases {
        let o = bin()
            .args(["eval", "--no-progress", "--run"])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(std::fs::read(out.join("runs.csv")).unwrap() == before);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_sweep_input_is_refused_with_one_line_and_nothing_written() {
    let dir = tmp("eval-bad");
    let cfg = tiny_config(&dir);
    for (args, needle) in [
        (vec!["--seeds", "x"], "--seeds x"),
        (vec!["--seeds", "2,2"], "seed 2 twice"),
        (vec!["--swap", "cauchy"], "--swap cauchy"),
        (vec!["--swap", "gaussian"], "already uses gaussian"),
        (vec!["--jobs", "0"], "--jobs 0"),
        (vec!["--episodes", "0"], "--episodes 0"),
        (vec!["--set", "ppo.gamma=2"], "gamma"),
    ] {
        let out = dir.join("never");
        let o = bin()
            .args(["eval", "--no-progress", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    // A folder holding another sweep is refused, and its sweep.toml kept.
    let out = dir.join("sw");
    assert!(eval(&cfg, &out, &["--seeds", "1"]).status.success());
    let before = std::fs::read(out.join("sweep.toml")).unwrap();
    let o = eval(&cfg, &out, &["--seeds", "1", "--set", "ppo.gamma=0.9"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("another config"));
    assert_eq!(std::fs::read(out.join("sweep.toml")).unwrap(), before);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A seed's run folder trained under another config than the sweep's (edited after the
/// sweep, or copied in) is refused on a re-run with one line naming it and the first line that
/// differs, exit code 2, and the sweep's files as they were: its scores used to be reused.
#[test]
fn a_run_folder_of_another_config_is_refused_not_reused() {
    let dir = tmp("eval-other-config");
    let cfg = tiny_config(&dir);
    let out = dir.join("sw");
    assert!(eval(&cfg, &out, &["--seeds", "1"]).status.success());
    let run_cfg = out.join("base/seed0/config.toml");
    let text0 = std::fs::read_to_string(&run_cfg).unwrap();
    assert!(text0.contains("n_epochs = 1"), "{text0}");
    std::fs::write(&run_cfg, text0.replace("n_epochs = 1", "n_epochs = 3")).unwrap();
    let before = std::fs::read(out.join("runs.csv")).unwrap();
    let o = eval(&cfg, &out, &["--seeds", "1"]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains("seed0/config.toml") && err.contains("`n_epochs = 3` there"),
        "{err}"
    );
    assert!(std::fs::read(out.join("runs.csv")).unwrap() == before);
    // Refused with more seeds, it does not add them to sweep.toml either.
    let spec = std::fs::read(out.join("sweep.toml")).unwrap();
    assert_eq!(eval(&cfg, &out, &["--seeds", "3"]).status.code(), Some(2));
    assert!(std::fs::read(out.join("sweep.toml")).unwrap() == spec);
    assert!(!out.join("base/seed1").exists());
    // The same damaged folder through a study (`--storage`): refused the same way, exit 2,
    // the summary files as they were.
    std::fs::write(&run_cfg, &text0).unwrap();
    std::fs::write(out.join("base/seed0/model.safetensors"), b"junk").unwrap();
    std::fs::write(out.join("base/seed0/checkpoint.safetensors"), b"junk").unwrap();
    std::fs::remove_file(out.join("base/seed0/test_episodes.csv")).unwrap();
    let db = dir.join("study.db");
    let o = eval(
        &cfg,
        &out,
        &[
            "--seeds",
            "1",
            "--storage",
            db.to_str().unwrap(),
            "--study",
            "s",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        err.contains("were refused") && err.contains("seed0"),
        "{err}"
    );
    assert!(std::fs::read(out.join("runs.csv")).unwrap() == before);
    std::fs::remove_dir_all(&dir).unwrap();
}
