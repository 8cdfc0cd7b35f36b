//! `crane-rl protocol`: the paper's whole protocol from one TOML. For each pair (a tune
//! config: one environment × one family) it tunes with TPE, retrains the top trials on the
//! seeds (and with the pair's swap family), scores every model on the test episodes, and
//! writes a report over every finished retrain.
//!
//! The protocol folder is its whole state, so a run that is stopped, killed, or copied to
//! another machine continues where it was: a tune stage goes on with its study file (a
//! trial left running by a stopped process is failed and re-queued), a retrain stage with
//! its sweep folders (finished runs kept, unfinished ones resumed from their checkpoints or
//! started again). `protocol.lock` records what each stage was started with; a stage whose
//! inputs changed is refused until it is discarded by name ([`Protocol::discard`]).
//!
//! This room sits above `tune`, `sweep` and `report` and below the CLI.

use std::collections::BTreeMap;
use std::path::Path;

use crate::config::EvalActions;
use crate::error::{Error, Result};
use crate::run::files::write_atomic;
use crate::store::db::Location;
use crate::tune::study::StudyOptions;

pub mod plan;
pub mod run;
pub mod status;
mod tables;

pub use plan::{Layout, Pair, Plan, Stage};

/// A protocol file and its folder.
pub struct Protocol {
    pub plan: Plan,
    pub layout: Layout,
    /// What each started stage was started with (`protocol.lock`).
    lock: BTreeMap<String, String>,
    /// The shared study database every host works through (`--storage`), if any.
    pub storage: Option<Location>,
    /// The retrain runs' files travel through that study, not a shared disk
    /// (`--artifacts study`).
    pub artifacts: bool,
}

impl Protocol {
    /// Reads the protocol file, every pair's tune config and the folder's lock; nothing is
    /// written.
    pub fn open(config: &Path, out: &Path, storage: Option<Location>) -> Result<Self> {
        let plan = plan::load(config)?;
        let layout = Layout {
            root: out.to_path_buf(),
        };
        let lock = read_lock(&layout.lock())?;
        let p = Protocol {
            plan,
            layout,
            lock,
            storage,
            artifacts: false,
        };
        for pair in &p.plan.pairs {
            // A tune config that is wrong is refused before any stage runs.
            p.inputs(&Stage::Tune(pair.name.clone()))?;
        }
        Ok(p)
    }

    /// The study of a pair: its file in the pair's tune folder, named after the pair, or
    /// `<protocol>/<pair>` in the shared database.
    pub fn study_options(&self, pair: &Pair) -> StudyOptions {
        let dir = self.layout.tune(&pair.name);
        let (storage, name) = match &self.storage {
            Some(at) => (at.clone(), format!("{}/{}", self.plan.name, pair.name)),
            None => (Location::Sqlite(dir.join("study.db")), pair.name.clone()),
        };
        StudyOptions {
            config: pair.config.clone(),
            sets: self.sets(),
            storage,
            name,
            dir,
            n_trials: self.plan.trials,
            seed: self.plan.sampler_seed,
        }
    }

    /// The overrides every trial of every study takes: the trial budget, and sampled
    /// validation actions when they are the objective (the retrained runs keep the latter).
    fn sets(&self) -> Vec<String> {
        let mut sets = Vec::new();
        if let Some(n) = self.plan.trial_timesteps {
            sets.push(format!("train.total_timesteps={n}"));
        }
        if self.plan.objective == EvalActions::Sampled {
            sets.push("train.eval_actions=\"sampled\"".into());
        }
        sets
    }

    /// The shared database's queue of every retrain run (`--storage`).
    pub fn queue_name(&self) -> String {
        format!("{}/retrain", self.plan.name)
    }

    /// What a stage's outputs depend on, as text: the resolved tune config and the study's
    /// settings for a tune stage, the retrain settings for a retrain stage.
    pub fn inputs(&self, stage: &Stage) -> Result<String> {
        let pair = self
            .plan
            .pair(stage.pair())
            .ok_or_else(|| Error::usage(format!("{}: no such pair", stage.key())))?;
        let p = &self.plan;
        match stage {
            Stage::Tune(_) => {
                let opts = self.study_options(pair);
                // Checks the tune config whole; the text is its [tune] table as TOML (comments
                // and layout aside) and the training config it resolves to.
                let (_, base) = crate::tune::space::load(&opts.config, &opts.sets)?;
                Ok(format!(
                    "trials = {}\nsampler_seed = {}\ntrial_timesteps = {:?}\n{}[config]\n{}",
                    p.trials,
                    p.sampler_seed,
                    p.trial_timesteps,
                    tune_table(&opts.config)?,
                    base.to_toml()?
                ))
            }
            Stage::Retrain(_) => Ok(format!(
                "top = {}\nseeds = {:?}\nepisodes = {}\nswap = {:?}\n",
                p.top, p.seeds, p.episodes, pair.swap
            )),
        }
    }

