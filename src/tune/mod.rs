//! Hyperparameter tuning: the search space of a config's `[tune]` table, the TPE and random
//! samplers, the median pruner, and the study stored in Optuna's RDB schema.
//!
//! `space` reads the `[tune]` table; `parzen`, `tpe` and `random` propose points and know
//! nothing of training; `pruner` decides from intermediate values; `storage` is the study
//! (SQLite or PostgreSQL) that many workers share and that Optuna and optuna-dashboard open;
//! `artifacts` keeps the files of sweep runs in it for workers without a shared disk; `study`
//! runs trials through [`crate::run::Trainer`]. Nothing here prints: progress goes through
//! the caller's callback.

pub mod artifacts;
pub mod db;
pub mod parzen;
pub mod pruner;
pub mod random;
pub mod space;
pub mod storage;
pub mod study;
pub mod tls;
pub mod tpe;
