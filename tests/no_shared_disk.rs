//! A sweep whose workers share no disk (`eval --artifacts study`): the study carries the
//! sweep's description to the workers and their finished runs back to the sweeper. The same
//! flow against PostgreSQL is in tests/postgres.rs; a damaged or cut-short file is refused
//! in the library's tests (src/tune/artifacts.rs).

mod common;
use common::{bin, text, tmp};

#[test]
fn a_sweep_with_workers_in_separate_folders_equals_the_same_sweep_on_one_host() {
    let dir = tmp("far-sqlite");
    let study = dir.join("study.db");
    common::sweep_without_a_shared_disk(study.to_str().unwrap(), &dir, 10);
    // Optuna reads the study beside the artifact table: every run a COMPLETE trial.
    let Ok(py) = std::env::var("CRANE_RL_OPTUNA_PYTHON") else {
        eprintln!("skipped the Optuna check: set CRANE_RL_OPTUNA_PYTHON");
        return;
    };
    let o = std::process::Command::new(py)
        .args([
            "-c",
            "import optuna, sys; s = optuna.load_study(study_name='far', storage='sqlite:///' + sys.argv[1]); print(sorted({t.state.name for t in s.trials}), len(s.trials))",
        ])
        .arg(&study)
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        "['COMPLETE'] 10",
        "{}",
        text(&o)
    );
}

#[test]
fn artifacts_need_a_study_and_a_known_place() {
    let dir = tmp("far-bad");
    let o = bin()
        .args([
            "eval",
            "--seeds",
            "2",
            "--artifacts",
            "study",
            "--config",
            "configs/lunar-gaussian.toml",
        ])
        .arg("--out")
        .arg(dir.join("x"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let o = bin()
        .args([
            "eval",
            "--seeds",
            "2",
            "--artifacts",
            "nfs",
            "--config",
            "configs/lunar-gaussian.toml",
        ])
        .args(["--storage"])
        .arg(dir.join("s.db"))
        .args(["--study", "s", "--out"])
        .arg(dir.join("x"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--artifacts nfs"), "{}", text(&o));
    assert!(!dir.join("x").exists() && !dir.join("s.db").exists());
}
