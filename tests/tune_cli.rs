//! `crane-rl tune` as a user runs it, on tiny budgets: bad spaces and storage files refused
//! before any trial, a study killed with SIGKILL mid-trial and run again, and workers sharing
//! one study.

mod common;
use common::{bin, text, tiny_study as tiny, tmp, TINY_SPACE as SPACE};

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use crane_rl::store::db::Location;
use crane_rl::store::{Direction, Storage, TrialState};

/// (finished, numbers in order, states) of the study in `db`.
fn study(db: &Path, name: &str) -> (usize, Vec<u64>, Vec<TrialState>) {
    let mut s = Storage::open(&Location::Sqlite(db.to_path_buf())).unwrap();
    let id = s.study(name, Direction::Maximize).unwrap();
    let t = s.trials(id).unwrap();
    let finished = t.iter().filter(|t| t.state.is_finished_ok()).count();
    (
        finished,
        t.iter().map(|t| t.number).collect(),
        t.iter().map(|t| t.state).collect(),
    )
}

/// `crane-rl tune --trials 2 ARGS --config CFG --out OUT` must exit 2 with one line that
/// contains `want`, and write no study folder.
fn refused(cfg: &Path, args: &[&str], out: &Path, want: &str) {
    let o = bin()
        .args(["tune", "--trials", "2"])
        .args(args)
        .arg("--config")
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(2), "{want}: {}", text(&o));
    assert!(err.contains(want), "{want}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(!out.exists(), "{want}: something was written");
}

#[test]
fn bad_spaces_and_storage_files_are_refused_before_any_trial() {
    let dir = tmp("tune-bad");
    let cases = [
        ("\"ppo.gamma\" = { type = \"float\", low = 0.99, high = 0.9 }\n", "must be below high"),
        ("\"ppo.ent_coef\" = { type = \"float\", low = 0.0, high = 0.1, log = true }\n", "low > 0"),
        ("\"ppo.n_epochs\" = { type = \"int\", low = 1, high = 10, step = 4 }\n", "does not divide"),
        ("\"ppo.no_such_key\" = { type = \"float\", low = 0.1, high = 0.2 }\n", "no_such_key"),
        ("\"ppo.gamma\" = { type = \"float\", low = 0.9, high = 0.99 }\nppo.gamma = { type = \"float\", low = 0.9, high = 0.99 }\n", "duplicated key"),
        ("\"policy.actor_hidden\" = { type = \"categorical\", choices = [] }\n", "choices is empty"),
    ];
    for (i, (params, want)) in cases.iter().enumerate() {
        let out = dir.join(format!("study{i}"));
        refused(&tiny(&dir, params), &[], &out, want);
    }
    // A misspelt [tune] beside its [tune.params] is named, not blamed on the [tune] it emptied.
    let cfg = tiny(&dir, SPACE);
    let body = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, body.replace("[tune]\n", "[tunez]\n")).unwrap();
    refused(&cfg, &[], &dir.join("tunez-study"), "unknown field `tunez`");
    // A training fault that a --set mends does not hide the [tune] one.
    let cfg = tiny(&dir, SPACE);
    let body = std::fs::read_to_string(&cfg).unwrap();
    let body = body.replace("[ppo]\n", "[ppo]\ngamma = 1.5\n");
    std::fs::write(&cfg, body.replace("\"return_mean\"", "\"return_men\"")).unwrap();
    let set = ["--set", "ppo.gamma=0.99"];
    refused(&cfg, &set, &dir.join("metric-study"), "[tune] metric");
    let junk = dir.join("junk.db");
    std::fs::write(
        &junk,
        "this is not an SQLite database, it is a text file of some length",
    )
    .unwrap();
    let cfg = tiny(&dir, SPACE);
    let storage = ["--storage", junk.to_str().unwrap()];
    refused(
        &cfg,
        &storage,
        &dir.join("junk-study"),
        "not an Optuna study",
    );
    // --set reaches the training config only; a [tune] key says where the budget is set.
    let set = ["--set", "tune.total_timesteps=512"];
    let want = "--set train.total_timesteps=N";
    refused(&cfg, &set, &dir.join("set-study"), want);
}

