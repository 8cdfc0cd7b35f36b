//! A protocol's TOML (`configs/protocol.toml`) and the stages it plans: for each tune config
//! (a *pair*: one environment × one family), `tune:<pair>` then `retrain:<pair>` (its top
//! trials on the seeds, with the pair's swap family if it has one), and a report over them.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::config::EvalActions;
use crate::error::{Error, Result};

/// The protocol file as written: every key but `pairs` has the paper's value as its default.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    /// The tune configs, relative to the protocol file: one pair each, run in this order.
    pairs: Vec<PathBuf>,
    #[serde(default = "defaults::trials")]
    trials: u64,
    /// Steps per tune trial (default: each tune config's own `[tune] total_timesteps`).
    trial_timesteps: Option<u64>,
    #[serde(default = "defaults::top")]
    top: u64,
    #[serde(default = "defaults::seeds")]
    seeds: Seeds,
    #[serde(default = "defaults::episodes")]
    episodes: u64,
    #[serde(default)]
    sampler_seed: u64,
    /// What scores a trial: its validation episodes with `deterministic` or `sampled` actions.
    #[serde(default)]
    objective: EvalActions,
    #[serde(default)]
    swaps: Vec<Swap>,
}

mod defaults {
    pub fn trials() -> u64 {
        100
    }
    pub fn top() -> u64 {
        3
    }
    pub fn seeds() -> super::Seeds {
        super::Seeds::Count(10)
    }
    pub fn episodes() -> u64 {
        25
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
enum Seeds {
    Count(u64),
    List(Vec<u64>),
}

/// `[[swaps]]`: retrain `pair`'s top trials with `family` too.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Swap {
    pub pair: String,
    pub family: String,
}

/// One environment × family: its tune config and, if any, the family of its swap.
#[derive(Clone, Debug, PartialEq)]
pub struct Pair {
    /// The tune config's file stem (`crane-gaussian`).
    pub name: String,
    pub config: PathBuf,
    pub swap: Option<String>,
}

/// A checked protocol.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The protocol file's stem: its studies' prefix in a shared database.
    pub name: String,
    pub pairs: Vec<Pair>,
    pub trials: u64,
    pub trial_timesteps: Option<u64>,
    pub top: u64,
    pub seeds: Vec<u64>,
    pub episodes: u64,
    pub sampler_seed: u64,
    /// The actions of the validation episodes that score the trials (and choose each
    /// retrained run's best model).
    pub objective: EvalActions,
}

/// A stage of the protocol.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Stage {
    Tune(String),
    Retrain(String),
}

impl Stage {
    /// `tune:crane-gaussian`, as `--discard` takes it.
    pub fn key(&self) -> String {
        match self {
            Stage::Tune(p) => format!("tune:{p}"),
            Stage::Retrain(p) => format!("retrain:{p}"),
        }
    }

    pub fn parse(text: &str) -> Option<Stage> {
        let (kind, pair) = text.split_once(':')?;
        match kind {
            "tune" => Some(Stage::Tune(pair.to_string())),
            "retrain" => Some(Stage::Retrain(pair.to_string())),
            _ => None,
        }
    }

    pub fn pair(&self) -> &str {
        match self {
            Stage::Tune(p) | Stage::Retrain(p) => p,
        }
    }
}

