//! The training configuration: one TOML file with tables `[env]`, `[policy]`, `[ppo]` and
//! `[train]`, checked completely before anything runs.
//!
//! Every key, its default and its allowed range is a field below (this is the one place the
//! defaults are written). Unknown keys, wrong types and out-of-range values are refused with
//! the file, line, key and what is allowed. `--set table.key=value` overrides are applied on
//! top and checked the same way.
//!
//! The `[env]` table holds `id` (`lunar` or `crane`) and that environment's own settings
//! ([`LunarConfig`], [`CraneConfig`]).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::env::crane::CraneConfig;
use crate::env::lunar::LunarConfig;
use crate::error::{Error, Result};
use crate::policy::network::{Activation, LogStd};
use crate::policy::Deterministic;

/// `[policy]`: the action distribution and the networks.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    /// `gaussian` (tanh-squashed), `kumaraswamy` or `beta`.
    pub distribution: String,
    /// Hidden sizes of the actor's shared trunk.
    pub actor_hidden: Vec<usize>,
    /// Hidden sizes of the critic.
    pub critic_hidden: Vec<usize>,
    /// `tanh` or `relu`.
    pub activation: Activation,
    /// Gaussian only: `state_independent` (one parameter per action) or `head`.
    pub log_std: LogStd,
    /// Gaussian only: initial ln σ.
    pub log_std_init: f64,
    /// Evaluation action: `mean` or `mode` (the Gaussian always uses tanh(μ)).
    pub deterministic: Deterministic,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            distribution: "gaussian".into(),
            actor_hidden: vec![64, 64],
            critic_hidden: vec![64, 64],
            activation: Activation::Tanh,
            log_std: LogStd::StateIndependent,
            log_std_init: 0.0,
            deterministic: Deterministic::Mean,
        }
    }
}

/// Learning-rate schedule over the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    Constant,
    /// Linear decay to 0 at the end of training, SB3's way: each update uses the fraction of
    /// the budget that remains after its rollout.
    Linear,
}

/// `[ppo]`: SB3's names and defaults, plus the paper's separate learning rates.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    pub n_envs: usize,
    pub n_steps: usize,
    pub batch_size: usize,
    pub n_epochs: usize,
    pub gamma: f64,
    pub gae_lambda: f64,
    pub clip_range: f64,
    /// Value clipping around the rollout's values; absent = off.
    pub clip_range_vf: Option<f64>,
    pub ent_coef: f64,
    pub vf_coef: f64,
    pub max_grad_norm: f64,
    /// Early stop of an update when approx KL exceeds 1.5 × this; absent = off.
    pub target_kl: Option<f64>,
    pub normalize_advantage: bool,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub lr_schedule: LrSchedule,
    /// Running observation normalisation (SB3's VecNormalize `norm_obs`).
    pub normalize_obs: bool,
    /// Reward scaling by the running std of the discounted return (VecNormalize `norm_reward`).
    pub normalize_reward: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            n_envs: 16,
            n_steps: 2048,
            batch_size: 64,
            n_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_range: 0.2,
            clip_range_vf: None,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: None,
            normalize_advantage: true,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            lr_schedule: LrSchedule::Constant,
            normalize_obs: false,
            normalize_reward: false,
        }
    }
}

/// `[train]`: the run's length, seed, evaluation and checkpoints.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub total_timesteps: u64,
    pub seed: u64,
    /// Timesteps between deterministic evaluations (0 = only at the end).
    pub eval_freq: u64,
    /// Episodes per periodic evaluation.
    pub eval_episodes: u64,
    /// Episodes of the final evaluation.
    pub final_eval_episodes: u64,
    /// Updates between checkpoints.
    pub checkpoint_every: u64,
    /// Threads stepping the environments (the network math always uses one).
    pub env_threads: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            total_timesteps: 1_200_000,
            seed: 0,
            eval_freq: 50_000,
            eval_episodes: 10,
            final_eval_episodes: 25,
            checkpoint_every: 5,
            env_threads: 1,
        }
    }
}

/// The environment and its settings.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "id", rename_all = "lowercase")]
// One config per run: the size difference between variants costs nothing.
#[allow(clippy::large_enum_variant)]
pub enum EnvConfig {
    Lunar(LunarConfig),
    Crane(CraneConfig),
}