#[test]
fn a_killed_study_run_again_reaches_exactly_the_requested_trials() {
    let dir = tmp("tune-kill");
    // Trials four times the usual budget, so that one lasts long past the moment it is seen.
    let cfg = tiny(&dir, SPACE);
    let base = std::fs::read_to_string(&cfg).unwrap();
    assert!(base.contains("total_timesteps = 4096"), "{base}");
    std::fs::write(
        &cfg,
        base.replace("total_timesteps = 4096", "total_timesteps = 16384"),
    )
    .unwrap();
    let out = dir.join("study");
    let cmd = |trials: &str| {
        let mut c = bin();
        c.args(["tune", "--trials", trials, "--study", "s", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out);
        c
    };
    let mut child = cmd("4")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it while trial 1 trains: at once when its log appears (a wait after it let the
    // trials finish first on a fast machine).
    let t0 = Instant::now();
    while !out.join("trials/0001/progress.csv").exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "trial 1 never started"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let (done, _, states) = study(&out.join("study.db"), "s");
    assert_eq!(states.last(), Some(&TrialState::Running), "{states:?}");
    assert!(done < 4);
    let o = cmd("4").output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("marked FAIL and re-queued"), "{stdout}");
    let (done, numbers, states) = study(&out.join("study.db"), "s");
    assert_eq!(done, 4, "{states:?}");
    assert_eq!(numbers, (0..numbers.len() as u64).collect::<Vec<_>>());
    assert_eq!(states.iter().filter(|s| **s == TrialState::Fail).count(), 1);
    assert!(!states.contains(&TrialState::Running));
    // The same command again adds nothing.
    let o = cmd("4").output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(study(&out.join("study.db"), "s").1, numbers);
    for f in ["trials.csv", "best-1.toml", "best-2.toml", "best-3.toml"] {
        assert!(out.join(f).exists(), "{f}");
    }
    let csv = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    assert_eq!(csv.lines().count(), numbers.len() + 1);
    assert!(csv.starts_with("number,state,value,ppo.actor_lr,ppo.batch_size,"));
    // A best trial is a ready-to-train config with the file's own budget.
    let best = std::fs::read_to_string(out.join("best-1.toml")).unwrap();
    assert!(best.contains("total_timesteps = 100000"), "{best}");
    assert!(!best.contains("[tune]"));
}

#[test]
fn workers_share_one_study() {
    let dir = tmp("tune-jobs");
    let cfg = tiny(&dir, SPACE);
    let out = dir.join("study");
    let o = bin()
        .args([
            "tune", "--trials", "5", "--jobs", "2", "--study", "j", "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let (done, numbers, states) = study(&out.join("study.db"), "j");
    assert_eq!(done, 5, "{states:?}");
    assert_eq!(numbers, (0..5).collect::<Vec<_>>());
    let lines = String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter(|l| l.starts_with("trial "))
        .count();
    assert_eq!(lines, 5);
}

#[test]
fn a_study_holds_tune_trials_or_sweep_runs_never_both() {
    let dir = tmp("tune-mixed");
    let cfg = tiny(&dir, SPACE);
    let train_only = dir.join("train.toml");
    let text_cfg = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&train_only, text_cfg.split("[tune]").next().unwrap()).unwrap();
    let db = dir.join("study.db");
    let tune = |study: &str| {
        bin()
            .args(["tune", "--trials", "1", "--study", study, "--config"])
            .arg(&cfg)
            .arg("--storage")
            .arg(&db)
            .arg("--out")
            .arg(dir.join(format!("tune-{study}")))
            .output()
            .unwrap()
    };
    let sweep = |study: &str| {
        bin()
            .args(["eval", "--seeds", "1", "--episodes", "1", "--jobs", "1"])
            .args(["--set", "train.total_timesteps=512", "--study", study])
            .arg("--config")
            .arg(&train_only)
            .arg("--storage")
            .arg(&db)
            .arg("--out")
            .arg(dir.join(format!("sweep-{study}")))
            .output()
            .unwrap()
    };
    let o = tune("t");
    assert!(o.status.success(), "{}", text(&o));
    let o = sweep("s");
    assert!(o.status.success(), "{}", text(&o));
    for (o, want) in [
        (sweep("t"), "not sweep runs"),
        (tune("s"), "holds the runs of a sweep"),
    ] {
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(want), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    }
    assert!(
        !dir.join("sweep-t").exists(),
        "the refused sweep wrote its folder"
    );
}

#[test]
fn a_missing_required_flag_is_named_on_the_one_line() {
    for (args, want) in [
        (vec!["tune"], "--config"),
        (
            vec![
                "eval",
                "--config",
                "configs/lunar-gaussian.toml",
                "--storage",
                "x.db",
            ],
            "--study",
        ),
    ] {
        let o = bin()
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains("not provided") && err.contains(want), "{err}");
    }
}

/// A study stays with the space it was sampled from: run again with other bounds it is refused
/// before any trial, the file untouched (it used to run trials, then fail writing the best
/// configs). A bad `--enqueue` file makes no study file, and a worker neither makes a study
/// file nor adds a mistyped study to one.
#[test]
fn a_study_keeps_its_space_and_refused_input_writes_no_study() {
    let dir = tmp("tune-space");
    let out = dir.join("study");
    let run = |cfg: &Path, trials: &str| {
        bin()
            .args(["tune", "--trials", trials, "--config"])
            .arg(cfg)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = run(&tiny(&dir, SPACE), "1");
    assert!(o.status.success(), "{}", text(&o));
    let db = out.join("study.db");
    let before = std::fs::read(&db).unwrap();
    let narrower = SPACE.replace("low = 1e-5", "low = 1e-4");
    let wider = format!("{SPACE}\"ppo.n_epochs\" = {{ type = \"int\", low = 1, high = 2 }}\n");
    for (space, needle) in [
        (narrower.as_str(), "has `ppo.actor_lr` as"),
        (wider.as_str(), "has no `ppo.n_epochs`"),
    ] {
        let o = run(&tiny(&dir, space), "2");
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(
            err.contains("another search space") && err.contains(needle),
            "{err}"
        );
        assert!(
            std::fs::read(&db).unwrap() == before,
            "the refused tune wrote"
        );
    }
    // An enqueued value outside the space: refused before the study file is made.
    let enq = dir.join("enqueue.toml");
    std::fs::write(&enq, "\"ppo.actor_lr\" = 5.0\n").unwrap();
    let fresh = dir.join("fresh");
    let o = bin()
        .args(["tune", "--trials", "1", "--config"])
        .arg(tiny(&dir, SPACE))
        .arg("--enqueue")
        .arg(&enq)
        .arg("--out")
        .arg(&fresh)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("outside the search space"));
    assert!(!fresh.exists(), "a refused --enqueue made {fresh:?}");
    // A worker: a mistyped study, then a study file that does not exist.
    let missing = dir.join("missing.db");
    for (storage, study, needle) in [
        (&db, "no-such-study", "no study `no-such-study`"),
        (&missing, "tiny", "no such study file"),
    ] {
        let o = bin()
            .args(["worker", "--storage"])
            .arg(storage)
            .args(["--study", study])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(err.contains(needle), "{err}");
    }
    assert!(std::fs::read(&db).unwrap() == before, "the worker wrote");
    assert!(!missing.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn study_names_with_quotes_semicolons_and_comments_reach_sql_only_as_parameters() {
    let dir = tmp("tune-sql-names");
    let cfg = tiny(&dir, SPACE);
    let db = dir.join("study.db");
    let name = "a'b\"c; DROP TABLE trials; -- d";
    let o = bin()
        .args([
            "tune",
            "--trials",
            "1",
            "--study",
            name,
            "--set",
            "train.total_timesteps=512",
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--storage")
        .arg(&db)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let (finished, _, _) = study(&db, name);
    assert_eq!(finished, 1);
    let s = Storage::open(&Location::Sqlite(db.clone())).unwrap();
    assert!(s.has_study(name).unwrap());
    assert!(!s.has_study("a").unwrap());
}

/// With `seeds_per_trial = 2` each trial trains the config's seed and the next one, in
/// `trials/NNNN/seedK`, and its value is the mean of their final metrics (kept per seed in
/// the trial's `seed_values`); the pruner's intermediate values are the first seed's.
#[test]
fn a_trial_over_several_seeds_scores_their_mean() {
    let dir = tmp("tune-seeds");
    let cfg = tiny(&dir, SPACE);
    let base = std::fs::read_to_string(&cfg).unwrap();
    let text_cfg = base.replace("[tune]\n", "[tune]\nseeds_per_trial = 2\n");
    std::fs::write(&cfg, text_cfg).unwrap();
    let out = dir.join("study");
    let o = bin()
        .args(["tune", "--trials", "2", "--study", "s", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let final_return = |run: &Path| -> f64 {
        let csv = std::fs::read_to_string(run.join("eval.csv")).unwrap();
        let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
        let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
        assert_eq!(last[col("final")], "1", "{csv}");
        last[col("return_mean")].parse().unwrap()
    };
    let mut s = Storage::open(&Location::Sqlite(out.join("study.db"))).unwrap();
    let id = s.study("s", Direction::Maximize).unwrap();
    let trials = s.trials(id).unwrap();
    assert_eq!(trials.len(), 2);
    for t in &trials {
        assert_eq!(t.state, TrialState::Complete, "{t:?}");
        let trial = out.join(format!("trials/{:04}", t.number));
        let per_seed = [
            final_return(&trial.join("seed0")),
            final_return(&trial.join("seed1")),
        ];
        assert_ne!(per_seed[0], per_seed[1], "two seeds, two runs");
        let value = t.value.unwrap();
        assert!(
            (value - (per_seed[0] + per_seed[1]) / 2.0).abs() < 1e-9,
            "{value} {per_seed:?}"
        );
        let kept: Vec<f64> = t.user_attrs["seed_values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(kept, per_seed);
        assert!(
            !t.intermediate.is_empty(),
            "the first seed reports to the pruner"
        );
        assert!(!trial.join("seed2").exists());
    }
}
