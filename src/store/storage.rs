//! The study in Optuna's RDB schema (schema version 12, alembic head v3.2.0.a, as Optuna 5.1.0
//! writes it), in an SQLite file or a PostgreSQL database, so `optuna.load_study` and
//! optuna-dashboard open it. The SQL is written once; [`super::db`] runs it on either,
//! and [`super::schema`] holds the tables.
//!
//! Several worker processes may share one study, on one host (the file) or many (the server).
//! A trial is numbered, sampled and given its parameters inside one transaction that holds
//! the study's lock (the file's write lock; the study's row on PostgreSQL), so numbers stay
//! unique and contiguous
//! and every other worker sees the parameters of running trials (the constant liar needs
//! them). Running trials write heartbeats; a trial whose heartbeat is older than the grace
//! period is marked FAIL by the next worker that asks and its parameters are re-queued once as
//! a WAITING trial, as Optuna's `fail_stale_trials` with `RetryFailedTrialCallback(max_retry=1)`
//! do. Enqueued trials are WAITING trials with a `fixed_params` system attribute.
//!
//! Times are UTC, written as SQLAlchemy writes DATETIME columns (`YYYY-MM-DD HH:MM:SS.ffffff`).

use std::cell::RefCell;
use std::collections::BTreeMap;

use serde_json::{json, Value};

use super::db::{now_utc, Db, DbError, DbResult, Location, Lock, Val};
use super::optuna_json::{loaded_float, py_json, stored_float};
use super::rows::{Ask, Claimed, Direction, StoredParam, TrialRecord, TrialState};
use super::schema::{ALEMBIC_HEAD, OPTUNA_VERSION, PG_SCHEMA, SCHEMA, SCHEMA_VERSION};
use crate::error::{Error, Result};

/// The trial system attribute that makes a trial a sweep's run (the sweeper's queue,
/// `crate::sweep::queue`, writes it): `{"dir", "variant", "seed",
/// "deterministic"}`.
pub const RUN_ATTR: &str = "crane_rl_sweep_run";

/// An open study database.
pub struct Storage {
    pub(super) db: RefCell<Db>,
    pub(super) at: Location,
}