impl EnvConfig {
    pub fn id(&self) -> &'static str {
        match self {
            EnvConfig::Lunar(_) => "lunar",
            EnvConfig::Crane(_) => "crane",
        }
    }

    /// A new environment with these settings.
    pub fn make(&self) -> std::result::Result<Box<dyn crate::env::Env>, crate::env::EnvError> {
        Ok(match self {
            EnvConfig::Lunar(c) => Box::new(crate::env::lunar::LunarLander::new(c.clone())?),
            EnvConfig::Crane(c) => Box::new(crate::env::crane::Crane::new(c.clone())?),
        })
    }
}

/// A whole, checked configuration.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Config {
    pub env: EnvConfig,
    pub policy: PolicyConfig,
    pub ppo: PpoConfig,
    pub train: TrainConfig,
}

/// The file as serde sees it: `[env]` stays a raw table until its `id` is known.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    env: toml::Table,
    #[serde(default)]
    policy: PolicyConfig,
    #[serde(default)]
    ppo: PpoConfig,
    #[serde(default)]
    train: TrainConfig,
}

/// Where a message points: a file (and line), or a `--set` override.
#[derive(Clone, Debug)]
enum Origin<'a> {
    File { path: &'a Path, text: &'a str },
    Override(&'a str),
}

impl Origin<'_> {
    fn error(&self, line: Option<usize>, message: String) -> Error {
        match self {
            Origin::File { path, .. } => Error::BadFile {
                path: path.to_path_buf(),
                message: match line {
                    Some(l) => format!("line {l}: {message}"),
                    None => message,
                },
            },
            Origin::Override(o) => Error::Usage(format!("--set {o}: {message}")),
        }
    }

    /// The line of `key` inside `[table]` (or a sub-table of it) in the file, if written there.
    fn line_of(&self, table: &str, key: &str) -> Option<usize> {
        let Origin::File { text, .. } = self else {
            return None;
        };
        let mut current = String::new();
        for (i, raw) in text.lines().enumerate() {
            let l = raw.trim();
            if l.starts_with('[') {
                current = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
                continue;
            }
            let in_table = current == table || current.starts_with(&format!("{table}."));
            if in_table {
                if let Some((k, _)) = l.split_once('=') {
                    if k.trim().trim_matches('"') == key {
                        return Some(i + 1);
                    }
                }
            }
        }
        None
    }
}

fn line_of_offset(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The key a serde message is about: the last `field` in backticks after "unknown field".
fn key_in_message(msg: &str) -> Option<String> {
    let rest = msg.split("unknown field `").nth(1)?;
    Some(rest.split('`').next()?.to_string())
}

/// Parses, checks and resolves a config file with `--set` overrides.
pub fn load(path: &Path, overrides: &[String]) -> Result<Config> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse(path, &text, overrides)
}

/// [`load`] on text already read.
pub fn parse(path: &Path, text: &str, overrides: &[String]) -> Result<Config> {
    let origin = Origin::File { path, text };
    // First the file alone, so every message about it can name its line.
    let raw: RawConfig = toml::from_str(text).map_err(|e| toml_error(&origin, text, &e))?;
    let mut cfg = resolve(raw, &origin)?;
    if overrides.is_empty() {
        return Ok(cfg);
    }
    let mut table: toml::Table = toml::from_str(text).map_err(|e| toml_error(&origin, text, &e))?;
    for o in overrides {
        apply_override(&mut table, o)?;
        let origin = Origin::Override(o);
        let raw: RawConfig = toml::Value::Table(table.clone())
            .try_into()
            .map_err(|e: toml::de::Error| origin.error(None, e.message().to_string()))?;
        cfg = resolve(raw, &origin)?;
    }
    Ok(cfg)
}

fn toml_error(origin: &Origin, text: &str, e: &toml::de::Error) -> Error {
    let line = e.span().map(|s| line_of_offset(text, s.start));
    let mut msg = e.message().trim().to_string();
    if let Some(line) = line {
        // Name the key written on that line when the message does not.
        let l = text.lines().nth(line - 1).unwrap_or("");
        if let Some((k, _)) = l.split_once('=') {
            let k = k.trim();
            if !msg.contains(k) {
                msg = format!("`{k}`: {msg}");
            }
        }
    }
    origin.error(line, msg)
}

