//! One worker of a study: ask → train → tell until the study holds the requested number of
//! finished (complete or pruned) trials.
//!
//! A trial's parameters go into the config as `--set` overrides; it trains with
//! [`crate::run::Trainer`] in `<study dir>/trials/<number>/`, reports each periodic
//! evaluation's metric as an intermediate value (step 1, 2, ...) and is pruned by the median
//! rule. A training error or a panic ends the trial as FAIL with its reason, and the study goes
//! on. The trial's sampler seed is derived from the study seed and the trial number, so
//! workers never share a stream and a rerun proposes the same points for the same history.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;

use super::pruner::{Curve, MedianPruner};
use super::space::{self, Distribution, Param, TuneConfig, TuneFile};
use super::space::{choice_json, distribution_json};
use super::tpe::{Observation, Seen, TpeSampler};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::eval::EvalSummary;
use crate::rng::{derive_seed, Rng};
use crate::run::files::write_atomic;
use crate::run::{Control, Observer, ProgressRow, Trainer};
use crate::store::db::Location;
use crate::store::optuna_json::same_distribution;
use crate::store::{Ask, Claimed, Heartbeat, Storage, StoredParam, TrialRecord, TrialState};

/// Where and how a study runs.
#[derive(Clone, Debug)]
pub struct StudyOptions {
    pub config: PathBuf,
    /// The user's `--set` overrides, applied before each trial's parameters.
    pub sets: Vec<String>,
    pub storage: Location,
    pub name: String,
    pub dir: PathBuf,
    pub n_trials: u64,
    pub seed: u64,
}

/// What a worker tells its caller as it goes.
#[derive(Clone, Debug)]
pub enum Event {
    /// A trial finished; `best` is the study's best (number, value) after it.
    Finished {
        number: u64,
        params: String,
        state: TrialState,
        value: Option<f64>,
        reason: Option<String>,
        best: Option<(u64, f64)>,
    },
    /// Trials left running by a stopped worker were marked FAIL (and re-queued once).
    Stale(Vec<u64>),
}

/// An open study: the tune config, the stored trials, the sampler and the pruner.
pub struct Study {
    pub opts: StudyOptions,
    pub file: TuneFile,
    pub base: Config,
    storage: Storage,
    study_id: i64,
    sampler: TpeSampler,
    pruner: Option<MedianPruner>,
    /// Replaces training (benchmarks of the coordination alone).
    objective: Option<Box<SyntheticObjective>>,
    heart: Heartbeat,
}

/// A stand-in for training: the value of a trial's parameters (it may sleep to stand for the
/// training time).
pub type SyntheticObjective = dyn FnMut(&[f64]) -> f64 + Send;

impl Study {
    /// Checks the config, the space and the storage file, and opens (or creates) the study.
    pub fn open(opts: StudyOptions) -> Result<Self> {
        let (file, base) = space::load(&opts.config, &opts.sets)?;
        let t = &file.tune;
        let rates = t.metric.contains("success") || t.metric.contains("collision");
        if rates && !base.env.kind().reports_success {
            return Err(Error::BadFile {
                path: opts.config.clone(),
                message: format!("[tune] metric {} needs the crane environment", t.metric),
            });
        }
        if let Location::Sqlite(file) = &opts.storage {
            if let Some(parent) = file.parent().filter(|p| !p.as_os_str().is_empty()) {
                std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
            }
        }
        let mut storage = Storage::open(&opts.storage)?;
        let study_id = storage.study(&opts.name, t.direction)?;
        let runs = storage.trials(study_id)?;
        check_same_space(&opts, &t.params, &runs)?;
        if runs
            .iter()
            .any(|r| r.system_attrs.contains_key(crate::store::RUN_ATTR))
        {
            return Err(Error::Storage {
                at: opts.storage.to_string(),
                message: format!(
                    "study `{}` holds the runs of a sweep (`eval --storage`); give the tune \
                     its own --study",
                    opts.name
                ),
            });
        }
        let n_evals = match base.train.eval_freq {
            0 => 0,
            f => base.train.total_timesteps.saturating_sub(1) / f,
        };
        let pruner = (t.pruner.enabled && n_evals > 0)
            .then(|| MedianPruner::new(&t.pruner, t.direction, n_evals));
        let heart = Heartbeat::start(&opts.storage, t.heartbeat_interval_s);
        Ok(Study {
            sampler: TpeSampler::new(t),
            pruner,
            opts,
            file,
            base,
            storage,
            study_id,
            objective: None,
            heart,
        })
    }

