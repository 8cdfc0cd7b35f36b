//! Studies and sweeps on a real PostgreSQL server: workers numbering trials contiguously, a
//! worker killed mid-trial, the database going away, refused connections, Optuna reading the
//! study, and sweeps run through the database (on a shared disk, and with no disk shared).
//!
//! Needs `CRANE_RL_TEST_PG`, the URL of a server where the tests may create databases (for
//! example `postgresql://crane@127.0.0.1:55432/postgres`; `.ci/run` starts one). Without it
//! each test prints a notice and passes. `CRANE_RL_TEST_PG_PASSWORD_URL` (a role that needs its
//! password) adds the wrong-password case; `CRANE_RL_OPTUNA_PYTHON` (with psycopg) the Optuna
//! case.

mod common;
use common::{bin, table_without_walls, text, tiny_study, tmp, TINY_SPACE};

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crane_rl::store::db::Location;
use crane_rl::store::{Direction, Storage, TrialRecord, TrialState};

/// The server's admin URL, or a notice and `None`.
fn server() -> Option<String> {
    match std::env::var("CRANE_RL_TEST_PG") {
        Ok(u) if !u.is_empty() => Some(u),
        _ => {
            eprintln!("skipped: set CRANE_RL_TEST_PG to a PostgreSQL URL to run the server tests");
            None
        }
    }
}

/// `url` with its database replaced by `db`.
fn with_db(url: &str, db: &str) -> String {
    let (base, _) = url.rsplit_once('/').expect("a URL with a database");
    format!("{base}/{db}")
}

/// A new, empty database for one test; its URL.
fn fresh_db(admin: &str, name: &str) -> String {
    let db = format!("crt_{name}_{}", std::process::id());
    let mut c = postgres::Client::connect(admin, postgres::NoTls).expect("the test server");
    c.batch_execute(&format!("DROP DATABASE IF EXISTS {db} WITH (FORCE)"))
        .unwrap();
    c.batch_execute(&format!("CREATE DATABASE {db}")).unwrap();
    with_db(admin, &db)
}

fn trials(url: &str, study: &str) -> Vec<TrialRecord> {
    let mut s = Storage::open(&Location::parse(url).unwrap()).unwrap();
    let id = s.study(study, Direction::Maximize).unwrap();
    s.trials(id).unwrap()
}

fn states(t: &[TrialRecord]) -> Vec<TrialState> {
    t.iter().map(|t| t.state).collect()
}

fn finished(t: &[TrialRecord]) -> usize {
    t.iter().filter(|t| t.state.is_finished_ok()).count()
}

fn contiguous(t: &[TrialRecord]) -> bool {
    t.iter().map(|t| t.number).eq(0..t.len() as u64)
}

/// A tiny tune config whose trials take `steps` steps.
fn config(dir: &Path, steps: u64) -> std::path::PathBuf {
    let p = tiny_study(dir, TINY_SPACE);
    let text = std::fs::read_to_string(&p).unwrap().replace(
        "[tune]\nmetric = \"return_mean\"\ntotal_timesteps = 4096",
        &format!("[tune]\nmetric = \"return_mean\"\ntotal_timesteps = {steps}"),
    );
    std::fs::write(&p, text).unwrap();
    p
}

fn tune(cfg: &Path, url: &str, study: &str, trials: u64, out: &Path) -> Command {
    let mut c = bin();
    c.args(["tune", "--config"])
        .arg(cfg)
        .args(["--storage", url, "--study", study, "--trials"])
        .arg(trials.to_string())
        .arg("--out")
        .arg(out);
    c
}

