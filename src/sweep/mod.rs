//! The seed sweeper behind `crane-rl eval`: one config trained on several seeds (and, for the
//! swap test, the same hyperparameters with another family), each a normal run folder, then
//! every final and best model scored on the test episodes, deterministically and by sampling.
//!
//! A sweep folder holds `sweep.toml` (what it trains), `<variant>/seed<k>/` run folders
//! (variant `base`, or `swap-<family>`), and each run's `test_episodes.csv`. Rerun on the same
//! folder, a sweep skips finished runs, resumes unfinished ones from their checkpoints and
//! reuses scores that are newer than the model they scored, so no seed is trained twice.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::error::{Error, Result};
use crate::eval::{ActionHistogram, EpisodeResult, Mode, SeedSet};
use crate::policy::Deterministic;
use crate::run::files::write_atomic;
use crate::run::{Control, Observer, ProgressRow, TrainedPolicy, Trainer};

pub mod queue;
pub mod summary;

/// What a sweep folder trains, as stored in its `sweep.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    pub seeds: Vec<u64>,
    /// Test episodes per model and mode.
    pub episodes: u64,
    /// The family of the swap test, if any.
    pub swap: Option<String>,
    /// The resolved base config (TOML text), every default written out.
    pub config: String,
}

/// One run of a sweep.
#[derive(Clone, Debug)]
pub struct RunJob {
    /// `base` or `swap-<family>`.
    pub variant: String,
    pub seed: u64,
    pub cfg: Config,
    pub dir: PathBuf,
}

/// The models of a run that are scored, by file.
pub const MODELS: [(&str, &str); 2] = [
    ("final", "model.safetensors"),
    ("best", "best_model.safetensors"),
];

pub const TEST_EPISODES_HEADER: &str =
    "model,mode,action,episode,episode_seed,return,length,success,collision,wall_s";

/// Bins of the per-action histograms of the test episodes (`test_actions.csv`).
pub const ACTION_BINS: usize = 40;

pub const TEST_ACTIONS_HEADER: &str = "model,mode,action,dim,bin,low,high,count";

impl SweepSpec {
    /// The runs of the sweep in `dir`, base variant first.
    pub fn jobs(&self, base: &Config, dir: &Path) -> Vec<RunJob> {
        let mut variants = vec![("base".to_string(), base.clone())];
        if let Some(family) = &self.swap {
            let mut cfg = base.clone();
            cfg.policy.distribution = family.clone();
            variants.push((format!("swap-{family}"), cfg));
        }
        let mut jobs = Vec::new();
        for (variant, cfg) in variants {
            for &seed in &self.seeds {
                let mut cfg = cfg.clone();
                cfg.train.seed = seed;
                jobs.push(RunJob {
                    dir: dir.join(&variant).join(format!("seed{seed}")),
                    variant: variant.clone(),
                    seed,
                    cfg,
                });
            }
        }
        jobs
    }

    /// This sweep checked against the folder's `sweep.toml`, if there is one: it must train the
    /// same config (its seeds may differ: a rerun with more seeds extends the sweep, and the
    /// result holds both). Nothing is written; [`SweepSpec::write`] does that.
    pub fn merged(&self, dir: &Path) -> Result<SweepSpec> {
        let path = dir.join("sweep.toml");
        let mut spec = self.clone();
        if path.exists() {
            let old = read_spec(&path)?;
            if old.config != self.config || old.swap != self.swap || old.episodes != self.episodes {
                return Err(Error::usage(format!(
                    "{} holds a sweep of another config, swap or episode count; \
                     choose another --out or rerun with the same flags",
                    dir.display()
                )));
            }
            for s in old.seeds {
                if !spec.seeds.contains(&s) {
                    spec.seeds.push(s);
                }
            }
        }
        Ok(spec)
    }

    /// Writes the folder's `sweep.toml` (and the folder).
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let text = toml::to_string(self)
            .map_err(|e| Error::Runtime(format!("cannot write sweep.toml: {e}")))?;
        write_atomic(&dir.join("sweep.toml"), text.as_bytes())
    }
}

/// Reads a sweep folder's `sweep.toml`.
pub fn read_spec(path: &Path) -> Result<SweepSpec> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let spec: SweepSpec = toml::from_str(&text).map_err(|e| Error::BadFile {
        path: path.into(),
        message: format!("not a sweep description: {}", e.message()),
    })?;
    // The swap family names a folder: only a known family does.
    if let Some(family) = &spec.swap {
        crate::policy::by_name(family).map_err(|e| Error::BadFile {
            path: path.into(),
            message: format!("swap = {family:?}: {e}"),
        })?;
    }
    Ok(spec)
}

