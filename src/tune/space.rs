//! The `[tune]` table of a config: the objective, the per-trial budget, the sampler and pruner
//! switches, and the search space, each parameter bound to a config key.
//!
//! ```toml
//! [tune]
//! metric = "return_mean"          # a validation metric of eval.csv
//! direction = "maximize"
//! total_timesteps = 300000        # per trial
//!
//! [tune.params]
//! "ppo.actor_lr" = { type = "float", low = 1e-5, high = 1e-2, log = true }
//! "ppo.n_epochs" = { type = "int", low = 5, high = 20, step = 5 }
//! "policy.actor_hidden" = { type = "categorical", choices = [[64, 64], [128, 128]] }
//! ```
//!
//! A trial's values reach the training config as `--set KEY=VALUE` overrides do, so they are
//! checked by the same code as the user's own overrides. Values are held in Optuna's internal
//! representation: the number itself for floats and ints, the choice's index for categoricals.

use std::path::Path;

use serde_json::{json, Value};

use crate::config::Config;
use crate::error::{Error, Result};
use crate::store::optuna_json::py_json;
pub use crate::store::Direction;

/// One parameter's domain, as Optuna's Float-, Int- and CategoricalDistribution.
#[derive(Clone, Debug, PartialEq)]
pub enum Distribution {
    Float {
        low: f64,
        high: f64,
        log: bool,
        step: Option<f64>,
    },
    Int {
        low: i64,
        high: i64,
        log: bool,
        step: i64,
    },
    Categorical {
        choices: Vec<toml::Value>,
    },
}

impl Distribution {
    /// `(low, high, step)` of a numerical domain, `step` 0 when continuous.
    pub fn bounds(&self) -> Option<(f64, f64, f64)> {
        match self {
            Distribution::Float {
                low, high, step, ..
            } => Some((*low, *high, step.unwrap_or(0.0))),
            Distribution::Int {
                low, high, step, ..
            } => Some((*low as f64, *high as f64, *step as f64)),
            Distribution::Categorical { .. } => None,
        }
    }

    pub fn is_log(&self) -> bool {
        matches!(
            self,
            Distribution::Float { log: true, .. } | Distribution::Int { log: true, .. }
        )
    }

    /// Whether an internal value belongs to this domain (used on values read from a study).
    pub fn contains(&self, x: f64) -> bool {
        match self {
            Distribution::Categorical { choices } => {
                x >= 0.0 && x.fract() == 0.0 && (x as usize) < choices.len()
            }
            _ => {
                let (lo, hi, _) = self.bounds().unwrap_or((0.0, 0.0, 0.0));
                x.is_finite() && x >= lo && x <= hi
            }
        }
    }

    /// The value as a TOML literal for a `--set` override.
    pub fn toml_literal(&self, x: f64) -> String {
        match self {
            Distribution::Float { .. } => format!("{x:?}"),
            Distribution::Int { .. } => format!("{}", x.round() as i64),
            Distribution::Categorical { choices } => choices
                .get(x as usize)
                .map(|v| v.to_string())
                .unwrap_or_default(),
        }
    }

    /// The value as JSON for reports (a float, an int, or the choice itself).
    pub fn json_value(&self, x: f64) -> serde_json::Value {
        match self {
            Distribution::Float { .. } => serde_json::json!(x),
            Distribution::Int { .. } => serde_json::json!(x.round() as i64),
            Distribution::Categorical { choices } => choices
                .get(x as usize)
                .and_then(|v| serde_json::to_value(v).ok())
                .unwrap_or(serde_json::Value::Null),
        }
    }
}

/// A search-space parameter: the config key it sets and its domain.
#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    pub key: String,
    pub dist: Distribution,
}

/// `[tune.pruner]`: Optuna's MedianPruner settings, in evaluations of the run.
#[derive(Clone, Debug, PartialEq)]
pub struct PrunerConfig {
    pub enabled: bool,
    pub n_startup_trials: usize,
    /// `None`: a third of the run's periodic evaluations (RL-zoo's choice).
    pub n_warmup_steps: Option<u64>,
    pub interval_steps: u64,
    pub n_min_trials: usize,
}

impl Default for PrunerConfig {
    fn default() -> Self {
        PrunerConfig {
            enabled: true,
            n_startup_trials: 5,
            n_warmup_steps: None,
            interval_steps: 1,
            n_min_trials: 1,
        }
    }
}

