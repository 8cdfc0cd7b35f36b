//! `crane-rl eval`: the seed sweeper. Trains a config on several seeds (and the swap test),
//! scores every model on the test episodes, and writes the sweep's tables.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

use super::emit;
use crate::error::{Error, Result};
use crate::policy::Deterministic;
use crate::store::db::Location;
use crate::sweep::queue::{self, SweepQueue};
use crate::sweep::{
    self, hms, job_state, summary, JobState, RunJob, Scoring, SweepProgress, SweepSpec,
};

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// The config to sweep (a training config, or a tuned trial's TOML).
    #[arg(long, required_unless_present = "run", conflicts_with = "run")]
    pub config: Option<PathBuf>,
    /// Seeds: a count N (seeds 0..N-1) or a comma-separated list (3,5,7).
    #[arg(long, default_value = "10", conflicts_with = "run")]
    pub seeds: String,
    /// Test episodes per model and mode.
    #[arg(long, default_value_t = 25)]
    pub episodes: u64,
    /// Also retrain the same hyperparameters with this family (the swap test).
    #[arg(long, value_name = "DIST", conflicts_with = "run")]
    pub swap: Option<String>,
    /// Trainings at once (default: the number of cores). With --storage, 0: this host trains
    /// nothing, it enqueues the runs, waits for the workers and writes the summary.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Sweep folder (default: sweeps/<config file stem>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override a config value as in `train` (repeatable).
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE", conflicts_with = "run")]
    pub set: Vec<String>,
    /// Score run folders that exist already instead of training.
    #[arg(long, num_args = 1.., value_name = "RUN_DIR")]
    pub run: Vec<PathBuf>,
    /// The deterministic test action: mean, mode or median (default: each run's
    /// `[policy] deterministic`). Changing it rescores the runs.
    #[arg(long, value_name = "KIND")]
    pub deterministic: Option<String>,
    /// Plain log lines even on a terminal.
    #[arg(long)]
    pub no_progress: bool,
    /// Run the sweep through a shared study (an SQLite file or postgresql://user@host/db):
    /// each run becomes a trial that any `crane-rl worker --storage ... --study ...` on any
    /// host may take; this command works too (--jobs) and writes the summary at the end.
    #[arg(long, requires = "study", conflicts_with = "run")]
    pub storage: Option<String>,
    /// The study's name in --storage.
    #[arg(long, requires = "storage")]
    pub study: Option<String>,
    /// Where the runs' files go with --storage: `shared-disk` (the default: every worker
    /// writes into the sweep folder, at the same path on every host) or `study` (no shared
    /// disk: workers store finished runs in the study, and this command fetches them into
    /// the sweep folder before it writes the summary).
    #[arg(
        long,
        value_name = "WHERE",
        requires = "storage",
        default_value = "shared-disk"
    )]
    pub artifacts: String,
}

fn parse_deterministic(text: &str) -> Result<Deterministic> {
    Deterministic::parse(text)
        .ok_or_else(|| Error::usage(format!("--deterministic {text}: one of mean, mode, median")))
}

/// `10` → 0..9; `3,5,7` → [3, 5, 7].
pub fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let bad = || {
        Error::usage(format!(
            "--seeds {text}: give a count (10) or a comma-separated list of seeds (3,5,7)"
        ))
    };
    if !text.contains(',') {
        let n: u64 = text.trim().parse().map_err(|_| bad())?;
        if n == 0 || n > 10_000 {
            return Err(Error::usage(format!(
                "--seeds {n}: between 1 and 10000 seeds"
            )));
        }
        return Ok((0..n).collect());
    }
    let mut seeds = Vec::new();
    for part in text.split(',') {
        let s: u64 = part.trim().parse().map_err(|_| bad())?;
        if seeds.contains(&s) {
            return Err(Error::usage(format!("--seeds {text}: seed {s} twice")));
        }
        seeds.push(s);
    }
    Ok(seeds)
}

