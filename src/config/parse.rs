//! From text to a checked [`Config`]: the file is parsed, every `--set` override is applied to
//! it, and only then is the result typed and checked, once. So the order of the flags does
//! not matter and a bad value in the file can be fixed with `--set`.
//!
//! An error about a key blames the last `--set` that wrote the key, and otherwise the file and
//! the key's line.

use std::path::Path;

use serde::Deserialize;

use super::rules::{self, shown};
use super::{Config, EnvConfig, PolicyConfig, PpoConfig, TrainConfig};
use crate::env::crane::CraneConfig;
use crate::env::lunar::LunarConfig;
use crate::env::{kind, EnvError};
use crate::error::{Error, Result};

/// Keys that may be switched off with `--set KEY=none` (in a file: leave the key out).
pub const OPTIONAL: [&str; 2] = ["ppo.target_kl", "ppo.clip_range_vf"];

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

/// Where the settings came from: the file's text and the `--set` overrides on top of it.
struct Origin<'a> {
    path: &'a Path,
    text: &'a str,
    overrides: &'a [String],
}

impl Origin<'_> {
    /// An error about the dotted `key` (e.g. `ppo.gamma`), or about no key in particular.
    fn error(&self, key: Option<&str>, message: String) -> Error {
        if let Some(key) = key {
            let written = |o: &&String| {
                let k = override_key(o);
                k == key || key.starts_with(&format!("{k}."))
            };
            if let Some(o) = self.overrides.iter().rev().find(written) {
                return Error::Usage(format!("--set {o}: {message}"));
            }
        }
        self.file_error(key.and_then(|k| self.line_of(k)), message)
    }

    fn file_error(&self, line: Option<usize>, message: String) -> Error {
        Error::BadFile {
            path: self.path.to_path_buf(),
            message: match line {
                Some(l) => format!("line {l}: {message}"),
                None => message,
            },
        }
    }

    /// The line where the dotted `key` is written: under its table header, as a dotted key, or
    /// (for keys inside arrays of tables) as its last part inside the same top-level table.
    fn line_of(&self, key: &str) -> Option<usize> {
        let (top, last) = (key.split('.').next()?, key.rsplit('.').next()?);
        let mut current = String::new();
        let mut loose = None;
        for (i, raw) in self.text.lines().enumerate() {
            let l = raw.trim();
            if l.starts_with('[') {
                current = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
                if current == key {
                    return Some(i + 1);
                }
                continue;
            }
            let Some((k, _)) = l.split_once('=') else {
                continue;
            };
            let k: String = k
                .split('.')
                .map(|p| p.trim().trim_matches('"'))
                .collect::<Vec<_>>()
                .join(".");
            let full = if current.is_empty() {
                k.clone()
            } else {
                format!("{current}.{k}")
            };
            if full == key {
                return Some(i + 1);
            }
            let same_top = current.split('.').next() == Some(top);
            if loose.is_none() && same_top && k.rsplit('.').next() == Some(last) {
                loose = Some(i + 1);
            }
        }
        loose
    }
}

/// The dotted key an override writes (`ppo.gamma` for `ppo.gamma=0.9`).
fn override_key(o: &str) -> &str {
    o.split_once('=').map_or(o, |(k, _)| k).trim()
}

/// Parses the file, applies the overrides, then types and checks the result once.
pub fn parse(path: &Path, text: &str, overrides: &[String]) -> Result<Config> {
    let origin = Origin {
        path,
        text,
        overrides,
    };
    let mut table: toml::Table = toml::from_str(text).map_err(|e| syntax_error(&origin, &e))?;
    for o in overrides {
        apply_override(&mut table, o)?;
    }
    let raw: RawConfig = toml::Value::Table(table)
        .try_into()
        .map_err(|e| serde_error(&origin, "", &e))?;
    let cfg = Config {
        env: resolve_env(raw.env, &origin)?,
        policy: raw.policy,
        ppo: raw.ppo,
        train: raw.train,
    };
    rules::validate(&cfg).map_err(|(key, message)| origin.error(Some(key), message))?;
    Ok(cfg)
}

/// An `[env]` table given as data rather than text (the Python binding's keyword arguments):
/// typed and checked exactly as a file's `[env]` is. `source` stands where a file's path would
/// in the messages, e.g. `MiniCrane-v0: [env] slew: unknown field ...`.
pub fn env_from_table(source: &str, id: &str, mut table: toml::Table) -> Result<EnvConfig> {
    let path = Path::new(source);
    let origin = Origin {
        path,
        text: "",
        overrides: &[],
    };
    table.insert("id".into(), toml::Value::String(id.into()));
    resolve_env(table, &origin)
}

/// A file that is not TOML: the parser's message at its line, with the key that line sets
/// when it sets one (toml's messages for a bad value, such as an integer too large, name none).
fn syntax_error(origin: &Origin, e: &toml::de::Error) -> Error {
    let at = e.span().map(|s| s.start.min(origin.text.len()));
    let line = at.map(|a| origin.text[..a].matches('\n').count() + 1);
    let key = at.and_then(|a| line_key(origin.text, a));
    let msg = e.message().trim();
    let msg = match key {
        Some(k) if !msg.contains(&format!("`{k}`")) => format!("`{k}`: {msg}"),
        _ => msg.to_string(),
    };
    origin.file_error(line, msg)
}

/// The bare key set on the line holding byte `at`, if that line starts a `key = value`: the
/// text before it must read as TOML on its own (else the line lies inside a multi-line string
/// or array, and what precedes its `=` is no key).
fn line_key(text: &str, at: usize) -> Option<String> {
    let start = text.get(..at)?.rfind('\n').map_or(0, |i| i + 1);
    let (key, _) = text[start..].split_once('=')?;
    let key = key.trim();
    let bare = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-. ".contains(c));
    let fresh = text[..start].parse::<toml::Table>().is_ok();
    (bare && fresh).then(|| key.to_string())
}