/// The whole `[tune]` table.
#[derive(Clone, Debug, PartialEq)]
pub struct TuneConfig {
    /// An [`crate::eval::EvalSummary`] field: return_mean, success_rate, collision_rate, ...
    pub metric: String,
    pub direction: Direction,
    /// Per-trial training budget (`train.total_timesteps` of each trial).
    pub total_timesteps: Option<u64>,
    pub n_startup_trials: usize,
    pub n_ei_candidates: usize,
    pub multivariate: bool,
    pub constant_liar: bool,
    pub pruner: PrunerConfig,
    /// Seconds between a running trial's heartbeats, and the age at which a trial counts as
    /// crashed (Optuna: grace period = 2 × interval unless given).
    pub heartbeat_interval_s: u64,
    pub grace_period_s: u64,
    /// Training seeds per trial (the config's seed, then the next ones): the trial's value is
    /// the mean of their final metrics, and the pruner watches the first seed's evaluations.
    pub seeds_per_trial: usize,
    pub params: Vec<Param>,
}

/// How much less than a success the return's metre counts in `success_return`: the blend is
/// `success_rate + return_mean / SUCCESS_RETURN_SCALE`. A crane return lies within about
/// [-2,300, 300] (at most -1 per step of the 2,048 at a joint limit, a collision's -100, a
/// success's +100 and the progress), so two returns differ by at most 0.026 in the blend: less
/// than one success in 25 episodes (0.04). The return then only orders trials of equal
/// success rate, those at 0 included (early in a study nearly all of them).
pub const SUCCESS_RETURN_SCALE: f64 = 1e5;

/// The metrics a study can optimise, with the direction that is better.
pub const METRICS: &[(&str, Direction)] = &[
    ("return_mean", Direction::Maximize),
    ("success_rate", Direction::Maximize),
    ("success_return", Direction::Maximize),
    ("collision_rate", Direction::Minimize),
    ("length_mean", Direction::Minimize),
    ("success_length_mean", Direction::Minimize),
];

impl TuneConfig {
    /// The metric's value in an evaluation summary.
    pub fn metric_of(&self, s: &crate::eval::EvalSummary) -> f64 {
        match self.metric.as_str() {
            "success_rate" => s.success_rate,
            "success_return" => s.success_rate + s.return_mean / SUCCESS_RETURN_SCALE,
            "collision_rate" => s.collision_rate,
            "length_mean" => s.length_mean,
            "success_length_mean" => s.success_length_mean,
            _ => s.return_mean,
        }
    }

    /// The `--set` overrides that put a trial's internal values into the config.
    pub fn overrides(&self, values: &[f64]) -> Vec<String> {
        self.params
            .iter()
            .zip(values)
            .map(|(p, &x)| format!("{}={}", p.key, p.dist.toml_literal(x)))
            .collect()
    }

    /// The per-trial budget as an override, applied before the user's own `--set`s.
    pub fn budget_override(&self) -> Option<String> {
        self.total_timesteps
            .map(|t| format!("train.total_timesteps={t}"))
    }
}

/// A tune config file split in two: the training config text (the `[tune]` lines blanked, so
/// line numbers in messages stay right) and the parsed `[tune]` table.
pub struct TuneFile {
    pub train_text: String,
    pub tune: TuneConfig,
}

/// Reads a config with a `[tune]` table, checks the space and the training config with every
/// parameter at its bounds (or each choice) through the `--set` path.
pub fn load(path: &Path, sets: &[String]) -> Result<(TuneFile, Config)> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |m: String| Error::BadFile {
        path: path.to_path_buf(),
        message: m,
    };
    if let Some(s) = sets.iter().find(|s| s.trim_start().starts_with("tune.")) {
        return Err(Error::usage(format!(
            "--set {s}: --set changes the training config, not the [tune] table; the trials' \
             budget is --set train.total_timesteps=N"
        )));
    }
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| bad(e.message().trim().to_string()))?;
    let raw = table.remove("tune");
    let train_text =
        blank_tune(&text).unwrap_or_else(|| toml::to_string(&table).unwrap_or_default());
    // When [tune] is wrong, a fault of the training config's comes first: a misspelt table
    // (`[tunez]` beside a `[tune.params]`) is then named as such, rather than blamed on the
    // [tune] it left without keys.
    let tune = raw
        .ok_or_else(|| bad("no [tune] table: add one with metric, direction and params".into()))
        .and_then(|raw| {
            let raw = raw
                .as_table()
                .ok_or_else(|| bad("`tune` must be a table".into()))?;
            parse_tune(raw).map_err(|m| bad(format!("[tune] {m}")))
        })
        .map_err(|e| match crate::config::parse(path, &train_text, sets) {
            Err(train @ Error::BadFile { .. }) => train,
            _ => e,
        })?;
    let mut all: Vec<String> = tune.budget_override().into_iter().collect();
    all.extend_from_slice(sets);
    let cfg = crate::config::parse(path, &train_text, &all)?;
    for p in &tune.params {
        for x in probe_values(&p.dist) {
            let mut s = all.clone();
            s.push(format!("{}={}", p.key, p.dist.toml_literal(x)));
            crate::config::parse(path, &train_text, &s)
                .map_err(|e| bad(format!("[tune.params] \"{}\": {e}", p.key)))?;
        }
    }
    Ok((TuneFile { train_text, tune }, cfg))
}