/// Reads and checks a protocol file (the tune configs themselves are checked when their stage
/// is planned).
pub fn load(path: &Path) -> Result<Plan> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |message: String| Error::BadFile {
        path: path.to_path_buf(),
        message,
    };
    let file: File = toml::from_str(&text).map_err(|e| bad(e.message().trim().to_string()))?;
    let base = path.parent().unwrap_or(Path::new(""));
    let mut pairs: Vec<Pair> = Vec::new();
    for p in &file.pairs {
        let name = p
            .file_stem()
            .and_then(|s| s.to_str())
            .filter(|s| !s.is_empty() && !s.contains(':'))
            .ok_or_else(|| {
                bad(format!(
                    "pairs: `{}` is not a tune config's file",
                    p.display()
                ))
            })?;
        if pairs.iter().any(|q| q.name == name) {
            return Err(bad(format!("pairs: `{name}` twice")));
        }
        pairs.push(Pair {
            name: name.to_string(),
            config: base.join(p),
            swap: None,
        });
    }
    if pairs.is_empty() {
        return Err(bad("pairs: give at least one tune config".into()));
    }
    for s in &file.swaps {
        add_swap(&mut pairs, s).map_err(|m| bad(format!("swaps: {m}")))?;
    }
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("protocol");
    Ok(Plan {
        name: name.to_string(),
        pairs,
        trials: within("trials", file.trials, 1, 100_000).map_err(bad)?,
        trial_timesteps: match file.trial_timesteps {
            Some(n) => Some(within("trial_timesteps", n, 1, 1 << 40).map_err(bad)?),
            None => None,
        },
        top: within("top", file.top, 1, 10).map_err(bad)?,
        seeds: seeds(&file.seeds).map_err(bad)?,
        episodes: within("episodes", file.episodes, 1, 100_000).map_err(bad)?,
        sampler_seed: file.sampler_seed,
        objective: file.objective,
    })
}

fn within(key: &str, n: u64, low: u64, high: u64) -> std::result::Result<u64, String> {
    match (low..=high).contains(&n) {
        true => Ok(n),
        false => Err(format!("{key} = {n}: between {low} and {high}")),
    }
}

fn seeds(s: &Seeds) -> std::result::Result<Vec<u64>, String> {
    match s {
        Seeds::Count(n) => within("seeds", *n, 1, 10_000).map(|n| (0..n).collect()),
        Seeds::List(v) if v.is_empty() => Err("seeds = []: give at least one seed".into()),
        Seeds::List(v) => {
            for (i, s) in v.iter().enumerate() {
                if v[..i].contains(s) {
                    return Err(format!("seeds: seed {s} twice"));
                }
            }
            Ok(v.clone())
        }
    }
}

fn add_swap(pairs: &mut [Pair], s: &Swap) -> std::result::Result<(), String> {
    crate::policy::by_name(&s.family).map_err(|e| format!("`{}`: {e}", s.pair))?;
    let pair = pairs
        .iter_mut()
        .find(|p| p.name == s.pair)
        .ok_or_else(|| format!("`{}` is not one of the pairs", s.pair))?;
    if pair.swap.is_some() {
        return Err(format!(
            "`{}` has two swaps; a pair has at most one",
            s.pair
        ));
    }
    pair.swap = Some(s.family.clone());
    Ok(())
}

impl Plan {
    /// Every stage, in the order one host runs them.
    pub fn stages(&self) -> Vec<Stage> {
        self.pairs
            .iter()
            .flat_map(|p| [Stage::Tune(p.name.clone()), Stage::Retrain(p.name.clone())])
            .collect()
    }

    pub fn pair(&self, name: &str) -> Option<&Pair> {
        self.pairs.iter().find(|p| p.name == name)
    }

    /// The runs of one retrain stage: top × seeds, twice with a swap.
    pub fn retrain_runs(&self, pair: &Pair) -> u64 {
        let variants = 1 + u64::from(pair.swap.is_some());
        self.top * self.seeds.len() as u64 * variants
    }
}

/// Where a protocol folder keeps each stage's outputs.
#[derive(Clone, Debug)]
pub struct Layout {
    pub root: PathBuf,
}

impl Layout {
    /// The study folder of a pair: `study.db`, `trials.csv`, `best-<k>.toml`, `trials/`.
    pub fn tune(&self, pair: &str) -> PathBuf {
        self.root.join("tune").join(pair)
    }

    /// The sweep folder of a pair's `rank`-th trial (1-based).
    pub fn sweep(&self, pair: &str, rank: u64) -> PathBuf {
        self.root.join("retrain").join(format!("{pair}-{rank}"))
    }

    pub fn report(&self) -> PathBuf {
        self.root.join("report")
    }

    /// The record of what each stage was run with.
    pub fn lock(&self) -> PathBuf {
        self.root.join("protocol.lock")
    }
}
