//! The study as an SQLite file in Optuna's RDB schema (schema version 12, alembic head
//! v3.2.0.a, as Optuna 5.1.0 writes it), so `optuna.load_study` and optuna-dashboard open it.
//!
//! Several worker processes may share one file. A trial is numbered, sampled and given its
//! parameters inside one `BEGIN IMMEDIATE` transaction, so numbers stay unique and contiguous
//! and every other worker sees the parameters of running trials (the constant liar needs
//! them). Running trials write heartbeats; a trial whose heartbeat is older than the grace
//! period is marked FAIL by the next worker that asks and its parameters are re-queued once as
//! a WAITING trial, as Optuna's `fail_stale_trials` with `RetryFailedTrialCallback(max_retry=1)`
//! do. Enqueued trials are WAITING trials with a `fixed_params` system attribute.
//!
//! Times are UTC, written as SQLAlchemy writes DATETIME columns (`YYYY-MM-DD HH:MM:SS.ffffff`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use rusqlite::{params, Connection, OptionalExtension, TransactionBehavior};
use serde_json::{json, Value};

use super::space::{Direction, Distribution};
use crate::error::{Error, Result};

/// Optuna's RDB schema version and alembic head (optuna/storages/_rdb/models.py, alembic/).
pub const SCHEMA_VERSION: i64 = 12;
pub const ALEMBIC_HEAD: &str = "v3.2.0.a";
/// The Optuna release whose schema this matches, written as `library_version`.
pub const OPTUNA_VERSION: &str = "5.1.0";

/// The tables, exactly as `sqlite3 study.db .schema` shows them for a study Optuna 5.1.0
/// created.
const SCHEMA: &str = r#"
CREATE TABLE studies (
	study_id INTEGER NOT NULL, 
	study_name VARCHAR(512) NOT NULL, 
	PRIMARY KEY (study_id)
);
CREATE UNIQUE INDEX ix_studies_study_name ON studies (study_name);
CREATE TABLE version_info (
	version_info_id INTEGER NOT NULL, 
	schema_version INTEGER, 
	library_version VARCHAR(256), 
	PRIMARY KEY (version_info_id), 
	CHECK (version_info_id=1)
);
CREATE TABLE study_directions (
	study_direction_id INTEGER NOT NULL, 
	direction VARCHAR(8) NOT NULL, 
	study_id INTEGER NOT NULL, 
	objective INTEGER NOT NULL, 
	PRIMARY KEY (study_direction_id), 
	UNIQUE (study_id, objective), 
	FOREIGN KEY(study_id) REFERENCES studies (study_id)
);
CREATE TABLE study_user_attributes (
	study_user_attribute_id INTEGER NOT NULL, 
	study_id INTEGER, 
	"key" VARCHAR(512), 
	value_json TEXT, 
	PRIMARY KEY (study_user_attribute_id), 
	UNIQUE (study_id, "key"), 
	FOREIGN KEY(study_id) REFERENCES studies (study_id)
);
CREATE TABLE study_system_attributes (
	study_system_attribute_id INTEGER NOT NULL, 
	study_id INTEGER, 
	"key" VARCHAR(512), 
	value_json TEXT, 
	PRIMARY KEY (study_system_attribute_id), 
	UNIQUE (study_id, "key"), 
	FOREIGN KEY(study_id) REFERENCES studies (study_id)
);
CREATE TABLE trials (
	trial_id INTEGER NOT NULL, 
	number INTEGER, 
	study_id INTEGER, 
	state VARCHAR(8) NOT NULL, 
	datetime_start DATETIME, 
	datetime_complete DATETIME, 
	PRIMARY KEY (trial_id), 
	FOREIGN KEY(study_id) REFERENCES studies (study_id)
);
CREATE INDEX ix_trials_study_id ON trials (study_id);
CREATE TABLE trial_user_attributes (
	trial_user_attribute_id INTEGER NOT NULL, 
	trial_id INTEGER, 
	"key" VARCHAR(512), 
	value_json TEXT, 
	PRIMARY KEY (trial_user_attribute_id), 
	UNIQUE (trial_id, "key"), 
	FOREIGN KEY(trial_id) REFERENCES trials (trial_id)
);
CREATE TABLE trial_system_attributes (
	trial_system_attribute_id INTEGER NOT NULL, 
	trial_id INTEGER, 
	"key" VARCHAR(512), 
	value_json TEXT, 
	PRIMARY KEY (trial_system_attribute_id), 
	UNIQUE (trial_id, "key"), 
	FOREIGN KEY(trial_id) REFERENCES trials (trial_id)
);
CREATE TABLE trial_params (
	param_id INTEGER NOT NULL, 
	trial_id INTEGER, 
	param_name VARCHAR(512), 
	param_value FLOAT, 
	distribution_json TEXT, 
	PRIMARY KEY (param_id), 
	UNIQUE (trial_id, param_name), 
	FOREIGN KEY(trial_id) REFERENCES trials (trial_id)
);
CREATE TABLE trial_values (
	trial_value_id INTEGER NOT NULL, 
	trial_id INTEGER NOT NULL, 
	objective INTEGER NOT NULL, 
	value FLOAT, 
	value_type VARCHAR(7) NOT NULL, 
	PRIMARY KEY (trial_value_id), 
	UNIQUE (trial_id, objective), 
	FOREIGN KEY(trial_id) REFERENCES trials (trial_id)
);
CREATE TABLE trial_intermediate_values (
	trial_intermediate_value_id INTEGER NOT NULL, 
	trial_id INTEGER NOT NULL, 
	step INTEGER NOT NULL, 
	intermediate_value FLOAT, 
	intermediate_value_type VARCHAR(7) NOT NULL, 
	PRIMARY KEY (trial_intermediate_value_id), 
	UNIQUE (trial_id, step), 
	FOREIGN KEY(trial_id) REFERENCES trials (trial_id)
);
CREATE TABLE trial_heartbeats (
	trial_heartbeat_id INTEGER NOT NULL, 
	trial_id INTEGER NOT NULL, 
	heartbeat DATETIME NOT NULL, 
	PRIMARY KEY (trial_heartbeat_id), 
	UNIQUE (trial_id), 
	FOREIGN KEY(trial_id) REFERENCES trials (trial_id)
);
CREATE TABLE alembic_version (
	version_num VARCHAR(32) NOT NULL, 
	CONSTRAINT alembic_version_pkc PRIMARY KEY (version_num)
);
"#;

