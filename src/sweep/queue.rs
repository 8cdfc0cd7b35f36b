//! Sweeps through a shared study: `crane-rl eval --storage URL` enqueues one WAITING trial per
//! run (seed and variant), and every worker on every host (`crane-rl worker`, or the `eval`
//! that enqueued) claims them one at a time, trains and scores the run, and ends the trial.
//!
//! By default the run folders live in the sweep folder, which every worker reaches at the same
//! path (a shared file system: NFS or Lustre under Slurm, a ReadWriteMany volume under
//! Kubernetes); each trial names its folder, so a worker needs no flags but the study. A run is
//! resumed from its checkpoint by whichever worker claims it next, so a worker killed mid-run
//! loses only the updates since that run's last checkpoint. With the files in the study
//! (`eval --artifacts study`) no disk is shared: the study holds the sweep's `sweep.toml`, a
//! worker trains a run in a folder of its own (`--workdir`) and stores the finished run's
//! files in the study ([`crate::store::artifacts`]), and the sweeper fetches them into the
//! sweep folder before it writes the summary. The trials are ordinary Optuna trials
//! (enqueued, no parameters; the value is the final model's mean deterministic test return),
//! so optuna-dashboard follows a sweep as it follows a tune.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{json, Value};

use super::{read_spec, train_and_score, Failure, RunJob, Scoring, SweepProgress};
use crate::error::{Error, Result};
use crate::policy::Deterministic;
use crate::run::files::write_atomic;
use crate::store::artifacts::{sha256_hex, ArtifactStore};
use crate::store::db::Location;
use crate::store::{Ask, Claimed, Heartbeat, Storage, TrialRecord, TrialState, RUN_ATTR};
use crate::tune::space::Direction;

/// The user attribute of a failed run trial whose folder held damaged input.
const DAMAGED_ATTR: &str = "damaged_input";

/// Seconds between a running sweep trial's heartbeats, and the age after which a silent
/// one is failed and re-queued.
pub const HEARTBEAT_S: u64 = 10;
pub const GRACE_S: u64 = 60;

/// One sweep run as a trial describes it.
#[derive(Clone, Debug, PartialEq)]
pub struct QueuedRun {
    /// The sweep folder on the host that enqueued it (absolute); with `artifacts`, the name
    /// of the sweep's files in the study, and of the worker's own folder for it.
    pub dir: PathBuf,
    pub variant: String,
    pub seed: u64,
    pub deterministic: Option<Deterministic>,
    /// The run's files travel through the study, not a shared disk.
    pub artifacts: bool,
}

impl QueuedRun {
    fn json(&self) -> Value {
        let mut v = json!({
            "dir": self.dir.display().to_string(),
            "variant": self.variant,
            "seed": self.seed,
            "deterministic": self.deterministic.map(|d| d.name()),
        });
        if self.artifacts {
            v["artifacts"] = Value::Bool(true);
        }
        v
    }

    fn of(t: &TrialRecord) -> Option<QueuedRun> {
        Self::of_json(t.system_attrs.get(RUN_ATTR)?)
    }

    fn of_json(v: &Value) -> Option<QueuedRun> {
        Some(QueuedRun {
            dir: PathBuf::from(v.get("dir")?.as_str()?),
            variant: v.get("variant")?.as_str()?.to_owned(),
            seed: v.get("seed")?.as_u64()?,
            deterministic: match v.get("deterministic")? {
                Value::String(s) => Some(Deterministic::parse(s)?),
                _ => None,
            },
            artifacts: v.get("artifacts").and_then(Value::as_bool) == Some(true),
        })
    }
}

/// The files of a finished run that the study carries, in the order they are fetched: the
/// models before the scores of them, so the scores read as newer than the models.
pub const RUN_FILES: [&str; 8] = [
    "config.toml",
    "model.safetensors",
    "best_model.safetensors",
    "progress.csv",
    "eval.csv",
    "final_episodes.csv",
    "test_episodes.csv",
    "test_actions.csv",
];

