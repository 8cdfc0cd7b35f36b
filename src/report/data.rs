//! Reading a sweep folder as `crane-rl eval` writes it: sweep.toml, runs.csv, episodes.csv,
//! summary.csv (optional, used to cross-check) and each run's eval.csv and progress.csv.
//!
//! Every problem is an [`Error::BadFile`] or [`Error::Io`] naming the file (and the line):
//! the report reads everything before it writes anything.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::run::table::Table;

/// The numeric columns of runs.csv, in its order.
pub const RUN_METRICS: [&str; 14] = [
    "episodes",
    "return_mean",
    "return_std",
    "success_rate",
    "collision_rate",
    "completion_steps",
    "completion_s",
    "length_mean",
    "auc",
    "approx_kl_mean",
    "approx_kl_max",
    "grad_var_mean",
    "train_wall_s",
    "episode_wall_s",
];

/// Which model of a run and how it acts at test time.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Cond {
    /// `final` or `best`.
    pub model: String,
    /// `deterministic` or `stochastic`.
    pub mode: String,
}

/// One row of runs.csv: a (variant, seed, model, mode) scored on the test episodes.
#[derive(Clone, Debug)]
pub struct RunRow {
    pub variant: String,
    pub distribution: String,
    pub env: String,
    pub seed: u64,
    pub cond: Cond,
    pub metrics: BTreeMap<&'static str, f64>,
}

impl RunRow {
    /// A runs.csv metric; NaN where the column was empty.
    pub fn metric(&self, name: &str) -> f64 {
        self.metrics.get(name).copied().unwrap_or(f64::NAN)
    }
}

/// One test episode of episodes.csv (the columns the report uses).
#[derive(Clone, Debug)]
pub struct EpisodeRow {
    pub variant: String,
    pub seed: u64,
    pub cond: Cond,
    pub length: f64,
}

/// One row of summary.csv.
#[derive(Clone, Debug)]
pub struct SummaryRow {
    pub variant: String,
    pub cond: Cond,
    pub metric: String,
    pub values: BTreeMap<&'static str, f64>,
}

/// The columns of summary.csv after the keys.
pub const SUMMARY_VALUES: [&str; 8] = [
    "n",
    "mean",
    "std",
    "ci95_low",
    "ci95_high",
    "iqm",
    "iqm_low",
    "iqm_high",
];

/// A run's validation curve (eval.csv, periodic rows only) and its per-update diagnostics
/// (progress.csv).
#[derive(Clone, Debug, Default)]
pub struct RunCurves {
    /// (timesteps, return_mean, success_rate) of rows with final = 0.
    pub eval: Vec<(f64, f64, f64)>,
    /// (update, timesteps, approx_kl, grad_var).
    pub progress: Vec<(f64, f64, f64, f64)>,
}

/// One bin of a run's test-action histogram (test_actions.csv): how many actions of component
/// `dim` fell in [low, high) under a test condition.
#[derive(Clone, Debug)]
pub struct ActionBin {
    pub cond: Cond,
    pub dim: usize,
    pub low: f64,
    pub high: f64,
    pub count: f64,
}

/// One sweep folder.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub dir: PathBuf,
    /// The folder's name, the label of its rows.
    pub name: String,
    /// Seeds and test episodes per model as sweep.toml gives them (for the index page).
    pub seeds: String,
    pub episodes: String,
    pub runs: Vec<RunRow>,
    pub test_episodes: Vec<EpisodeRow>,
    /// Empty when the sweep has no summary.csv.
    pub summary: Vec<SummaryRow>,
    /// Keyed by (variant, seed).
    pub curves: BTreeMap<(String, u64), RunCurves>,
    /// Test-action histograms keyed by (variant, seed); a run without test_actions.csv (a
    /// sweep written before it existed) has none.
    pub actions: BTreeMap<(String, u64), Vec<ActionBin>>,
}

/// A row's `model` and `mode`, each one of its two values.
fn cond(t: &Table, line: usize, row: &[String]) -> Result<Cond> {
    let model = t.word(line, row, "model")?;
    let mode = t.word(line, row, "mode")?;
    if !matches!(model.as_str(), "final" | "best") {
        return Err(t.bad(
            line,
            format!("`model` must be final or best, not {model:?}"),
        ));
    }
    if !matches!(mode.as_str(), "deterministic" | "stochastic") {
        return Err(t.bad(
            line,
            format!("`mode` must be deterministic or stochastic, not {mode:?}"),
        ));
    }
    Ok(Cond { model, mode })
}

/// The metric derived from runs.csv's `episode_wall_s` and `length_mean`: milliseconds per
/// 1,000 test steps.
pub const ACTING_MS: &str = "acting_ms_per_1000_steps";

fn read_runs(path: &Path) -> Result<Vec<RunRow>> {
    let t = Table::read(path)?;
    let mut out = Vec::new();
    for (line, row) in &t.rows {
        let mut metrics = BTreeMap::new();
        for m in RUN_METRICS {
            metrics.insert(m, t.num(*line, row, m)?);
        }
        // The acting cost: test-episode wall time per step (the policy's forward pass, its
        // draw and the env's step), per 1,000 steps in ms.
        let per_step = metrics["episode_wall_s"] / metrics["length_mean"];
        metrics.insert(ACTING_MS, per_step * 1e6);
        out.push(RunRow {
            variant: t.word(*line, row, "variant")?,
            distribution: t.word(*line, row, "distribution")?,
            env: t.word(*line, row, "env")?,
            seed: t.whole(*line, row, "seed")?,
            cond: cond(&t, *line, row)?,
            metrics,
        });
    }
    if out.is_empty() {
        return Err(Error::BadFile {
            path: path.into(),
            message: "no runs (the file has a header and nothing else)".into(),
        });
    }
    Ok(out)
}

