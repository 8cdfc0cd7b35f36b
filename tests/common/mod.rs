//! What the CLI test files share: the binary, a fresh temporary folder, and a command's output.
// Each test file uses the part it needs.
#![allow(dead_code)]

pub mod fixture;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_crane-rl"))
}

/// An empty folder `crane-rl-<name>-<pid>` under the system's temporary directory, removed
/// with what it holds when the value is dropped (a failed test's folder goes too: rerun it
/// with `CRANE_RL_KEEP_TMP=1` to keep it).
pub fn tmp(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("crane-rl-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// A temporary folder that removes itself; see [`tmp`].
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = PathBuf;
    fn deref(&self) -> &PathBuf {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for Scratch {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::env::var_os("CRANE_RL_KEEP_TMP").is_none() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// stdout then stderr, for assertion messages.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Runs the binary with `args` and waits for it.
/// `--set`s that cut a crane training to the shortest that writes a model: 64 steps on 2
/// environments, one epoch, no periodic evaluation and one final episode.
pub const TINY_CRANE: [&str; 14] = [
    "--set",
    "ppo.n_envs=2",
    "--set",
    "ppo.n_steps=32",
    "--set",
    "ppo.batch_size=64",
    "--set",
    "ppo.n_epochs=1",
    "--set",
    "train.total_timesteps=64",
    "--set",
    "train.eval_freq=0",
    "--set",
    "train.final_eval_episodes=1",
];

/// Trains `config` (a path from the repository's root) into `run` with [`TINY_CRANE`], and
/// returns the run folder.
pub fn train_tiny_crane(config: &str, run: &Path) -> PathBuf {
    let o = bin()
        .args(["train", "--config", config, "--no-progress", "--out"])
        .arg(run)
        .args(TINY_CRANE)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs");
    assert!(o.status.success(), "{}", text(&o));
    run.to_path_buf()
}

pub fn crane_rl(args: &[&str]) -> Output {
    bin().args(args).output().expect("the binary runs")
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A tiny lunar study: 8 updates of 512 steps per trial, an evaluation every 1024 steps.
pub fn tiny_study(dir: &Path, params: &str) -> PathBuf {
    let p = dir.join("tiny.toml");
    std::fs::write(
        &p,
        format!(
            "[env]\nid = \"lunar\"\n\n[policy]\ndistribution = \"gaussian\"\nactor_hidden = [16, 16]\ncritic_hidden = [16, 16]\n\n\
             [ppo]\nn_envs = 4\nn_steps = 128\nbatch_size = 64\nn_epochs = 1\n\n\
             [train]\ntotal_timesteps = 100000\neval_freq = 1024\neval_episodes = 1\nfinal_eval_episodes = 1\ncheckpoint_every = 4\n\n\
             [tune]\nmetric = \"return_mean\"\ntotal_timesteps = 4096\nn_startup_trials = 2\nheartbeat_interval_s = 1\ngrace_period_s = 2\n\n\
             [tune.params]\n{params}"
        ),
    )
    .unwrap();
    p
}

/// A two-parameter space for [`tiny_study`].
pub const TINY_SPACE: &str =
    "\"ppo.actor_lr\" = { type = \"float\", low = 1e-5, high = 1e-3, log = true }\n\
                     \"ppo.batch_size\" = { type = \"categorical\", choices = [64, 128] }\n";

/// Every file under `dir` (not folders), sorted.
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// A sweep's table (`runs.csv`, `summary.csv`) without its wall-time columns and rows, which
/// differ from run to run.
pub fn table_without_walls(p: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..head.len())
        .filter(|&i| !head[i].contains("wall"))
        .collect();
    lines
        .filter(|l| !l.contains("_wall_s,"))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| f[i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

/// A LunarLander sweep of `seeds` seeds at 2,048 steps through the study at `storage` with the
/// runs' files in the study (`--artifacts study`): the sweeper enqueues and waits (`--jobs
/// 0`) in `dir/host`, two workers train in folders of their own (`dir/w1`, `dir/w2`, no
/// folder shared). Checks that its runs.csv and summary.csv are those of the same sweep on one
/// host with `--jobs 2` (`dir/plain`), that the sweeper's models are the workers' bytes, and
/// that a rerun enqueues and fetches nothing.
pub fn sweep_without_a_shared_disk(storage: &str, dir: &Path, seeds: u64) {
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        "[env]\nid = \"lunar\"\n\n[policy]\ndistribution = \"gaussian\"\nactor_hidden = [16, 16]\n\
         critic_hidden = [16, 16]\n\n[ppo]\nn_envs = 4\nn_steps = 128\nbatch_size = 128\nn_epochs = 1\n\n\
         [train]\ntotal_timesteps = 2048\neval_freq = 1024\neval_episodes = 2\n\
         final_eval_episodes = 2\n",
    )
    .unwrap();
    let seeds = seeds.to_string();
    let sweep = |out: &str, db: &[&str]| {
        let mut c = bin();
        c.args([
            "eval",
            "--no-progress",
            "--episodes",
            "3",
            "--seeds",
            &seeds,
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join(out))
        .args(db);
        c
    };
    let db = [
        "--storage",
        storage,
        "--study",
        "far",
        "--artifacts",
        "study",
    ];
    let host = sweep("host", &[&db[..], &["--jobs", "0"]].concat())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let worker = |name: &str| {
        let home = dir.join(name);
        std::fs::create_dir_all(&home).unwrap();
        // The study exists once the sweeper has enqueued; a worker started before is refused.
        loop {
            let o = bin()
                .current_dir(&home)
                .args([
                    "worker",
                    "--storage",
                    storage,
                    "--study",
                    "far",
                    "--jobs",
                    "1",
                ])
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap();
            let o = o.wait_with_output().unwrap();
            if o.status.success() {
                return;
            }
            assert!(
                o.status.code() == Some(2) && t0.elapsed().as_secs() < 60,
                "{}",
                String::from_utf8_lossy(&o.stderr)
            );
            std::thread::sleep(std::time::Duration::from_millis(200));
        }
    };
    std::thread::scope(|s| {
        s.spawn(|| worker("w1"));
        s.spawn(|| worker("w2"));
    });
    let o = host.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let plain = sweep("plain", &["--jobs", "2"]).output().unwrap();
    assert!(plain.status.success(), "{}", text(&plain));
    for f in ["runs.csv", "summary.csv"] {
        assert_eq!(
            table_without_walls(&dir.join("host").join(f)),
            table_without_walls(&dir.join("plain").join(f)),
            "{f}"
        );
    }
    // Every model the sweeper holds came from one worker's own folder, byte for byte.
    let models = |d: &Path| -> Vec<Vec<u8>> {
        files_under(d)
            .into_iter()
            .filter(|p| p.ends_with("model.safetensors"))
            .map(|p| std::fs::read(p).unwrap())
            .collect()
    };
    let mut theirs = models(&dir.join("w1"));
    theirs.extend(models(&dir.join("w2")));
    let mut mine = models(&dir.join("host"));
    assert_eq!(mine.len(), seeds.parse::<usize>().unwrap());
    theirs.sort();
    mine.sort();
    assert_eq!(mine, theirs, "the sweeper's models are the workers'");
    // Run again: nothing enqueued, nothing fetched, the same tables.
    let again = sweep("host", &db).output().unwrap();
    assert!(again.status.success(), "{}", text(&again));
    let said = String::from_utf8_lossy(&again.stderr).into_owned();
    assert!(
        said.contains("0 runs enqueued") && said.contains("fetched 0 files"),
        "{said}"
    );
}