impl Storage {
    /// Opens a study database (an SQLite file or a PostgreSQL database), creating the schema
    /// in a new or empty one; refuses one that is not an Optuna study database, or one in
    /// another schema version.
    pub fn open(at: &Location) -> Result<Self> {
        let fresh = match at {
            Location::Sqlite(path) => std::fs::metadata(path)
                .map(|m| m.len() == 0)
                .unwrap_or(true),
            Location::Postgres(_) => true,
        };
        let not_study = |why: &str| Error::Storage {
            at: at.to_string(),
            message: format!("not an Optuna study database ({why})"),
        };
        let s = Storage {
            db: RefCell::new(Db::connect(at)?),
            at: at.clone(),
        };
        let tables = match s.db.borrow_mut().tables() {
            Ok(t) => t,
            Err(e) if at.is_postgres() => return Err(s.open_err(e)),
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
        let version =
            s.db.borrow_mut()
                .query_one("SELECT schema_version FROM version_info", &[])
                .map_err(|_| not_study("unreadable version_info"))?
                .and_then(|v| v.int());
        if version != Some(SCHEMA_VERSION) {
            return Err(Error::Storage {
                at: at.to_string(),
                message: format!(
                    "Optuna schema version {} (crane-rl reads and writes {SCHEMA_VERSION}, \
                     Optuna {OPTUNA_VERSION}); upgrade it with `optuna storage upgrade`",
                    version.map_or("unknown".into(), |v| v.to_string())
                ),
            });
        }
        Ok(s)
    }

    /// A failure while opening: the user's storage argument is wrong (exit 2).
    fn open_err(&self, e: DbError) -> Error {
        Error::Storage {
            at: self.at.to_string(),
            message: e.message,
        }
    }

    /// A failure while the study runs (exit 1); a lost connection says so; a damaged file is
    /// bad input (exit 2).
    fn err(&self, e: DbError) -> Error {
        if e.damaged {
            Error::Storage {
                at: self.at.to_string(),
                message: format!("{}: the study file is damaged", e.message),
            }
        } else if e.lost {
            Error::Runtime(format!(
                "{}: the database went away ({}); the study is kept, run the same command \
                 again when it is back",
                self.at, e.message
            ))
        } else {
            Error::Runtime(format!("{}: {}", self.at, e.message))
        }
    }

    fn create_schema(&self) -> Result<()> {
        let mut db = self.db.borrow_mut();
        let fill = format!(
            "INSERT INTO version_info (version_info_id, schema_version, library_version)
                 VALUES (1, {SCHEMA_VERSION}, '{OPTUNA_VERSION}');
             INSERT INTO alembic_version (version_num) VALUES ('{ALEMBIC_HEAD}');"
        );
        let r = db.transaction(Lock::Global, |db| {
            // Another worker may have created it while this one waited for the lock.
            if !db.tables()?.is_empty() {
                return Ok(());
            }
            db.create(
                &format!("{SCHEMA}\n{fill}"),
                &format!("{PG_SCHEMA}\n{fill}"),
            )
        });
        match r {
            Ok(()) => Ok(()),
            // Two workers creating one SQLite file: the first one's tables stand.
            Err(e) if e.message.contains("already exists") => Ok(()),
            Err(e) => Err(self.open_err(e)),
        }
    }

    /// Runs `f` in a write transaction holding `lock`.
    fn write<T>(&self, lock: Lock, f: impl FnOnce(&mut Db) -> DbResult<T>) -> Result<T> {
        self.db
            .borrow_mut()
            .transaction(lock, f)
            .map_err(|e| self.err(e))
    }

    /// The id of study `name`, created with `direction` if new; a stored study with another
    /// direction is refused.
    pub fn study(&mut self, name: &str, direction: Direction) -> Result<i64> {
        let found = self.write(Lock::Global, |db| {
            let id = db
                .query_one(
                    "SELECT study_id FROM studies WHERE study_name = ?1",
                    &[name.into()],
                )?
                .and_then(|v| v.int());
            let Some(id) = id else {
                let id = db
                    .query_one(
                        "INSERT INTO studies (study_name) VALUES (?1) RETURNING study_id",
                        &[name.into()],
                    )?
                    .and_then(|v| v.int())
                    .unwrap_or(0);
                db.execute(
                    "INSERT INTO study_directions (direction, study_id, objective)
                     VALUES (?1, ?2, 0)",
                    &[direction.optuna_name().into(), id.into()],
                )?;
                return Ok((id, vec![direction.optuna_name().to_string()]));
            };
            let dirs = db
                .query(
                    "SELECT CAST(direction AS TEXT) FROM study_directions WHERE study_id = ?1
                     ORDER BY objective",
                    &[id.into()],
                )?
                .into_iter()
                .filter_map(|r| r.first()?.text().map(str::to_owned))
                .collect::<Vec<String>>();
            Ok((id, dirs))
        })?;
        let (id, dirs) = found;
        if dirs != [direction.optuna_name()] {
            return Err(Error::Storage {
                at: self.at.to_string(),
                message: format!(
                    "study `{name}` has direction(s) {dirs:?}, the config asks {}",
                    direction.optuna_name()
                ),
            });
        }
        Ok(id)
    }

    /// Whether the storage holds a study of this name; unlike [`Storage::study`], this makes
    /// none (an empty file or database was given Optuna's schema when it was opened).
    pub fn has_study(&self, name: &str) -> Result<bool> {
        let found = self
            .db
            .borrow_mut()
            .query_one(
                "SELECT study_id FROM studies WHERE study_name = ?1",
                &[name.into()],
            )
            .map_err(|e| self.err(e))?;
        Ok(found.is_some())
    }

    /// Every trial of a study, in number order.
    pub fn trials(&self, study: i64) -> Result<Vec<TrialRecord>> {
        load_trials(&mut self.db.borrow_mut(), study).map_err(|e| self.err(e))
    }

    /// Marks RUNNING trials whose heartbeat is older than `grace_s` as FAIL and re-queues each
    /// once (a trial that is itself a retry is not retried again). Returns the failed numbers.
    pub fn fail_stale(&mut self, study: i64, grace_s: u64) -> Result<Vec<u64>> {
        // A read first: the common case (nothing stale) takes no lock and writes nothing.
        let stale_ids = |db: &mut Db| -> DbResult<Vec<i64>> {
            let sql = format!(
                "SELECT t.trial_id FROM trials t JOIN trial_heartbeats h ON h.trial_id = t.trial_id
                 WHERE t.study_id = ?1 AND CAST(t.state AS TEXT) = 'RUNNING' AND {}
                 ORDER BY t.trial_id",
                db.older_than_sql(2)
            );
            Ok(db
                .query(&sql, &[study.into(), (grace_s as f64).into()])?
                .iter()
                .filter_map(|r| r.first()?.int())
                .collect())
        };
        let any = stale_ids(&mut self.db.borrow_mut()).map_err(|e| self.err(e))?;
        if any.is_empty() {
            return Ok(Vec::new());
        }
        self.write(Lock::Study(study), |db| {
            let stale = stale_ids(db)?;
            let all = load_trials(db, study)?;
            let mut failed = Vec::new();
            for t in stale
                .iter()
                .filter_map(|id| all.iter().find(|t| t.trial_id == *id))
            {
                requeue_stale(db, study, t, grace_s)?;
                failed.push(t.number);
            }
            Ok(failed)
        })
    }

    /// Claims a trial: the oldest WAITING one, else a new one, with the parameters `choose`
    /// gives (from the other trials and the claimed WAITING trial, if any); or says to wait
    /// or that the study is done.
    pub fn ask<F>(&mut self, study: i64, target: u64, choose: F) -> Result<Ask>
    where
        F: FnOnce(&[TrialRecord], Option<&TrialRecord>) -> Result<Vec<(String, StoredParam)>>,
    {
        // Under the study's lock only what numbering needs: the states, and the claim. The
        // sampling reads every trial and runs outside it, as Optuna's does, so that workers
        // do not queue behind each other's samplers.
        let claimed = self.write(Lock::Study(study), |db| {
            let states = db.query(
                "SELECT trial_id, CAST(state AS TEXT), number FROM trials WHERE study_id = ?1
                 ORDER BY number, trial_id",
                &[study.into()],
            )?;
            let state = |r: &Vec<Val>| r[1].text().and_then(TrialState::parse);
            let count = |f: fn(TrialState) -> bool| {
                states.iter().filter(|r| state(r).is_some_and(f)).count() as u64
            };
            let finished = count(TrialState::is_finished_ok);
            let running = count(|s| s == TrialState::Running);
            if finished >= target {
                return Ok(Err(Ask::Done));
            }
            if finished + running >= target {
                return Ok(Err(Ask::Wait));
            }
            let waiting = states
                .iter()
                .find(|r| state(r) == Some(TrialState::Waiting))
                .map(|r| Claimed {
                    trial_id: r[0].int().unwrap_or(0),
                    number: r[2].int().unwrap_or(0) as u64,
                });
            let was_waiting = waiting.is_some();
            let c = match waiting {
                Some(w) => claim(db, w)?,
                None => {
                    let c = insert_trial(db, study, TrialState::Running, Some(now_utc()))?;
                    beat(db, c.trial_id)?;
                    c
                }
            };
            Ok(Ok((c, was_waiting)))
        })?;
        let (claimed, was_waiting) = match claimed {
            Ok(c) => c,
            Err(ask) => return Ok(ask),
        };
        let all = self.trials(study)?;
        let (mine, others): (Vec<TrialRecord>, Vec<TrialRecord>) = all
            .into_iter()
            .partition(|t| t.trial_id == claimed.trial_id);
        let waiting = mine.first().filter(|_| was_waiting);
        let params = match choose(&others, waiting) {
            Ok(p) => p,
            Err(e) => {
                let why = format!("sampling failed: {e}");
                self.finish(claimed.trial_id, TrialState::Fail, None, Some(&why))?;
                return Err(e);
            }
        };
        self.write(Lock::None, |db| {
            for (k, p) in &params {
                set_param_in(db, claimed.trial_id, k, p)?;
            }
            Ok(())
        })?;
        Ok(Ask::Run(claimed))
    }

    /// Claims the oldest WAITING trial that `wanted` accepts, without sampling or adding any:
    /// `Wait` while such trials run elsewhere (one may fail and be re-queued), `Done` when
    /// none is waiting or running.
    pub fn claim_waiting(
        &mut self,
        study: i64,
        wanted: impl Fn(&TrialRecord) -> bool,
    ) -> Result<(Ask, Option<TrialRecord>)> {
        self.write(Lock::Study(study), |db| {
            let all = load_trials(db, study)?;
            let mine = || all.iter().filter(|t| wanted(t));
            if let Some(w) = mine().find(|t| t.state == TrialState::Waiting) {
                let c = claim(
                    db,
                    Claimed {
                        trial_id: w.trial_id,
                        number: w.number,
                    },
                )?;
                return Ok((Ask::Run(c), Some(w.clone())));
            }
            if mine().any(|t| t.state == TrialState::Running) {
                return Ok((Ask::Wait, None));
            }
            Ok((Ask::Done, None))
        })
    }

    /// Adds a WAITING trial with `fixed_params` (name → value as Optuna's external value), as
    /// `study.enqueue_trial` does.
    pub fn enqueue(&mut self, study: i64, fixed: &serde_json::Map<String, Value>) -> Result<u64> {
        self.enqueue_with(study, fixed, &BTreeMap::new())
    }

    /// [`Storage::enqueue`] with more system attributes on the trial.
    pub fn enqueue_with(
        &mut self,
        study: i64,
        fixed: &serde_json::Map<String, Value>,
        system: &BTreeMap<String, Value>,
    ) -> Result<u64> {
        self.write(Lock::Study(study), |db| {
            enqueue_in(db, study, fixed, system)
        })
    }

    /// Enqueues (no fixed parameters) each set of system attributes in `each` that `held`
    /// does not find among the study's trials, all in one transaction holding the study: hosts
    /// that enqueue the same trials at once add each of them once. The new trials' numbers.
    pub fn enqueue_absent(
        &mut self,
        study: i64,
        each: &[BTreeMap<String, Value>],
        held: impl Fn(&[TrialRecord], &BTreeMap<String, Value>) -> bool,
    ) -> Result<Vec<u64>> {
        self.write(Lock::Study(study), |db| {
            let trials = load_trials(db, study)?;
            let mut numbers = Vec::new();
            for system in each.iter().filter(|s| !held(&trials, s)) {
                numbers.push(enqueue_in(db, study, &serde_json::Map::new(), system)?);
            }
            Ok(numbers)
        })
    }

    pub fn heartbeat(&self, trial_id: i64) -> Result<()> {
        beat(&mut self.db.borrow_mut(), trial_id).map_err(|e| self.err(e))
    }

    pub fn report(&self, trial_id: i64, step: u64, value: f64) -> Result<()> {
        let (v, kind) = stored_float(value);
        self.db
            .borrow_mut()
            .execute(
                "INSERT INTO trial_intermediate_values
                     (trial_id, step, intermediate_value, intermediate_value_type)
                 VALUES (?1, ?2, ?3, ?4)
                 ON CONFLICT (trial_id, step) DO UPDATE SET
                     intermediate_value = excluded.intermediate_value,
                     intermediate_value_type = excluded.intermediate_value_type",
                &[trial_id.into(), (step as i64).into(), v, kind.into()],
            )
            .map(|_| ())
            .map_err(|e| self.err(e))
    }

    pub fn set_user_attr(&self, trial_id: i64, key: &str, value: &Value) -> Result<()> {
        set_attr_in(
            &mut self.db.borrow_mut(),
            "trial_user_attributes",
            trial_id,
            key,
            value,
        )
        .map_err(|e| self.err(e))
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
        self.write(Lock::StudyOf(trial_id), |db| {
            let current = db.query_one(
                "SELECT CAST(state AS TEXT) FROM trials WHERE trial_id = ?1",
                &[trial_id.into()],
            )?;
            if current.as_ref().and_then(Val::text) != Some("RUNNING") {
                return Ok(false);
            }
            finish_in(db, trial_id, state, value, reason)?;
            Ok(true)
        })
    }
}

/// Marks a WAITING trial RUNNING, with a first heartbeat.
fn claim(db: &mut Db, w: Claimed) -> DbResult<Claimed> {
    db.execute(
        "UPDATE trials SET state = ?2, datetime_start = ?3 WHERE trial_id = ?1",
        &[w.trial_id.into(), "RUNNING".into(), now_utc().into()],
    )?;
    beat(db, w.trial_id)?;
    Ok(w)
}

/// Writes a trial's heartbeat (its first, or a newer one).
fn beat(db: &mut Db, trial_id: i64) -> DbResult<()> {
    let sql = format!(
        "INSERT INTO trial_heartbeats (trial_id, heartbeat) VALUES (?1, {})
         ON CONFLICT (trial_id) DO UPDATE SET heartbeat = excluded.heartbeat",
        db.now_sql()
    );
    db.execute(&sql, &[trial_id.into()]).map(|_| ())
}

/// Fails a stale trial and re-queues its parameters once (RetryFailedTrialCallback with
/// max_retry=1).
fn requeue_stale(db: &mut Db, study: i64, t: &TrialRecord, grace_s: u64) -> DbResult<()> {
    let reason = format!("heartbeat older than {grace_s} s: the worker running it stopped");
    finish_in(db, t.trial_id, TrialState::Fail, None, Some(&reason))?;
    let mut sys = t.system_attrs.clone();
    sys.entry("failed_trial".into()).or_insert(json!(t.number));
    let mut history = sys
        .get("retry_history")
        .and_then(|v| v.as_array().cloned())
        .unwrap_or_default();
    history.push(json!(t.number));
    if history.len() > 1 {
        return Ok(());
    }
    sys.insert("retry_history".into(), Value::Array(history));
    let retry = insert_trial(db, study, TrialState::Waiting, None)?;
    for (k, v) in &sys {
        set_attr_in(db, "trial_system_attributes", retry.trial_id, k, v)?;
    }
    for (k, p) in &t.params {
        set_param_in(db, retry.trial_id, k, p)?;
    }
    Ok(())
}

fn insert_trial(
    db: &mut Db,
    study: i64,
    state: TrialState,
    start: Option<String>,
) -> DbResult<Claimed> {
    let id = db
        .query_one(
            "INSERT INTO trials (number, study_id, state, datetime_start)
             VALUES (NULL, ?1, ?2, ?3) RETURNING trial_id",
            &[study.into(), state.name().into(), start.into()],
        )?
        .and_then(|v| v.int())
        .unwrap_or(0);
    // Optuna: number = the count of the study's earlier trials.
    let number = db
        .query_one(
            "SELECT COUNT(*) FROM trials WHERE study_id = ?1 AND trial_id < ?2",
            &[study.into(), id.into()],
        )?
        .and_then(|v| v.int())
        .unwrap_or(0);
    db.execute(
        "UPDATE trials SET number = ?2 WHERE trial_id = ?1",
        &[id.into(), number.into()],
    )?;
    Ok(Claimed {
        trial_id: id,
        number: number as u64,
    })
}

fn set_param_in(db: &mut Db, trial_id: i64, name: &str, p: &StoredParam) -> DbResult<()> {
    db.execute(
        "INSERT INTO trial_params (trial_id, param_name, param_value, distribution_json)
         VALUES (?1, ?2, ?3, ?4)
         ON CONFLICT (trial_id, param_name) DO UPDATE SET
             param_value = excluded.param_value, distribution_json = excluded.distribution_json",
        &[
            trial_id.into(),
            name.into(),
            p.internal.into(),
            p.distribution_json.as_str().into(),
        ],
    )
    .map(|_| ())
}

/// A WAITING trial with its fixed parameters and system attributes; its number.
fn enqueue_in(
    db: &mut Db,
    study: i64,
    fixed: &serde_json::Map<String, Value>,
    system: &BTreeMap<String, Value>,
) -> DbResult<u64> {
    let t = insert_trial(db, study, TrialState::Waiting, None)?;
    let fixed = Value::Object(fixed.clone());
    set_attr_in(
        db,
        "trial_system_attributes",
        t.trial_id,
        "fixed_params",
        &fixed,
    )?;
    for (k, v) in system {
        set_attr_in(db, "trial_system_attributes", t.trial_id, k, v)?;
    }
    Ok(t.number)
}

fn set_attr_in(db: &mut Db, table: &str, trial_id: i64, key: &str, value: &Value) -> DbResult<()> {
    db.execute(
        &format!(
            "INSERT INTO {table} (trial_id, \"key\", value_json) VALUES (?1, ?2, ?3)
             ON CONFLICT (trial_id, \"key\") DO UPDATE SET value_json = excluded.value_json"
        ),
        &[trial_id.into(), key.into(), py_json(value).into()],
    )
    .map(|_| ())
}

fn finish_in(
    db: &mut Db,
    trial_id: i64,
    state: TrialState,
    value: Option<f64>,
    reason: Option<&str>,
) -> DbResult<()> {
    db.execute(
        "UPDATE trials SET state = ?2, datetime_complete = ?3 WHERE trial_id = ?1",
        &[trial_id.into(), state.name().into(), now_utc().into()],
    )?;
    if let Some(v) = value {
        let (v, kind) = stored_float(v);
        db.execute(
            "INSERT INTO trial_values (trial_id, objective, value, value_type)
             VALUES (?1, 0, ?2, ?3)
             ON CONFLICT (trial_id, objective) DO UPDATE SET
                 value = excluded.value, value_type = excluded.value_type",
            &[trial_id.into(), v, kind.into()],
        )?;
    }
    if let Some(r) = reason {
        set_attr_in(
            db,
            "trial_user_attributes",
            trial_id,
            "fail_reason",
            &json!(r),
        )?;
    }
    Ok(())
}

/// The rows of `table` joined to the study's trials: trial id, then `cols`.
fn scoped_rows(db: &mut Db, study: i64, table: &str, cols: &str) -> DbResult<Vec<Vec<Val>>> {
    db.query(
        &format!(
            "SELECT x.trial_id, {cols} FROM {table} x JOIN trials t ON t.trial_id = x.trial_id
             WHERE t.study_id = ?1"
        ),
        &[study.into()],
    )
}

fn load_trials(db: &mut Db, study: i64) -> DbResult<Vec<TrialRecord>> {
    let mut out = trial_headers(db, study)?;
    let index: TrialIndex = out
        .iter()
        .enumerate()
        .map(|(i, t)| (t.trial_id, i))
        .collect();
    load_values(db, study, &index, &mut out)?;
    load_attributes(db, study, &index, &mut out)?;
    Ok(out)
}

/// Where each trial id's record is in the study's list.
type TrialIndex = BTreeMap<i64, usize>;

/// The slot of the trial a row (trial id first) belongs to.
fn slot(index: &TrialIndex, r: &[Val]) -> Option<usize> {
    r[0].int().and_then(|id| index.get(&id).copied())
}

/// The study's trials in order of number, without their values, parameters or attributes.
fn trial_headers(db: &mut Db, study: i64) -> DbResult<Vec<TrialRecord>> {
    Ok(db
        .query(
            "SELECT trial_id, number, CAST(state AS TEXT), CAST(datetime_start AS TEXT),
                    CAST(datetime_complete AS TEXT)
             FROM trials WHERE study_id = ?1 ORDER BY number, trial_id",
            &[study.into()],
        )?
        .into_iter()
        .map(|r| TrialRecord {
            trial_id: r[0].int().unwrap_or(0),
            number: r[1].int().unwrap_or(0) as u64,
            state: r[2]
                .text()
                .and_then(TrialState::parse)
                .unwrap_or(TrialState::Fail),
            value: None,
            params: BTreeMap::new(),
            intermediate: BTreeMap::new(),
            user_attrs: BTreeMap::new(),
            system_attrs: BTreeMap::new(),
            datetime_start: r[3].text().map(str::to_owned),
            datetime_complete: r[4].text().map(str::to_owned),
        })
        .collect())
}

/// Each trial's value, parameters and intermediate values.
fn load_values(
    db: &mut Db,
    study: i64,
    index: &TrialIndex,
    out: &mut [TrialRecord],
) -> DbResult<()> {
    let cols = "x.value, CAST(x.value_type AS TEXT)";
    for r in scoped_rows(db, study, "trial_values", cols)? {
        if let Some(i) = slot(index, &r) {
            out[i].value = Some(loaded_float(&r[1], &r[2]));
        }
    }
    let cols = "x.param_name, x.param_value, x.distribution_json";
    for r in scoped_rows(db, study, "trial_params", cols)? {
        if let (Some(i), Some(name), Some(json)) = (slot(index, &r), r[1].text(), r[3].text()) {
            out[i].params.insert(
                name.to_owned(),
                StoredParam {
                    internal: r[2].float().unwrap_or(f64::NAN),
                    distribution_json: json.to_owned(),
                },
            );
        }
    }
    let cols = "x.step, x.intermediate_value, CAST(x.intermediate_value_type AS TEXT)";
    for r in scoped_rows(db, study, "trial_intermediate_values", cols)? {
        if let (Some(i), Some(step)) = (slot(index, &r), r[1].int()) {
            out[i]
                .intermediate
                .insert(step as u64, loaded_float(&r[2], &r[3]));
        }
    }
    Ok(())
}

/// Each trial's user and system attributes (JSON values; text that is not JSON as a string).
fn load_attributes(
    db: &mut Db,
    study: i64,
    index: &TrialIndex,
    out: &mut [TrialRecord],
) -> DbResult<()> {
    for (table, user) in [
        ("trial_user_attributes", true),
        ("trial_system_attributes", false),
    ] {
        for r in scoped_rows(db, study, table, "x.\"key\", x.value_json")? {
            let (Some(i), Some(key), Some(text)) = (slot(index, &r), r[1].text(), r[2].text())
            else {
                continue;
            };
            let v = serde_json::from_str(text).unwrap_or_else(|_| Value::String(text.into()));
            let map = if user {
                &mut out[i].user_attrs
            } else {
                &mut out[i].system_attrs
            };
            map.insert(key.to_owned(), v);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    fn open(p: &Path) -> Result<Storage> {
        Storage::open(&Location::Sqlite(p.to_path_buf()))
    }

    fn age_heartbeats(s: &Storage, trial: Option<i64>) {
        let old = "2000-01-01 00:00:00.000000";
        match trial {
            Some(t) => s.db.borrow_mut().execute(
                "UPDATE trial_heartbeats SET heartbeat = ?2 WHERE trial_id = ?1",
                &[t.into(), old.into()],
            ),
            None => {
                s.db.borrow_mut()
                    .execute("UPDATE trial_heartbeats SET heartbeat = ?1", &[old.into()])
            }
        }
        .unwrap();
    }

    fn temp_db(tag: &str) -> PathBuf {
        let p =
            std::env::temp_dir().join(format!("crane-rl-storage-{tag}-{}.db", std::process::id()));
        let _ = std::fs::remove_file(&p);
        p
    }

    #[test]
    fn numbers_stay_contiguous_and_stale_trials_are_requeued_once() {
        let p = temp_db("stale");
        let mut s = open(&p).unwrap();
        let id = s.study("x", Direction::Maximize).unwrap();
        assert_eq!(s.study("x", Direction::Maximize).unwrap(), id);
        assert!(s.study("x", Direction::Minimize).is_err());
        let param = StoredParam {
            internal: 0.5,
            distribution_json: r#"{"name": "FloatDistribution", "attributes": {"step": null, "low": 0.0, "high": 1.0, "log": false}}"#.into(),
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
        age_heartbeats(&s, Some(b.trial_id));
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
        age_heartbeats(&s, None);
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
        let e = open(&p).err().unwrap().to_string();
        assert!(e.contains("not an Optuna study"), "{e}");
        let _ = std::fs::remove_file(&p);
        let c = rusqlite::Connection::open(&p).unwrap();
        c.execute_batch("CREATE TABLE t (x INTEGER);").unwrap();
        drop(c);
        let e = open(&p).err().unwrap().to_string();
        assert!(e.contains("no `studies` table"), "{e}");
        let _ = std::fs::remove_file(&p);
    }
}