/// The values a space is checked with before any trial runs.
fn probe_values(d: &Distribution) -> Vec<f64> {
    match d {
        Distribution::Categorical { choices } => (0..choices.len()).map(|i| i as f64).collect(),
        _ => {
            let (lo, hi, _) = d.bounds().unwrap_or((0.0, 0.0, 0.0));
            vec![lo, hi]
        }
    }
}

/// The text with every `[tune]`, `[tune.*]` and `[[tune.*]]` section blanked, or `None` when
/// the file writes `tune` some other way (then line numbers are not kept).
fn blank_tune(text: &str) -> Option<String> {
    let mut out = String::with_capacity(text.len());
    let mut in_tune = false;
    for line in text.lines() {
        if let Some(name) = header_name(line) {
            in_tune = name == "tune" || name.starts_with("tune.");
        }
        if !in_tune {
            out.push_str(line);
        }
        out.push('\n');
    }
    let t: toml::Table = out.parse().ok()?;
    (!t.contains_key("tune")).then_some(out)
}

/// The table name of a `[a.b]` or `[[a.b]]` header line, spaces removed.
fn header_name(line: &str) -> Option<String> {
    let l = line.split('#').next()?.trim();
    let inner = l
        .strip_prefix("[[")
        .and_then(|r| r.strip_suffix("]]"))
        .or_else(|| l.strip_prefix('[').and_then(|r| r.strip_suffix(']')))?;
    let ok = !inner.is_empty()
        && inner
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-. \"".contains(c));
    ok.then(|| inner.replace([' ', '"'], ""))
}

/// The tune table's `metric` and `direction` (by default the metric's natural one).
fn parse_metric(t: &toml::Table) -> std::result::Result<(String, Direction), String> {
    let metric = match t.get("metric") {
        Some(toml::Value::String(s)) => s.clone(),
        Some(v) => return Err(format!("metric must be a string, not {v}")),
        None => return Err("metric is missing (e.g. \"return_mean\" or \"success_rate\")".into()),
    };
    let names: Vec<&str> = METRICS.iter().map(|m| m.0).collect();
    let natural = METRICS
        .iter()
        .find(|m| m.0 == metric)
        .map(|m| m.1)
        .ok_or_else(|| {
            format!(
                "metric `{metric}` is unknown (allowed: {})",
                names.join(", ")
            )
        })?;
    let direction = match t.get("direction").map(|v| v.as_str()) {
        None => natural,
        Some(Some("maximize")) => Direction::Maximize,
        Some(Some("minimize")) => Direction::Minimize,
        Some(_) => return Err("direction must be \"maximize\" or \"minimize\"".into()),
    };
    Ok((metric, direction))
}

/// Refuses the first key of the table that is not one of `keys`, naming those.
fn known_keys(t: &toml::Table, keys: &[&str]) -> std::result::Result<(), String> {
    match t.keys().find(|k| !keys.contains(&k.as_str())) {
        Some(k) => Err(format!("unknown key `{k}` (allowed: {})", keys.join(", "))),
        None => Ok(()),
    }
}

/// An integer key of the table, at least `min`; `default` where it is absent.
fn uint_key(t: &toml::Table, k: &str, default: u64, min: u64) -> std::result::Result<u64, String> {
    match t.get(k) {
        None => Ok(default),
        Some(toml::Value::Integer(i)) if *i >= min as i64 => Ok(*i as u64),
        Some(v) => Err(format!("{k} = {v}: expected an integer ≥ {min}")),
    }
}

