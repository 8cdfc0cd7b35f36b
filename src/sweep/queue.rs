//! Sweeps through a shared study: `crane-rl eval --storage URL` enqueues one WAITING trial per
//! run (seed and variant), and every worker on every host (`crane-rl worker`, or the `eval`
//! that enqueued) claims them one at a time, trains and scores the run, and ends the trial.
//!
//! The run folders live in the sweep folder, which every worker reaches at the same path (a
//! shared file system: NFS or Lustre under Slurm, a ReadWriteMany volume under Kubernetes);
//! each trial names its folder, so a worker needs no flags but the study. A run is resumed
//! from its checkpoint by whichever worker claims it next, so a worker killed mid-run loses
//! only the updates since that run's last checkpoint. The trials are ordinary Optuna trials
//! (enqueued, no parameters; the value is the final model's mean deterministic test return),
//! so optuna-dashboard follows a sweep as it follows a tune.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{json, Value};

use super::{read_spec, train_and_score, Failure, RunJob, Scoring, SweepProgress};
use crate::error::{Error, Result};
use crate::policy::Deterministic;
use crate::tune::db::Location;
use crate::tune::space::Direction;
use crate::tune::storage::{Ask, Claimed, Heartbeat, Storage, TrialRecord, TrialState, RUN_ATTR};

/// The user attribute of a failed run trial whose folder held damaged input.
const DAMAGED_ATTR: &str = "damaged_input";

/// Seconds between a running sweep trial's heartbeats, and the age after which a silent
/// one is failed and re-queued.
pub const HEARTBEAT_S: u64 = 10;
pub const GRACE_S: u64 = 60;

/// One sweep run as a trial describes it.
#[derive(Clone, Debug, PartialEq)]
pub struct QueuedRun {
    pub dir: PathBuf,
    pub variant: String,
    pub seed: u64,
    pub deterministic: Option<Deterministic>,
}

impl QueuedRun {
    fn json(&self) -> Value {
        json!({
            "dir": self.dir.display().to_string(),
            "variant": self.variant,
            "seed": self.seed,
            "deterministic": self.deterministic.map(|d| d.name()),
        })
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
        })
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
    study: i64,
    heart: Heartbeat,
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
            study,
            heart,
        })
    }

    /// Enqueues every job of the sweep in `dir` that no trial already holds (waiting, running
    /// or complete; a failed run is enqueued again), in one transaction, so hosts enqueueing
    /// the same sweep at once add each run once. Returns the numbers of the new trials.
    pub fn enqueue(
        &mut self,
        dir: &Path,
        jobs: &[RunJob],
        deterministic: Option<Deterministic>,
    ) -> Result<Vec<u64>> {
        let dir = absolute(dir)?;
        let each: Vec<BTreeMap<String, Value>> = jobs
            .iter()
            .map(|job| {
                let run = QueuedRun {
                    dir: dir.clone(),
                    variant: job.variant.clone(),
                    seed: job.seed,
                    deterministic,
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

    /// Runs queued runs until none is waiting or running, calling `on_done` after each.
    pub fn work(&mut self, progress: &SweepProgress, on_done: &mut dyn FnMut(&Done)) -> Result<()> {
        let mut waits = 0u64;
        loop {
            self.storage.fail_stale(self.study, GRACE_S)?;
            let (ask, rec) = self
                .storage
                .claim_waiting(self.study, |t| QueuedRun::of(t).is_some())?;
            match (ask, rec.as_ref().and_then(QueuedRun::of)) {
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
            train_queued(&run, progress)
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
    on_done: &(dyn Fn(&Done) + Sync),
) -> Result<()> {
    let progress = SweepProgress::default();
    let results: Vec<Result<()>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..jobs.max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut q = SweepQueue::open(at, name)?;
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

fn absolute(dir: &Path) -> Result<PathBuf> {
    std::path::absolute(dir).map_err(|e| Error::io(dir, e))
}

/// Trains and scores one queued run from its sweep folder's `sweep.toml`; the final model's
/// mean deterministic test return.
fn train_queued(run: &QueuedRun, progress: &SweepProgress) -> Result<f64> {
    let spec_path = run.dir.join("sweep.toml");
    let spec = read_spec(&spec_path)?;
    let base = crate::config::parse(&spec_path, &spec.config, &[])?;
    let job = spec
        .jobs(&base, &run.dir)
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
