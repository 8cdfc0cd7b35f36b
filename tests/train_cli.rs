//! `crane-rl train` as a user runs it: learning, bad input, exact resume after a kill, and a
//! run that diverges.

mod common;
use common::{bin, text, tmp};

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

/// A small, fast lunar config.
fn small_config(dir: &Path, extra: &str) -> PathBuf {
    let p = dir.join("small.toml");
    std::fs::write(
        &p,
        format!(
            "[env]\nid = \"lunar\"\n\n[policy]\ndistribution = \"kumaraswamy\"\nactor_hidden = [32, 32]\ncritic_hidden = [32, 32]\n\n\
             [ppo]\nn_envs = 4\nn_steps = 128\nbatch_size = 64\nn_epochs = 2\ngamma = 0.99\n\n\
             [train]\ntotal_timesteps = 16384\neval_freq = 4096\neval_episodes = 2\nfinal_eval_episodes = 2\ncheckpoint_every = 1\n{extra}"
        ),
    )
    .unwrap();
    p
}

/// [`small_config`] with some of its lines replaced: (what, by what).
fn small_config_with(dir: &Path, edits: &[(&str, &str)]) -> PathBuf {
    let cfg = small_config(dir, "");
    let mut text_cfg = std::fs::read_to_string(&cfg).unwrap();
    for (from, to) in edits {
        assert!(text_cfg.contains(from), "small_config has no {from:?}");
        text_cfg = text_cfg.replace(from, to);
    }
    std::fs::write(&cfg, text_cfg).unwrap();
    cfg
}

fn final_return(stdout: &str) -> f64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("final eval:"))
        .expect("a final eval line");
    line.split_whitespace().nth(3).unwrap().parse().unwrap()
}