fn wait_until(what: &str, limit_s: u64, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(t0.elapsed() < Duration::from_secs(limit_s), "{what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn quiet(mut c: Command) -> Child {
    c.stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn four_workers_number_their_trials_contiguously() {
    let Some(admin) = server() else { return };
    let url = fresh_db(&admin, "four");
    let dir = tmp("pg-four");
    let cfg = config(&dir, 1024);
    let o = tune(&cfg, &url, "four", 12, &dir.join("out"))
        .args(["--jobs", "4"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let t = trials(&url, "four");
    assert_eq!(finished(&t), 12, "{:?}", states(&t));
    assert_eq!(t.len(), 12);
    assert!(contiguous(&t));
    // Four workers, each with a distinct process: every trial's run folder is its own.
    let dirs: std::collections::BTreeSet<String> = t
        .iter()
        .map(|t| t.user_attrs["run_dir"].to_string())
        .collect();
    assert_eq!(dirs.len(), 12);
}

#[test]
fn a_worker_killed_mid_trial_loses_only_that_trial() {
    let Some(admin) = server() else { return };
    let url = fresh_db(&admin, "kill");
    let dir = tmp("pg-kill");
    let cfg = config(&dir, 65_536);
    let out = dir.join("out");
    let mut a = quiet(tune(&cfg, &url, "kill", 4, &out));
    wait_until("a trial never started", 120, || {
        out.join("trials/0000/progress.csv").exists()
    });
    a.kill().unwrap(); // SIGKILL
    a.wait().unwrap();
    let t = trials(&url, "kill");
    assert_eq!(states(&t), [TrialState::Running]);
    let o = tune(&cfg, &url, "kill", 4, &out)
        .args(["--jobs", "3"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let t = trials(&url, "kill");
    assert_eq!(finished(&t), 4, "{:?}", states(&t));
    assert!(contiguous(&t));
    assert_eq!(t[0].state, TrialState::Fail);
    let reason = t[0].user_attrs["fail_reason"].as_str().unwrap_or("");
    assert!(reason.contains("heartbeat"), "{reason}");
    // Its parameters were re-queued once, as the next trial.
    let retry = t
        .iter()
        .find(|r| r.system_attrs.get("failed_trial") == Some(&0.into()))
        .expect("a retry of trial 0");
    assert_eq!(retry.params, t[0].params);
    assert!(retry.state.is_finished_ok());
}

#[test]
fn the_database_going_away_stops_workers_and_restarted_ones_carry_on() {
    let Some(admin) = server() else { return };
    let url = fresh_db(&admin, "gone");
    let db = url.rsplit_once('/').unwrap().1.to_string();
    let dir = tmp("pg-gone");
    let cfg = config(&dir, 16_384);
    let out = dir.join("out");
    let workers: Vec<Child> = (0..2)
        .map(|_| quiet(tune(&cfg, &url, "gone", 10, &out)))
        .collect();
    wait_until("no trial finished", 120, || {
        Storage::open(&Location::parse(&url).unwrap())
            .ok()
            .and_then(|mut s| {
                let id = s.study("gone", Direction::Maximize).ok()?;
                Some(finished(&s.trials(id).ok()?) >= 1)
            })
            .unwrap_or(false)
    });
    // The server ends every session of the database, as a restart or failover would.
    let mut c = postgres::Client::connect(&admin, postgres::NoTls).unwrap();
    c.execute(
        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity
         WHERE datname = $1 AND pid <> pg_backend_pid()",
        &[&db],
    )
    .unwrap();
    for w in workers {
        let o = w.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains("the database went away"), "{err}");
        assert!(
            err.contains("127.0.0.1") || err.contains("localhost"),
            "{err}"
        );
    }
    let before = trials(&url, "gone");
    let done_before = finished(&before);
    assert!(done_before < 10, "{:?}", states(&before));
    let o = tune(&cfg, &url, "gone", 10, &out)
        .args(["--jobs", "2"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let t = trials(&url, "gone");
    assert_eq!(finished(&t), 10, "{:?}", states(&t));
    assert!(contiguous(&t));
    assert!(!states(&t).contains(&TrialState::Running));
    // Nothing finished before was redone or lost.
    for b in before.iter().filter(|b| b.state.is_finished_ok()) {
        assert_eq!(t[b.number as usize].value, b.value);
        assert_eq!(t[b.number as usize].state, b.state);
    }
}

#[test]
fn refused_connections_name_the_server_never_the_password() {
    let Some(admin) = server() else { return };
    let dir = tmp("pg-refused");
    let cfg = config(&dir, 1024);
    let check = |url: &str, secret: &str, want: &str| {
        let o = tune(&cfg, url, "x", 1, &dir.join("out")).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(want), "{err}");
        assert!(!err.contains(secret), "the password shows: {err}");
        assert!(!dir.join("out").exists());
    };
    check(
        "postgresql://crane:topsecret@127.0.0.1:1/none",
        "topsecret",
        "postgresql://crane@127.0.0.1:1/none: cannot connect",
    );
    check(
        &with_db(&admin, "no_such_database_here"),
        "\u{0}",
        "does not exist",
    );
    let Ok(pw_url) = std::env::var("CRANE_RL_TEST_PG_PASSWORD_URL") else {
        eprintln!("skipped the password cases: set CRANE_RL_TEST_PG_PASSWORD_URL");
        return;
    };
    let (cred, host) = pw_url
        .trim_start_matches("postgresql://")
        .split_once('@')
        .unwrap();
    let (user, password) = cred.split_once(':').unwrap();
    let wrong = format!("postgresql://{user}:wr0ngpass@{host}");
    check(&wrong, "wr0ngpass", "password authentication failed");
    // The right password from PGPASSWORD, and from a password file, with none in the URL:
    // the worker gets in and finds no study `w` (it makes none).
    let bare = format!("postgresql://{user}@{host}");
    let logged_in = |o: &std::process::Output| {
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}", text(o));
        assert!(err.contains("no study `w` here"), "{err}");
    };
    let o = bin()
        .args(["worker", "--storage", &bare, "--study", "w"])
        .env("PGPASSWORD", password)
        .output()
        .unwrap();
    logged_in(&o);
    let pgpass = dir.join("pgpass");
    std::fs::write(&pgpass, format!("*:*:*:{user}:{password}\n")).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&pgpass, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let o = bin()
        .args(["worker", "--storage", &bare, "--study", "w"])
        .env_remove("PGPASSWORD")
        .env("PGPASSFILE", &pgpass)
        .output()
        .unwrap();
    logged_in(&o);
}

#[test]
fn optuna_reads_the_same_study_from_postgres_as_from_sqlite() {
    let Some(admin) = server() else { return };
    let Some(py) = std::env::var("CRANE_RL_OPTUNA_PYTHON")
        .ok()
        .filter(|p| !p.is_empty())
    else {
        eprintln!("skipped: set CRANE_RL_OPTUNA_PYTHON to a Python with optuna and psycopg");
        return;
    };
    let url = fresh_db(&admin, "optuna");
    let dir = tmp("pg-optuna");
    let cfg = config(&dir, 2048);
    let sqlite = dir.join("study.db");
    for (storage, out) in [(url.as_str(), "pg"), (sqlite.to_str().unwrap(), "sq")] {
        let o = tune(&cfg, storage, "same", 5, &dir.join(out))
            .args(["--seed", "3"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
    }
    let script = "import json, sys, optuna\n\
        st = optuna.load_study(storage=sys.argv[1], study_name='same')\n\
        print(json.dumps([[t.number, t.state.name, t.params, t.value, \
        sorted(t.intermediate_values.items()), t.user_attrs, \
        sorted(str(d) for d in t.distributions.values())] for t in st.trials], sort_keys=True))\n";
    let view = |storage: &str| {
        let o = Command::new(&py)
            .args(["-c", script, storage])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let from_pg = view(&url);
    let from_sqlite = view(&format!("sqlite:///{}", sqlite.display()));
    assert!(from_pg.contains("COMPLETE"), "{from_pg}");
    assert_eq!(from_pg, from_sqlite);
}

#[test]
fn a_sweep_through_the_database_equals_the_same_sweep_without() {
    let Some(admin) = server() else { return };
    let url = fresh_db(&admin, "sweep");
    let dir = tmp("pg-sweep");
    let cfg = dir.join("sweep.toml");
    let text_cfg = std::fs::read_to_string(config(&dir, 1024)).unwrap();
    let train_only = text_cfg
        .split("[tune]")
        .next()
        .unwrap()
        .replace("total_timesteps = 100000", "total_timesteps = 4096");
    std::fs::write(&cfg, train_only).unwrap();
    let sweep = |out: &str, db: bool| {
        let mut c = bin();
        c.args(["eval", "--seeds", "4", "--episodes", "3", "--jobs", "1"])
            .arg("--config")
            .arg(&cfg)
            .arg("--out")
            .arg(dir.join(out));
        if db {
            c.args(["--storage", &url, "--study", "sw"]);
        }
        c
    };
    let mut via_db = sweep("db", true)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // A second worker takes runs from the same study once they are enqueued.
    wait_until("the runs were never enqueued", 60, || {
        trials(&url, "sw").len() == 4
    });
    let w = bin()
        .args(["worker", "--storage", &url, "--study", "sw", "--jobs", "1"])
        .output()
        .unwrap();
    assert!(w.status.success(), "{}", text(&w));
    assert!(via_db.wait().unwrap().success());
    let o = sweep("plain", false).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    for f in ["runs.csv", "summary.csv"] {
        assert_eq!(
            table_without_walls(&dir.join("db").join(f)),
            table_without_walls(&dir.join("plain").join(f)),
            "{f}"
        );
    }
    let t = trials(&url, "sw");
    assert_eq!(t.len(), 4);
    assert!(t.iter().all(|t| t.state == TrialState::Complete));
    // Run again: nothing is enqueued twice, nothing retrained.
    let o = sweep("db", true).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(trials(&url, "sw").len(), 4);
}

#[test]
fn a_sweep_whose_workers_share_no_disk_equals_the_same_sweep_on_one_host() {
    let Some(admin) = server() else { return };
    let url = fresh_db(&admin, "far");
    let dir = tmp("pg-far");
    common::sweep_without_a_shared_disk(&url, &dir, 10);
}

#[test]
fn a_protocol_on_two_hosts_through_the_server_trains_each_run_once() {
    let Some(admin) = server() else { return };
    let url = fresh_db(&admin, "protocol");
    let dir = tmp("pg-protocol");
    // Two start-up trials (seeded by their numbers, so the same on any host), the top one
    // retrained on two seeds with a Beta swap.
    std::fs::write(
        dir.join("pair.toml"),
        "[env]\nid = \"lunar\"\n\n[policy]\ndistribution = \"gaussian\"\nactor_hidden = [16, 16]\n\
         critic_hidden = [16, 16]\n\n[ppo]\nn_envs = 4\nn_steps = 128\nbatch_size = 128\nn_epochs = 1\n\n\
         [train]\ntotal_timesteps = 1024\neval_freq = 512\neval_episodes = 1\nfinal_eval_episodes = 1\n\n\
         [tune]\nmetric = \"return_mean\"\ntotal_timesteps = 1024\nn_startup_trials = 5\n\n\
         [tune.params]\n\"ppo.actor_lr\" = { type = \"float\", low = 1e-5, high = 1e-3, log = true }\n",
    )
    .unwrap();
    let cfg = dir.join("protocol.toml");
    std::fs::write(
        &cfg,
        "pairs = [\"pair.toml\"]\ntrials = 2\ntop = 1\nseeds = [0, 1]\nepisodes = 2\n\n\
         [[swaps]]\npair = \"pair\"\nfamily = \"beta\"\n",
    )
    .unwrap();
    let host = || {
        bin()
            .args([
                "protocol",
                "--jobs",
                "1",
                "--no-episodes",
                "--storage",
                &url,
                "--config",
            ])
            .arg(&cfg)
            .arg("--out")
            .arg(dir.join("p"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let hosts = [host(), host()];
    let outs: Vec<_> = hosts
        .into_iter()
        .map(|h| h.wait_with_output().unwrap())
        .collect();
    for o in &outs {
        assert!(o.status.success(), "{}", text(o));
    }
    assert_eq!(finished(&trials(&url, "protocol/pair")), 2);
    let runs = trials(&url, "protocol/retrain");
    assert_eq!(runs.len(), 4, "each run enqueued once");
    assert!(runs.iter().all(|t| t.state == TrialState::Complete));
    let table = std::fs::read_to_string(dir.join("p/retrain/pair-1/runs.csv")).unwrap();
    assert_eq!(table.lines().count(), 1 + 16, "{table}");
}

#[test]
fn study_names_with_quotes_semicolons_and_comments_reach_the_server_only_as_parameters() {
    let Some(admin) = server() else { return };
    let url = fresh_db(&admin, "names");
    let dir = tmp("pg-names");
    let cfg = tiny_study(&dir, TINY_SPACE);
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
        .args(["--storage", &url, "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(finished(&trials(&url, name)), 1);
    let s = Storage::open(&Location::parse(&url).unwrap()).unwrap();
    assert!(s.has_study(name).unwrap() && !s.has_study("a").unwrap());
}

/// The TLS-only server's URL and its CA and another CA's certificates, or a notice and `None`.
fn tls_server() -> Option<(String, String, String)> {
    let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
    match (
        var("CRANE_RL_TEST_PG_TLS"),
        var("CRANE_RL_TEST_PG_TLS_CA"),
        var("CRANE_RL_TEST_PG_TLS_OTHER_CA"),
    ) {
        (Some(u), Some(ca), Some(other)) => Some((u, ca, other)),
        _ => {
            eprintln!(
                "skipped: set CRANE_RL_TEST_PG_TLS, CRANE_RL_TEST_PG_TLS_CA and \
                 CRANE_RL_TEST_PG_TLS_OTHER_CA (`.ci/run` starts such a server)"
            );
            None
        }
    }
}

/// `crane-rl tune --trials 1` of a tiny study through `storage`.
fn tune_through(dir: &Path, storage: &str, out: &str) -> std::process::Output {
    let cfg = tiny_study(dir, TINY_SPACE);
    bin()
        .args([
            "tune",
            "--trials",
            "1",
            "--study",
            out,
            "--set",
            "train.total_timesteps=512",
        ])
        .args(["--storage", storage, "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join(out))
        .output()
        .unwrap()
}

#[test]
fn tls_verify_full_connects_and_each_failed_check_is_named_in_one_line() {
    let Some((url, ca, other)) = tls_server() else {
        return;
    };
    // The server's own database, with study names of this process.
    let dir = tmp("pg-tls");
    let with = |host: &str, q: &str| url.replace("127.0.0.1", host) + "?" + q;
    let full = with(
        "127.0.0.1",
        &format!("sslmode=verify-full&sslrootcert={ca}"),
    );
    let pid = std::process::id();
    let o = tune_through(&dir, &full, &format!("full-{pid}"));
    assert!(o.status.success(), "{}", text(&o));
    // verify-ca checks the chain and not the name; `localhost` is not on the certificate.
    let ca_only = with("localhost", &format!("sslmode=verify-ca&sslrootcert={ca}"));
    let o = tune_through(&dir, &ca_only, &format!("ca-{pid}"));
    assert!(o.status.success(), "{}", text(&o));
    let refused = |storage: String, want: &str| {
        let o = tune_through(&dir, &storage, &format!("refused-{pid}"));
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(2), "{want}: {}", text(&o));
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(want), "{want}: {err}");
    };
    refused(
        with(
            "127.0.0.1",
            &format!("sslmode=verify-full&sslrootcert={other}"),
        ),
        "not signed by the CA of sslrootcert=",
    );
    refused(
        with(
            "localhost",
            &format!("sslmode=verify-full&sslrootcert={ca}"),
        ),
        "not made out to host `localhost`",
    );
    refused(
        with("127.0.0.1", "sslmode=disable"),
        "takes TLS connections only",
    );
    refused(
        with(
            "127.0.0.1",
            "sslmode=verify-full&sslrootcert=/no/such/ca.pem",
        ),
        "/no/such/ca.pem",
    );
    refused(with("127.0.0.1", "sslmode=allow"), "sslmode=allow: one of");
}
