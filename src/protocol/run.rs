//! Running a protocol on this host: each pair's tune, then its retrain, then the report over
//! every finished retrain, one line per finished trial or run.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use super::status::is_done;
use super::{Pair, Protocol, Stage};
use crate::error::{Error, Result};
use crate::store::db::Location;
use crate::store::TrialState;
use crate::sweep::queue::{self, SweepQueue};
use crate::sweep::{self, hms, summary, Failure, RunJob, Scoring, SweepProgress, SweepSpec};
use crate::tune::study::{Event, Study};

/// How this host runs the protocol.
#[derive(Clone, Copy, Debug)]
pub struct RunOptions {
    /// Trainings at once (tune workers, sweep runs).
    pub jobs: usize,
    /// The report's rendered test episodes (every k-th step), or none.
    pub episodes_every: Option<usize>,
}

/// The line of one finished run: its sweep folder, variant, seed and error.
type Line<'a> = dyn Fn(&Path, &str, u64, Option<String>) + Sync + 'a;

/// Where the report went and which sweeps it covers.
pub struct Done {
    pub report: PathBuf,
    pub sweeps: Vec<PathBuf>,
}

impl Protocol {
    /// Runs every stage not yet done, in order; a stage whose inputs changed since it started
    /// is refused before anything runs ([`Protocol::check`]).
    pub fn run(&mut self, opts: RunOptions, log: &(dyn Fn(String) + Sync)) -> Result<Done> {
        for stage in self.plan.stages() {
            self.check(&stage)?;
        }
        crate::run::set_trainings_at_once(opts.jobs);
        let mut done = None;
        for pair in self.plan.pairs.clone() {
            let tune = Stage::Tune(pair.name.clone());
            self.record(&tune)?;
            self.tune(&pair, opts.jobs, log)?;
            self.record(&Stage::Retrain(pair.name.clone()))?;
            if self.retrain(&pair, opts.jobs, log)? || done.is_none() {
                // The report over every finished retrain, after each that trained something.
                done = Some(self.write_report(opts, log)?);
            }
        }
        done.ok_or_else(|| Error::Runtime("a protocol without pairs".into()))
    }

    /// Runs the pair's study to its number of finished trials with `jobs` workers (one
    /// thread and one connection each), then writes trials.csv and best-1..k.toml.
    fn tune(&self, pair: &Pair, jobs: usize, log: &(dyn Fn(String) + Sync)) -> Result<()> {
        let opts = self.study_options(pair);
        let total = self.plan.trials;
        let study = Study::open(opts.clone())?;
        let finished = AtomicU64::new(finished_trials(&study)?);
        if finished.load(Ordering::Relaxed) < total {
            log(format!(
                "tune {}: {}/{total} trials, {jobs} at once",
                pair.name,
                finished.load(Ordering::Relaxed)
            ));
            let (started, first) = (Instant::now(), finished.load(Ordering::Relaxed));
            let on_event = |ev: &Event| {
                if let Some(line) = trial_line(&pair.name, ev, &finished, total, started, first) {
                    log(line);
                }
            };
            std::thread::scope(|s| {
                let workers: Vec<_> = (0..jobs.max(1))
                    .map(|_| {
                        let opts = opts.clone();
                        let on_event = &on_event;
                        s.spawn(move || Study::open(opts)?.run_worker(&mut |ev| on_event(ev)))
                    })
                    .collect();
                join_all(workers)
            })?;
        }
        let best = study.write_outputs()?;
        if (best.len() as u64) < self.plan.top {
            return Err(Error::Runtime(format!(
                "tune {}: {} complete trials, fewer than the top {} the retrain needs",
                pair.name,
                best.len(),
                self.plan.top
            )));
        }
        Ok(())
    }