#[test]
fn a_short_training_beats_the_random_policy_clearly() {
    let dir = tmp("test-learn");
    let out = bin()
        .args([
            "train",
            "--config",
            "configs/lunar-gaussian.toml",
            "--no-progress",
            "--out",
        ])
        .arg(dir.join("run"))
        .args([
            "--set",
            "train.total_timesteps=262144",
            "--set",
            "train.eval_freq=0",
            "--set",
            "train.final_eval_episodes=10",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let trained = final_return(&String::from_utf8_lossy(&out.stdout));
    // The random policy on the same environment: uniform actions, 10 episodes.
    let rnd = bin()
        .args([
            "play",
            "--env",
            "lunar",
            "--policy",
            "random",
            "--episodes",
            "10",
            "--format",
            "csv",
        ])
        .output()
        .unwrap();
    let rows = column(&String::from_utf8_lossy(&rnd.stdout), "return");
    let random = rows.iter().sum::<f64>() / rows.len() as f64;
    assert!(
        trained > random + 100.0,
        "trained {trained} vs random {random}"
    );
    // The run folder holds what the other commands read.
    for f in [
        "config.toml",
        "progress.csv",
        "eval.csv",
        "final_episodes.csv",
        "checkpoint.safetensors",
        "model.safetensors",
    ] {
        assert!(dir.join("run").join(f).exists(), "{f}");
    }
    let progress = std::fs::read_to_string(dir.join("run/progress.csv")).unwrap();
    assert_eq!(progress.lines().count(), 1 + 16, "one row per update");
    // `play` with the trained model replays the final evaluation episode for episode.
    let model = dir.join("run/model.safetensors");
    let play = bin()
        .args([
            "play",
            "--env",
            "lunar",
            "--episodes",
            "10",
            "--seed",
            "1000000000",
            "--format",
            "csv",
            "--policy",
        ])
        .arg(&model)
        .output()
        .unwrap();
    assert!(play.status.success(), "{}", text(&play));
    let played = column(&String::from_utf8_lossy(&play.stdout), "return");
    let evaluated = column(
        &std::fs::read_to_string(dir.join("run/final_episodes.csv")).unwrap(),
        "return",
    );
    assert_eq!(played.len(), evaluated.len());
    for (p, e) in played.iter().zip(&evaluated) {
        assert!((p - e).abs() < 1e-3, "play {p} vs final eval {e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_configs_and_flags_exit_2_and_write_nothing() {
    let dir = tmp("test-bad");
    let cases = [
        ("[env]\nid = \"lunar\"\n[ppo]\nn_stepz = 3\n", "line 4"),
        ("[env]\nid = \"lunar\"\n[ppo]\ngamma = 1.5\n", "gamma = 1.5"),
        (
            "[env]\nid = \"lunar\"\n[policy]\ndistribution = \"cauchy\"\n",
            "distribution",
        ),
        (
            "[env]\nid = \"lunar\"\n[train]\ntotal_timesteps = -5\n",
            "total_timesteps",
        ),
    ];
    for (i, (cfg, needle)) in cases.iter().enumerate() {
        let p = dir.join(format!("bad{i}.toml"));
        std::fs::write(&p, cfg).unwrap();
        let run = dir.join(format!("run{i}"));
        let out = train_cmd(&p, &run).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{}", text(&out));
        let msg = String::from_utf8_lossy(&out.stderr);
        assert!(
            msg.contains(&*p.to_string_lossy()) && msg.contains(needle),
            "{msg}"
        );
        assert_eq!(msg.lines().count(), 1, "{msg}");
        assert!(!run.exists(), "nothing is written for a refused config");
    }
    let good = small_config(&dir, "");
    let out = bin()
        .args(["train", "--config"])
        .arg(&good)
        .args(["--set", "ppo.clip_range=-1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--set ppo.clip_range=-1"));
    let out = bin()
        .args(["train", "--config"])
        .arg(dir.join("missing.toml"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    // An existing run is never overwritten.
    let run = dir.join("taken");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("config.toml"), "precious").unwrap();
    let out = train_cmd(&good, &run).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--resume"));
    assert_eq!(
        std::fs::read_to_string(run.join("config.toml")).unwrap(),
        "precious"
    );
    let out = bin()
        .args(["train", "--resume"])
        .arg(dir.join("nowhere"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Runs `train` with `args`, expecting exit 2 with one line on stderr that holds every needle.
fn refused(args: &[&std::ffi::OsStr], needles: &[&str]) -> String {
    let out = bin()
        .arg("train")
        .arg("--no-progress")
        .args(args)
        .output()
        .unwrap();
    let msg = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
    assert_eq!(msg.lines().count(), 1, "{msg}");
    for n in needles {
        assert!(msg.contains(n), "{args:?}: `{n}` not in {msg}");
    }
    msg
}

#[test]
fn io_failures_name_the_path_and_cause_and_exit_2() {
    let dir = tmp("test-io");
    let good = small_config(&dir, "");
    let os = |s: &str| std::ffi::OsString::from(s);
    let path = |p: &Path| p.as_os_str().to_os_string();
    // A folder given as the config file.
    let folder = dir.join("a-folder");
    std::fs::create_dir_all(&folder).unwrap();
    let f = folder.to_string_lossy().to_string();
    refused(
        &[&os("--config"), &path(&folder)],
        &[&f, "is a folder, not a file"],
    );
    // Bytes that are not UTF-8, on line 2.
    let latin1 = dir.join("latin1.toml");
    std::fs::write(&latin1, b"[env]\nid = \"lunar\" # caf\xe9\n").unwrap();
    let l = latin1.to_string_lossy().to_string();
    refused(
        &[&os("--config"), &path(&latin1)],
        &[&l, "not UTF-8 text (line 2"],
    );
    // A file nobody may read (root reads it anyway: then there is nothing to test).
    let locked = dir.join("locked.toml");
    std::fs::copy(&good, &locked).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o000)).unwrap();
    if std::fs::read(&locked).is_err() {
        let l = locked.to_string_lossy().to_string();
        refused(
            &[&os("--config"), &path(&locked)],
            &[&l, "permission denied"],
        );
    }
    // --out under a file, and --out that is a file.
    let file = dir.join("plain-file");
    std::fs::write(&file, "x").unwrap();
    let under = file.join("run");
    let u = under.to_string_lossy().to_string();
    refused(
        &[&os("--config"), &path(&good), &os("--out"), &path(&under)],
        &[&u, "is a file, not a folder"],
    );
    let fl = file.to_string_lossy().to_string();
    refused(
        &[&os("--config"), &path(&good), &os("--out"), &path(&file)],
        &[&fl, "is a file, not a folder"],
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
    // --resume on a file.
    refused(&[&os("--resume"), &path(&file)], &[&fl]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sizes_are_checked_before_anything_is_written() {
    let dir = tmp("test-sizes");
    let good = small_config(&dir, "");
    let run = dir.join("run");
    let os = |s: &str| std::ffi::OsString::from(s);
    let (cfg, out) = (
        good.as_os_str().to_os_string(),
        run.as_os_str().to_os_string(),
    );
    for (set, needle) in [
        ("ppo.n_steps=1099511627776", "at most 16777216"),
        ("ppo.n_steps=9223372036854775807", "at most 16777216"),
        ("ppo.batch_size=100", "divisor of n_envs × n_steps = 512"),
        (
            "ppo.gamma=none",
            "only ppo.target_kl and ppo.clip_range_vf can be none",
        ),
    ] {
        let msg = refused(
            &[
                &os("--config"),
                &cfg,
                &os("--out"),
                &out,
                &os("--set"),
                &os(set),
            ],
            &[needle],
        );
        assert!(msg.contains(&format!("--set {set}")), "{msg}");
        assert!(!run.exists(), "{set}: nothing is written");
    }
    // The order of the flags does not matter, and --set fixes a bad value in the file.
    let bad = dir.join("bad.toml");
    let cfg_text = std::fs::read_to_string(&good).unwrap();
    std::fs::write(
        &bad,
        cfg_text.replace("batch_size = 64", "batch_size = 100"),
    )
    .unwrap();
    let bad_cfg = bad.as_os_str().to_os_string();
    refused(
        &[&os("--config"), &bad_cfg, &os("--out"), &out],
        &["line 12", "batch_size = 100"],
    );
    assert!(!run.exists());
    let out = train_cmd(&bad, &run)
        .args([
            "--set",
            "ppo.batch_size=128",
            "--set",
            "train.total_timesteps=512",
        ])
        .args(["--set", "ppo.target_kl=none", "--set", "train.eval_freq=0"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let written = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(
        written.contains("batch_size = 128") && !written.contains("target_kl"),
        "{written}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_set_inside_a_nested_table_keeps_the_rest_of_it() {
    // The shipped crane config does not write [env.slew]; setting one of its keys used to
    // replace the whole joint table ("missing field `min`").
    let dir = tmp("test-nested-set");
    let run = dir.join("run");
    let out = train_cmd(Path::new("configs/crane-gaussian.toml"), &run)
        .args([
            "--set",
            "env.slew.max_speed=0.4",
            "--set",
            "env.max_steps=32",
        ])
        .args(common::TINY_CRANE)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let written: toml::Table =
        toml::from_str(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    let slew = written["env"]["slew"].as_table().unwrap();
    assert_eq!(slew["max_speed"].as_float(), Some(0.4));
    let deg = std::f64::consts::PI / 180.0;
    assert_eq!(slew["min"].as_float(), Some(-170.0 * deg));
    assert_eq!(slew["max"].as_float(), Some(170.0 * deg));
    assert_eq!(slew["max_accel"].as_float(), Some(5.0));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// progress.csv without the timing columns, which differ between any two runs.
fn progress_values(run: &Path) -> Vec<String> {
    csv_values(&run.join("progress.csv"))
}

/// `train --no-progress --config cfg --out run`, to add flags to and run.
fn train_cmd(cfg: &Path, run: &Path) -> std::process::Command {
    let mut cmd = bin();
    cmd.args(["train", "--no-progress", "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(run);
    cmd
}

/// Trains `cfg` into `run`, which must succeed.
fn train_ok(cfg: &Path, run: &Path) {
    let out = train_cmd(cfg, run).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
}

/// Starts a training run and kills it once `ready(run folder)` holds (or after a minute).
fn train_and_kill(cfg: &Path, run: &Path, ready: impl Fn(&Path) -> bool) {
    kill_when(train_cmd(cfg, run), run, ready);
}

/// Runs `cmd` and kills it (SIGKILL) once `ready(run folder)` holds (or after a minute).
fn kill_when(mut cmd: std::process::Command, run: &Path, ready: impl Fn(&Path) -> bool) {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !ready(run) && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
}

fn progress_rows(run: &Path) -> usize {
    std::fs::read_to_string(run.join("progress.csv"))
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

#[test]
fn a_killed_run_resumes_to_the_same_weights_and_rows() {
    let dir = tmp("test-resume");
    let cfg = small_config(&dir, "");
    let whole = dir.join("whole");
    train_ok(&cfg, &whole);

    let cut = dir.join("cut");
    // Kill it mid-run, after a few checkpoints.
    train_and_kill(&cfg, &cut, |r| progress_rows(r) > 5);
    assert!(
        !cut.join("model.safetensors").exists(),
        "the run was killed before it finished"
    );
    let out = bin()
        .args(["train", "--no-progress", "--resume"])
        .arg(&cut)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));

    let a = std::fs::read(whole.join("model.safetensors")).unwrap();
    let b = std::fs::read(cut.join("model.safetensors")).unwrap();
    assert!(
        a == b,
        "a resumed run ends with other weights than an uninterrupted one"
    );
    assert_eq!(
        progress_values(&whole),
        progress_values(&cut),
        "lost or doubled rows"
    );
    assert_eq!(progress_values(&cut).len(), 1 + 32);
    // A finished run is not resumed again.
    let out = bin()
        .args(["train", "--resume"])
        .arg(&cut)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_run_killed_before_its_first_checkpoint_resumes_from_the_start() {
    let dir = tmp("test-early");
    let cfg = small_config_with(&dir, &[("checkpoint_every = 1", "checkpoint_every = 1000")]);
    let whole = dir.join("whole");
    train_ok(&cfg, &whole);
    let cut = dir.join("cut");
    train_and_kill(&cfg, &cut, |r| progress_rows(r) >= 3);
    assert!(
        !cut.join("checkpoint.safetensors").exists() && !cut.join("model.safetensors").exists()
    );
    let out = bin()
        .args(["train", "--no-progress", "--resume"])
        .arg(&cut)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let model = |d: &Path| std::fs::read(d.join("model.safetensors")).unwrap();
    assert!(model(&whole) == model(&cut));
    assert_eq!(progress_values(&whole), progress_values(&cut));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_diverging_run_stops_naming_the_update_and_keeps_its_checkpoint() {
    let dir = tmp("test-nan");
    let cfg = small_config(&dir, "");
    let run = dir.join("run");
    let ck = run.join("checkpoint.safetensors");
    train_and_kill(&cfg, &run, |r| r.join("checkpoint.safetensors").exists());
    // Poison the critic with a finite weight at f32's edge (a NaN would be refused as a
    // damaged file): its output overflows at the next rollout.
    use crane_rl::run::checkpoint::{Array, Checkpoint};
    let mut c = Checkpoint::load(&ck).unwrap();
    if let Some(Array::F32(_, w)) = c.arrays.get_mut("param.critic.value.weight") {
        w.iter_mut().for_each(|x| *x = f32::MAX);
    } else {
        panic!("no critic weight in the checkpoint");
    }
    c.save(&ck).unwrap();
    let before = std::fs::read(&ck).unwrap();
    let out = bin()
        .args(["train", "--no-progress", "--resume"])
        .arg(&run)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let msg = String::from_utf8_lossy(&out.stderr);
    let updates = c.u64_meta(&ck, "updates").unwrap();
    assert!(
        msg.contains(&format!("update {}", updates + 1)) && msg.contains("non-finite value"),
        "{msg}"
    );
    assert!(msg.contains("checkpoint.safetensors"), "{msg}");
    assert_eq!(
        std::fs::read(&ck).unwrap(),
        before,
        "the last checkpoint is left as it was"
    );
    assert!(Checkpoint::load(&ck).is_ok());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The numbers of the column `name` of CSV text (its header the first line).
fn column(csv: &str, name: &str) -> Vec<f64> {
    let mut lines = csv.lines();
    let head = lines.next().expect("a header");
    let col = head
        .split(',')
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {head}"));
    lines
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect()
}

/// A CSV file without the columns that measure time.
fn csv_values(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let timing = ["steps_per_s", "rollout_s", "env_s", "update_s", "wall_s"];
    text.lines()
        .map(|l| {
            l.split(',')
                .zip(&header)
                .filter(|(_, h)| !timing.contains(h))
                .map(|(v, _)| v)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

/// Every file a finished run leaves, compared between two run folders.
fn assert_same_run(a: &Path, b: &Path, what: &str) {
    for f in ["progress.csv", "eval.csv", "final_episodes.csv"] {
        assert_eq!(
            csv_values(&a.join(f)),
            csv_values(&b.join(f)),
            "{what}: {f}"
        );
    }
    for f in ["model.safetensors", "best_model.safetensors"] {
        let same = std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap();
        assert!(same, "{what}: {f} differs");
    }
}

/// A copy of a run folder, as a run killed later or earlier would have left it.
fn copy_run(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

/// `train --resume run`, which must succeed.
fn resume(run: &Path) {
    let out = bin()
        .args(["train", "--no-progress", "--resume"])
        .arg(run)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
}

/// The rows of eval.csv whose `final` column is 1, without the wall-clock column.
fn final_rows(run: &Path) -> Vec<String> {
    let rows = csv_values(&run.join("eval.csv"));
    let col = rows[0].split(',').position(|h| h == "final").unwrap();
    rows.into_iter()
        .filter(|l| l.split(',').nth(col) == Some("1"))
        .collect()
}

/// A small run with both normalisers, a linear learning rate, target_kl and exploration noise
/// held over 3 steps (rollout state a checkpoint must carry): 6 updates,
/// checkpoints after updates 4 and 6 (the end), evaluations at 1024, 2048 and the final one.
fn resume_config(dir: &Path) -> PathBuf {
    small_config_with(
        dir,
        &[
            ("total_timesteps = 16384", "total_timesteps = 3072"),
            ("eval_freq = 4096", "eval_freq = 1024"),
            ("checkpoint_every = 1", "checkpoint_every = 4"),
            (
                "gamma = 0.99\n",
                "gamma = 0.99\nnormalize_obs = true\nnormalize_reward = true\nlr_schedule = \"linear\"\ntarget_kl = 0.01\nnoise_hold = 3\n",
            ),
        ],
    )
}

#[test]
fn resume_is_exact_with_normalisers_lr_schedule_target_kl_and_held_noise() {
    let dir = tmp("resume-all");
    let cfg = resume_config(&dir);
    let whole = dir.join("whole");
    train_ok(&cfg, &whole);
    assert_eq!(final_rows(&whole).len(), 1);
    // Killed between the last checkpoint (the end's) and model.safetensors: before the final
    // evaluation, halfway through writing its row, and after it (with final_episodes.csv and
    // best_model written). The final evaluation is redone, never doubled.
    let eval = std::fs::read_to_string(whole.join("eval.csv")).unwrap();
    let last = eval.trim_end().rfind('\n').unwrap() + 1;
    let ends: [(&str, &str, bool); 3] = [
        ("before-final", &eval[..last], false),
        ("half-final-row", &eval[..last + 12], false),
        ("after-final", &eval, true),
    ];
    for (name, eval_text, episodes) in ends {
        let run = dir.join(name);
        copy_run(&whole, &run);
        std::fs::remove_file(run.join("model.safetensors")).unwrap();
        std::fs::write(run.join("eval.csv"), eval_text).unwrap();
        if !episodes {
            std::fs::remove_file(run.join("final_episodes.csv")).unwrap();
        }
        resume(&run);
        assert_same_run(&whole, &run, name);
    }
    // Killed during training: before the first checkpoint, about it, past it and about the end.
    for rows in [2, 4, 5, 6] {
        let cut = dir.join(format!("cut{rows}"));
        train_and_kill(&cfg, &cut, |r| progress_rows(r) > rows);
        if !cut.join("model.safetensors").exists() {
            resume(&cut);
        }
        assert_same_run(&whole, &cut, &format!("killed after {rows} progress rows"));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every file in a folder, by name.
fn folder_bytes(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            let name = e.file_name().to_string_lossy().into_owned();
            (name, std::fs::read(e.path()).unwrap())
        })
        .collect()
}

/// The weights a model file holds (its metadata names the config, whose total may differ).
fn weights(path: &Path) -> Vec<(String, Vec<f32>)> {
    use crane_rl::run::checkpoint::{Array, Checkpoint};
    Checkpoint::load(path)
        .unwrap()
        .arrays
        .into_iter()
        .filter_map(|(k, a)| match a {
            Array::F32(_, v) => Some((k, v)),
            Array::F64(..) => None,
        })
        .collect()
}

#[test]
fn a_finished_run_extends_to_a_larger_total_as_if_it_had_been_set_from_the_start() {
    let dir = tmp("test-extend");
    let cfg = small_config_with(
        &dir,
        &[
            ("total_timesteps = 16384", "total_timesteps = 2048"),
            ("eval_freq = 4096", "eval_freq = 1024"),
            ("checkpoint_every = 1", "checkpoint_every = 3"),
        ],
    );
    let train = |out: &Path, sets: &[&str]| {
        let mut cmd = train_cmd(&cfg, out);
        for s in sets {
            cmd.args(["--set", s]);
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{}", text(&out));
    };
    let short = dir.join("short");
    train(&short, &[]);
    let direct = dir.join("direct");
    train(&direct, &["train.total_timesteps=4096"]);
    let extend = |run: &Path, sets: &[&str]| {
        let mut cmd = bin();
        cmd.args(["train", "--no-progress", "--resume"]).arg(run);
        for s in sets {
            cmd.args(["--set", s]);
        }
        cmd.output().unwrap()
    };
    // Refused with one line and exit 2, the folder untouched: not beyond the end, another key.
    let before = folder_bytes(&short);
    for (set, needle) in [
        ("train.total_timesteps=2048", "more than 2048"),
        ("train.total_timesteps=1000", "more than 2048"),
        ("ppo.ent_coef=0.01", "only train.total_timesteps"),
        ("train.total_timesteps=-5", "total_timesteps"),
    ] {
        let out = extend(&short, &[set]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{set}: {}", text(&out));
        assert!(
            err.contains(needle) && err.trim().lines().count() == 1,
            "{set}: {err}"
        );
        assert!(
            folder_bytes(&short) == before,
            "{set} changed the run folder"
        );
    }
    let ext = dir.join("ext");
    copy_run(&short, &ext);
    let out = extend(&ext, &["train.total_timesteps=4096"]);
    assert!(out.status.success(), "{}", text(&out));
    // Same training as a run set to 4096 from the start (constant learning rate).
    assert!(
        std::fs::read(ext.join("model.safetensors")).unwrap()
            == std::fs::read(direct.join("model.safetensors")).unwrap()
    );
    assert_eq!(
        csv_values(&ext.join("progress.csv")),
        csv_values(&direct.join("progress.csv"))
    );
    assert_eq!(
        csv_values(&ext.join("final_episodes.csv")),
        csv_values(&direct.join("final_episodes.csv"))
    );
    assert_eq!(
        weights(&ext.join("best_model.safetensors")),
        weights(&direct.join("best_model.safetensors"))
    );
    // The earlier end stays on record under its timesteps; its final row counts as the
    // evaluation at 2048, where the direct run has a periodic one.
    assert!(
        std::fs::read(ext.join("model-2048.safetensors")).unwrap()
            == std::fs::read(short.join("model.safetensors")).unwrap()
    );
    assert_eq!(
        csv_values(&ext.join("final_episodes-2048.csv")),
        csv_values(&short.join("final_episodes.csv"))
    );
    let finals = final_rows(&ext);
    assert_eq!(finals.len(), 2, "{finals:?}");
    assert_eq!(finals[0], final_rows(&short)[0]);
    let without_2048 = |run: &Path| -> Vec<String> {
        csv_values(&run.join("eval.csv"))
            .into_iter()
            .filter(|r| !r.starts_with("2048,"))
            .collect()
    };
    assert_eq!(without_2048(&ext), without_2048(&direct));
    // An extension killed half-way resumes to the same files.
    for rows in [5, 7] {
        let cut = dir.join(format!("cut{rows}"));
        copy_run(&short, &cut);
        let mut cmd = bin();
        cmd.args(["train", "--no-progress", "--resume"])
            .arg(&cut)
            .args(["--set", "train.total_timesteps=4096"]);
        kill_when(cmd, &cut, |r| progress_rows(r) > rows);
        // Killed after the earlier end was renamed, before the new end.
        if !cut.join("model.safetensors").exists() {
            resume(&cut);
        }
        assert_same_run(&ext, &cut, &format!("extension killed after {rows} rows"));
        assert_eq!(final_rows(&cut), finals);
    }
    // The extended run has finished too.
    let out = extend(&ext, &[]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[cfg(unix)]
#[test]
fn ctrl_c_stops_after_the_update_with_a_checkpoint_and_resumes_exactly() {
    use std::io::BufRead;
    let dir = tmp("test-ctrl-c");
    let cfg = small_config_with(&dir, &[("checkpoint_every = 1", "checkpoint_every = 100")]);
    let whole = dir.join("whole");
    train_ok(&cfg, &whole);
    let cut = dir.join("cut");
    let mut child = train_cmd(&cfg, &cut)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
    let mut last = String::new();
    let mut sent = false;
    for l in lines {
        last = l.unwrap();
        if !sent && last.starts_with("update     3") {
            let pid = child.id().to_string();
            let kill = std::process::Command::new("kill")
                .args(["-INT", &pid])
                .status();
            assert!(kill.unwrap().success());
            sent = true;
        }
    }
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{last}");
    assert!(
        last.contains("--resume") && last.contains(&cut.display().to_string()),
        "{last}"
    );
    // The checkpoint was written at the update it stopped after (none was due before 100).
    use crane_rl::run::checkpoint::Checkpoint;
    let ck = cut.join("checkpoint.safetensors");
    let updates = Checkpoint::load(&ck)
        .unwrap()
        .u64_meta(&ck, "updates")
        .unwrap();
    assert_eq!(updates as usize + 1, progress_rows(&cut));
    assert!(updates >= 3 && !cut.join("model.safetensors").exists());
    resume(&cut);
    assert_same_run(&whole, &cut, "stopped by Ctrl-C");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `lr_schedule = "linear"` as SB3 applies it: each update's learning rates are the initial
/// ones times the fraction of the budget left after its rollout (1 - timesteps / total), so
/// the last update of a run that ends on a rollout boundary steps with 0.
#[test]
fn a_linear_schedule_scales_each_update_by_the_budget_left() {
    let dir = tmp("lr-linear");
    let run = dir.join("run");
    let o = bin()
        .args(["train", "--config"])
        .arg(small_config(&dir, ""))
        .args(["--out"])
        .arg(&run)
        .args([
            "--set",
            "ppo.lr_schedule=\"linear\"",
            "--set",
            "ppo.actor_lr=0.001",
            "--set",
            "ppo.critic_lr=0.0005",
            "--set",
            "train.total_timesteps=2048",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let text = std::fs::read_to_string(run.join("progress.csv")).unwrap();
    let steps = column(&text, "timesteps");
    assert_eq!(steps.len(), 4, "{text}");
    for (k, &t) in steps.iter().enumerate() {
        assert_eq!(t, 512.0 * (k + 1) as f64);
        let left = 1.0 - t / 2048.0;
        for (name, lr) in [("actor_lr", 0.001), ("critic_lr", 0.0005)] {
            let got = column(&text, name)[k];
            assert!(
                (got - lr * left).abs() <= 1e-15,
                "update {}: {name} {got}",
                k + 1
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A checkpoint written under another replay fingerprint (crate version, environment and
/// learner replay versions), or under none, is refused on `--resume` with one line naming both,
/// exit code 2, and nothing in the folder changes, even for an extension that would write.
#[test]
fn resume_refuses_a_checkpoint_of_another_replay_fingerprint() {
    use crane_rl::run::checkpoint::Checkpoint;
    let dir = tmp("test-fingerprint");
    let cfg = small_config_with(
        &dir,
        &[
            ("total_timesteps = 16384", "total_timesteps = 1024"),
            ("eval_freq = 4096", "eval_freq = 0"),
        ],
    );
    let run = dir.join("run");
    train_ok(&cfg, &run);
    let ckpt = run.join("checkpoint.safetensors");
    let mut ck = Checkpoint::load(&ckpt).unwrap();
    let ours = ck.meta["replay_fingerprint"].as_str().unwrap().to_string();
    assert!(
        ours.starts_with(&format!(
            "crane-rl {} env lunar r",
            env!("CARGO_PKG_VERSION")
        )) && ours.contains(" learner r"),
        "{ours}"
    );
    let theirs = ours.replace("learner r", "learner r9");
    for (stored, needles) in [
        (Some(theirs.as_str()), vec![theirs.as_str(), ours.as_str()]),
        (None, vec!["records no replay fingerprint", ours.as_str()]),
    ] {
        match stored {
            Some(s) => ck.meta.insert("replay_fingerprint".into(), s.into()),
            None => ck.meta.remove("replay_fingerprint"),
        };
        ck.save(&ckpt).unwrap();
        let before = folder_bytes(&run);
        let out = bin()
            .args(["train", "--no-progress", "--resume"])
            .arg(&run)
            .args(["--set", "train.total_timesteps=2048"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{}", text(&out));
        assert_eq!(err.lines().count(), 1, "{err}");
        for n in needles {
            assert!(err.contains(n), "{err} lacks {n}");
        }
        assert!(folder_bytes(&run) == before, "the refused resume wrote");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A killed run whose folder was damaged is refused on `--resume` with one line, exit code 2,
/// and every file as it was: a config.toml edited after the checkpoint (the checks used to run
/// after the logs were cut back), a progress log cut short (it used to continue with a gap),
/// and a lost checkpoint whose log shows one was written (it used to start again from update 0
/// over the logs).
#[test]
fn a_damaged_run_folder_is_refused_on_resume_and_left_as_it_was() {
    let dir = tmp("test-damaged");
    let cfg = small_config(&dir, "");
    let killed = dir.join("killed");
    train_and_kill(&cfg, &killed, |r| progress_rows(r) > 6);
    assert!(!killed.join("model.safetensors").exists());
    let edit = |name: &str, f: &dyn Fn(&str) -> String| {
        let run = dir.join(name);
        copy_run(&killed, &run);
        let p = run.join(if name == "config" {
            "config.toml"
        } else {
            "progress.csv"
        });
        std::fs::write(&p, f(&std::fs::read_to_string(&p).unwrap())).unwrap();
        run
    };
    let config = edit("config", &|t| t.replace("seed = 0", "seed = 7"));
    // Rows 2 to 4 gone: the checkpoint is past them.
    let progress = edit("progress", &|t| {
        let lines: Vec<&str> = t.lines().collect();
        let kept: Vec<&str> = [&lines[..2], &lines[5..]].concat();
        format!("{}\n", kept.join("\n"))
    });
    let lost = dir.join("lost");
    copy_run(&killed, &lost);
    std::fs::remove_file(lost.join("checkpoint.safetensors")).unwrap();
    for (run, needle) in [
        (&config, "another config.toml"),
        (&progress, "cannot be continued without a gap"),
        (&lost, "checkpoint.safetensors: missing, but"),
    ] {
        let before = folder_bytes(run);
        refused(&["--resume".as_ref(), run.as_os_str()], &[needle]);
        assert!(
            folder_bytes(run) == before,
            "the refused resume wrote in {run:?}"
        );
    }
    // The undamaged folder still resumes, and clears what a killed writer left half-written
    // (a temporary file of a process that has exited).
    let dead = std::process::Command::new("true").spawn().unwrap();
    let pid = dead.id();
    let mut dead = dead;
    dead.wait().unwrap();
    let left = killed.join(format!(".checkpoint.safetensors.tmp-{pid}"));
    std::fs::write(&left, b"half a checkpoint").unwrap();
    resume(&killed);
    assert!(killed.join("model.safetensors").exists());
    assert!(
        !left.exists(),
        "the killed writer's temporary file is still there"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--set nope.x=1` and an unknown key inside a table are blamed on the `--set` that wrote
/// them, not on the config file.
#[test]
fn an_unknown_key_from_a_set_is_blamed_on_the_set() {
    let dir = tmp("test-unknown-set");
    let cfg = small_config(&dir, "");
    for set in ["nope.x=1", "env.reward.c3=1"] {
        let o = train_cmd(&cfg, &dir.join("run"))
            .args(["--set", set])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(
            err.contains(&format!("--set {set}:")) && err.contains("unknown field"),
            "{err}"
        );
        assert!(!dir.join("run").exists());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