/// A value of the wrong type or an unknown key, found while typing the merged table. `prefix`
/// is the dotted path of the table that was being typed (`env` for the environment's table).
fn serde_error(origin: &Origin, prefix: &str, e: &toml::de::Error) -> Error {
    let msg = e.message().trim().to_string();
    // Without input text, toml names the path on a line `in `a.b``.
    let full = e.to_string();
    let mut parts: Vec<String> = prefix
        .split('.')
        .filter(|p| !p.is_empty())
        .map(String::from)
        .collect();
    if let Some(path) = full
        .lines()
        .find_map(|l| l.strip_prefix("in `")?.strip_suffix('`'))
    {
        parts.extend(path.split('.').map(String::from));
    }
    let unknown = msg
        .split("unknown field `")
        .nth(1)
        .and_then(|r| r.split('`').next());
    // An unknown key is reported at its table; a bad value at its own name.
    let at = match parts.as_slice() {
        [] if unknown.is_none() => return origin.error(None, msg),
        [] => "the top level".to_string(),
        _ => shown(&parts.join(".")),
    };
    if let Some(field) = unknown {
        parts.push(field.to_string());
    }
    let key = parts.join(".");
    let msg = format!("{at}: {msg}");
    // An unknown key that an override wrote, or wrote inside (`--set nope.x=1` makes the
    // unknown table `nope`): the override is to blame, not the file.
    if unknown.is_some() {
        let inside = format!("{key}.");
        let wrote_inside = |o: &&String| override_key(o).starts_with(&inside);
        if let Some(o) = origin.overrides.iter().rev().find(wrote_inside) {
            return Error::Usage(format!("--set {o}: {msg}"));
        }
    }
    origin.error(Some(&key), msg)
}

fn apply_override(table: &mut toml::Table, o: &str) -> Result<()> {
    let bad = |m: &str| Error::Usage(format!("--set {o}: {m}"));
    let (path, value) = o
        .split_once('=')
        .ok_or_else(|| bad("expected table.key=value"))?;
    let path = path.trim();
    let keys: Vec<&str> = path.split('.').collect();
    if keys.len() < 2 || keys.iter().any(|k| k.is_empty()) {
        return Err(bad("expected table.key=value, e.g. ppo.ent_coef=0.01"));
    }
    let value = value.trim();
    let mut cur = table;
    for k in &keys[..keys.len() - 1] {
        let entry = cur
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = entry
            .as_table_mut()
            .ok_or_else(|| bad(&format!("`{k}` is not a table")))?;
    }
    let last = keys[keys.len() - 1].to_string();
    if value == "none" {
        if !OPTIONAL.contains(&path) {
            return Err(bad(&format!(
                "only {} can be none (off)",
                OPTIONAL.join(" and ")
            )));
        }
        cur.remove(&last);
        return Ok(());
    }
    // A bare word that is not TOML (e.g. `kumaraswamy`) is taken as a string.
    let parsed: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(value.into())),
        Err(_) => toml::Value::String(value.into()),
    };
    cur.insert(last, parsed);
    Ok(())
}

/// Types `[env]` by its `id` and runs the environment's own checks.
fn resolve_env(mut table: toml::Table, origin: &Origin) -> Result<EnvConfig> {
    let id = match table.remove("id") {
        Some(toml::Value::String(s)) => s,
        Some(other) => {
            let msg = format!("[env] id must be a string (lunar or crane), not {other}");
            return Err(origin.error(Some("env.id"), msg));
        }
        None => return Err(origin.error(None, "[env] needs id = \"lunar\" or \"crane\"".into())),
    };
    // The environments' own checks start their messages with the setting's name.
    let invalid = |e: EnvError| {
        let msg = match e {
            EnvError::Config(m) => m,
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
            .map(|k| format!("env.{k}"));
        origin.error(key.as_deref(), format!("[env] {msg}"))
    };
    let typed = |e: toml::de::Error| serde_error(origin, "env", &e);
    Ok(match id.as_str() {
        id if id == kind::LUNAR.id => {
            let c: LunarConfig = over_defaults(LunarConfig::default(), table)?
                .try_into()
                .map_err(typed)?;
            c.validate().map_err(invalid)?;
            EnvConfig::Lunar(c)
        }
        id if id == kind::CRANE.id => {
            let c: CraneConfig = over_defaults(CraneConfig::default(), table)?
                .try_into()
                .map_err(typed)?;
            c.validate().map_err(invalid)?;
            EnvConfig::Crane(c)
        }
        other => {
            let known = kind::ids();
            let msg = format!("[env] id: unknown environment `{other}` (allowed: {known})");
            return Err(origin.error(Some("env.id"), msg));
        }
    })
}

/// The environment's defaults with `table` written over them, table by table: a nested table
/// that gives only some keys (`[env.slew] max_speed = 0.4`, `--set env.slew.max_speed=0.4`)
/// keeps the defaults of the others. The joints' tables need this: their defaults differ per
/// joint, so serde cannot fill a partial one.
fn over_defaults(defaults: impl serde::Serialize, table: toml::Table) -> Result<toml::Value> {
    let mut base = toml::Value::try_from(defaults)
        .map_err(|e| Error::Runtime(format!("cannot write the defaults: {e}")))?;
    if let toml::Value::Table(base) = &mut base {
        merge(base, table);
    }
    Ok(base)
}

/// Writes `over` into `base`: tables in both are merged, anything else is replaced.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}
