//! A fuzz harness the project owns: mutated bytes and tokens of the shipped configs, tune
//! configs, the protocol file, action CSVs, model files, checkpoints, study files and sweep
//! folders, each fed to the command that reads it. Every input must end in exit 0 or 2, with
//! one message (`crane-rl: ...`, the last line on stderr) when it is refused, never a panic, an
//! abort or a hang, and nothing written outside the folders the command was given.
//!
//! `cargo test` runs a few rounds per input (`FUZZ_ROUNDS`, default 3); `scripts/fuzz.sh`
//! runs many, from a seed it prints (`FUZZ_SEED`), so a failure can be replayed.

mod common;
use common::{bin, tmp, TINY_CRANE};

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// splitmix64: the harness's own seeded stream.
struct Draws(u64);

impl Draws {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const TOKENS: [&str; 16] = [
    "0",
    "-1",
    "1e308",
    "nan",
    "inf",
    "-0",
    "99999999999999999999",
    "1e-400",
    "\"",
    "[",
    "]",
    "=",
    "\n[x]\n",
    "\0",
    "é",
    "'''",
];

/// Numbers a mutated number may become: odd ones, and ordinary ones that keep a file valid.
const NUMBERS: [&str; 14] = [
    "0",
    "-1",
    "1e308",
    "nan",
    "-0",
    "99999999999999999999",
    "1e-400",
    "inf",
    "2",
    "0.5",
    "1",
    "64",
    "3e-4",
    "0.99",
];

/// One to three edits: a byte changed, a range cut, a line doubled or swapped, a number
/// replaced by an odd or an ordinary one, a token put in, or the end cut off. Text inputs get
/// mostly the edits that keep their syntax (numbers, lines), so that many reach the checks
/// behind the parser.
fn mutate(input: &[u8], d: &mut Draws) -> Vec<u8> {
    let text = std::str::from_utf8(input).is_ok();
    let mut b = input.to_vec();
    for _ in 0..1 + d.below(3) {
        let at = d.below(b.len());
        let op = match text {
            true => [3, 3, 3, 3, 2, 6, 4, 0, 1, 5][d.below(10)],
            false => [0, 0, 0, 0, 1, 3, 4, 5][d.below(8)],
        };
        match op {
            0 if !b.is_empty() => b[at] = d.next() as u8,
            1 => {
                let end = (at + 1 + d.below(16)).min(b.len());
                b.drain(at..end);
            }
            2 | 6 => {
                let text = String::from_utf8_lossy(&b).into_owned();
                let mut lines: Vec<&str> = text.lines().collect();
                if lines.len() > 1 {
                    let (i, j) = (d.below(lines.len()), d.below(lines.len()));
                    if d.below(2) == 0 {
                        lines.swap(i, j);
                    } else {
                        lines.insert(j, lines[i]);
                    }
                }
                b = lines.join("\n").into_bytes();
            }
            3 => {
                // The number that starts nearest after `at`.
                if let Some(s) = (at..b.len()).find(|&i| b[i].is_ascii_digit()) {
                    let e = (s..b.len())
                        .find(|&i| !(b[i].is_ascii_digit() || b[i] == b'.' || b[i] == b'_'))
                        .unwrap_or(b.len());
                    let t = NUMBERS[d.below(NUMBERS.len())].as_bytes();
                    b.splice(s..e, t.iter().copied());
                }
            }
            4 => {
                let t = TOKENS[d.below(TOKENS.len())].as_bytes();
                b.splice(at..at, t.iter().copied());
            }
            _ => b.truncate(at),
        }
    }
    b
}

fn rounds() -> usize {
    std::env::var("FUZZ_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3)
}

fn seed() -> u64 {
    std::env::var("FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20261225)
}

/// Every path under `dir`.
fn listing(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            out.push(p.clone());
            if p.is_dir() {
                stack.push(p);
            }
        }
    }
    out.sort();
    out
}

/// Runs `crane-rl ARGS` in `cwd` (at most 120 s) and checks how it ended: exit 0, or exit 2
/// with one message; no panic; nothing new in `cwd` but under `outs`. Returns the exit code.
fn check(what: &str, cwd: &Path, args: &[String], outs: &[&str]) -> i32 {
    let before = listing(cwd);
    let mut child = bin()
        .current_dir(cwd)
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("{what}: crane-rl {args:?} ran past 120 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut e, &mut err);
    }
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert!(!err.contains("panicked"), "{what}: a panic: {err}");
    match status.code() {
        Some(0) => {}
        // A training whose settings are allowed but extreme (a learning rate of 1, no
        // gradient clipping) may diverge: a run-time failure, said in one line.
        Some(1) if err.contains("non-finite") => {
            assert_eq!(lines.len(), 1, "{what}: {err}");
        }
        // One message, the last line (a sweep's log lines may come before it).
        Some(2) => {
            let messages = lines.iter().filter(|l| l.starts_with("crane-rl:")).count();
            let last = lines.last().is_some_and(|l| l.starts_with("crane-rl:"));
            assert!(
                messages == 1 && last,
                "{what}: refused with {messages} messages: {err}"
            );
        }
        c => panic!("{what}: exit {c:?} (0 or 2 expected): {err}"),
    }
    let stray: Vec<PathBuf> = listing(cwd)
        .into_iter()
        .filter(|p| !before.contains(p))
        .filter(|p| !outs.iter().any(|o| p.starts_with(cwd.join(o))))
        .collect();
    assert!(
        stray.is_empty(),
        "{what}: wrote outside its folders: {stray:?}"
    );
    status.code().unwrap_or(-1)
}

/// How many inputs were accepted and how many refused; a harness whose inputs all end one
/// way is not testing what it claims.
#[derive(Default)]
struct Tally {
    ok: usize,
    refused: usize,
}

impl Tally {
    fn add(&mut self, code: i32) {
        match code {
            0 => self.ok += 1,
            _ => self.refused += 1,
        }
    }