    /// Runs `f` instead of training each trial: what `benches/study_scaling.rs` measures
    /// the study's coordination with.
    pub fn with_objective(mut self, f: Box<SyntheticObjective>) -> Self {
        self.objective = Some(f);
        self
    }

    pub fn tune(&self) -> &TuneConfig {
        &self.file.tune
    }

    pub fn trials(&self) -> Result<Vec<TrialRecord>> {
        self.storage.trials(self.study_id)
    }

    /// Enqueues trials that [`enqueued_trials`] read.
    pub fn enqueue(&mut self, trials: &[serde_json::Map<String, Value>]) -> Result<Vec<u64>> {
        trials
            .iter()
            .map(|fixed| self.storage.enqueue(self.study_id, fixed))
            .collect()
    }
}

/// The trials of an `--enqueue` TOML file as fixed parameters, each checked against the space:
/// one trial per `[[trial]]` table, or the file's top-level keys as one (`"ppo.actor_lr" =
/// 3e-4`, values as in the config). Reads nothing else, so that a bad file is refused before
/// the study is opened.
pub fn enqueued_trials(
    tune: &TuneConfig,
    path: &Path,
) -> Result<Vec<serde_json::Map<String, Value>>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |m: String| Error::BadFile {
        path: path.to_path_buf(),
        message: m,
    };
    let t: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| bad(e.message().trim().to_string()))?;
    let sets: Vec<toml::Table> = match t.get("trial") {
        Some(toml::Value::Array(a)) => a
            .iter()
            .map(|v| {
                v.as_table()
                    .cloned()
                    .ok_or_else(|| bad("[[trial]] must be tables".into()))
            })
            .collect::<Result<_>>()?,
        _ => vec![t.clone()],
    };
    let mut trials = Vec::new();
    for set in sets {
        let mut fixed = serde_json::Map::new();
        for (k, v) in flatten(&set) {
            let p = tune
                .params
                .iter()
                .find(|p| p.key == k)
                .ok_or_else(|| bad(format!("`{k}` is not a parameter of the search space")))?;
            let x = internal_of(&p.dist, &v)
                .ok_or_else(|| bad(format!("`{k}` = {v} is outside the search space")))?;
            fixed.insert(k, p.dist.json_value(x));
        }
        trials.push(fixed);
    }
    Ok(trials)
}

/// Refuses a study whose trials were sampled from another search space (a parameter with
/// other bounds or choices, one the space lacks, or one missing): their values cannot be
/// compared with new ones, and the best trials' configs could not be written.
fn check_same_space(opts: &StudyOptions, space: &[Param], trials: &[TrialRecord]) -> Result<()> {
    let refuse = |number: u64, what: String| Error::Storage {
        at: opts.storage.to_string(),
        message: format!(
            "study `{}` was sampled from another search space: trial {number} {what}; give \
             this space its own --study",
            opts.name
        ),
    };
    for tr in trials.iter().filter(|t| !t.params.is_empty()) {
        for p in space {
            let ours = distribution_json(&p.dist);
            match tr.params.get(&p.key) {
                None => return Err(refuse(tr.number, format!("has no `{}`", p.key))),
                Some(st) if !same_distribution(&st.distribution_json, &ours) => {
                    return Err(refuse(
                        tr.number,
                        format!(
                            "has `{}` as {}, the config as {ours}",
                            p.key, st.distribution_json
                        ),
                    ))
                }
                Some(_) => {}
            }
        }
        if let Some(k) = tr
            .params
            .keys()
            .find(|k| space.iter().all(|p| &p.key != *k))
        {
            return Err(refuse(
                tr.number,
                format!("has `{k}`, which the config's space lacks"),
            ));
        }
    }
    Ok(())
}