fn apply_override(table: &mut toml::Table, o: &str) -> Result<()> {
    let bad = |m: &str| Error::Usage(format!("--set {o}: {m}"));
    let (path, value) = o
        .split_once('=')
        .ok_or_else(|| bad("expected table.key=value"))?;
    let keys: Vec<&str> = path.trim().split('.').collect();
    if keys.len() < 2 || keys.iter().any(|k| k.is_empty()) {
        return Err(bad("expected table.key=value, e.g. ppo.ent_coef=0.01"));
    }
    let value = value.trim();
    // A bare word that is not TOML (e.g. `kumaraswamy`) is taken as a string.
    let parsed: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(value.into())),
        Err(_) => toml::Value::String(value.into()),
    };
    let mut cur = table;
    for k in &keys[..keys.len() - 1] {
        let entry = cur
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = entry
            .as_table_mut()
            .ok_or_else(|| bad(&format!("`{k}` is not a table")))?;
    }
    cur.insert(keys[keys.len() - 1].to_string(), parsed);
    Ok(())
}

fn resolve(raw: RawConfig, origin: &Origin) -> Result<Config> {
    let mut env_table = raw.env;
    let id = match env_table.remove("id") {
        Some(toml::Value::String(s)) => s,
        Some(other) => {
            return Err(origin.error(
                origin.line_of("env", "id"),
                format!("[env] id must be a string (lunar or crane), not {other}"),
            ))
        }
        None => return Err(origin.error(None, "[env] needs id = \"lunar\" or \"crane\"".into())),
    };
    let env_err = |e: toml::de::Error| {
        let msg = e.message().trim().to_string();
        // Without the input text, toml names the key path on a line `in `a.b``.
        let full = e.to_string();
        let path = full
            .lines()
            .find_map(|l| l.strip_prefix("in `")?.strip_suffix('`'))
            .map(str::to_string);
        let key = key_in_message(&msg).or_else(|| {
            path.as_ref()
                .and_then(|p| p.rsplit('.').next().map(str::to_string))
        });
        let line = key.and_then(|k| origin.line_of("env", &k));
        let at = path
            .map(|p| format!("[env] {p}"))
            .unwrap_or_else(|| "[env]".into());
        origin.error(line, format!("{at}: {msg}"))
    };
    // The environments' own checks start their messages with the setting's name.
    let invalid = |e: crate::env::EnvError| {
        let msg = match e {
            crate::env::EnvError::Config(m) => m,
            other => other.to_string(),
        };
        let body = msg.strip_prefix(&format!("{id}: ")).unwrap_or(&msg);
        let key = body
            .split([' ', '='])
            .next()
            .filter(|k| {
                !k.is_empty()
                    && k.chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.')
            })
            .map(|k| k.rsplit('.').next().unwrap_or(k).to_string());
        let line = key.and_then(|k| origin.line_of("env", &k));
        origin.error(line, format!("[env] {msg}"))
    };
    let env = match id.as_str() {
        "lunar" => {
            let c: LunarConfig = toml::Value::Table(env_table).try_into().map_err(env_err)?;
            c.validate().map_err(invalid)?;
            EnvConfig::Lunar(c)
        }
        "crane" => {
            let c: CraneConfig = toml::Value::Table(env_table).try_into().map_err(env_err)?;
            c.validate().map_err(invalid)?;
            EnvConfig::Crane(c)
        }
        other => {
            return Err(origin.error(
                origin.line_of("env", "id"),
                format!("[env] id: unknown environment `{other}` (allowed: lunar, crane)"),
            ))
        }
    };
    let cfg = Config {
        env,
        policy: raw.policy,
        ppo: raw.ppo,
        train: raw.train,
    };
    validate(&cfg, origin)?;
    Ok(cfg)
}