    fn both(&self, what: &str) {
        eprintln!("{what}: {} accepted, {} refused", self.ok, self.refused);
        assert!(
            self.ok > 0 && self.refused > 0,
            "{what}: every input ended one way"
        );
    }
}

/// The lines of `mutated` that `original` does not have, for a failure's message.
fn changed(original: &[u8], mutated: &[u8]) -> String {
    let (a, b) = (
        String::from_utf8_lossy(original),
        String::from_utf8_lossy(mutated),
    );
    let old: Vec<&str> = a.lines().collect();
    let new: Vec<&str> = b.lines().filter(|l| !old.contains(l)).collect();
    format!("{new:?}")
}

fn s(x: &str) -> String {
    x.to_string()
}

/// A tiny crane run (model, best model, checkpoint) to mutate the files of.
fn tiny_run(dir: &Path) -> PathBuf {
    common::train_tiny_crane("configs/crane-gaussian.toml", &dir.join("run"))
}

fn copy_dir(from: &Path, to: &Path) {
    let ok = Command::new("cp")
        .arg("-r")
        .arg(from)
        .arg(to)
        .status()
        .unwrap()
        .success();
    assert!(ok);
}

#[test]
fn mutated_configs_are_trained_or_refused_cleanly() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tmp("fuzz-configs");
    let mut d = Draws(seed());
    let mut configs: Vec<PathBuf> = Vec::new();
    for sub in ["configs", "configs/tune"] {
        let mut v: Vec<PathBuf> = std::fs::read_dir(root.join(sub))
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        v.sort();
        configs.extend(v);
    }
    let mut tally = Tally::default();
    for (k, path) in configs.iter().enumerate() {
        let text = std::fs::read(path).unwrap();
        for r in 0..rounds() {
            let cwd = dir.join(format!("c{k}-{r}"));
            std::fs::create_dir_all(&cwd).unwrap();
            let m = mutate(&text, &mut d);
            std::fs::write(cwd.join("m.toml"), &m).unwrap();
            let what = format!(
                "{} round {r} (FUZZ_SEED={}), lines changed: {}",
                path.display(),
                seed(),
                changed(&text, &m)
            );
            let tiny: Vec<String> = TINY_CRANE.iter().map(|x| s(x)).collect();
            let mut args = if path.file_name().is_some_and(|n| n == "protocol.toml") {
                vec![
                    s("protocol"),
                    s("--status"),
                    s("--config"),
                    s("m.toml"),
                    s("--out"),
                    s("out"),
                ]
            } else if path.parent().is_some_and(|p| p.ends_with("tune")) {
                let a = [
                    "tune", "--trials", "1", "--config", "m.toml", "--out", "out",
                ];
                a.iter().map(|x| s(x)).chain(tiny).collect()
            } else {
                let a = [
                    "train",
                    "--no-progress",
                    "--config",
                    "m.toml",
                    "--out",
                    "out",
                ];
                a.iter().map(|x| s(x)).chain(tiny).collect()
            };
            args.retain(|a| !a.is_empty());
            tally.add(check(&what, &cwd, &args, &["out"]));
            std::fs::remove_dir_all(&cwd).unwrap();
        }
    }
    tally.both("configs");
}

