//! Hyperparameter tuning: the search space of a config's `[tune]` table, the TPE and random
//! samplers, the median pruner, and the study stored in Optuna's RDB schema.
//!
//! `space` reads the `[tune]` table; `parzen`, `tpe` and `random` propose points and know
//! nothing of training; `pruner` decides from intermediate values; `study` runs trials
//! through [`crate::run::Trainer`] and keeps them in the study store ([`crate::store`]). Nothing here prints: progress goes through
//! the caller's callback.

pub mod parzen;
pub mod pruner;
pub mod random;
pub mod space;
pub mod study;
pub mod tpe;