    /// Refuses a stage that was started with other inputs than it has now, naming the first
    /// line that differs and the `--discard` that would let it run again.
    pub fn check(&self, stage: &Stage) -> Result<()> {
        let Some(then) = self.lock.get(&stage.key()) else {
            return Ok(());
        };
        let now = self.inputs(stage)?;
        if *then == now {
            return Ok(());
        }
        let differs = then
            .lines()
            .zip(now.lines())
            .find(|(a, b)| a != b)
            .map_or_else(String::new, |(a, b)| format!(" (`{a}` then, `{b}` now)"));
        let key = stage.key();
        Err(Error::usage(format!(
            "{}: stage {key} was started with other settings{differs}; run it with the \
             settings it was started with, or give --discard {key} to delete its outputs{} \
             and run it again",
            self.layout.root.display(),
            match stage {
                Stage::Tune(p) => format!(" (and those of retrain:{p})"),
                Stage::Retrain(_) => String::new(),
            }
        )))
    }

    /// Records that `stage` starts with its present inputs.
    pub fn record(&mut self, stage: &Stage) -> Result<()> {
        let now = self.inputs(stage)?;
        if self.lock.get(&stage.key()) == Some(&now) {
            return Ok(());
        }
        self.lock.insert(stage.key(), now);
        self.write_lock()
    }

    /// Deletes a stage's outputs, and a tune stage's retrain with it, so they run again.
    pub fn discard(&mut self, stage: &Stage) -> Result<()> {
        let pair = stage.pair().to_string();
        if self.plan.pair(&pair).is_none() {
            return Err(Error::usage(format!(
                "--discard {}: no pair `{pair}` in the protocol",
                stage.key()
            )));
        }
        let mut gone = vec![Stage::Retrain(pair.clone())];
        if let Stage::Tune(_) = stage {
            gone.push(stage.clone());
        }
        for s in &gone {
            for dir in self.outputs(s) {
                if dir.exists() {
                    std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
                }
            }
            self.lock.remove(&s.key());
        }
        self.write_lock()
    }

    /// The folders a stage writes.
    pub fn outputs(&self, stage: &Stage) -> Vec<std::path::PathBuf> {
        match stage {
            Stage::Tune(p) => vec![self.layout.tune(p)],
            // Every rank a sweep folder may have, whatever `top` is now.
            Stage::Retrain(p) => (1..=10).map(|r| self.layout.sweep(p, r)).collect(),
        }
    }

    fn write_lock(&self) -> Result<()> {
        let path = self.layout.lock();
        std::fs::create_dir_all(&self.layout.root).map_err(|e| Error::io(&self.layout.root, e))?;
        let text = toml::to_string(&Lock {
            stages: self.lock.clone(),
        })
        .map_err(|e| Error::Runtime(format!("cannot write {}: {e}", path.display())))?;
        let head = "# What each stage of this protocol was started with (crane-rl protocol).\n";
        write_atomic(&path, format!("{head}{text}").as_bytes())
    }
}

/// A tune config's `[tune]` table written out by `toml` (a file `space::load` accepted).
fn tune_table(path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| Error::BadFile {
        path: path.to_path_buf(),
        message: e.message().trim().to_string(),
    })?;
    let mut tune = toml::Table::new();
    if let Some(t) = table.remove("tune") {
        tune.insert("tune".into(), t);
    }
    toml::to_string(&tune).map_err(|e| Error::Runtime(format!("{}: {e}", path.display())))
}

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Lock {
    stages: BTreeMap<String, String>,
}

fn read_lock(path: &Path) -> Result<BTreeMap<String, String>> {
    if !path.exists() {
        return Ok(BTreeMap::new());
    }
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let lock: Lock = toml::from_str(&text).map_err(|e| Error::BadFile {
        path: path.to_path_buf(),
        message: format!("not a protocol lock: {}", e.message().trim()),
    })?;
    Ok(lock.stages)
}