/// File `name` of the run of `variant` and `seed`, as the study names it: its path within
/// the sweep folder.
fn run_file(variant: &str, seed: u64, name: &str) -> String {
    format!("{variant}/seed{seed}/{name}")
}

/// Files a finished run cannot be without.
const REQUIRED_FILES: [&str; 4] = [
    "config.toml",
    "model.safetensors",
    "test_episodes.csv",
    "test_actions.csv",
];

/// Where this process trains the runs it claims.
#[derive(Clone, Debug)]
pub struct Local {
    /// Runs whose files travel through the study train under here, one folder per sweep.
    pub workdir: PathBuf,
    /// The sweep folders this process enqueued (`crane-rl eval`, `crane-rl protocol`),
    /// absolute: their runs train in place.
    pub own: Vec<PathBuf>,
}

impl Default for Local {
    fn default() -> Self {
        Local {
            workdir: PathBuf::from("crane-rl-work"),
            own: Vec::new(),
        }
    }
}

impl Local {
    /// Whether `run` trains in its sweep's own folder here: on a shared disk, or in a sweep
    /// this process enqueued.
    fn in_place(&self, run: &QueuedRun) -> bool {
        !run.artifacts || self.own.contains(&run.dir)
    }

    /// This worker's folder for the sweep of `run`, whose `sweep.toml` is `spec`: named after
    /// the sweep folder, and a hash of its path and description, so a sweep made anew at the
    /// same path (another config) never resumes or reuses this worker's older runs.
    fn worker_dir(&self, run: &QueuedRun, spec: &[u8]) -> PathBuf {
        let name = run
            .dir
            .file_name()
            .and_then(|n| n.to_str())
            .filter(|n| {
                n.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
            })
            .filter(|n| !n.starts_with('.'))
            .unwrap_or("sweep");
        let mut id = run.dir.display().to_string().into_bytes();
        id.push(b'\n');
        id.extend_from_slice(spec);
        self.workdir
            .join(format!("{name}-{}", &sha256_hex(&id)[..12]))
    }
}

/// What happened to one claimed run.
pub struct Done {
    pub run: QueuedRun,
    pub number: u64,
    pub result: Result<f64>,
}

/// Where a sweep's trials stand.
pub struct QueueStatus {
    /// Runs that failed and were not redone, with the reason and whether it was damaged input
    /// in the run's folder.
    pub failed: Vec<(QueuedRun, String, bool)>,
    /// Runs still waiting or running.
    pub open: usize,
}

/// A sweep study: its trials are runs.
pub struct SweepQueue {
    storage: Storage,
    at: Location,
    study: i64,
    heart: Heartbeat,
    local: Local,
    /// Opened when a run's files travel through the study.
    store: Option<ArtifactStore>,
}

impl SweepQueue {
    pub fn open(at: &Location, name: &str) -> Result<Self> {
        let mut storage = Storage::open(at)?;
        let study = storage.study(name, Direction::Maximize)?;
        if storage
            .trials(study)?
            .iter()
            .any(|t| QueuedRun::of(t).is_none())
        {
            return Err(Error::Storage {
                at: at.to_string(),
                message: format!(
                    "study `{name}` holds trials that are not sweep runs (a tune?); give the \
                     sweep its own --study"
                ),
            });
        }
        let heart = Heartbeat::start(at, HEARTBEAT_S);
        Ok(SweepQueue {
            storage,
            at: at.clone(),
            study,
            heart,
            local: Local::default(),
            store: None,
        })
    }

    /// This queue training its runs where `local` says.
    pub fn with_local(mut self, local: Local) -> Self {
        self.local = local;
        self
    }

    fn store(&mut self) -> Result<&mut ArtifactStore> {
        let store = match self.store.take() {
            Some(s) => s,
            None => ArtifactStore::open(&self.at, self.study)?,
        };
        Ok(self.store.insert(store))
    }