/// Optuna's TrialState names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrialState {
    Running,
    Complete,
    Pruned,
    Fail,
    Waiting,
}

impl TrialState {
    pub fn name(self) -> &'static str {
        match self {
            TrialState::Running => "RUNNING",
            TrialState::Complete => "COMPLETE",
            TrialState::Pruned => "PRUNED",
            TrialState::Fail => "FAIL",
            TrialState::Waiting => "WAITING",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "RUNNING" => TrialState::Running,
            "COMPLETE" => TrialState::Complete,
            "PRUNED" => TrialState::Pruned,
            "FAIL" => TrialState::Fail,
            "WAITING" => TrialState::Waiting,
            _ => return None,
        })
    }

    /// Finished trials count towards the study's budget (Optuna's MaxTrialsCallback).
    pub fn is_finished_ok(self) -> bool {
        matches!(self, TrialState::Complete | TrialState::Pruned)
    }
}

/// One stored parameter: its internal value and its distribution as Optuna's JSON.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredParam {
    pub internal: f64,
    pub distribution_json: String,
}

/// A trial as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialRecord {
    pub trial_id: i64,
    pub number: u64,
    pub state: TrialState,
    pub value: Option<f64>,
    pub params: BTreeMap<String, StoredParam>,
    pub intermediate: BTreeMap<u64, f64>,
    pub user_attrs: BTreeMap<String, Value>,
    pub system_attrs: BTreeMap<String, Value>,
    pub datetime_start: Option<String>,
    pub datetime_complete: Option<String>,
}

/// A trial a worker now runs.
#[derive(Clone, Debug, PartialEq)]
pub struct Claimed {
    pub trial_id: i64,
    pub number: u64,
}

/// What [`Storage::ask`] found.
#[derive(Clone, Debug, PartialEq)]
pub enum Ask {
    /// A trial to run, with its parameters set.
    Run(Claimed),
    /// The budget is reached by finished plus running trials: wait for the running ones.
    Wait,
    /// The study holds the requested number of finished trials.
    Done,
}