impl Study {
    /// Runs trials until the study holds `n_trials` finished ones.
    pub fn run_worker(&mut self, on_event: &mut dyn FnMut(&Event)) -> Result<()> {
        let t = self.file.tune.clone();
        let mut waits = 0u64;
        loop {
            let stale = self.storage.fail_stale(self.study_id, t.grace_period_s)?;
            if !stale.is_empty() {
                on_event(&Event::Stale(stale));
            }
            let (space, sampler, seed) = (&t.params, &self.sampler, self.opts.seed);
            let ask = self
                .storage
                .ask(self.study_id, self.opts.n_trials, |others, claimed| {
                    choose(space, sampler, seed, others, claimed)
                })?;
            match ask {
                Ask::Done => return Ok(()),
                Ask::Wait => {
                    waits += 1;
                    std::thread::sleep(Duration::from_millis(250.min(50 * waits)));
                }
                Ask::Run(c) => {
                    waits = 0;
                    let ev = self.run_trial(&c)?;
                    on_event(&ev);
                }
            }
        }
    }

    fn run_trial(&mut self, c: &Claimed) -> Result<Event> {
        let rec = self
            .trials()?
            .into_iter()
            .find(|r| r.trial_id == c.trial_id)
            .ok_or_else(|| Error::Runtime(format!("trial {} vanished from the study", c.number)))?;
        let values = values_of(&self.file.tune.params, &rec);
        let params = describe(&self.file.tune.params, &values);
        let dir = self
            .opts
            .dir
            .join("trials")
            .join(format!("{:04}", c.number));
        let rel = dir
            .strip_prefix(&self.opts.dir)
            .unwrap_or(&dir)
            .display()
            .to_string();
        self.storage
            .set_user_attr(c.trial_id, "run_dir", &Value::String(rel))?;
        self.heart.track(Some(c.trial_id));
        let outcome = match &mut self.objective {
            Some(f) => Ok((TrialState::Complete, Some(f(&values)), None)),
            None => self.train(c, &values, &dir),
        };
        self.heart.track(None);
        let (state, value, reason) = match outcome {
            Ok(o) => o,
            Err(e) => (TrialState::Fail, None, Some(e)),
        };
        self.storage
            .finish(c.trial_id, state, value, reason.as_deref())?;
        let best = best_trial(&self.trials()?, self.file.tune.direction);
        Ok(Event::Finished {
            number: c.number,
            params,
            state,
            value,
            reason,
            best,
        })
    }

