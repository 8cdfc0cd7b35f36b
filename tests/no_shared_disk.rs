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

/// A worker started on a sweep study that exists but holds no run yet (its sweeper has made it
/// and not yet enqueued, or, here, Optuna made it) waits for the runs instead of finding
/// nothing to do and leaving the sweeper waiting forever.
#[test]
fn a_worker_on_a_study_not_yet_filled_waits_for_its_runs() {
    let Ok(py) = std::env::var("CRANE_RL_OPTUNA_PYTHON") else {
        eprintln!("skipped: set CRANE_RL_OPTUNA_PYTHON (Optuna makes the empty study)");
        return;
    };
    let dir = tmp("early-worker");
    let study = dir.join("study.db");
    let o = std::process::Command::new(py)
        .args([
            "-c",
            "import optuna, sys; optuna.create_study(study_name='early', storage='sqlite:///' + sys.argv[1], direction='maximize')",
        ])
        .arg(&study)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        "[env]\nid = \"lunar\"\n\n[policy]\ndistribution = \"gaussian\"\nactor_hidden = [16, 16]\n\
         critic_hidden = [16, 16]\n\n[ppo]\nn_envs = 4\nn_steps = 128\nbatch_size = 128\nn_epochs = 1\n\n\
         [train]\ntotal_timesteps = 1024\neval_freq = 0\nfinal_eval_episodes = 2\n",
    )
    .unwrap();
    let home = dir.join("w");
    std::fs::create_dir_all(&home).unwrap();
    let mut worker = bin()
        .current_dir(&home)
        .args(["worker", "--study", "early", "--jobs", "1", "--storage"])
        .arg(&study)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    assert!(
        worker.try_wait().unwrap().is_none(),
        "the worker left an empty study at once"
    );
    let host = bin()
        .args(["eval", "--no-progress", "--episodes", "2", "--seeds", "2"])
        .args(["--study", "early", "--artifacts", "study", "--jobs", "0"])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("host"))
        .arg("--storage")
        .arg(&study)
        .output()
        .unwrap();
    assert!(host.status.success(), "{}", text(&host));
    let w = worker.wait_with_output().unwrap();
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    assert!(dir.join("host").join("runs.csv").is_file());
}