/// A boolean key of the table, true where it is absent.
fn bool_key(t: &toml::Table, k: &str) -> std::result::Result<bool, String> {
    match t.get(k) {
        None => Ok(true),
        Some(toml::Value::Boolean(b)) => Ok(*b),
        Some(v) => Err(format!("{k} = {v}: expected true or false")),
    }
}

fn parse_tune(t: &toml::Table) -> std::result::Result<TuneConfig, String> {
    const KEYS: &[&str] = &[
        "metric",
        "direction",
        "total_timesteps",
        "n_startup_trials",
        "n_ei_candidates",
        "multivariate",
        "constant_liar",
        "pruner",
        "heartbeat_interval_s",
        "grace_period_s",
        "seeds_per_trial",
        "params",
    ];
    known_keys(t, KEYS)?;
    let (metric, direction) = parse_metric(t)?;
    let uint = |k: &str, d: u64, min: u64| uint_key(t, k, d, min);
    let boolean = |k: &str| bool_key(t, k);
    let total_timesteps = match t.get("total_timesteps") {
        None => None,
        Some(_) => Some(uint("total_timesteps", 0, 1)?),
    };
    let heartbeat_interval_s = uint("heartbeat_interval_s", 10, 1)?;
    let grace_period_s = uint("grace_period_s", 2 * heartbeat_interval_s, 1)?;
    let pruner = match t.get("pruner") {
        None => PrunerConfig::default(),
        Some(toml::Value::Table(p)) => parse_pruner(p).map_err(|m| format!("pruner: {m}"))?,
        Some(v) => return Err(format!("pruner must be a table, not {v}")),
    };
    let params = match t.get("params") {
        Some(toml::Value::Table(p)) => parse_params(p)?,
        Some(_) => return Err("params must be a table of `\"table.key\" = { type = ... }`".into()),
        None => return Err("params is missing: the search space is empty".into()),
    };
    if params.is_empty() {
        return Err("params is empty: the search space needs at least one parameter".into());
    }
    Ok(TuneConfig {
        metric,
        direction,
        total_timesteps,
        n_startup_trials: uint("n_startup_trials", 10, 0)? as usize,
        n_ei_candidates: uint("n_ei_candidates", 24, 1)? as usize,
        multivariate: boolean("multivariate")?,
        constant_liar: boolean("constant_liar")?,
        pruner,
        heartbeat_interval_s,
        grace_period_s,
        seeds_per_trial: uint("seeds_per_trial", 1, 1)? as usize,
        params,
    })
}

fn parse_pruner(p: &toml::Table) -> std::result::Result<PrunerConfig, String> {
    const KEYS: &[&str] = &[
        "kind",
        "n_startup_trials",
        "n_warmup_steps",
        "interval_steps",
        "n_min_trials",
    ];
    known_keys(p, KEYS)?;
    let int = |k: &str, min: u64| p.get(k).map(|_| uint_key(p, k, 0, min)).transpose();
    let d = PrunerConfig::default();
    let enabled = match p.get("kind").map(|v| v.as_str()) {
        None | Some(Some("median")) => true,
        Some(Some("none")) => false,
        _ => return Err("kind must be \"median\" or \"none\"".into()),
    };
    Ok(PrunerConfig {
        enabled,
        n_startup_trials: int("n_startup_trials", 0)?.map_or(d.n_startup_trials, |v| v as usize),
        n_warmup_steps: int("n_warmup_steps", 0)?,
        interval_steps: int("interval_steps", 1)?.unwrap_or(d.interval_steps),
        n_min_trials: int("n_min_trials", 1)?.map_or(d.n_min_trials, |v| v as usize),
    })
}

/// Flattens `[tune.params]`: a key is either quoted (`"ppo.actor_lr" = {..}`) or dotted
/// (`ppo.actor_lr = {..}`); a table with `type` is a parameter.
fn parse_params(t: &toml::Table) -> std::result::Result<Vec<Param>, String> {
    let mut out = Vec::new();
    let mut stack: Vec<(String, &toml::Table)> = vec![(String::new(), t)];
    while let Some((prefix, tab)) = stack.pop() {
        for (k, v) in tab {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            let sub = v
                .as_table()
                .ok_or_else(|| format!("params \"{key}\": expected {{ type = ..., ... }}"))?;
            if sub.contains_key("type") {
                if out.iter().any(|p: &Param| p.key == key) {
                    return Err(format!("params \"{key}\": duplicated key"));
                }
                let dist = parse_dist(sub).map_err(|m| format!("params \"{key}\": {m}"))?;
                out.push(Param { key, dist });
            } else {
                stack.push((key, sub));
            }
        }
    }
    out.sort_by(|a, b| a.key.cmp(&b.key));
    Ok(out)
}