/// Seconds as `h:mm:ss`, for the ETAs of sweeps and protocols.
pub fn hms(s: f64) -> String {
    let s = s.max(0.0) as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// Where a job stands before the sweep touches it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JobState {
    /// Trained: its final model is there (and is scored, or will be).
    Finished,
    /// Trained and scored, its models left out (a sweep's state published without them, as
    /// `crane-rl protocol` commits it): its scores are kept as they are.
    Scored,
    Resumable,
    New,
}

pub fn job_state(dir: &Path) -> JobState {
    if dir.join("model.safetensors").exists() {
        JobState::Finished
    } else if dir.join("test_episodes.csv").exists() && dir.join("test_actions.csv").exists() {
        JobState::Scored
    } else if dir.join("config.toml").exists() {
        JobState::Resumable
    } else {
        JobState::New
    }
}

/// The jobs of `spec` in `dir`, checked against what the folder holds (its `sweep.toml` and
/// any run folder's `config.toml`), and the folder's `sweep.toml` written: every check comes
/// before the write, so a refused rerun adds nothing.
pub fn prepare(spec: &SweepSpec, base: &Config, dir: &Path) -> Result<Vec<RunJob>> {
    let spec = spec.merged(dir)?;
    let jobs = spec.jobs(base, dir);
    for job in &jobs {
        check_run_config(job)?;
    }
    spec.write(dir)?;
    Ok(jobs)
}

/// Refuses a sweep's run folder that was trained under another config than the sweep gives
/// its seed (edited, or copied in from elsewhere): its scores would be reused as the sweep's.
fn check_run_config(job: &RunJob) -> Result<()> {
    let path = job.dir.join("config.toml");
    if !path.exists() {
        return Ok(());
    }
    let theirs = crate::config::load(&path, &[])?;
    if theirs == job.cfg {
        return Ok(());
    }
    let (a, b) = (theirs.to_toml()?, job.cfg.to_toml()?);
    let differs = a
        .lines()
        .zip(b.lines())
        .find(|(x, y)| x != y)
        .map_or_else(String::new, |(x, y)| {
            format!(" (`{x}` there, `{y}` in the sweep)")
        });
    Err(Error::BadFile {
        path,
        message: format!(
            "this run was trained under another config than the sweep gives seed {}{differs}; remove its folder to retrain it, or use another --out",
            job.seed
        ),
    })
}

/// Steps trained so far across the sweep, for its progress display.
#[derive(Default)]
pub struct SweepProgress {
    pub steps: AtomicU64,
    pub runs_done: AtomicU64,
    pub runs_failed: AtomicU64,
}

struct JobObserver<'a> {
    progress: &'a SweepProgress,
    last: u64,
}

impl Observer for JobObserver<'_> {
    fn on_update(&mut self, row: &ProgressRow) {
        let delta = row.timesteps.saturating_sub(self.last);
        self.last = row.timesteps;
        self.progress.steps.fetch_add(delta, Ordering::Relaxed);
    }

    fn on_eval(&mut self, _: u64, _: &crate::eval::EvalSummary, _: bool) -> Control {
        Control::Continue
    }
}

/// How test episodes are scored.
#[derive(Clone, Copy, Debug)]
pub struct Scoring {
    pub episodes: u64,
    /// The deterministic action; `None`: the run's `[policy] deterministic`.
    pub deterministic: Option<Deterministic>,
}

/// Trains one job to the end (starting, resuming or skipping it) and scores its models.
pub fn train_and_score(job: &RunJob, scoring: Scoring, progress: &SweepProgress) -> Result<()> {
    let state = job_state(&job.dir);
    if state == JobState::Scored {
        return Ok(());
    }
    if state != JobState::Finished {
        let mut trainer = match state {
            JobState::Resumable => Trainer::resume(&job.dir, &[])?,
            _ => Trainer::start(job.cfg.clone(), &job.dir)?,
        };
        let mut observer = JobObserver {
            progress,
            last: trainer.timesteps(),
        };
        trainer.run(&mut observer)?;
    }
    score_run(&job.dir, scoring)
}