    /// Retrains the pair's top trials on the seeds (with the swap family too), scores each
    /// model, and writes each rank's sweep tables; whether anything was left to run.
    fn retrain(&self, pair: &Pair, jobs: usize, log: &(dyn Fn(String) + Sync)) -> Result<bool> {
        let ranks = self.sweeps_of(pair)?;
        let all: Vec<RunJob> = ranks.iter().flat_map(|(_, r)| r.clone()).collect();
        let left: Vec<RunJob> = all.iter().filter(|j| !is_done(j)).cloned().collect();
        let failures = if left.is_empty() {
            Vec::new()
        } else {
            log(format!(
                "retrain {}: {}/{} runs, {jobs} at once",
                pair.name,
                all.len() - left.len(),
                all.len()
            ));
            let (started, total, before) = (Instant::now(), all.len(), all.len() - left.len());
            let finished = AtomicU64::new(0);
            let line = |sweep: &Path, variant: &str, seed: u64, error: Option<String>| {
                let here = finished.fetch_add(1, Ordering::Relaxed) + 1;
                let done = before as u64 + here;
                let secs = started.elapsed().as_secs_f64() / here as f64
                    * total.saturating_sub(done as usize) as f64;
                let what = error.map_or("done".into(), |e| format!("FAILED: {e}"));
                log(format!(
                    "retrain {}: {} {variant} seed {seed} {what}  [{done}/{total} runs, eta {}]",
                    pair.name,
                    rank_of(sweep),
                    hms(secs)
                ));
            };
            match &self.storage {
                None => self.retrain_here(left.clone(), jobs, &line),
                Some(at) => self.retrain_shared(at, &ranks, &left, jobs, &line)?,
            }
        };
        // Tables from the runs' own files (also those a stopped process did not write).
        for (dir, runs) in &ranks {
            summary::write_sweep(dir, runs)?;
        }
        match failures.first() {
            None => Ok(!left.is_empty()),
            Some(f) => Err(Error::Runtime(format!(
                "retrain {}: {} of {} runs failed (first: {}: {}); run the protocol again \
                 to retry them",
                pair.name,
                failures.len(),
                all.len(),
                f.dir.display(),
                f.error
            ))),
        }
    }

    /// The sweep folder and runs of each of the pair's top trials, checked and prepared.
    fn sweeps_of(&self, pair: &Pair) -> Result<Vec<(PathBuf, Vec<RunJob>)>> {
        let mut ranks = Vec::new();
        for rank in 1..=self.plan.top {
            let tune = self.layout.tune(&pair.name);
            let cfg = crate::config::load(&tune.join(format!("best-{rank}.toml")), &[])?;
            let spec = SweepSpec {
                seeds: self.plan.seeds.clone(),
                episodes: self.plan.episodes,
                swap: pair.swap.clone(),
                config: cfg.to_toml()?,
            };
            let dir = self.layout.sweep(&pair.name, rank);
            let runs = sweep::prepare(&spec, &cfg, &dir)?;
            ranks.push((dir, runs));
        }
        Ok(ranks)
    }

    /// Trains and scores `left` on this host, `jobs` at once.
    fn retrain_here(&self, left: Vec<RunJob>, jobs: usize, line: &Line) -> Vec<Failure> {
        let scoring = Scoring {
            episodes: self.plan.episodes,
            deterministic: None,
        };
        let on_done = |job: &RunJob, result: &Result<()>| {
            let sweep = job.dir.parent().and_then(Path::parent).unwrap_or(&job.dir);
            let error = result.as_ref().err().map(|e| e.to_string());
            line(sweep, &job.variant, job.seed, error);
        };
        sweep::run_jobs(left, jobs, scoring, &SweepProgress::default(), &on_done)
    }

    /// Enqueues `left` in the shared study's queue of runs and works it with the other hosts
    /// until no run of it is waiting or running.
    fn retrain_shared(
        &self,
        at: &Location,
        ranks: &[(PathBuf, Vec<RunJob>)],
        left: &[RunJob],
        jobs: usize,
        line: &Line,
    ) -> Result<Vec<Failure>> {
        let name = self.queue_name();
        let mut q = SweepQueue::open(at, &name)?;
        for (dir, runs) in ranks {
            let mine: Vec<RunJob> = runs
                .iter()
                .filter(|j| left.iter().any(|l| l.dir == j.dir))
                .cloned()
                .collect();
            q.enqueue(dir, &mine, None, self.artifacts)?;
        }
        drop(q);
        let own = ranks
            .iter()
            .map(|(dir, _)| queue::absolute(dir))
            .collect::<Result<_>>()?;
        let local = queue::Local {
            own,
            ..queue::Local::default()
        };
        queue::work_threads(at, &name, jobs, &local, &|d| {
            let error = d.result.as_ref().err().map(|e| e.to_string());
            line(&d.run.dir, &d.run.variant, d.run.seed, error);
        })?;
        let mut q = SweepQueue::open(at, &name)?;
        let mut failures = Vec::new();
        for (dir, runs) in ranks {
            if self.artifacts {
                q.fetch(dir, runs)?;
            }
            failures.extend(q.failures(dir, runs)?);
        }
        Ok(failures)
    }