fn parse_dist(t: &toml::Table) -> std::result::Result<Distribution, String> {
    let kind = t.get("type").and_then(|v| v.as_str()).unwrap_or("");
    let allowed: &[&str] = match kind {
        "float" => &["type", "low", "high", "log", "step"],
        "int" => &["type", "low", "high", "log", "step"],
        "categorical" => &["type", "choices"],
        _ => return Err("type must be \"float\", \"int\" or \"categorical\"".into()),
    };
    if let Some(k) = t.keys().find(|k| !allowed.contains(&k.as_str())) {
        return Err(format!("unknown key `{k}` for a {kind} parameter"));
    }
    let log = match t.get("log") {
        None => false,
        Some(toml::Value::Boolean(b)) => *b,
        Some(v) => return Err(format!("log = {v}: expected true or false")),
    };
    let num = |k: &str| -> std::result::Result<f64, String> {
        match t.get(k) {
            Some(toml::Value::Float(f)) if f.is_finite() => Ok(*f),
            Some(toml::Value::Integer(i)) => Ok(*i as f64),
            Some(v) => Err(format!("{k} = {v}: expected a number")),
            None => Err(format!("{k} is missing")),
        }
    };
    match kind {
        "categorical" => {
            let choices = match t.get("choices") {
                Some(toml::Value::Array(a)) => a.clone(),
                _ => return Err("choices must be an array".into()),
            };
            if choices.is_empty() {
                return Err("choices is empty".into());
            }
            Ok(Distribution::Categorical { choices })
        }
        "int" => {
            let int = |k: &str| match t.get(k) {
                Some(toml::Value::Integer(i)) => Ok(*i),
                Some(v) => Err(format!("{k} = {v}: expected an integer")),
                None => Err(format!("{k} is missing")),
            };
            let (low, high) = (int("low")?, int("high")?);
            let step = if t.contains_key("step") {
                int("step")?
            } else {
                1
            };
            check_numeric(low as f64, high as f64, log, Some(step as f64))?;
            Ok(Distribution::Int {
                low,
                high,
                log,
                step,
            })
        }
        _ => {
            let (low, high) = (num("low")?, num("high")?);
            let step = if t.contains_key("step") {
                Some(num("step")?)
            } else {
                None
            };
            check_numeric(low, high, log, step)?;
            Ok(Distribution::Float {
                low,
                high,
                log,
                step,
            })
        }
    }
}

/// Optuna's rules (and one stricter: low < high, since a one-point range is not a search).
fn check_numeric(
    low: f64,
    high: f64,
    log: bool,
    step: Option<f64>,
) -> std::result::Result<(), String> {
    if low >= high {
        return Err(format!("low = {low} must be below high = {high}"));
    }
    if log && low <= 0.0 {
        return Err(format!("log = true needs low > 0, not {low}"));
    }
    if let Some(s) = step {
        if s <= 0.0 {
            return Err(format!("step = {s} must be positive"));
        }
        if log && s != 1.0 {
            return Err("log = true cannot be combined with a step (Optuna's rule)".into());
        }
        let n = (high - low) / s;
        if (n - n.round()).abs() > 1e-8 * n.max(1.0) {
            return Err(format!(
                "step = {s} does not divide the range {low}..{high}"
            ));
        }
    }
    Ok(())
}

/// A categorical choice in Optuna's JSON: scalars as themselves, arrays and tables (which
/// Optuna cannot hold as choices) as their TOML text.
pub fn choice_json(v: &toml::Value) -> Value {
    match v {
        toml::Value::String(s) => json!(s),
        toml::Value::Integer(i) => json!(i),
        toml::Value::Float(f) => json!(f),
        toml::Value::Boolean(b) => json!(b),
        other => json!(other.to_string()),
    }
}

