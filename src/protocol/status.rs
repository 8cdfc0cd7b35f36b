//! Where a protocol folder stands, read from its files alone (`crane-rl protocol --status`):
//! per stage the trials or runs done, running and left, and the hours left at the pace
//! measured so far.

use std::time::{Duration, SystemTime};

use super::{Pair, Protocol, Stage};
use crate::error::Result;
use crate::store::db::Location;
use crate::store::{Storage, TrialState};
use crate::sweep::{self, RunJob, SweepSpec};
use crate::tune::study::Study;

/// One stage's standing.
#[derive(Clone, Debug, PartialEq)]
pub struct StageStatus {
    pub stage: Stage,
    pub done: u64,
    pub total: u64,
    pub running: u64,
    /// Seconds of one trial or run, measured (or, for a retrain not begun, its study's
    /// complete trials); `None` when nothing is measured yet.
    pub each_s: Option<f64>,
    /// Seconds of training the finished trials or runs took, summed (their own clocks).
    pub spent_s: f64,
}

impl StageStatus {
    pub fn left(&self) -> u64 {
        self.total.saturating_sub(self.done)
    }

    /// Hours the finished part took with `jobs` trainings at once.
    pub fn hours_spent(&self, jobs: usize) -> f64 {
        self.spent_s / jobs.max(1) as f64 / 3600.0
    }

    /// Hours left with `jobs` trainings at once.
    pub fn hours_left(&self, jobs: usize) -> Option<f64> {
        match self.left() {
            0 => Some(0.0),
            n => self
                .each_s
                .map(|s| s * n as f64 / jobs.max(1) as f64 / 3600.0),
        }
    }
}

/// Counts of one retrain stage.
pub struct RetrainCounts {
    pub done: u64,
    pub running: u64,
    pub wall_s: Vec<f64>,
}

/// Every stage of the protocol, in the order they run.
pub fn status(p: &Protocol) -> Result<Vec<StageStatus>> {
    let mut rows = Vec::new();
    for pair in &p.plan.pairs {
        let (tune, complete_s) = tune_status(p, pair)?;
        let c = retrain_counts(p, pair)?;
        rows.push(tune);
        rows.push(StageStatus {
            stage: Stage::Retrain(pair.name.clone()),
            done: c.done,
            total: p.plan.retrain_runs(pair),
            running: c.running,
            each_s: mean(&c.wall_s).or(complete_s),
            spent_s: c.wall_s.iter().fold(0.0, |a, b| a + b),
        });
    }
    Ok(rows)
}

/// A tune stage, and the mean seconds of its complete trials (a full-length training).
fn tune_status(p: &Protocol, pair: &Pair) -> Result<(StageStatus, Option<f64>)> {
    let opts = p.study_options(pair);
    let mut row = StageStatus {
        stage: Stage::Tune(pair.name.clone()),
        done: 0,
        total: p.plan.trials,
        running: 0,
        each_s: None,
        spent_s: 0.0,
    };
    let exists = match &opts.storage {
        Location::Sqlite(file) if !file.exists() => false,
        at => Storage::open(at)?.has_study(&opts.name)?,
    };
    if !exists {
        return Ok((row, None));
    }
    let trials = Study::open(opts)?.trials()?;
    let (mut all, mut complete) = (Vec::new(), Vec::new());
    for t in &trials {
        let secs = match (&t.datetime_start, &t.datetime_complete) {
            (Some(a), Some(b)) => crate::store::db::parse_utc(b)
                .zip(crate::store::db::parse_utc(a))
                .map(|(b, a)| b - a),
            _ => None,
        };
        match t.state {
            TrialState::Running => row.running += 1,
            TrialState::Complete | TrialState::Pruned => {
                row.done += 1;
                all.extend(secs);
                if t.state == TrialState::Complete {
                    complete.extend(secs);
                }
            }
            _ => {}
        }
    }
    row.each_s = mean(&all);
    row.spent_s = all.iter().fold(0.0, |a, b| a + b);
    Ok((row, mean(&complete)))
}

/// The runs of a pair's retrain stage that are done, and those trained in the last ten
/// minutes (a live training writes its progress.csv every update).
pub fn retrain_counts(p: &Protocol, pair: &Pair) -> Result<RetrainCounts> {
    let mut c = RetrainCounts {
        done: 0,
        running: 0,
        wall_s: Vec::new(),
    };
    for rank in 1..=p.plan.top {
        let dir = p.layout.sweep(&pair.name, rank);
        let Ok(spec) = sweep::read_spec(&dir.join("sweep.toml")) else {
            continue;
        };
        let Ok(cfg) = crate::config::parse(&dir.join("sweep.toml"), &spec.config, &[]) else {
            continue;
        };
        for job in SweepSpec::jobs(&spec, &cfg, &dir) {
            let progress = job.dir.join("progress.csv");
            if is_done(&job) {
                c.done += 1;
                c.wall_s.extend(last_wall_s(&progress));
            } else if recently_written(&progress) {
                c.running += 1;
            }
        }
    }
    Ok(c)
}

/// Whether a run is trained and scored (its models may be gone: see [`sweep::JobState`]).
pub fn is_done(job: &RunJob) -> bool {
    matches!(
        sweep::job_state(&job.dir),
        sweep::JobState::Scored | sweep::JobState::Finished
    ) && job.dir.join("test_episodes.csv").exists()
}

fn recently_written(path: &std::path::Path) -> bool {
    let Ok(t) = std::fs::metadata(path).and_then(|m| m.modified()) else {
        return false;
    };
    SystemTime::now()
        .duration_since(t)
        .is_ok_and(|d| d < Duration::from_secs(600))
}

/// The `wall_s` of a progress.csv's last row.
fn last_wall_s(path: &std::path::Path) -> Option<f64> {
    let table = crate::run::table::Table::read(path).ok()?;
    table.nums("wall_s").ok()?.last().copied()
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}