    /// Enqueues every job of the sweep in `dir` that no trial already holds (waiting, running
    /// or complete; a failed run is enqueued again), in one transaction, so hosts enqueueing
    /// the same sweep at once add each run once. Returns the numbers of the new trials.
    /// With `artifacts`, the sweep's `sweep.toml` is stored in the study first, and the runs'
    /// files travel through it.
    pub fn enqueue(
        &mut self,
        dir: &Path,
        jobs: &[RunJob],
        deterministic: Option<Deterministic>,
        artifacts: bool,
    ) -> Result<Vec<u64>> {
        let dir = absolute(dir)?;
        if artifacts {
            let path = dir.join("sweep.toml");
            let spec = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
            let key = dir.display().to_string();
            self.store()?.put(&key, &[("sweep.toml".into(), spec)])?;
        }
        let each: Vec<BTreeMap<String, Value>> = jobs
            .iter()
            .map(|job| {
                let run = QueuedRun {
                    dir: dir.clone(),
                    variant: job.variant.clone(),
                    seed: job.seed,
                    deterministic,
                    artifacts,
                };
                [(RUN_ATTR.to_string(), run.json())].into_iter().collect()
            })
            .collect();
        self.storage
            .enqueue_absent(self.study, &each, |trials, attrs| {
                let Some(run) = attrs.get(RUN_ATTR).and_then(QueuedRun::of_json) else {
                    return false;
                };
                trials
                    .iter()
                    .filter(|t| t.state != TrialState::Fail)
                    .filter_map(QueuedRun::of)
                    .any(|h| h.dir == run.dir && h.variant == run.variant && h.seed == run.seed)
            })
    }

    /// Runs queued runs until none is waiting or running, calling `on_done` after each. A
    /// study that holds no trial yet is one whose sweeper has created it and not yet enqueued
    /// (two steps: a worker started beside its sweeper can fall between them): that is
    /// waited for, up to [`GRACE_S`], before the queue counts as done.
    pub fn work(&mut self, progress: &SweepProgress, on_done: &mut dyn FnMut(&Done)) -> Result<()> {
        let mut waits = 0u64;
        let started = std::time::Instant::now();
        loop {
            self.storage.fail_stale(self.study, GRACE_S)?;
            let (ask, rec) = self
                .storage
                .claim_waiting(self.study, |t| QueuedRun::of(t).is_some())?;
            let empty = |q: &mut Self| -> Result<bool> {
                Ok(started.elapsed().as_secs() < GRACE_S && q.storage.trials(q.study)?.is_empty())
            };
            match (ask, rec.as_ref().and_then(QueuedRun::of)) {
                (Ask::Done, _) if empty(self)? => {
                    std::thread::sleep(Duration::from_millis(250));
                }
                (Ask::Done, _) => return Ok(()),
                (Ask::Run(c), Some(run)) => {
                    waits = 0;
                    let done = self.run_one(&c, run, progress)?;
                    on_done(&done);
                }
                _ => {
                    waits += 1;
                    std::thread::sleep(Duration::from_millis(2000.min(250 * waits)));
                }
            }
        }
    }