pub fn run(args: &EvalArgs, out: &mut dyn Write) -> Result<()> {
    if args.episodes == 0 || args.episodes > 100_000 {
        return Err(Error::usage(format!(
            "--episodes {}: between 1 and 100000",
            args.episodes
        )));
    }
    let in_study = artifacts_in_study(&args.artifacts)?;
    // Through a study, this host may only enqueue, wait and collect.
    let wait_only = args.storage.is_some() && args.jobs == Some(0);
    let jobs = if wait_only {
        1
    } else {
        trainings_at_once(args.jobs)?
    };
    crate::run::set_trainings_at_once(jobs);
    let scoring = Scoring {
        episodes: args.episodes,
        deterministic: args
            .deterministic
            .as_deref()
            .map(parse_deterministic)
            .transpose()?,
    };
    // A study that cannot take the sweep is refused before the sweep folder is written.
    let shared = match (&args.storage, &args.study) {
        (Some(at), Some(name)) => {
            let at = Location::parse(at)?;
            Some(Shared {
                queue: SweepQueue::open(&at, name)?,
                at,
                name,
                in_study,
                jobs: (!wait_only).then_some(jobs),
            })
        }
        _ => None,
    };
    let (dir, runs) = match &args.config {
        Some(config) => plan_sweep(args, config)?,
        None => plan_runs(args)?,
    };
    let failures = match shared {
        Some(s) => s.sweep(&dir, &runs, scoring.deterministic)?,
        None => train(&runs, jobs, scoring, args)?,
    };
    refuse_bad_input(&failures, runs.len())?;
    let written = summary::write_sweep(&dir, &runs)?;
    emit(out, &written.markdown)?;
    emit(
        out,
        &format!(
            "\nwrote {}, {}, {} and {}\n",
            dir.join("summary.md").display(),
            dir.join("summary.csv").display(),
            dir.join("runs.csv").display(),
            dir.join("episodes.csv").display()
        ),
    )?;
    left_out(&failures, runs.len())
}

/// A sweep through a shared study (`--storage`, `--study`).
struct Shared<'a> {
    queue: SweepQueue,
    at: Location,
    name: &'a str,
    /// The runs' files travel through the study (`--artifacts study`).
    in_study: bool,
    /// Trainings at once here; `None` (`--jobs 0`): this host trains nothing.
    jobs: Option<usize>,
}

impl Shared<'_> {
    /// Enqueues the runs, works on them here (or waits for the workers) until none is left,
    /// fetches their files from the study if they travel through it, and returns the runs
    /// that failed.
    fn sweep(
        mut self,
        dir: &Path,
        runs: &[RunJob],
        deterministic: Option<Deterministic>,
    ) -> Result<Vec<sweep::Failure>> {
        let (at, name) = (&self.at, self.name);
        let new = self
            .queue
            .enqueue(dir, runs, deterministic, self.in_study)?;
        eprintln!(
            "study `{name}` in {at}: {} runs enqueued, {} already there",
            new.len(),
            runs.len() - new.len()
        );
        let mut q = match self.jobs {
            None => {
                eprintln!("waiting for the workers to take and finish them");
                self.queue.wait(dir)?;
                self.queue
            }
            Some(jobs) => {
                drop(self.queue);
                let local = queue::Local {
                    own: vec![queue::absolute(dir)?],
                    ..queue::Local::default()
                };
                work_queue(at, name, jobs, &local)?;
                SweepQueue::open(at, name)?
            }
        };
        if self.in_study {
            let n = q.fetch(dir, runs)?;
            eprintln!("fetched {n} files of the sweep's runs from the study");
        }
        q.failures(dir, runs)
    }
}

/// The runs that failed at run time, left out of the summary, as the command's error.
fn left_out(failures: &[sweep::Failure], runs: usize) -> Result<()> {
    if failures.is_empty() {
        return Ok(());
    }
    let names: Vec<String> = failures
        .iter()
        .map(|f| format!("{} ({})", f.dir.display(), f.error))
        .collect();
    Err(Error::Runtime(format!(
        "{} of {runs} runs failed and are left out of the summary: {}",
        failures.len(),
        names.join("; ")
    )))
}