    /// Trains one trial on its seeds; `Err` holds a failure reason.
    fn train(&mut self, c: &Claimed, values: &[f64], dir: &Path) -> TrialOutcome {
        let cfg = self.trial_config(values, true).map_err(|e| e.to_string())?;
        if dir.exists() {
            // A folder left by an earlier study of the same name: keep it aside.
            let aside = dir.with_extension(format!("old-{}", std::process::id()));
            std::fs::rename(dir, &aside).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        let seeds = self.file.tune.seeds_per_trial;
        if seeds == 1 {
            return self.train_seed(c, cfg, dir, true);
        }
        // Several seeds: each in trials/NNNN/seedK; the first one's evaluations feed the pruner.
        let mut finals = Vec::with_capacity(seeds);
        for j in 0..seeds as u64 {
            let mut cfg_j = cfg.clone();
            cfg_j.train.seed = cfg.train.seed.wrapping_add(j);
            let run = dir.join(format!("seed{}", cfg_j.train.seed));
            match self.train_seed(c, cfg_j, &run, j == 0)? {
                (TrialState::Complete, Some(v), _) => finals.push(v),
                other => return Ok(other),
            }
        }
        let per_seed = Value::Array(finals.iter().map(|v| crate::json::number(*v)).collect());
        self.storage
            .set_user_attr(c.trial_id, "seed_values", &per_seed)
            .map_err(|e| e.to_string())?;
        let mean = finals.iter().sum::<f64>() / finals.len() as f64;
        Ok((TrialState::Complete, Some(mean), None))
    }

    /// Trains one seed of a trial into `dir`; `reports` sends its evaluations to the study and
    /// the pruner.
    fn train_seed(&mut self, c: &Claimed, cfg: Config, dir: &Path, reports: bool) -> TrialOutcome {
        let mut trainer = Trainer::start(cfg, dir).map_err(|e| e.to_string())?;
        let mut obs = TrialObserver {
            storage: &self.storage,
            study_id: self.study_id,
            trial_id: c.trial_id,
            tune: &self.file.tune,
            pruner: self.pruner.as_ref(),
            reports,
            curve: Curve::new(),
            pruned: false,
            error: None,
        };
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| trainer.run(&mut obs)));
        if let Some(e) = obs.error.take() {
            return Err(e);
        }
        let summary = match run {
            Ok(Ok(s)) => s,
            Ok(Err(e)) => return Err(e.to_string()),
            Err(p) => {
                let msg = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "unknown".into());
                return Err(format!("training panicked: {msg}"));
            }
        };
        if obs.pruned {
            let last = obs.curve.values().next_back().copied();
            return Ok((TrialState::Pruned, last, None));
        }
        let v = self.file.tune.metric_of(&summary.final_eval);
        if v.is_finite() {
            Ok((TrialState::Complete, Some(v), None))
        } else {
            Err(format!("final {} is {v}", self.file.tune.metric))
        }
    }

    /// The training config of a trial: the base with the user's overrides and the trial's
    /// values, with the tune budget (`budget`) or the config's own `total_timesteps`.
    pub fn trial_config(&self, values: &[f64], budget: bool) -> Result<Config> {
        // The tune budget, then the user's overrides (which may change it for the trials; a
        // ready-to-train config keeps the file's own budget), then the trial's values.
        let mut sets: Vec<String> = Vec::new();
        if budget {
            sets.extend(self.file.tune.budget_override());
        }
        sets.extend(
            self.opts
                .sets
                .iter()
                .filter(|s| budget || !s.trim_start().starts_with("train.total_timesteps"))
                .cloned(),
        );
        sets.extend(self.file.tune.overrides(values));
        crate::config::parse(&self.opts.config, &self.file.train_text, &sets)
    }

    /// Writes trials.csv and the best three trials as ready-to-train configs
    /// (`best-1.toml`, ...; the config's own budget, not the tune budget).
    pub fn write_outputs(&self) -> Result<Vec<PathBuf>> {
        let trials = self.trials()?;
        let params = &self.file.tune.params;
        let mut csv = String::from("number,state,value");
        for p in params {
            csv += &format!(",{}", p.key);
        }
        csv += ",datetime_start,datetime_complete,run_dir,fail_reason\n";
        for t in &trials {
            let vals = values_of(params, t);
            let mut row = vec![
                t.number.to_string(),
                t.state.name().to_string(),
                t.value.map(|v| v.to_string()).unwrap_or_default(),
            ];
            for (p, v) in params.iter().zip(&vals) {
                row.push(if v.is_nan() {
                    String::new()
                } else {
                    p.dist.toml_literal(*v)
                });
            }
            row.push(t.datetime_start.clone().unwrap_or_default());
            row.push(t.datetime_complete.clone().unwrap_or_default());
            for k in ["run_dir", "fail_reason"] {
                row.push(
                    t.user_attrs
                        .get(k)
                        .and_then(|v| v.as_str())
                        .unwrap_or("")
                        .to_string(),
                );
            }
            csv += &row
                .iter()
                .map(|c| csv_cell(c))
                .collect::<Vec<_>>()
                .join(",");
            csv.push('\n');
        }
        std::fs::create_dir_all(&self.opts.dir).map_err(|e| Error::io(&self.opts.dir, e))?;
        write_atomic(&self.opts.dir.join("trials.csv"), csv.as_bytes())?;
        let mut done: Vec<&TrialRecord> = trials
            .iter()
            .filter(|t| t.state == TrialState::Complete && t.value.is_some_and(f64::is_finite))
            .collect();
        let dir = self.file.tune.direction;
        done.sort_by(|a, b| {
            let (x, y) = (a.value.unwrap_or(0.0), b.value.unwrap_or(0.0));
            if dir.better(x, y) {
                std::cmp::Ordering::Less
            } else if dir.better(y, x) {
                std::cmp::Ordering::Greater
            } else {
                a.number.cmp(&b.number)
            }
        });
        let mut written = Vec::new();
        for (rank, t) in done.iter().take(3).enumerate() {
            let vals = values_of(params, t);
            let cfg = self.trial_config(&vals, false)?;
            let text = format!(
                "# Trial {} of study `{}`: {} = {}\n# {}\n{}",
                t.number,
                self.opts.name,
                self.file.tune.metric,
                t.value.unwrap_or(f64::NAN),
                describe(params, &vals),
                cfg.to_toml()?
            );
            let path = self.opts.dir.join(format!("best-{}.toml", rank + 1));
            write_atomic(&path, text.as_bytes())?;
            written.push(path);
        }
        Ok(written)
    }
}

