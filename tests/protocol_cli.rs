//! `crane-rl protocol` as a user runs it, on a tiny LunarLander pair: the whole protocol
//! (tune, retrain with a swap, report) run, run again (nothing redone), `--status`, a changed
//! protocol refused until its stage is discarded, a folder published without its models and
//! trial folders continued elsewhere, and bad protocol files refused.

mod common;
use common::{bin, files_under, text, tmp};

use std::path::{Path, PathBuf};
use std::process::Output;

/// A tune config whose trials and retrains train 1,024 LunarLander steps; its few trials are
/// all the sampler's seeded random start-up ones, so they are the same points whichever host
/// or worker takes them.
fn tiny_pair(dir: &Path) -> PathBuf {
    let p = dir.join("tiny.toml");
    std::fs::write(
        &p,
        "[env]\nid = \"lunar\"\n\n[policy]\ndistribution = \"gaussian\"\nactor_hidden = [16, 16]\n\
         critic_hidden = [16, 16]\n\n[ppo]\nn_envs = 4\nn_steps = 128\nbatch_size = 128\nn_epochs = 1\n\n\
         [train]\ntotal_timesteps = 1024\neval_freq = 512\neval_episodes = 1\n\
         final_eval_episodes = 1\ncheckpoint_every = 1\n\n\
         [tune]\nmetric = \"return_mean\"\ntotal_timesteps = 1024\nn_startup_trials = 5\n\n\
         [tune.params]\n\"ppo.actor_lr\" = { type = \"float\", low = 1e-5, high = 1e-3, log = true }\n",
    )
    .unwrap();
    p
}

/// A protocol of the tiny pair: 3 trials, the top 2 on seeds 0 and 1 with a Kumaraswamy swap.
fn tiny_protocol(dir: &Path, seeds: &str) -> PathBuf {
    tiny_pair(dir);
    let p = dir.join("protocol.toml");
    std::fs::write(
        &p,
        format!(
            "pairs = [\"tiny.toml\"]\ntrials = 3\ntop = 2\nseeds = {seeds}\nepisodes = 2\n\n\
             [[swaps]]\npair = \"tiny\"\nfamily = \"kumaraswamy\"\n"
        ),
    )
    .unwrap();
    p
}