fn validate(c: &Config, origin: &Origin) -> Result<()> {
    let check = |ok: bool, table: &str, key: &str, value: String, allowed: &str| -> Result<()> {
        if ok {
            Ok(())
        } else {
            Err(origin.error(
                origin.line_of(table, key),
                format!("[{table}] {key} = {value} is out of range: allowed {allowed}"),
            ))
        }
    };
    let p = &c.policy;
    check(
        crate::policy::FAMILIES.contains(&p.distribution.as_str()),
        "policy",
        "distribution",
        format!("{:?}", p.distribution),
        "\"gaussian\", \"kumaraswamy\" or \"beta\"",
    )?;
    for (key, h) in [
        ("actor_hidden", &p.actor_hidden),
        ("critic_hidden", &p.critic_hidden),
    ] {
        check(
            !h.is_empty() && h.len() <= 8 && h.iter().all(|&n| (1..=4096).contains(&n)),
            "policy",
            key,
            format!("{h:?}"),
            "1 to 8 layers of 1 to 4096 units",
        )?;
    }
    check(
        p.log_std_init.is_finite() && p.log_std_init.abs() <= 20.0,
        "policy",
        "log_std_init",
        p.log_std_init.to_string(),
        "[-20, 20]",
    )?;
    let o = &c.ppo;
    let unit = |x: f64| (0.0..=1.0).contains(&x);
    let pos = |x: f64| x.is_finite() && x > 0.0;
    check(
        (1..=1024).contains(&o.n_envs),
        "ppo",
        "n_envs",
        o.n_envs.to_string(),
        "1 to 1024",
    )?;
    check(
        o.n_steps >= 1,
        "ppo",
        "n_steps",
        o.n_steps.to_string(),
        "at least 1",
    )?;
    check(
        o.batch_size >= 1 && o.batch_size <= o.n_steps * o.n_envs,
        "ppo",
        "batch_size",
        o.batch_size.to_string(),
        &format!("1 to n_steps × n_envs = {}", o.n_steps * o.n_envs),
    )?;
    check(
        o.n_epochs >= 1,
        "ppo",
        "n_epochs",
        o.n_epochs.to_string(),
        "at least 1",
    )?;
    check(unit(o.gamma), "ppo", "gamma", o.gamma.to_string(), "[0, 1]")?;
    check(
        unit(o.gae_lambda),
        "ppo",
        "gae_lambda",
        o.gae_lambda.to_string(),
        "[0, 1]",
    )?;
    check(
        pos(o.clip_range),
        "ppo",
        "clip_range",
        o.clip_range.to_string(),
        "> 0",
    )?;
    if let Some(v) = o.clip_range_vf {
        check(
            pos(v),
            "ppo",
            "clip_range_vf",
            v.to_string(),
            "> 0 (or leave it out)",
        )?;
    }
    check(
        o.ent_coef.is_finite() && o.ent_coef >= 0.0,
        "ppo",
        "ent_coef",
        o.ent_coef.to_string(),
        ">= 0",
    )?;
    check(
        o.vf_coef.is_finite() && o.vf_coef >= 0.0,
        "ppo",
        "vf_coef",
        o.vf_coef.to_string(),
        ">= 0",
    )?;
    check(
        pos(o.max_grad_norm),
        "ppo",
        "max_grad_norm",
        o.max_grad_norm.to_string(),
        "> 0",
    )?;
    if let Some(v) = o.target_kl {
        check(
            pos(v),
            "ppo",
            "target_kl",
            v.to_string(),
            "> 0 (or leave it out)",
        )?;
    }
    check(
        pos(o.actor_lr) && o.actor_lr <= 1.0,
        "ppo",
        "actor_lr",
        o.actor_lr.to_string(),
        "(0, 1]",
    )?;
    check(
        pos(o.critic_lr) && o.critic_lr <= 1.0,
        "ppo",
        "critic_lr",
        o.critic_lr.to_string(),
        "(0, 1]",
    )?;
    let t = &c.train;
    check(
        t.total_timesteps >= 1,
        "train",
        "total_timesteps",
        t.total_timesteps.to_string(),
        "at least 1",
    )?;
    check(
        t.eval_episodes >= 1,
        "train",
        "eval_episodes",
        t.eval_episodes.to_string(),
        "at least 1",
    )?;
    check(
        t.final_eval_episodes >= 1,
        "train",
        "final_eval_episodes",
        t.final_eval_episodes.to_string(),
        "at least 1",
    )?;
    check(
        t.checkpoint_every >= 1,
        "train",
        "checkpoint_every",
        t.checkpoint_every.to_string(),
        "at least 1",
    )?;
    check(
        (1..=64).contains(&t.env_threads),
        "train",
        "env_threads",
        t.env_threads.to_string(),
        "1 to 64",
    )?;
    Ok(())
}

impl Config {
    /// The resolved config as TOML, every default written out.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Runtime(format!("cannot write the config: {e}")))
    }

    /// A short name for run folders: `lunar-kumaraswamy-seed0`.
    pub fn run_name(&self) -> String {
        format!(
            "{}-{}-seed{}",
            self.env.id(),
            self.policy.distribution,
            self.train.seed
        )
    }
}