/// Optuna's `distribution_to_json`, byte for byte (attribute order included).
pub fn distribution_json(d: &Distribution) -> String {
    // serde_json's map sorts its keys: the attributes are written in Optuna's order by hand.
    let (name, attrs): (&str, Vec<(&str, Value)>) = match d {
        Distribution::Float {
            low,
            high,
            log,
            step,
        } => (
            "FloatDistribution",
            vec![
                ("step", step.map_or(Value::Null, |s| json!(s))),
                ("low", json!(low)),
                ("high", json!(high)),
                ("log", json!(log)),
            ],
        ),
        Distribution::Int {
            low,
            high,
            log,
            step,
        } => (
            "IntDistribution",
            vec![
                ("log", json!(log)),
                ("step", json!(step)),
                ("low", json!(low)),
                ("high", json!(high)),
            ],
        ),
        Distribution::Categorical { choices } => (
            "CategoricalDistribution",
            vec![(
                "choices",
                Value::Array(choices.iter().map(choice_json).collect()),
            )],
        ),
    };
    let body: Vec<String> = attrs
        .iter()
        .map(|(k, v)| format!("\"{k}\": {}", py_json(v)))
        .collect();
    format!(
        "{{\"name\": \"{name}\", \"attributes\": {{{}}}}}",
        body.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distribution_json_is_optunas() {
        // Strings copied from a study written by Optuna 5.1.0 (`trial_params.distribution_json`).
        let f = Distribution::Float {
            low: 1e-5,
            high: 1.0,
            log: true,
            step: None,
        };
        assert_eq!(
            distribution_json(&f),
            r#"{"name": "FloatDistribution", "attributes": {"step": null, "low": 1e-05, "high": 1.0, "log": true}}"#
        );
        let i = Distribution::Int {
            low: 1,
            high: 9,
            log: false,
            step: 2,
        };
        assert_eq!(
            distribution_json(&i),
            r#"{"name": "IntDistribution", "attributes": {"log": false, "step": 2, "low": 1, "high": 9}}"#
        );
        let c = Distribution::Categorical {
            choices: vec!["a".into(), 1.5.into(), true.into()],
        };
        assert_eq!(
            distribution_json(&c),
            r#"{"name": "CategoricalDistribution", "attributes": {"choices": ["a", 1.5, true]}}"#
        );
    }

    const BASE: &str = "[env]\nid = \"lunar\"\n\n[tune]\nmetric = \"return_mean\"\n";

    fn write(extra: &str) -> (tempdir::Dir, std::path::PathBuf) {
        let d = tempdir::Dir::new();
        let p = d.path().join("t.toml");
        std::fs::write(&p, format!("{BASE}{extra}")).unwrap();
        (d, p)
    }

    fn err(extra: &str) -> String {
        let (_d, p) = write(extra);
        match load(&p, &[]) {
            Ok(_) => panic!("accepted: {extra}"),
            Err(e) => e.to_string(),
        }
    }

    mod tempdir {
        pub struct Dir(std::path::PathBuf);
        impl Dir {
            pub fn new() -> Self {
                use std::sync::atomic::{AtomicU64, Ordering};
                static N: AtomicU64 = AtomicU64::new(0);
                let p = std::env::temp_dir().join(format!(
                    "crane-rl-space-{}-{}",
                    std::process::id(),
                    N.fetch_add(1, Ordering::Relaxed)
                ));
                std::fs::create_dir_all(&p).unwrap();
                Dir(p)
            }
            pub fn path(&self) -> &std::path::Path {
                &self.0
            }
        }
        impl Drop for Dir {
            fn drop(&mut self) {
                let _ = std::fs::remove_dir_all(&self.0);
            }
        }
    }

    /// `success_return` orders by success first, whatever the returns, and by return among
    /// equal success rates (0 included).
    #[test]
    fn success_return_ranks_success_then_return() {
        let crane = format!(
            "{}\n[tune.params]\n\"ppo.gamma\" = {{ type = \"float\", low = 0.9, high = 0.99 }}\n",
            BASE.replace("lunar", "crane")
                .replace("return_mean", "success_return")
        );
        let d = tempdir::Dir::new();
        let p = d.path().join("t.toml");
        std::fs::write(&p, crane).unwrap();
        let (f, _) = load(&p, &[]).unwrap();
        assert_eq!(f.tune.direction, Direction::Maximize);
        let at = |success_rate: f64, return_mean: f64| {
            f.tune.metric_of(&crate::eval::EvalSummary {
                episodes: 25,
                return_mean,
                return_std: 0.0,
                length_mean: 100.0,
                success_rate,
                collision_rate: 0.0,
                success_length_mean: 100.0,
            })
        };
        // One more success in 25 beats the widest gap of crane returns.
        assert!(at(0.04, -2300.0) > at(0.0, 300.0));
        assert!(at(1.0, -2300.0) > at(0.96, 300.0));
        // Equal success: the larger return wins.
        assert!(at(0.0, 12.0) > at(0.0, -40.0));
        assert!(at(0.96, 150.0) > at(0.96, 149.0));
        assert_eq!(at(0.5, 0.0), 0.5);
    }

    #[test]
    fn parses_a_space_and_applies_it_through_set() {
        let (_d, p) = write(
            "total_timesteps = 4096\n[tune.params]\n\"ppo.actor_lr\" = { type = \"float\", low = 1e-5, high = 1e-2, log = true }\n\
             ppo.n_epochs = { type = \"int\", low = 5, high = 20, step = 5 }\n\
             \"policy.actor_hidden\" = { type = \"categorical\", choices = [[64, 64], [128, 128, 128]] }\n",
        );
        let (f, cfg) = load(&p, &[]).unwrap();
        assert_eq!(cfg.train.total_timesteps, 4096);
        let keys: Vec<&str> = f.tune.params.iter().map(|p| p.key.as_str()).collect();
        assert_eq!(
            keys,
            ["policy.actor_hidden", "ppo.actor_lr", "ppo.n_epochs"]
        );
        assert!(f.tune.multivariate && f.tune.constant_liar);
        assert_eq!(f.tune.n_startup_trials, 10);
        assert_eq!(f.tune.direction, Direction::Maximize);
        let sets = f.tune.overrides(&[1.0, 3e-4, 15.0]);
        let c = crate::config::parse(&p, &f.train_text, &sets).unwrap();
        assert_eq!(c.policy.actor_hidden, vec![128, 128, 128]);
        assert_eq!(c.ppo.actor_lr, 3e-4);
        assert_eq!(c.ppo.n_epochs, 15);
    }

    #[test]
    fn refuses_bad_spaces_with_one_line() {
        let cases = [
            ("[tune.params]\n\"ppo.gamma\" = { type = \"float\", low = 0.99, high = 0.9 }\n", "must be below high"),
            ("[tune.params]\n\"ppo.gamma\" = { type = \"float\", low = 0.9, high = 0.9 }\n", "must be below high"),
            ("[tune.params]\n\"ppo.ent_coef\" = { type = \"float\", low = 0.0, high = 0.1, log = true }\n", "needs low > 0"),
            ("[tune.params]\n\"ppo.n_epochs\" = { type = \"int\", low = 1, high = 10, step = 4 }\n", "does not divide"),
            ("[tune.params]\n\"ppo.gamma\" = { type = \"float\", low = 0.9, high = 0.99, step = 0.02 }\n", "does not divide"),
            ("[tune.params]\n\"ppo.actor_lrr\" = { type = \"float\", low = 1e-5, high = 1e-3 }\n", "actor_lrr"),
            ("[tune.params]\n\"ppo.actor_lr\" = { type = \"float\", low = 1e-5, high = 1e-3 }\nppo.actor_lr = { type = \"float\", low = 1e-5, high = 1e-3 }\n", "duplicate"),
            ("[tune.params]\n\"policy.actor_hidden\" = { type = \"categorical\", choices = [] }\n", "choices is empty"),
            ("[tune.params]\n", "params is empty"),
            ("[tune.params]\n\"ppo.gamma\" = { type = \"float\", low = 0.9, high = 1.5 }\n", "gamma"),
        ];
        for (extra, want) in cases {
            let e = err(extra);
            assert!(e.contains(want), "{extra:?} gave {e:?}, wanted {want:?}");
            assert_eq!(e.lines().count(), 1, "{e}");
        }
    }

    #[test]
    fn blanking_keeps_line_numbers_and_multiline_arrays() {
        let text = "[env]\nid = \"lunar\"\n[tune]\nmetric = \"return_mean\"\n[tune.params]\n\"policy.actor_hidden\" = { type = \"categorical\", choices = [\n  [64],\n  [128, 128],\n] }\n[ppo]\ngamma = 0.9\n";
        let b = blank_tune(text).unwrap();
        assert_eq!(b.lines().count(), text.lines().count());
        let t: toml::Table = b.parse().unwrap();
        assert!(!t.contains_key("tune"));
        assert_eq!(t["ppo"]["gamma"].as_float(), Some(0.9));
    }
}