    fn run_one(&mut self, c: &Claimed, run: QueuedRun, progress: &SweepProgress) -> Result<Done> {
        self.heart.track(Some(c.trial_id));
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.train_claimed(&run, progress)
        }))
        .unwrap_or_else(|_| Err(Error::Runtime("the run panicked".into())));
        self.heart.track(None);
        let (state, value, reason) = match &result {
            Ok(v) => (TrialState::Complete, Some(*v), None),
            Err(e) => (TrialState::Fail, None, Some(e.to_string())),
        };
        let rel = Value::String(format!("{}/seed{}", run.variant, run.seed));
        self.storage.set_user_attr(c.trial_id, "run_dir", &rel)?;
        if let Err(e) = &result {
            if e.is_damaged_input() {
                self.storage
                    .set_user_attr(c.trial_id, DAMAGED_ATTR, &Value::Bool(true))?;
            }
        }
        self.storage
            .finish(c.trial_id, state, value, reason.as_deref())?;
        Ok(Done {
            run,
            number: c.number,
            result,
        })
    }

    /// Trains and scores a claimed run where it belongs on this host; a run whose files
    /// travel through the study gets its `sweep.toml` from there, and its files go back.
    fn train_claimed(&mut self, run: &QueuedRun, progress: &SweepProgress) -> Result<f64> {
        if !run.artifacts {
            return train_queued(run, &run.dir, progress);
        }
        let key = run.dir.display().to_string();
        let local = if self.local.in_place(run) {
            run.dir.clone()
        } else {
            let spec = self.store()?.get(&key, "sweep.toml")?.ok_or_else(|| {
                Error::Runtime(format!("the study holds no sweep.toml of sweep {key}"))
            })?;
            let local = self.local.worker_dir(run, &spec);
            std::fs::create_dir_all(&local).map_err(|e| Error::io(&local, e))?;
            write_atomic(&local.join("sweep.toml"), &spec)?;
            local
        };
        let value = train_queued(run, &local, progress)?;
        let run_dir = local.join(&run.variant).join(format!("seed{}", run.seed));
        let mut files = Vec::new();
        for name in RUN_FILES {
            let path = run_dir.join(name);
            match std::fs::read(&path) {
                Ok(bytes) => files.push((run_file(&run.variant, run.seed, name), bytes)),
                Err(_) if !REQUIRED_FILES.contains(&name) => {}
                Err(e) => return Err(Error::io(&path, e)),
            }
        }
        self.store()?.put(&key, &files)?;
        Ok(value)
    }

    /// Fetches the files of `runs` (the sweep in `dir`) that the study holds and the sweep
    /// folder does not (or holds other bytes of); the number of files written.
    pub fn fetch(&mut self, dir: &Path, runs: &[RunJob]) -> Result<usize> {
        let key = absolute(dir)?.display().to_string();
        let stored = self.store()?.list(&key)?;
        let mut written = 0;
        for job in runs {
            for name in RUN_FILES {
                let rel = run_file(&job.variant, job.seed, name);
                let Some(f) = stored.iter().find(|f| f.path == rel) else {
                    continue;
                };
                let path = job.dir.join(name);
                let same = std::fs::read(&path).is_ok_and(|b| sha256_hex(&b) == f.sha256);
                if same {
                    continue;
                }
                let bytes = self.store()?.get(&key, &rel)?.ok_or_else(|| {
                    Error::Runtime(format!("{rel} left the study while it was fetched"))
                })?;
                std::fs::create_dir_all(&job.dir).map_err(|e| Error::io(&job.dir, e))?;
                write_atomic(&path, &bytes)?;
                written += 1;
            }
        }
        Ok(written)
    }

    /// Waits, training nothing, until no run of the sweep in `dir` is waiting or running
    /// (failing and re-queueing the runs of workers gone silent, as a working queue does).
    pub fn wait(&mut self, dir: &Path) -> Result<()> {
        loop {
            self.storage.fail_stale(self.study, GRACE_S)?;
            if self.status(dir)?.open == 0 {
                return Ok(());
            }
            std::thread::sleep(Duration::from_secs(2));
        }
    }

    /// Where the trials of the sweep in `dir` stand.
    pub fn status(&self, dir: &Path) -> Result<QueueStatus> {
        let dir = absolute(dir)?;
        let trials = self.storage.trials(self.study)?;
        let mine: Vec<(&TrialRecord, QueuedRun)> = trials
            .iter()
            .filter_map(|t| Some((t, QueuedRun::of(t)?)))
            .filter(|(_, r)| r.dir == dir)
            .collect();
        let ok = |r: &QueuedRun| {
            mine.iter()
                .any(|(t, q)| t.state == TrialState::Complete && q == r)
        };
        let open = mine
            .iter()
            .filter(|(t, _)| matches!(t.state, TrialState::Waiting | TrialState::Running))
            .count();
        let mut failed: Vec<(QueuedRun, String, bool)> = Vec::new();
        for (t, r) in &mine {
            if t.state == TrialState::Fail && !ok(r) && !failed.iter().any(|(f, ..)| f == r) {
                let why = t
                    .user_attrs
                    .get("fail_reason")
                    .and_then(Value::as_str)
                    .unwrap_or("failed");
                let damaged = t.user_attrs.get(DAMAGED_ATTR) == Some(&Value::Bool(true));
                failed.push((r.clone(), why.to_owned(), damaged));
            }
        }
        Ok(QueueStatus { failed, open })
    }
}