fn protocol(cfg: &Path, out: &Path, extra: &[&str]) -> Output {
    bin()
        .args(["protocol", "--jobs", "2", "--no-episodes", "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn modified(p: &Path) -> std::time::SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

/// Every file under `dir` with its contents, for before/after comparisons.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    files_under(dir)
        .into_iter()
        .map(|p| {
            let bytes = std::fs::read(&p).unwrap();
            (p, bytes)
        })
        .collect()
}

#[test]
fn the_protocol_runs_every_stage_and_a_rerun_redoes_nothing() {
    let dir = tmp("protocol-run");
    let cfg = tiny_protocol(&dir, "[0, 1]");
    let out = dir.join("p");
    let o = protocol(&cfg, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("tune tiny: trial 2"), "{err}");
    assert!(err.contains("[8/8 runs"), "{err}");
    for f in ["study.db", "trials.csv", "best-1.toml", "best-2.toml"] {
        assert!(out.join("tune/tiny").join(f).exists(), "{f}");
    }
    for rank in 1..=2 {
        let sweep = out.join(format!("retrain/tiny-{rank}"));
        let runs = std::fs::read_to_string(sweep.join("runs.csv")).unwrap();
        // 2 variants × 2 seeds × 2 models × 2 modes.
        assert_eq!(runs.lines().count(), 1 + 16, "{runs}");
        assert!(runs.contains("swap-kumaraswamy"));
    }
    let index = std::fs::read_to_string(out.join("report/index.md")).unwrap();
    assert!(
        index.contains("tiny-1") && index.contains("tiny-2"),
        "{index}"
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("tune:tiny") && stdout.contains("3/3"),
        "{stdout}"
    );
    assert!(
        stdout.contains("retrain:tiny") && stdout.contains("8/8"),
        "{stdout}"
    );

    // Run again: no trial, no training, no score is redone.
    let model = out.join("retrain/tiny-1/base/seed0/model.safetensors");
    let (t0, trials0) = (
        modified(&model),
        std::fs::read(out.join("tune/tiny/trials.csv")).unwrap(),
    );
    let o = protocol(&cfg, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        !String::from_utf8_lossy(&o.stderr).contains("trial "),
        "{}",
        text(&o)
    );
    assert_eq!(modified(&model), t0);
    assert_eq!(
        std::fs::read(out.join("tune/tiny/trials.csv")).unwrap(),
        trials0
    );

    // --status reads the folder and writes nothing.
    let before = snapshot(&out);
    let o = protocol(&cfg, &out, &["--status"]);
    assert!(o.status.success(), "{}", text(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    for want in ["tune:tiny", "3/3", "retrain:tiny", "8/8", "in all"] {
        assert!(table.contains(want), "{want}: {table}");
    }
    assert_eq!(snapshot(&out), before);
}

#[test]
fn a_changed_stage_is_refused_until_it_is_discarded() {
    let dir = tmp("protocol-changed");
    let cfg = tiny_protocol(&dir, "[0]");
    let out = dir.join("p");
    assert!(protocol(&cfg, &out, &[]).status.success());
    tiny_protocol(&dir, "[0, 1]");
    let before = snapshot(&out);
    let o = protocol(&cfg, &out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains("retrain:tiny") && err.contains("--discard retrain:tiny"),
        "{err}"
    );
    assert!(err.contains("seeds = [0]"), "{err}");
    assert_eq!(snapshot(&out), before, "a refused run changed the folder");

    // Discarding the retrain keeps the study and retrains on both seeds.
    let trials = std::fs::read(out.join("tune/tiny/trials.csv")).unwrap();
    let o = protocol(&cfg, &out, &["--discard", "retrain:tiny"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        std::fs::read(out.join("tune/tiny/trials.csv")).unwrap(),
        trials
    );
    assert!(out
        .join("retrain/tiny-2/swap-kumaraswamy/seed1/test_episodes.csv")
        .exists());

    // A changed tune config names its stage, and the retrain that goes with it.
    let pair = dir.join("tiny.toml");
    let body = std::fs::read_to_string(&pair).unwrap();
    std::fs::write(&pair, body.replace("high = 1e-3", "high = 2e-3")).unwrap();
    let o = protocol(&cfg, &out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        err.contains("--discard tune:tiny") && err.contains("retrain:tiny"),
        "{err}"
    );
}

#[test]
fn a_folder_published_without_models_and_trial_folders_continues_elsewhere() {
    let dir = tmp("protocol-published");
    let cfg = tiny_protocol(&dir, "[0, 1]");
    let out = dir.join("p");
    assert!(protocol(&cfg, &out, &[]).status.success());
    // What a repository keeps: no trial folders, no models or checkpoints, fresh mtimes.
    std::fs::remove_dir_all(out.join("tune/tiny/trials")).unwrap();
    for (p, _) in snapshot(&out) {
        if p.extension().is_some_and(|e| e == "safetensors") {
            std::fs::remove_file(&p).unwrap();
        }
    }
    let copy = dir.join("clone");
    let status = std::process::Command::new("cp")
        .arg("-r")
        .arg(&out)
        .arg(&copy)
        .status()
        .unwrap();
    assert!(status.success());
    let runs = std::fs::read(copy.join("retrain/tiny-1/runs.csv")).unwrap();
    let o = protocol(&cfg, &copy, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !err.contains("trial ") && !err.contains("seed 0 done"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(copy.join("retrain/tiny-1/runs.csv")).unwrap(),
        runs
    );
    assert!(copy.join("report/index.md").exists());
}

#[test]
fn bad_protocol_files_are_refused_with_one_line_and_nothing_written() {
    let dir = tmp("protocol-bad");
    tiny_pair(&dir);
    let cases = [
        (
            "pairs = [\"tiny.toml\"]\ntrails = 3\n",
            "unknown field `trails`",
        ),
        ("trials = 3\n", "missing field `pairs`"),
        ("pairs = []\n", "at least one tune config"),
        ("pairs = [\"tiny.toml\", \"tiny.toml\"]\n", "`tiny` twice"),
        ("pairs = [\"tiny.toml\"]\ntop = 0\n", "top = 0"),
        ("pairs = [\"tiny.toml\"]\nseeds = [1, 1]\n", "seed 1 twice"),
        ("pairs = [\"nope.toml\"]\n", "nope.toml"),
        (
            "pairs = [\"tiny.toml\"]\n[[swaps]]\npair = \"other\"\nfamily = \"beta\"\n",
            "`other` is not one of the pairs",
        ),
        (
            "pairs = [\"tiny.toml\"]\n[[swaps]]\npair = \"tiny\"\nfamily = \"cauchy\"\n",
            "cauchy",
        ),
    ];
    for (i, (body, want)) in cases.iter().enumerate() {
        let cfg = dir.join(format!("bad{i}.toml"));
        std::fs::write(&cfg, body).unwrap();
        let out = dir.join(format!("out{i}"));
        let o = protocol(&cfg, &out, &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{want}: {}", text(&o));
        assert!(err.contains(want), "{want}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(!out.exists(), "{want}: something was written");
    }
    let cfg = dir.join("good.toml");
    std::fs::write(&cfg, "pairs = [\"tiny.toml\"]\n").unwrap();
    let o = protocol(&cfg, &dir.join("o"), &["--discard", "tune"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--discard tune"), "{}", text(&o));
    let o = protocol(&cfg, &dir.join("o"), &["--discard", "tune:other"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("no pair `other`"), "{}", text(&o));
    assert!(!dir.join("o").exists());
}

#[test]
fn a_crane_pair_gets_the_columns_of_table_6() {
    let dir = tmp("protocol-crane");
    std::fs::write(
        dir.join("crane-kumaraswamy.toml"),
        "[env]\nid = \"crane\"\n\n[policy]\ndistribution = \"kumaraswamy\"\nactor_hidden = [8]\n\
         critic_hidden = [8]\n\n[ppo]\nn_envs = 2\nn_steps = 32\nbatch_size = 64\nn_epochs = 1\n\n\
         [train]\ntotal_timesteps = 64\neval_freq = 0\nfinal_eval_episodes = 1\n\n\
         [tune]\nmetric = \"success_return\"\ntotal_timesteps = 64\nn_startup_trials = 1\n\n\
         [tune.params]\n\"ppo.actor_lr\" = { type = \"float\", low = 1e-5, high = 1e-3, log = true }\n",
    )
    .unwrap();
    let cfg = dir.join("protocol.toml");
    std::fs::write(
        &cfg,
        "pairs = [\"crane-kumaraswamy.toml\"]\ntrials = 1\ntop = 1\nseeds = [0, 1]\nepisodes = 1\n\n\
         [[swaps]]\npair = \"crane-kumaraswamy\"\nfamily = \"gaussian\"\n",
    )
    .unwrap();
    let out = dir.join("p");
    let o = protocol(&cfg, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let index = std::fs::read_to_string(out.join("report/index.md")).unwrap();
    let head = index.split("Sweeps read").next().unwrap();
    for want in [
        "Crane (the paper's Table 6)",
        "seeds at 0 | collisions | completion (s) | paper |",
        "| Kumaraswamy #1 | 0 (",
        "0.80–0.84 (#1–#3)",
        "| Gaussian with Kumaraswamy #1's hyperparameters |",
    ] {
        assert!(head.contains(want), "{want}: {head}");
    }
}

/// A sweep table without its wall-time columns and rows (which differ from run to run).
fn without_wall(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<bool> = head.iter().map(|h| !h.contains("wall")).collect();
    text.lines()
        .map(|l| {
            l.split(',')
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(c, _)| c)
                .collect::<Vec<_>>()
                .join(",")
        })
        .filter(|l| !l.contains("wall"))
        .collect()
}

#[test]
fn two_hosts_on_a_shared_study_give_the_tables_of_one() {
    let dir = tmp("protocol-shared");
    let cfg = tiny_protocol(&dir, "[0, 1]");
    let one = dir.join("one");
    assert!(protocol(&cfg, &one, &[]).status.success());
    // Two processes with one training each, on one study file and one folder.
    let (db, two) = (dir.join("shared.db"), dir.join("two"));
    let hosts: Vec<_> = (0..2)
        .map(|_| {
            bin()
                .args(["protocol", "--jobs", "1", "--no-episodes", "--config"])
                .arg(&cfg)
                .arg("--out")
                .arg(&two)
                .arg("--storage")
                .arg(&db)
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let outs: Vec<Output> = hosts
        .into_iter()
        .map(|h| h.wait_with_output().unwrap())
        .collect();
    for o in &outs {
        assert!(o.status.success(), "{}", text(o));
    }
    // Each run was trained once, by one host or the other.
    let lines: Vec<String> = outs
        .iter()
        .flat_map(|o| {
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .map(String::from)
                .collect::<Vec<_>>()
        })
        .filter(|l| l.starts_with("retrain tiny: #") && l.contains(" done "))
        .collect();
    assert_eq!(lines.len(), 8, "{lines:#?}");
    for rank in 1..=2 {
        for f in ["runs.csv", "summary.csv"] {
            let (a, b) = (
                one.join(format!("retrain/tiny-{rank}/{f}")),
                two.join(format!("retrain/tiny-{rank}/{f}")),
            );
            assert_eq!(without_wall(&a), without_wall(&b), "{}", b.display());
        }
    }
    let status = protocol(&cfg, &two, &["--status", "--storage", db.to_str().unwrap()]);
    let table = String::from_utf8_lossy(&status.stdout);
    assert!(
        table.contains("3/3") && table.contains("8/8"),
        "{}",
        text(&status)
    );
}

#[test]
fn a_worker_without_the_protocol_folder_takes_retrain_runs_through_the_study() {
    let dir = tmp("protocol-far");
    let cfg = tiny_protocol(&dir, "[0, 1]");
    let one = dir.join("one");
    assert!(protocol(&cfg, &one, &[]).status.success());
    let (db, two) = (dir.join("far.db"), dir.join("two"));
    let mut host = bin()
        .args(["protocol", "--jobs", "1", "--no-episodes", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&two)
        .arg("--storage")
        .arg(&db)
        .args(["--artifacts", "study"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // A worker in a folder of its own, started again until the protocol ends (it leaves when
    // no run is waiting, and is refused while the retrain queue does not exist yet).
    let home = dir.join("elsewhere");
    std::fs::create_dir_all(&home).unwrap();
    let mut taken = 0;
    while host.try_wait().unwrap().is_none() {
        let w = bin()
            .current_dir(&home)
            .args([
                "worker",
                "--jobs",
                "1",
                "--study",
                "protocol/retrain",
                "--storage",
            ])
            .arg(&db)
            .output()
            .unwrap();
        assert!(matches!(w.status.code(), Some(0 | 2)), "{}", text(&w));
        taken += String::from_utf8_lossy(&w.stderr)
            .matches(" done (")
            .count();
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let o = host.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let here = String::from_utf8_lossy(&o.stderr)
        .matches(" done  [")
        .count();
    eprintln!("{here} runs trained by the protocol's host, {taken} by the worker");
    assert_eq!(
        here + taken,
        8,
        "each run trained once: {here} by the host, {taken} by the worker"
    );
    for rank in 1..=2 {
        for f in ["runs.csv", "summary.csv"] {
            let (a, b) = (
                one.join(format!("retrain/tiny-{rank}/{f}")),
                two.join(format!("retrain/tiny-{rank}/{f}")),
            );
            assert_eq!(without_wall(&a), without_wall(&b), "{}", b.display());
        }
    }
}

#[test]
fn a_sampled_objective_scores_trials_and_chooses_best_models_with_sampled_actions() {
    let dir = tmp("protocol-sampled");
    tiny_pair(&dir);
    let cfg = dir.join("protocol.toml");
    std::fs::write(
        &cfg,
        "pairs = [\"tiny.toml\"]\ntrials = 2\ntop = 1\nseeds = [0]\nepisodes = 1\nobjective = \"sampled\"\n",
    )
    .unwrap();
    let out = dir.join("p");
    let o = protocol(&cfg, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    for f in [
        "tune/tiny/trials/0000/config.toml",
        "tune/tiny/best-1.toml",
        "retrain/tiny-1/base/seed0/config.toml",
    ] {
        let body = std::fs::read_to_string(out.join(f)).unwrap();
        assert!(body.contains("eval_actions = \"sampled\""), "{f}: {body}");
    }
    let index = std::fs::read_to_string(out.join("report/index.md")).unwrap();
    assert!(
        index.contains("final validation evaluation, sampled actions"),
        "{index}"
    );
    std::fs::write(&cfg, "pairs = [\"tiny.toml\"]\nobjective = \"mode\"\n").unwrap();
    let o = protocol(&cfg, &dir.join("q"), &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("unknown variant `mode`"), "{}", text(&o));
}