fn csv_cell(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `[a.b] c = 1` → ("a.b.c", 1); quoted dotted keys stay as written.
fn flatten(t: &toml::Table) -> Vec<(String, toml::Value)> {
    let mut out = Vec::new();
    for (k, v) in t {
        match v {
            toml::Value::Table(sub) => {
                for (kk, vv) in flatten(sub) {
                    out.push((format!("{k}.{kk}"), vv));
                }
            }
            other => out.push((k.clone(), other.clone())),
        }
    }
    out
}

/// A config-style value in a parameter's internal representation, if inside the domain.
fn internal_of(d: &Distribution, v: &toml::Value) -> Option<f64> {
    let x = match (d, v) {
        (Distribution::Categorical { choices }, v) => choices.iter().position(|c| c == v)? as f64,
        (Distribution::Int { .. }, toml::Value::Integer(i)) => *i as f64,
        (Distribution::Float { .. }, toml::Value::Float(f)) => *f,
        (Distribution::Float { .. }, toml::Value::Integer(i)) => *i as f64,
        _ => return None,
    };
    d.contains(x).then_some(x)
}

/// A JSON value (Optuna's external representation) in internal representation.
fn internal_of_json(d: &Distribution, v: &Value) -> Option<f64> {
    let x = match d {
        Distribution::Categorical { choices } => choices.iter().position(|c| {
            choice_json(c) == *v || serde_json::to_value(c).ok().as_ref() == Some(v)
        })? as f64,
        _ => v.as_f64()?,
    };
    d.contains(x).then_some(x)
}

/// A trial's internal values aligned with the space; NaN where missing or from another
/// distribution.
fn values_of(space: &[Param], t: &TrialRecord) -> Vec<f64> {
    space
        .iter()
        .map(|p| {
            t.params
                .get(&p.key)
                .filter(|s| same_distribution(&s.distribution_json, &distribution_json(&p.dist)))
                .map(|s| s.internal)
                .filter(|x| p.dist.contains(*x))
                .unwrap_or(f64::NAN)
        })
        .collect()
}

/// `key=value` pairs for the progress line.
fn describe(space: &[Param], values: &[f64]) -> String {
    space
        .iter()
        .zip(values)
        .map(|(p, &v)| {
            let s = match &p.dist {
                Distribution::Float { .. } => format!("{v:.4e}"),
                d => d.toml_literal(v),
            };
            format!("{}={s}", p.key)
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The parameters of a claimed trial: stored ones (a retry), then `fixed_params` (enqueued),
/// the rest sampled by TPE from the other trials.
fn choose(
    space: &[Param],
    sampler: &TpeSampler,
    seed: u64,
    others: &[TrialRecord],
    claimed: Option<&TrialRecord>,
) -> Result<Vec<(String, StoredParam)>> {
    let number = claimed.map(|c| c.number).unwrap_or(others.len() as u64);
    let mut fixed: Vec<Option<f64>> = vec![None; space.len()];
    if let Some(c) = claimed {
        let stored = values_of(space, c);
        let fp = c
            .system_attrs
            .get("fixed_params")
            .and_then(|v| v.as_object());
        for (i, p) in space.iter().enumerate() {
            fixed[i] = (!stored[i].is_nan()).then_some(stored[i]).or_else(|| {
                fp.and_then(|m| m.get(&p.key))
                    .and_then(|v| internal_of_json(&p.dist, v))
            });
        }
    }
    let values = if fixed.iter().all(Option::is_some) {
        fixed.iter().map(|x| x.unwrap_or(f64::NAN)).collect()
    } else {
        let history = observations(space, others);
        let mut rng = Rng::seed_from(derive_seed(seed, number));
        let sampled = sampler.sample(space, &history, &mut rng);
        fixed
            .iter()
            .zip(sampled)
            .map(|(f, s)| f.unwrap_or(s))
            .collect::<Vec<f64>>()
    };
    Ok(space
        .iter()
        .zip(values)
        .map(|(p, x)| {
            (
                p.key.clone(),
                StoredParam {
                    internal: x,
                    distribution_json: distribution_json(&p.dist),
                },
            )
        })
        .collect())
}

/// The trials the sampler learns from.
fn observations(space: &[Param], trials: &[TrialRecord]) -> Vec<Observation> {
    trials
        .iter()
        .filter_map(|t| {
            let state = match t.state {
                TrialState::Complete => Seen::Complete,
                TrialState::Pruned => Seen::Pruned,
                TrialState::Running => Seen::Running,
                _ => return None,
            };
            let value = t.value.unwrap_or(f64::NAN);
            if state == Seen::Complete && !value.is_finite() {
                return None;
            }
            Some(Observation {
                number: t.number,
                state,
                value,
                last_intermediate: t.intermediate.iter().next_back().map(|(s, v)| (*s, *v)),
                params: values_of(space, t)
                    .into_iter()
                    .map(|x| (!x.is_nan()).then_some(x))
                    .collect(),
            })
        })
        .collect()
}

fn best_trial(trials: &[TrialRecord], dir: space::Direction) -> Option<(u64, f64)> {
    trials
        .iter()
        .filter(|t| t.state == TrialState::Complete)
        .filter_map(|t| Some((t.number, t.value.filter(|v| v.is_finite())?)))
        .fold(None, |best: Option<(u64, f64)>, (n, v)| match best {
            Some((_, b)) if !dir.better(v, b) => best,
            _ => Some((n, v)),
        })
}

/// A trial's end: its state, value and failure reason; `Err` holds a reason it failed for.
type TrialOutcome = std::result::Result<(TrialState, Option<f64>, Option<String>), String>;

/// Reports evaluations to the study and decides pruning.
struct TrialObserver<'a> {
    storage: &'a Storage,
    study_id: i64,
    trial_id: i64,
    tune: &'a TuneConfig,
    pruner: Option<&'a MedianPruner>,
    /// Whether this run's evaluations go to the study (the first seed of a trial).
    reports: bool,
    curve: Curve,
    pruned: bool,
    error: Option<String>,
}

impl TrialObserver<'_> {
    /// Records a periodic evaluation; true when the trial should stop.
    fn report(&mut self, timesteps: u64, s: &EvalSummary) -> bool {
        if timesteps == 0 || self.pruned || !self.reports {
            return self.pruned;
        }
        let step = self.curve.len() as u64 + 1;
        let v = self.tune.metric_of(s);
        self.curve.insert(step, v);
        if let Err(e) = self.storage.report(self.trial_id, step, v) {
            self.error = Some(e.to_string());
            return true;
        }
        let Some(p) = self.pruner else {
            return false;
        };
        let trials = match self.storage.trials(self.study_id) {
            Ok(t) => t,
            Err(e) => {
                self.error = Some(e.to_string());
                return true;
            }
        };
        let done: Vec<&BTreeMap<u64, f64>> = trials
            .iter()
            .filter(|t| t.state == TrialState::Complete)
            .map(|t| &t.intermediate)
            .collect();
        self.pruned = p.should_prune(&done, &self.curve);
        self.pruned
    }
}

impl Observer for TrialObserver<'_> {
    fn on_update(&mut self, _row: &ProgressRow) {}

    fn on_eval(&mut self, timesteps: u64, summary: &EvalSummary, is_final: bool) -> Control {
        if !is_final && self.report(timesteps, summary) {
            Control::Stop
        } else {
            Control::Continue
        }
    }
}