/// An open study file.
pub struct Storage {
    conn: Connection,
    path: PathBuf,
}

fn sql_err(path: &Path, e: rusqlite::Error) -> Error {
    Error::Runtime(format!("{}: {e}", path.display()))
}

/// Now in UTC as `YYYY-MM-DD HH:MM:SS.ffffff`.
pub fn now_utc() -> String {
    let d = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let secs = d.as_secs() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02}.{:06}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60,
        d.subsec_micros()
    )
}

/// A float as Python's `repr` writes it (json.dumps uses it): `1e-05`, `0.0003`, `1.0`.
pub fn py_float(x: f64) -> String {
    if !x.is_finite() {
        return if x.is_nan() {
            "NaN".into()
        } else if x > 0.0 {
            "Infinity".into()
        } else {
            "-Infinity".into()
        };
    }
    if x == 0.0 {
        return if x.is_sign_negative() { "-0.0" } else { "0.0" }.into();
    }
    let e = format!("{x:e}");
    let (mant, exp) = e.split_once('e').unwrap_or((&e, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    if (-4..16).contains(&exp) {
        let s = format!("{x}");
        if s.contains('.') {
            s
        } else {
            format!("{s}.0")
        }
    } else {
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{mant}e{sign}{:02}", exp.abs())
    }
}

/// A JSON value as Python's `json.dumps` writes it (", " and ": " separators).
fn py_json(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => match (n.as_i64(), n.as_f64()) {
            (Some(i), _) if !n.is_f64() => i.to_string(),
            (_, Some(f)) => py_float(f),
            _ => n.to_string(),
        },
        Value::String(s) => Value::String(s.clone()).to_string(),
        Value::Array(a) => format!("[{}]", a.iter().map(py_json).collect::<Vec<_>>().join(", ")),
        Value::Object(o) => format!(
            "{{{}}}",
            o.iter()
                .map(|(k, v)| format!("{}: {}", Value::String(k.clone()), py_json(v)))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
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

/// Whether two distribution JSON texts describe the same distribution.
pub fn same_distribution(a: &str, b: &str) -> bool {
    match (
        serde_json::from_str::<Value>(a),
        serde_json::from_str::<Value>(b),
    ) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

fn stored_float(v: f64) -> (Option<f64>, &'static str) {
    if v.is_nan() {
        (None, "NAN")
    } else if v == f64::INFINITY {
        (None, "INF_POS")
    } else if v == f64::NEG_INFINITY {
        (None, "INF_NEG")
    } else {
        (Some(v), "FINITE")
    }
}

fn loaded_float(v: Option<f64>, kind: &str) -> f64 {
    match kind {
        "INF_POS" => f64::INFINITY,
        "INF_NEG" => f64::NEG_INFINITY,
        "NAN" => f64::NAN,
        _ => v.unwrap_or(f64::NAN),
    }
}

impl Storage {
    /// Opens a study file, creating the schema in a new or empty file; refuses a file that is
    /// not an Optuna study database, or one in another schema version.
    pub fn open(path: &Path) -> Result<Self> {
        let fresh = std::fs::metadata(path)
            .map(|m| m.len() == 0)
            .unwrap_or(true);
        let not_study = |why: &str| Error::BadFile {
            path: path.to_path_buf(),
            message: format!("not an Optuna study database ({why})"),
        };
        let conn = Connection::open(path).map_err(|e| sql_err(path, e))?;
        conn.busy_timeout(Duration::from_secs(120))
            .map_err(|e| sql_err(path, e))?;
        let s = Storage {
            conn,
            path: path.to_path_buf(),
        };
        let tables: Vec<String> = match s
            .conn
            .prepare("SELECT name FROM sqlite_master WHERE type = 'table'")
            .and_then(|mut q| {
                q.query_map([], |r| r.get::<_, String>(0))?
                    .collect::<std::result::Result<Vec<_>, _>>()
            }) {
            Ok(t) => t,
            Err(_) => return Err(not_study("not an SQLite file")),
        };
        if tables.is_empty() && fresh {
            s.create_schema()?;
            return Ok(s);
        }
        for t in [
            "studies",
            "trials",
            "version_info",
            "trial_params",
            "trial_heartbeats",
        ] {
            if !tables.iter().any(|x| x == t) {
                return Err(not_study(&format!("no `{t}` table")));
            }
        }
        let version: Option<i64> = s
            .conn
            .query_row("SELECT schema_version FROM version_info", [], |r| r.get(0))
            .optional()
            .map_err(|_| not_study("unreadable version_info"))?
            .flatten();
        if version != Some(SCHEMA_VERSION) {
            return Err(Error::BadFile {
                path: path.to_path_buf(),
                message: format!(
                    "Optuna schema version {} (crane-rl reads and writes {SCHEMA_VERSION}, \
                     Optuna {OPTUNA_VERSION}); upgrade it with `optuna storage upgrade`",
                    version.map_or("unknown".into(), |v| v.to_string())
                ),
            });
        }
        Ok(s)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn create_schema(&self) -> Result<()> {
        let sql = format!(
            "BEGIN IMMEDIATE; {SCHEMA}
             INSERT INTO version_info (version_info_id, schema_version, library_version)
                 VALUES (1, {SCHEMA_VERSION}, '{OPTUNA_VERSION}');
             INSERT INTO alembic_version (version_num) VALUES ('{ALEMBIC_HEAD}');
             COMMIT;"
        );
        match self.conn.execute_batch(&sql) {
            Ok(()) => Ok(()),
            Err(e) => {
                let _ = self.conn.execute_batch("ROLLBACK");
                // Another worker created it first.
                if e.to_string().contains("already exists") {
                    Ok(())
                } else {
                    Err(sql_err(&self.path, e))
                }
            }
        }
    }

    /// A transaction that takes the write lock at once (SQLite's IMMEDIATE), so that workers
    /// sharing the file serialise their read-then-write steps.
    fn write_tx(&mut self) -> Result<rusqlite::Transaction<'_>> {
        self.conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(|e| sql_err(&self.path, e))
    }

    /// The id of study `name`, created with `direction` if new; a stored study with another
    /// direction is refused.
    pub fn study(&mut self, name: &str, direction: Direction) -> Result<i64> {
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self.write_tx()?;
        let id: Option<i64> = tx
            .query_row(
                "SELECT study_id FROM studies WHERE study_name = ?1",
                [name],
                |r| r.get(0),
            )
            .optional()
            .map_err(e)?;
        let id = match id {
            Some(id) => {
                let dirs: Vec<String> = tx
                    .prepare("SELECT direction FROM study_directions WHERE study_id = ?1 ORDER BY objective")
                    .and_then(|mut q| q.query_map([id], |r| r.get(0))?.collect())
                    .map_err(e)?;
                if dirs != [direction.optuna_name()] {
                    return Err(Error::BadFile {
                        path: path.clone(),
                        message: format!(
                            "study `{name}` has direction(s) {dirs:?}, the config asks {}",
                            direction.optuna_name()
                        ),
                    });
                }
                id
            }
            None => {
                tx.execute("INSERT INTO studies (study_name) VALUES (?1)", [name])
                    .map_err(e)?;
                let id = tx.last_insert_rowid();
                tx.execute(
                    "INSERT INTO study_directions (direction, study_id, objective) VALUES (?1, ?2, 0)",
                    params![direction.optuna_name(), id],
                )
                .map_err(e)?;
                id
            }
        };
        tx.commit().map_err(e)?;
        Ok(id)
    }

    /// Every trial of a study, in number order.
    pub fn trials(&self, study: i64) -> Result<Vec<TrialRecord>> {
        load_trials(&self.conn, study).map_err(|e| sql_err(&self.path, e))
    }

    /// Marks RUNNING trials whose heartbeat is older than `grace_s` as FAIL and re-queues each
    /// once (a trial that is itself a retry is not retried again). Returns the failed numbers.
    pub fn fail_stale(&mut self, study: i64, grace_s: u64) -> Result<Vec<u64>> {
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self.write_tx()?;
        let stale: Vec<i64> = tx
            .prepare(
                "SELECT t.trial_id FROM trials t JOIN trial_heartbeats h ON h.trial_id = t.trial_id
                 WHERE t.study_id = ?1 AND t.state = 'RUNNING'
                   AND (julianday('now') - julianday(h.heartbeat)) * 86400.0 > ?2
                 ORDER BY t.trial_id",
            )
            .and_then(|mut q| {
                q.query_map(params![study, grace_s as f64], |r| r.get(0))?
                    .collect()
            })
            .map_err(e)?;
        let mut failed = Vec::new();
        let all = load_trials(&tx, study).map_err(e)?;
        for id in stale {
            let Some(t) = all.iter().find(|t| t.trial_id == id) else {
                continue;
            };
            let reason = format!("heartbeat older than {grace_s} s: the worker running it stopped");
            finish_in(&tx, id, TrialState::Fail, None, Some(&reason)).map_err(e)?;
            failed.push(t.number);
            // RetryFailedTrialCallback(max_retry=1).
            let mut sys = t.system_attrs.clone();
            sys.entry("failed_trial".into()).or_insert(json!(t.number));
            let mut history = sys
                .get("retry_history")
                .and_then(|v| v.as_array().cloned())
                .unwrap_or_default();
            history.push(json!(t.number));
            if history.len() > 1 {
                continue;
            }
            sys.insert("retry_history".into(), Value::Array(history));
            let new = insert_trial(&tx, study, TrialState::Waiting, None).map_err(e)?;
            for (k, p) in &t.params {
                set_param_in(&tx, new.trial_id, k, p).map_err(e)?;
            }
            for (k, v) in &sys {
                set_attr_in(&tx, "trial_system_attributes", new.trial_id, k, v).map_err(e)?;
            }
            for (k, v) in t.user_attrs.iter().filter(|(k, _)| *k != "fail_reason") {
                set_attr_in(&tx, "trial_user_attributes", new.trial_id, k, v).map_err(e)?;
            }
        }
        tx.commit().map_err(e)?;
        Ok(failed)
    }

    /// Claims a trial unless the budget of `target` finished trials is reached or taken by
    /// running ones: the oldest WAITING trial if any, else a new one. `choose` gets the study's
    /// trials and the claimed trial (its stored params and `fixed_params`, if enqueued) and
    /// returns the parameters to store; all of it happens in one immediate transaction.
    pub fn ask<F>(&mut self, study: i64, target: u64, choose: F) -> Result<Ask>
    where
        F: FnOnce(&[TrialRecord], Option<&TrialRecord>) -> Result<Vec<(String, StoredParam)>>,
    {
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self.write_tx()?;
        let all = load_trials(&tx, study).map_err(e)?;
        let finished = all.iter().filter(|t| t.state.is_finished_ok()).count() as u64;
        let running = all
            .iter()
            .filter(|t| t.state == TrialState::Running)
            .count() as u64;
        if finished >= target {
            return Ok(Ask::Done);
        }
        if finished + running >= target {
            return Ok(Ask::Wait);
        }
        let waiting = all.iter().find(|t| t.state == TrialState::Waiting);
        let claimed = match waiting {
            Some(w) => {
                tx.execute(
                    "UPDATE trials SET state = 'RUNNING', datetime_start = ?2 WHERE trial_id = ?1",
                    params![w.trial_id, now_utc()],
                )
                .map_err(e)?;
                Claimed {
                    trial_id: w.trial_id,
                    number: w.number,
                }
            }
            None => insert_trial(&tx, study, TrialState::Running, Some(now_utc())).map_err(e)?,
        };
        tx.execute(
            "INSERT OR REPLACE INTO trial_heartbeats (trial_id, heartbeat) VALUES (?1, ?2)",
            params![claimed.trial_id, now_utc()],
        )
        .map_err(e)?;
        let others: Vec<TrialRecord> = all
            .iter()
            .filter(|t| t.trial_id != claimed.trial_id)
            .cloned()
            .collect();
        let params = choose(&others, waiting)?;
        for (k, p) in &params {
            set_param_in(&tx, claimed.trial_id, k, p).map_err(e)?;
        }
        tx.commit().map_err(e)?;
        Ok(Ask::Run(claimed))
    }

    /// Adds a WAITING trial with `fixed_params` (name → value as Optuna's external value), as
    /// `study.enqueue_trial` does.
    pub fn enqueue(&mut self, study: i64, fixed: &serde_json::Map<String, Value>) -> Result<u64> {
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self.write_tx()?;
        let t = insert_trial(&tx, study, TrialState::Waiting, None).map_err(e)?;
        set_attr_in(
            &tx,
            "trial_system_attributes",
            t.trial_id,
            "fixed_params",
            &Value::Object(fixed.clone()),
        )
        .map_err(e)?;
        tx.commit().map_err(e)?;
        Ok(t.number)
    }

    pub fn heartbeat(&self, trial_id: i64) -> Result<()> {
        self.conn
            .execute(
                "UPDATE trial_heartbeats SET heartbeat = ?2 WHERE trial_id = ?1",
                params![trial_id, now_utc()],
            )
            .map(|_| ())
            .map_err(|e| sql_err(&self.path, e))
    }

    pub fn report(&self, trial_id: i64, step: u64, value: f64) -> Result<()> {
        let (v, kind) = stored_float(value);
        self.conn
            .execute(
                "INSERT OR REPLACE INTO trial_intermediate_values
                 (trial_id, step, intermediate_value, intermediate_value_type) VALUES (?1, ?2, ?3, ?4)",
                params![trial_id, step as i64, v, kind],
            )
            .map(|_| ())
            .map_err(|e| sql_err(&self.path, e))
    }

    pub fn set_user_attr(&self, trial_id: i64, key: &str, value: &Value) -> Result<()> {
        set_attr_in(&self.conn, "trial_user_attributes", trial_id, key, value)
            .map_err(|e| sql_err(&self.path, e))
    }

    /// Ends a RUNNING trial; false when it is no longer running (another worker failed it as
    /// stale), in which case nothing is written.
    pub fn finish(
        &mut self,
        trial_id: i64,
        state: TrialState,
        value: Option<f64>,
        reason: Option<&str>,
    ) -> Result<bool> {
        let path = self.path.clone();
        let e = |e| sql_err(&path, e);
        let tx = self.write_tx()?;
        let current: Option<String> = tx
            .query_row(
                "SELECT state FROM trials WHERE trial_id = ?1",
                [trial_id],
                |r| r.get(0),
            )
            .optional()
            .map_err(e)?;
        if current.as_deref() != Some("RUNNING") {
            return Ok(false);
        }
        finish_in(&tx, trial_id, state, value, reason).map_err(e)?;
        tx.commit().map_err(e)?;
        Ok(true)
    }
}

fn insert_trial(
    c: &Connection,
    study: i64,
    state: TrialState,
    start: Option<String>,
) -> rusqlite::Result<Claimed> {
    c.execute(
        "INSERT INTO trials (number, study_id, state, datetime_start) VALUES (NULL, ?1, ?2, ?3)",
        params![study, state.name(), start],
    )?;
    let id = c.last_insert_rowid();
    // Optuna: number = the count of the study's earlier trials.
    let number: i64 = c.query_row(
        "SELECT COUNT(*) FROM trials WHERE study_id = ?1 AND trial_id < ?2",
        params![study, id],
        |r| r.get(0),
    )?;
    c.execute(
        "UPDATE trials SET number = ?2 WHERE trial_id = ?1",
        params![id, number],
    )?;
    Ok(Claimed {
        trial_id: id,
        number: number as u64,
    })
}

fn set_param_in(
    c: &Connection,
    trial_id: i64,
    name: &str,
    p: &StoredParam,
) -> rusqlite::Result<()> {
    c.execute(
        "INSERT OR REPLACE INTO trial_params (trial_id, param_name, param_value, distribution_json)
         VALUES (?1, ?2, ?3, ?4)",
        params![trial_id, name, p.internal, p.distribution_json],
    )
    .map(|_| ())
}

fn set_attr_in(
    c: &Connection,
    table: &str,
    trial_id: i64,
    key: &str,
    value: &Value,
) -> rusqlite::Result<()> {
    c.execute(
        &format!(
            "INSERT OR REPLACE INTO {table} (trial_id, \"key\", value_json) VALUES (?1, ?2, ?3)"
        ),
        params![trial_id, key, py_json(value)],
    )
    .map(|_| ())
}

fn finish_in(
    c: &Connection,
    trial_id: i64,
    state: TrialState,
    value: Option<f64>,
    reason: Option<&str>,
) -> rusqlite::Result<()> {
    c.execute(
        "UPDATE trials SET state = ?2, datetime_complete = ?3 WHERE trial_id = ?1",
        params![trial_id, state.name(), now_utc()],
    )?;
    if let Some(v) = value {
        let (v, kind) = stored_float(v);
        c.execute(
            "INSERT OR REPLACE INTO trial_values (trial_id, objective, value, value_type)
             VALUES (?1, 0, ?2, ?3)",
            params![trial_id, v, kind],
        )?;
    }
    if let Some(r) = reason {
        set_attr_in(
            c,
            "trial_user_attributes",
            trial_id,
            "fail_reason",
            &json!(r),
        )?;
    }
    Ok(())
}

fn load_trials(c: &Connection, study: i64) -> rusqlite::Result<Vec<TrialRecord>> {
    let mut out: Vec<TrialRecord> = c
        .prepare(
            "SELECT trial_id, number, state, datetime_start, datetime_complete FROM trials
             WHERE study_id = ?1 ORDER BY number, trial_id",
        )?
        .query_map([study], |r| {
            let state: String = r.get(2)?;
            Ok(TrialRecord {
                trial_id: r.get(0)?,
                number: r.get::<_, Option<i64>>(1)?.unwrap_or(0) as u64,
                state: TrialState::parse(&state).unwrap_or(TrialState::Fail),
                value: None,
                params: BTreeMap::new(),
                intermediate: BTreeMap::new(),
                user_attrs: BTreeMap::new(),
                system_attrs: BTreeMap::new(),
                datetime_start: r.get(3)?,
                datetime_complete: r.get(4)?,
            })
        })?
        .collect::<rusqlite::Result<_>>()?;
    let index: BTreeMap<i64, usize> = out
        .iter()
        .enumerate()
        .map(|(i, t)| (t.trial_id, i))
        .collect();
    let scoped = |table: &str, cols: &str| {
        format!(
            "SELECT x.trial_id, {cols} FROM {table} x JOIN trials t ON t.trial_id = x.trial_id
             WHERE t.study_id = ?1"
        )
    };
    let mut q = c.prepare(&scoped("trial_values", "x.value, x.value_type"))?;
    let mut rows = q.query([study])?;
    while let Some(r) = rows.next()? {
        if let Some(&i) = index.get(&r.get::<_, i64>(0)?) {
            out[i].value = Some(loaded_float(r.get(1)?, &r.get::<_, String>(2)?));
        }
    }
    let mut q = c.prepare(&scoped(
        "trial_params",
        "x.param_name, x.param_value, x.distribution_json",
    ))?;
    let mut rows = q.query([study])?;
    while let Some(r) = rows.next()? {
        if let Some(&i) = index.get(&r.get::<_, i64>(0)?) {
            out[i].params.insert(
                r.get(1)?,
                StoredParam {
                    internal: r.get(2)?,
                    distribution_json: r.get(3)?,
                },
            );
        }
    }
    let mut q = c.prepare(&scoped(
        "trial_intermediate_values",
        "x.step, x.intermediate_value, x.intermediate_value_type",
    ))?;
    let mut rows = q.query([study])?;
    while let Some(r) = rows.next()? {
        if let Some(&i) = index.get(&r.get::<_, i64>(0)?) {
            let v = loaded_float(r.get(2)?, &r.get::<_, String>(3)?);
            out[i].intermediate.insert(r.get::<_, i64>(1)? as u64, v);
        }
    }
    for (table, user) in [
        ("trial_user_attributes", true),
        ("trial_system_attributes", false),
    ] {
        let mut q = c.prepare(&scoped(table, "x.\"key\", x.value_json"))?;
        let mut rows = q.query([study])?;
        while let Some(r) = rows.next()? {
            if let Some(&i) = index.get(&r.get::<_, i64>(0)?) {
                let text: String = r.get(2)?;
                let v = serde_json::from_str(&text).unwrap_or(Value::String(text));
                let map = if user {
                    &mut out[i].user_attrs
                } else {
                    &mut out[i].system_attrs
                };
                map.insert(r.get(1)?, v);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_db(tag: &str) -> PathBuf {
        let p =
            std::env::temp_dir().join(format!("crane-rl-storage-{tag}-{}.db", std::process::id()));
        let _ = std::fs::remove_file(&p);
        p
    }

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
        assert_eq!(py_float(0.0003), "0.0003");
        assert_eq!(py_float(1e16), "1e+16");
        assert_eq!(py_float(123.0), "123.0");
    }

    #[test]
    fn numbers_stay_contiguous_and_stale_trials_are_requeued_once() {
        let p = temp_db("stale");
        let mut s = Storage::open(&p).unwrap();
        let id = s.study("x", Direction::Maximize).unwrap();
        assert_eq!(s.study("x", Direction::Maximize).unwrap(), id);
        assert!(s.study("x", Direction::Minimize).is_err());
        let param = StoredParam {
            internal: 0.5,
            distribution_json: distribution_json(&Distribution::Float {
                low: 0.0,
                high: 1.0,
                log: false,
                step: None,
            }),
        };
        let ask = |s: &mut Storage| {
            s.ask(id, 3, |_, _| Ok(vec![("x".to_string(), param.clone())]))
                .unwrap()
        };
        let Ask::Run(a) = ask(&mut s) else { panic!() };
        let Ask::Run(b) = ask(&mut s) else { panic!() };
        assert_eq!((a.number, b.number), (0, 1));
        assert!(s
            .finish(a.trial_id, TrialState::Complete, Some(1.0), None)
            .unwrap());
        // b's worker dies: its heartbeat ages.
        s.conn
            .execute(
                "UPDATE trial_heartbeats SET heartbeat = '2000-01-01 00:00:00.000000' WHERE trial_id = ?1",
                [b.trial_id],
            )
            .unwrap();
        assert_eq!(s.fail_stale(id, 60).unwrap(), vec![1]);
        assert!(!s
            .finish(b.trial_id, TrialState::Complete, Some(2.0), None)
            .unwrap());
        let t = s.trials(id).unwrap();
        assert_eq!(t[1].state, TrialState::Fail);
        assert_eq!(t[2].state, TrialState::Waiting);
        assert_eq!(t[2].params["x"].internal, 0.5);
        assert_eq!(t[2].system_attrs["retry_history"], json!([1]));
        // The retry is claimed first, fails again, and is not retried a second time.
        let Ask::Run(c) = ask(&mut s) else { panic!() };
        assert_eq!(c.number, 2);
        s.conn
            .execute(
                "UPDATE trial_heartbeats SET heartbeat = '2000-01-01 00:00:00.000000'",
                [],
            )
            .unwrap();
        assert_eq!(s.fail_stale(id, 60).unwrap(), vec![2]);
        assert_eq!(s.trials(id).unwrap().len(), 3);
        let Ask::Run(d) = ask(&mut s) else { panic!() };
        let Ask::Run(e) = ask(&mut s) else { panic!() };
        assert_eq!((d.number, e.number), (3, 4));
        assert_eq!(ask(&mut s), Ask::Wait);
        s.finish(d.trial_id, TrialState::Pruned, Some(0.3), None)
            .unwrap();
        s.finish(e.trial_id, TrialState::Complete, Some(0.2), None)
            .unwrap();
        assert_eq!(ask(&mut s), Ask::Done);
        let _ = std::fs::remove_file(&p);
    }

    #[test]
    fn refuses_files_that_are_not_studies() {
        let p = temp_db("junk");
        std::fs::write(&p, "hello, not a database at all, just some text....").unwrap();
        let e = Storage::open(&p).err().unwrap().to_string();
        assert!(e.contains("not an Optuna study"), "{e}");
        let _ = std::fs::remove_file(&p);
        let c = Connection::open(&p).unwrap();
        c.execute_batch("CREATE TABLE t (x INTEGER);").unwrap();
        drop(c);
        let e = Storage::open(&p).err().unwrap().to_string();
        assert!(e.contains("no `studies` table"), "{e}");
        let _ = std::fs::remove_file(&p);
    }
}