    /// The report over every retrain stage that is done (nothing when none is).
    pub fn write_report(&self, opts: RunOptions, log: &(dyn Fn(String) + Sync)) -> Result<Done> {
        let sweeps = self.finished_sweeps()?;
        let out = self.layout.report();
        if !sweeps.is_empty() {
            let read = crate::report::read_sweeps(&sweeps)?;
            let ropts = crate::report::Options {
                episodes_every: opts.episodes_every,
                preface: Some(super::tables::markdown(self, &read)),
            };
            let written = crate::report::write_sweeps(&read, &out, &ropts)?;
            log(format!(
                "report: {} sweeps, {} files in {}",
                sweeps.len(),
                written.len(),
                out.display()
            ));
        }
        Ok(Done {
            report: out,
            sweeps,
        })
    }

    /// The sweep folders of the retrain stages whose every run is trained and scored.
    pub fn finished_sweeps(&self) -> Result<Vec<PathBuf>> {
        let mut dirs = Vec::new();
        for pair in &self.plan.pairs {
            let ranks: Vec<PathBuf> = (1..=self.plan.top)
                .map(|r| self.layout.sweep(&pair.name, r))
                .collect();
            let done = super::status::retrain_counts(self, pair)?.done;
            if done == self.plan.retrain_runs(pair)
                && ranks.iter().all(|d| d.join("runs.csv").exists())
            {
                dirs.extend(ranks);
            }
        }
        Ok(dirs)
    }
}

/// `#2` for the sweep folder `<pair>-2`.
fn rank_of(sweep: &Path) -> String {
    let name = sweep.file_name().and_then(|n| n.to_str());
    match name.and_then(|n| n.rsplit_once('-')) {
        Some((_, r)) => format!("#{r}"),
        None => String::new(),
    }
}

/// Complete and pruned trials: those that count towards the study's number.
fn finished_trials(study: &Study) -> Result<u64> {
    Ok(study
        .trials()?
        .iter()
        .filter(|t| matches!(t.state, TrialState::Complete | TrialState::Pruned))
        .count() as u64)
}

fn trial_line(
    pair: &str,
    ev: &Event,
    finished: &AtomicU64,
    total: u64,
    started: Instant,
    first: u64,
) -> Option<String> {
    match ev {
        Event::Stale(n) => Some(format!(
            "tune {pair}: trials {n:?} were left running by a stopped worker: failed and re-queued"
        )),
        Event::Finished {
            number,
            state,
            value,
            best,
            ..
        } => {
            let counts = matches!(state, TrialState::Complete | TrialState::Pruned);
            let done = finished.fetch_add(u64::from(counts), Ordering::Relaxed) + u64::from(counts);
            let v = value.map_or("-".into(), |v| format!("{v:.4}"));
            let b = best.map_or("-".into(), |(n, v)| format!("{v:.4} (trial {n})"));
            let here = (done.saturating_sub(first)).max(1) as f64;
            let left = total.saturating_sub(done) as f64;
            let secs = started.elapsed().as_secs_f64() / here * left;
            Some(format!(
                "tune {pair}: trial {number} {} value {v}, best {b}  [{done}/{total} trials, eta {}]",
                state.name(),
                hms(secs)
            ))
        }
    }
}

fn join_all(workers: Vec<std::thread::ScopedJoinHandle<'_, Result<()>>>) -> Result<()> {
    let mut first = Ok(());
    for w in workers {
        let r = w
            .join()
            .unwrap_or_else(|_| Err(Error::Runtime("a tune worker panicked".into())));
        if first.is_ok() {
            first = r;
        }
    }
    first
}