/// A run refused for bad input (a damaged model, checkpoint or log in its folder) stops the
/// sweep before its summary files are rewritten, so those stay as they were until the input is
/// fixed (exit code 2); runs that failed at run time are left out of the summary instead.
fn refuse_bad_input(failures: &[sweep::Failure], runs: usize) -> Result<()> {
    let bad: Vec<String> = failures
        .iter()
        .filter(|f| f.damaged_input)
        .map(|f| format!("{} ({})", f.dir.display(), f.error))
        .collect();
    if bad.is_empty() {
        return Ok(());
    }
    Err(Error::usage(format!(
        "{} of {runs} runs were refused, so the summary files were not rewritten: {}",
        bad.len(),
        bad.join("; ")
    )))
}

/// `--artifacts`: whether the runs' files travel through the study.
pub fn artifacts_in_study(text: &str) -> Result<bool> {
    match text {
        "shared-disk" => Ok(false),
        "study" => Ok(true),
        other => Err(Error::usage(format!(
            "--artifacts {other}: `shared-disk` or `study`"
        ))),
    }
}

/// `--jobs`: trainings at once, by default one per core.
pub fn trainings_at_once(jobs: Option<usize>) -> Result<usize> {
    let jobs = jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    if jobs == 0 {
        return Err(Error::usage("--jobs 0: at least one training at a time"));
    }
    Ok(jobs)
}

/// The sweep folder and its jobs for `--config`.
fn plan_sweep(args: &EvalArgs, config: &Path) -> Result<(PathBuf, Vec<RunJob>)> {
    let seeds = parse_seeds(&args.seeds)?;
    let cfg = crate::config::load(config, &args.set)?;
    if let Some(family) = &args.swap {
        crate::policy::by_name(family)
            .map_err(|e| Error::usage(format!("--swap {family}: {e}")))?;
        if *family == cfg.policy.distribution {
            return Err(Error::usage(format!(
                "--swap {family}: the config already uses {family}"
            )));
        }
    }
    let dir = args.out.clone().unwrap_or_else(|| {
        let stem = config
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("sweep");
        PathBuf::from("sweeps").join(stem)
    });
    let spec = SweepSpec {
        seeds,
        episodes: args.episodes,
        swap: args.swap.clone(),
        config: cfg.to_toml()?,
    };
    let jobs = sweep::prepare(&spec, &cfg, &dir)?;
    Ok((dir, jobs))
}

/// Existing run folders for `--run`: scored, never trained.
fn plan_runs(args: &EvalArgs) -> Result<(PathBuf, Vec<RunJob>)> {
    let mut jobs = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for d in &args.run {
        // The same folder twice would count as two seeds in the summary.
        if !seen.insert(std::fs::canonicalize(d).unwrap_or_else(|_| d.clone())) {
            return Err(Error::usage(format!("--run {}: given twice", d.display())));
        }
        if job_state(d) != JobState::Finished {
            return Err(Error::usage(format!(
                "{}: not a finished run folder (no model.safetensors)",
                d.display()
            )));
        }
        let cfg = crate::config::load(&d.join("config.toml"), &[])?;
        jobs.push(RunJob {
            variant: cfg.policy.distribution.clone(),
            seed: cfg.train.seed,
            cfg,
            dir: d.clone(),
        });
    }
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("eval-runs"));
    if dir.join("sweep.toml").exists() {
        return Err(Error::usage(format!(
            "--out {}: holds the sweep of a config (sweep.toml), whose summary --run would replace; score the runs into another --out",
            dir.display()
        )));
    }
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    Ok((dir, jobs))
}