#[test]
fn mutated_action_files_models_and_checkpoints_are_refused_cleanly() {
    let dir = tmp("fuzz-files");
    let run = tiny_run(&dir);
    let mut d = Draws(seed() ^ 1);
    let mut tally = Tally::default();
    let actions: String = (0..40)
        .map(|i| format!("{:.2},{:.2},-0.3,{}\n", (i as f64 * 0.1).sin(), 0.5, i % 2))
        .collect();
    for r in 0..rounds() * 2 {
        let cwd = dir.join(format!("a{r}"));
        std::fs::create_dir_all(&cwd).unwrap();
        std::fs::write(cwd.join("m.csv"), mutate(actions.as_bytes(), &mut d)).unwrap();
        let args = [
            "play",
            "--env",
            "crane",
            "--actions",
            "m.csv",
            "--episodes",
            "1",
            "--trace",
            "out.csv",
        ];
        tally.add(check(
            &format!("actions round {r}"),
            &cwd,
            &args.map(s),
            &["out.csv"],
        ));
    }
    tally.both("action files");
    let mut tally = Tally::default();
    for file in [
        "model.safetensors",
        "best_model.safetensors",
        "checkpoint.safetensors",
    ] {
        let bytes = std::fs::read(run.join(file)).unwrap();
        for r in 0..rounds() * 2 {
            let cwd = dir.join(format!("m{r}"));
            std::fs::create_dir_all(&cwd).unwrap();
            copy_dir(&run, &cwd.join("run"));
            std::fs::write(cwd.join("run").join(file), mutate(&bytes, &mut d)).unwrap();
            let what = format!("{file} round {r} (FUZZ_SEED={})", seed());
            let args = if file == "checkpoint.safetensors" {
                vec![
                    "train",
                    "--resume",
                    "run",
                    "--no-progress",
                    "--set",
                    "train.total_timesteps=128",
                ]
            } else {
                vec!["play", "--policy", "run/MODEL", "--episodes", "1"]
            };
            let args: Vec<String> = args.iter().map(|a| a.replace("MODEL", file)).collect();
            tally.add(check(&what, &cwd, &args, &["run"]));
            if file == "model.safetensors" {
                let args = ["eval", "--run", "run", "--episodes", "1", "--out", "scores"];
                check(&what, &cwd, &args.map(s), &["run", "scores"]);
            }
            std::fs::remove_dir_all(&cwd).unwrap();
        }
    }
    eprintln!(
        "models and checkpoints: {} accepted, {} refused",
        tally.ok, tally.refused
    );
    assert!(
        tally.refused > 0,
        "no damaged model or checkpoint was refused"
    );
}

#[test]
fn mutated_study_files_and_sweep_folders_are_refused_cleanly() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tmp("fuzz-stores");
    let cfg = common::tiny_study(&dir, common::TINY_SPACE);
    let tiny = ["--set", "train.total_timesteps=1024"];
    let o = bin()
        .args(["tune", "--trials", "1", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("study"))
        .args(tiny)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sweep = dir.join("sweep");
    let o = bin()
        .args([
            "eval",
            "--seeds",
            "2",
            "--episodes",
            "1",
            "--no-progress",
            "--config",
        ])
        .arg(root.join("configs/crane-gaussian.toml"))
        .arg("--out")
        .arg(&sweep)
        .args(TINY_CRANE)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut d = Draws(seed() ^ 2);
    let db = std::fs::read(dir.join("study/study.db")).unwrap();
    for r in 0..rounds() * 2 {
        let cwd = dir.join(format!("s{r}"));
        std::fs::create_dir_all(&cwd).unwrap();
        std::fs::write(cwd.join("m.db"), mutate(&db, &mut d)).unwrap();
        std::fs::copy(&cfg, cwd.join("tiny.toml")).unwrap();
        let args = [
            "tune",
            "--trials",
            "2",
            "--config",
            "tiny.toml",
            "--storage",
            "m.db",
            "--out",
            "out",
            tiny[0],
            tiny[1],
        ];
        check(
            &format!("study.db round {r}"),
            &cwd,
            &args.map(s),
            &["out", "m.db"],
        );
    }
    for file in [
        "sweep.toml",
        "runs.csv",
        "episodes.csv",
        "summary.csv",
        "base/seed0/eval.csv",
        "base/seed1/progress.csv",
        "base/seed0/test_actions.csv",
    ] {
        let bytes = std::fs::read(sweep.join(file)).unwrap();
        for r in 0..rounds() {
            let cwd = dir.join(format!("w{r}"));
            std::fs::create_dir_all(&cwd).unwrap();
            copy_dir(&sweep, &cwd.join("sweep"));
            std::fs::write(cwd.join("sweep").join(file), mutate(&bytes, &mut d)).unwrap();
            let args = ["report", "sweep", "--no-episodes", "--out", "rep"];
            check(&format!("{file} round {r}"), &cwd, &args.map(s), &["rep"]);
            std::fs::remove_dir_all(&cwd).unwrap();
        }
    }
}