/// Scores a finished run's final and best models on `episodes` test episodes in both modes,
/// into `test_episodes.csv` and the histograms of their actions into `test_actions.csv` (both
/// kept if newer than both models and of the same size).
pub fn score_run(dir: &Path, scoring: Scoring) -> Result<()> {
    let out = dir.join("test_episodes.csv");
    let out_actions = dir.join("test_actions.csv");
    let kind = match scoring.deterministic {
        Some(k) => k,
        None => {
            TrainedPolicy::load(&dir.join(MODELS[0].1))?
                .config
                .policy
                .deterministic
        }
    };
    let modes = [Mode::Deterministic(kind), Mode::Stochastic];
    let episodes = scoring.episodes;
    if scores_are_fresh(dir, &out, episodes, &modes) && out_actions.exists() {
        return Ok(());
    }
    let mut text = format!("{TEST_EPISODES_HEADER}\n");
    let mut actions = format!("{TEST_ACTIONS_HEADER}\n");
    for (model, file) in MODELS {
        let path = dir.join(file);
        let policy = TrainedPolicy::load(&path)?;
        let mut env = policy.config.env.make()?;
        for mode in modes {
            let mut h = ActionHistogram::new(env.action_space().dim(), ACTION_BINS);
            let eps = policy.episodes(
                env.as_mut(),
                mode,
                SeedSet::Test,
                (0, episodes),
                Some(&mut h),
            )?;
            for (j, e) in eps.iter().enumerate() {
                text += &test_row(model, mode, j, e);
            }
            actions += &histogram_rows(model, mode, &h);
        }
    }
    write_atomic(&out_actions, actions.as_bytes())?;
    write_atomic(&out, text.as_bytes())
}

fn histogram_rows(model: &str, mode: Mode, h: &ActionHistogram) -> String {
    let width = 2.0 / h.bins as f64;
    let mut s = String::new();
    for (i, c) in h.counts.iter().enumerate() {
        let (dim, bin) = (i / h.bins, i % h.bins);
        let low = -1.0 + bin as f64 * width;
        s += &format!(
            "{model},{},{},{dim},{bin},{low},{},{c}\n",
            mode.name(),
            mode.action(),
            low + width
        );
    }
    s
}

fn test_row(model: &str, mode: Mode, j: usize, e: &EpisodeResult) -> String {
    let flag = |x: f64| {
        if x.is_nan() {
            String::new()
        } else {
            x.to_string()
        }
    };
    format!(
        "{model},{},{},{j},{},{},{},{},{},{:.6}\n",
        mode.name(),
        mode.action(),
        e.seed,
        e.episode_return,
        e.length,
        flag(e.success),
        flag(e.collision),
        e.wall_s
    )
}

/// Whether `out` holds `episodes` episodes per model of exactly `modes`, written after both
/// models.
fn scores_are_fresh(dir: &Path, out: &Path, episodes: u64, modes: &[Mode]) -> bool {
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let Some(t) = modified(out) else {
        return false;
    };
    let newer = MODELS
        .iter()
        .all(|(_, f)| modified(&dir.join(f)).is_some_and(|m| m <= t));
    let text = std::fs::read_to_string(out).unwrap_or_default();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    let same_modes = rows.iter().all(|r| {
        let mut f = r.split(',').skip(1);
        let (mode, action) = (f.next(), f.next());
        modes
            .iter()
            .any(|m| Some(m.name()) == mode && Some(m.action()) == action)
    });
    newer && same_modes && rows.len() as u64 == (MODELS.len() * modes.len()) as u64 * episodes
}

/// A job that failed, by name.
#[derive(Debug)]
pub struct Failure {
    pub variant: String,
    pub seed: u64,
    pub dir: PathBuf,
    pub error: String,
    /// Whether the run's folder held damaged input ([`Error::is_damaged_input`]).
    pub damaged_input: bool,
}

/// Runs `jobs` on `threads` worker threads, one training per thread (each keeps its network
/// math on its own thread). A job that fails is recorded and the others go on.
pub fn run_jobs(
    jobs: Vec<RunJob>,
    threads: usize,
    scoring: Scoring,
    progress: &SweepProgress,
    on_done: &(dyn Fn(&RunJob, &Result<()>) + Sync),
) -> Vec<Failure> {
    let queue = Mutex::new(jobs.into_iter().collect::<VecDeque<_>>());
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| {
                // The guard is dropped inside `pop`, so no worker holds the queue while training.
                while let Some(job) = pop(&queue) {
                    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        train_and_score(&job, scoring, progress)
                    }))
                    .unwrap_or_else(|_| Err(Error::Runtime("the run panicked".into())));
                    let counter = match &result {
                        Ok(()) => &progress.runs_done,
                        Err(_) => &progress.runs_failed,
                    };
                    counter.fetch_add(1, Ordering::Relaxed);
                    on_done(&job, &result);
                    if let Err(e) = result {
                        if let Ok(mut f) = failures.lock() {
                            f.push(Failure {
                                variant: job.variant.clone(),
                                seed: job.seed,
                                dir: job.dir.clone(),
                                error: e.to_string(),
                                damaged_input: e.is_damaged_input(),
                            });
                        }
                    }
                }
            });
        }
    });
    failures.into_inner().unwrap_or_default()
}

fn pop(queue: &Mutex<VecDeque<RunJob>>) -> Option<RunJob> {
    queue.lock().ok()?.pop_front()
}