/// Trains and scores every job, with a progress display for the sweep as a whole.
fn train(
    runs: &[RunJob],
    jobs: usize,
    scoring: Scoring,
    args: &EvalArgs,
) -> Result<Vec<sweep::Failure>> {
    let remaining: u64 = runs
        .iter()
        .filter(|j| !matches!(job_state(&j.dir), JobState::Finished | JobState::Scored))
        .map(|j| j.cfg.train.total_timesteps)
        .sum();
    let progress = SweepProgress::default();
    let bar = (!args.no_progress && std::io::stderr().is_terminal()).then(|| {
        let b = ProgressBar::new(remaining.max(1));
        if let Ok(style) = ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} steps  {per_sec}  eta {eta}  {msg}",
        ) {
            b.set_style(style.progress_chars("=> "));
        }
        b
    });
    let total = runs.len();
    let started = Instant::now();
    let log = |line: String| match &bar {
        Some(b) => b.println(line),
        None => eprintln!("{line}"),
    };
    let on_done = |job: &RunJob, result: &Result<()>| {
        let done = progress.runs_done.load(Ordering::Relaxed)
            + progress.runs_failed.load(Ordering::Relaxed);
        let steps = progress.steps.load(Ordering::Relaxed);
        let elapsed = started.elapsed().as_secs_f64();
        let rate = steps as f64 / elapsed.max(1e-9);
        let what = match result {
            Ok(()) => "done".to_string(),
            Err(e) => format!("FAILED: {e}"),
        };
        // A sweep that only scores finished runs trains nothing: no rate to show.
        let pace = if remaining == 0 {
            String::new()
        } else {
            format!("  ({rate:.0} steps/s, eta {})", eta(remaining, steps, rate))
        };
        log(format!(
            "[{done}/{total} runs] {} seed {} {what}{pace}",
            job.variant, job.seed
        ));
    };
    let failures = std::thread::scope(|s| {
        let ticker = bar.as_ref().map(|b| {
            let b = b.clone();
            let p = &progress;
            s.spawn(move || {
                while !b.is_finished() {
                    b.set_position(p.steps.load(Ordering::Relaxed));
                    std::thread::sleep(Duration::from_millis(500));
                }
            })
        });
        let f = sweep::run_jobs(runs.to_vec(), jobs, scoring, &progress, &on_done);
        if let Some(b) = &bar {
            b.finish_and_clear();
        }
        if let Some(t) = ticker {
            let _ = t.join();
        }
        f
    });
    Ok(failures)
}

/// Works a sweep study with `jobs` trainings at once, one line per finished run.
pub fn work_queue(at: &Location, name: &str, jobs: usize, local: &queue::Local) -> Result<()> {
    queue::work_threads(at, name, jobs, local, &|d| {
        let what = match &d.result {
            Ok(v) => format!("done (final test return {v:.2})"),
            Err(e) => format!("FAILED: {e}"),
        };
        eprintln!(
            "trial {}: {} seed {} {what}",
            d.number, d.run.variant, d.run.seed
        );
    })
}

/// Time left at `rate` for the steps not yet taken; unknown ("?") until a step is measured.
fn eta(remaining: u64, steps: u64, rate: f64) -> String {
    if steps >= remaining {
        hms(0.0)
    } else if steps == 0 || rate <= 0.0 {
        "?".into()
    } else {
        hms((remaining - steps) as f64 / rate)
    }
}

#[cfg(test)]
mod tests {
    use super::{eta, parse_seeds};

    #[test]
    fn eta_is_unknown_before_any_step_and_zero_at_the_end() {
        assert_eq!(eta(1000, 0, 0.0), "?");
        assert_eq!(eta(1000, 1000, 5.0), "0:00:00");
        assert_eq!(eta(7200, 3600, 1.0), "1:00:00");
    }

    #[test]
    fn seeds_are_a_count_or_a_list() {
        assert_eq!(parse_seeds("3").unwrap(), vec![0, 1, 2]);
        assert_eq!(parse_seeds("3,5,7").unwrap(), vec![3, 5, 7]);
        for bad in ["0", "x", "3,3", "1,,2", "-1"] {
            assert!(parse_seeds(bad).is_err(), "{bad}");
        }
    }
}
