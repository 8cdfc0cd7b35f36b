//! The study store: studies in Optuna's RDB schema, in an SQLite file or a PostgreSQL
//! database, that Optuna and optuna-dashboard open and that many workers share. Below the
//! tuner and the sweeper, which both keep their trials here; it knows nothing of training.
//!
//! One concept per file: `db` (a connection to either database, values, locks), `tls`
//! (libpq's `sslmode` with rustls), `schema` (Optuna's tables), `optuna_json` (Optuna's float
//! and JSON forms), `rows` (directions, trial states and records), `storage` (a study's
//! trials: asking, claiming, finishing, failing stale ones), `heartbeat` (a running trial's
//! heartbeat thread) and `artifacts` (the files of sweep runs, for workers without a shared
//! disk).

pub mod artifacts;
pub mod db;
pub mod heartbeat;
pub mod optuna_json;
pub mod rows;
pub mod schema;
pub mod storage;
pub mod tls;

pub use heartbeat::Heartbeat;
pub use rows::{Ask, Claimed, Direction, StoredParam, TrialRecord, TrialState};
pub use storage::{Storage, RUN_ATTR};
