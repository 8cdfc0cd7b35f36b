//! What the CLI test files share: the binary, a fresh temporary folder, and a command's output.
// Each test file uses the part it needs.
#![allow(dead_code)]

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
