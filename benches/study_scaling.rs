//! The coordination overhead of one shared study: W workers on one study run a synthetic
//! objective that sleeps S seconds (so two cores can host many workers), and the study's
//! trials per second are set against the ideal W / S. Each worker is a thread with its own
//! connection, as a worker process has; everything else is the real worker loop (stale check,
//! the locked ask with TPE sampling over every earlier trial, heartbeats, the tell).
//!
//! `cargo bench --bench study_scaling -- [STORAGE...] [--sleep S] [--per-worker K]`
//! STORAGE: an SQLite file path or a postgresql:// URL (default: a temporary SQLite file, plus
//! `$CRANE_RL_TEST_PG` when set).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crane_rl::store::db::Location;
use crane_rl::tune::study::{Study, StudyOptions};

const CONFIG: &str = "[env]\nid = \"lunar\"\n\n[train]\ntotal_timesteps = 4096\neval_freq = 0\n\n\
[tune]\nmetric = \"return_mean\"\ntotal_timesteps = 4096\nheartbeat_interval_s = 1\ngrace_period_s = 60\n\n\
[tune.params]\n\
\"ppo.actor_lr\" = { type = \"float\", low = 1e-5, high = 1e-2, log = true }\n\
\"ppo.gamma\" = { type = \"float\", low = 0.9, high = 0.9999 }\n\
\"ppo.n_epochs\" = { type = \"int\", low = 1, high = 20 }\n";

fn main() {
    let mut args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let flag = |args: &mut Vec<String>, name: &str, default: f64| -> f64 {
        match args.iter().position(|a| a == name) {
            Some(i) if i + 1 < args.len() => {
                let v = args[i + 1].parse().expect("a number");
                args.drain(i..i + 2);
                v
            }
            _ => default,
        }
    };
    let sleep = flag(&mut args, "--sleep", 1.0);
    let per_worker = flag(&mut args, "--per-worker", 8.0) as u64;
    let dir = std::env::temp_dir().join(format!("crane-rl-scaling-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    let config = dir.join("synthetic.toml");
    std::fs::write(&config, CONFIG).expect("the config");
    let mut stores = args;
    if stores.is_empty() {
        stores.push(dir.join("study.db").display().to_string());
        if let Ok(u) = std::env::var("CRANE_RL_TEST_PG") {
            stores.push(u);
        }
    }
    println!("| storage | workers | trials | wall (s) | trials/s | ideal | fraction of ideal |");
    println!("|---|---|---|---|---|---|---|");
    for store in &stores {
        let at = Location::parse(store).expect("a storage");
        for workers in [1u64, 4, 16] {
            let n = workers * per_worker;
            let opts = StudyOptions {
                config: config.clone(),
                sets: Vec::new(),
                storage: at.clone(),
                name: format!("scaling-{workers}-{}", std::process::id()),
                dir: dir.join(format!("w{workers}")),
                n_trials: n,
                seed: 0,
            };
            let wall = run(&opts, workers, sleep);
            let rate = n as f64 / wall;
            let ideal = workers as f64 / sleep;
            println!(
                "| {at} | {workers} | {n} | {wall:.2} | {rate:.3} | {ideal:.3} | {:.3} |",
                rate / ideal
            );
        }
    }
    let _ = std::fs::remove_dir_all::<PathBuf>(dir);
}

/// Wall seconds for `workers` threads to finish the study.
fn run(opts: &StudyOptions, workers: u64, sleep: f64) -> f64 {
    // Open (and create) the study once before the clock starts, as a real study would be.
    drop(Study::open(opts.clone()).expect("the study opens"));
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                let objective = Box::new(move |x: &[f64]| {
                    std::thread::sleep(Duration::from_secs_f64(sleep));
                    x.iter().sum::<f64>()
                });
                let mut study = Study::open(opts.clone())
                    .expect("the study opens")
                    .with_objective(objective);
                study.run_worker(&mut |_| {}).expect("the worker runs");
            });
        }
    });
    t0.elapsed().as_secs_f64()
}