fn read_episodes(path: &Path) -> Result<Vec<EpisodeRow>> {
    let t = Table::read(path)?;
    t.col("return")?;
    let mut out = Vec::new();
    for (line, row) in &t.rows {
        out.push(EpisodeRow {
            variant: t.word(*line, row, "variant")?,
            seed: t.whole(*line, row, "seed")?,
            cond: cond(&t, *line, row)?,
            length: t.num(*line, row, "length")?,
        });
    }
    Ok(out)
}

fn read_summary(path: &Path) -> Result<Vec<SummaryRow>> {
    let t = Table::read(path)?;
    let mut out = Vec::new();
    for (line, row) in &t.rows {
        let mut values = BTreeMap::new();
        for v in SUMMARY_VALUES {
            values.insert(v, t.num(*line, row, v)?);
        }
        out.push(SummaryRow {
            variant: t.word(*line, row, "variant")?,
            cond: cond(&t, *line, row)?,
            metric: t.word(*line, row, "metric")?,
            values,
        });
    }
    Ok(out)
}

fn read_curves(run_dir: &Path) -> Result<RunCurves> {
    let ev = Table::read(&run_dir.join("eval.csv"))?;
    ev.require(&["final", "timesteps", "return_mean", "success_rate"])?;
    let mut eval = Vec::new();
    for (line, row) in &ev.rows {
        if ev.num(*line, row, "final")? == 1.0 {
            continue;
        }
        eval.push((
            ev.num(*line, row, "timesteps")?,
            ev.num(*line, row, "return_mean")?,
            ev.num(*line, row, "success_rate")?,
        ));
    }
    let pr = Table::read(&run_dir.join("progress.csv"))?;
    pr.require(&["update", "timesteps", "approx_kl", "grad_var"])?;
    let mut progress = Vec::new();
    for (line, row) in &pr.rows {
        progress.push((
            pr.num(*line, row, "update")?,
            pr.num(*line, row, "timesteps")?,
            pr.num(*line, row, "approx_kl")?,
            pr.num(*line, row, "grad_var")?,
        ));
    }
    Ok(RunCurves { eval, progress })
}

fn read_actions(path: &Path) -> Result<Vec<ActionBin>> {
    let t = Table::read(path)?;
    t.require(&[
        "model", "mode", "action", "dim", "bin", "low", "high", "count",
    ])?;
    let mut out = Vec::new();
    for (line, row) in &t.rows {
        let dim = t.num(*line, row, "dim")?;
        if !(dim >= 0.0 && dim.fract() == 0.0 && dim < 64.0) {
            return Err(t.bad(*line, format!("`dim` is not an action index: {dim}")));
        }
        let (low, high) = (t.num(*line, row, "low")?, t.num(*line, row, "high")?);
        let count = t.num(*line, row, "count")?;
        let ordered = low < high && count >= 0.0;
        if !ordered {
            return Err(t.bad(
                *line,
                format!("a bin needs low < high and a count ≥ 0, not [{low}, {high}) × {count}"),
            ));
        }
        out.push(ActionBin {
            cond: cond(&t, *line, row)?,
            dim: dim as usize,
            low,
            high,
            count,
        });
    }
    Ok(out)
}

/// A scalar or list of sweep.toml as text, "?" when absent.
fn toml_text(v: Option<&toml::Value>) -> String {
    match v {
        Some(toml::Value::Array(a)) => a
            .iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        Some(toml::Value::String(s)) => s.clone(),
        Some(x) => x.to_string(),
        None => "?".into(),
    }
}

/// Reads the sweep folder `dir`. A folder without sweep.toml is not a sweep.
pub fn read_sweep(dir: &Path) -> Result<Sweep> {
    let meta_path = dir.join("sweep.toml");
    if !dir.is_dir() {
        return Err(Error::BadFile {
            path: dir.into(),
            message: "not a folder (expected a sweep written by `crane-rl eval`)".into(),
        });
    }
    if !meta_path.is_file() {
        return Err(Error::BadFile {
            path: dir.into(),
            message: "not a sweep: no sweep.toml (expected a folder written by `crane-rl eval`)"
                .into(),
        });
    }
    let text = std::fs::read_to_string(&meta_path).map_err(|e| Error::io(&meta_path, e))?;
    let meta: toml::Table = toml::from_str(&text).map_err(|e| Error::BadFile {
        path: meta_path.clone(),
        message: e.message().to_string(),
    })?;
    let runs = read_runs(&dir.join("runs.csv"))?;
    let test_episodes = read_episodes(&dir.join("episodes.csv"))?;
    let summary_path = dir.join("summary.csv");
    let summary = if summary_path.exists() {
        read_summary(&summary_path)?
    } else {
        Vec::new()
    };
    let mut curves = BTreeMap::new();
    let mut actions = BTreeMap::new();
    for r in &runs {
        let key = (r.variant.clone(), r.seed);
        if let std::collections::btree_map::Entry::Vacant(slot) = curves.entry(key.clone()) {
            let run_dir = dir.join(&r.variant).join(format!("seed{}", r.seed));
            slot.insert(read_curves(&run_dir)?);
            let hist = run_dir.join("test_actions.csv");
            if hist.exists() {
                actions.insert(key, read_actions(&hist)?);
            }
        }
    }
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string());
    Ok(Sweep {
        dir: dir.into(),
        name,
        seeds: toml_text(meta.get("seeds")),
        episodes: toml_text(meta.get("episodes")),
        runs,
        test_episodes,
        summary,
        curves,
        actions,
    })
}