/// The default run folder of a config.
pub fn default_run_dir(cfg: &Config) -> PathBuf {
    PathBuf::from("runs").join(cfg.run_name())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_str(text: &str, overrides: &[&str]) -> Result<Config> {
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        parse(Path::new("test.toml"), text, &o)
    }

    fn err(text: &str, overrides: &[&str]) -> String {
        match parse_str(text, overrides) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    const GOOD: &str = "[env]\nid = \"lunar\"\n\n[policy]\ndistribution = \"kumaraswamy\"\n\n[ppo]\nn_steps = 1024\ngamma = 0.999\n";

    #[test]
    fn defaults_fill_what_is_not_written() {
        let c = parse_str(GOOD, &[]).unwrap();
        assert_eq!(c.env, EnvConfig::Lunar(LunarConfig::default()));
        assert_eq!(c.ppo.n_steps, 1024);
        assert_eq!(c.ppo.batch_size, 64);
        assert_eq!(c.policy.distribution, "kumaraswamy");
        // The resolved TOML reads back to the same config.
        let again = parse_str(&c.to_toml().unwrap(), &[]).unwrap();
        assert_eq!(again, c);
    }

    #[test]
    fn errors_name_file_line_key_and_what_is_allowed() {
        let e = err("[env]\nid = \"lunar\"\n[ppo]\nn_stepz = 3\n", &[]);
        assert!(
            e.contains("test.toml") && e.contains("line 4") && e.contains("n_stepz"),
            "{e}"
        );
        assert!(e.contains("n_steps"), "lists the allowed keys: {e}");
        let e = err("[env]\nid = \"lunar\"\n[ppo]\ngamma = \"high\"\n", &[]);
        assert!(e.contains("line 4") && e.contains("gamma"), "{e}");
        let e = err("[env]\nid = \"lunar\"\n[ppo]\n\ngamma = 1.5\n", &[]);
        assert!(
            e.contains("line 5") && e.contains("gamma = 1.5") && e.contains("[0, 1]"),
            "{e}"
        );
        let e = err("[env]\nid = \"moon\"\n", &[]);
        assert!(
            e.contains("line 2") && e.contains("moon") && e.contains("lunar, crane"),
            "{e}"
        );
        let e = err("[env]\nid = \"lunar\"\n\ngravity = 5.0\n", &[]);
        assert!(e.contains("line 4") && e.contains("gravity"), "{e}");
        let e = err("[env]\nid = \"crane\"\nmax_steps = \"x\"\n", &[]);
        assert!(e.contains("line 3") && e.contains("max_steps"), "{e}");
        let e = err("[env]\nid = \"crane\"\nmax_steps = 0\n", &[]);
        assert!(e.contains("line 3") && e.contains("max_steps"), "{e}");
        let e = err("[env]\nid = \"crane\"\nwobble = 1\n", &[]);
        assert!(e.contains("line 3") && e.contains("wobble"), "{e}");
        let e = err(
            "[env]\nid = \"lunar\"\n[policy]\ndistribution = \"weibull\"\n",
            &[],
        );
        assert!(e.contains("line 4") && e.contains("kumaraswamy"), "{e}");
        let e = err(
            "[env]\nid = \"lunar\"\n[ppo]\nn_steps = 4\nn_envs = 2\nbatch_size = 9\n",
            &[],
        );
        assert!(e.contains("batch_size = 9") && e.contains("8"), "{e}");
        let e = err("[env\nid = 1", &[]);
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn overrides_apply_and_are_checked() {
        let c = parse_str(
            GOOD,
            &[
                "ppo.ent_coef=0.01",
                "policy.distribution=beta",
                "train.seed=7",
            ],
        )
        .unwrap();
        assert_eq!(c.ppo.ent_coef, 0.01);
        assert_eq!(c.policy.distribution, "beta");
        assert_eq!(c.train.seed, 7);
        let e = err(GOOD, &["ppo.gamma=2"]);
        assert!(
            e.contains("--set ppo.gamma=2") && e.contains("[0, 1]"),
            "{e}"
        );
        let e = err(GOOD, &["ppo.bogus=1"]);
        assert!(
            e.contains("--set ppo.bogus=1") && e.contains("bogus"),
            "{e}"
        );
        let e = err(GOOD, &["gamma"]);
        assert!(e.contains("table.key=value"), "{e}");
    }
}