impl SweepQueue {
    /// The runs among `runs` (the sweep in `dir`) that failed and were not redone; an error
    /// while any is still waiting or running.
    pub fn failures(&self, dir: &Path, runs: &[RunJob]) -> Result<Vec<Failure>> {
        let st = self.status(dir)?;
        if st.open > 0 {
            return Err(Error::Runtime(format!(
                "{} runs of {} are still waiting or running in the study",
                st.open,
                dir.display()
            )));
        }
        Ok(st
            .failed
            .into_iter()
            .map(|(r, error, damaged_input)| Failure {
                dir: runs
                    .iter()
                    .find(|j| j.variant == r.variant && j.seed == r.seed)
                    .map_or_else(|| r.dir.clone(), |j| j.dir.clone()),
                variant: r.variant,
                seed: r.seed,
                error,
                damaged_input,
            })
            .collect())
    }
}

/// Runs `jobs` workers of a sweep study in threads, each with its own connection, until no
/// run is waiting or running; `on_done` after each finished run.
pub fn work_threads(
    at: &Location,
    name: &str,
    jobs: usize,
    local: &Local,
    on_done: &(dyn Fn(&Done) + Sync),
) -> Result<()> {
    let progress = SweepProgress::default();
    let results: Vec<Result<()>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..jobs.max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut q = SweepQueue::open(at, name)?.with_local(local.clone());
                    q.work(&progress, &mut |d| on_done(d))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(Error::Runtime("a worker panicked".into())))
            })
            .collect()
    });
    results.into_iter().collect()
}

/// `dir` as the study names it: absolute.
pub fn absolute(dir: &Path) -> Result<PathBuf> {
    std::path::absolute(dir).map_err(|e| Error::io(dir, e))
}

/// Trains and scores one queued run from the `sweep.toml` of its sweep folder here, `local`;
/// the final model's mean deterministic test return.
fn train_queued(run: &QueuedRun, local: &Path, progress: &SweepProgress) -> Result<f64> {
    let spec_path = local.join("sweep.toml");
    let spec = read_spec(&spec_path)?;
    let base = crate::config::parse(&spec_path, &spec.config, &[])?;
    let job = spec
        .jobs(&base, local)
        .into_iter()
        .find(|j| j.variant == run.variant && j.seed == run.seed)
        .ok_or_else(|| Error::BadFile {
            path: spec_path.clone(),
            message: format!("no run {} seed {} in this sweep", run.variant, run.seed),
        })?;
    let scoring = Scoring {
        episodes: spec.episodes,
        deterministic: run.deterministic,
    };
    train_and_score(&job, scoring, progress)?;
    final_return(&job.dir)
}

/// The mean return of the final model's deterministic test episodes.
fn final_return(dir: &Path) -> Result<f64> {
    let path = dir.join("test_episodes.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let returns: Vec<f64> = text
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("final,deterministic,"))
        .filter_map(|l| l.split(',').nth(5)?.parse().ok())
        .collect();
    if returns.is_empty() {
        return Err(Error::BadFile {
            path,
            message: "no final deterministic episodes".into(),
        });
    }
    Ok(returns.iter().sum::<f64>() / returns.len() as f64)
}
