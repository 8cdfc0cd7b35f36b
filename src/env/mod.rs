//! Environments behind one [`Env`] trait with Gymnasium's semantics.
//!
//! `reset(seed, options) -> obs`, `step(action) -> Step { obs, reward, terminated, truncated,
//! info }`. Terminated (goal reached, crash) is kept apart from truncated (time limit), so the
//! learner bootstraps only where it should. A step after the episode ended is an error, never a
//! second terminal reward.
//!
//! This module depends on nothing else in the crate but [`crate::rng`]. Each environment lives
//! in its own folder (`lunar/`, `crane/`).

use std::collections::BTreeMap;

pub mod crane;
mod crew;
pub mod kind;
pub mod lunar;
mod slot;
pub mod vec_env;

pub use vec_env::{EpisodeEnd, VecEnv};

/// A box-shaped space: one `[low, high]` interval per dimension (Gymnasium's `Box`).
#[derive(Clone, Debug, PartialEq)]
pub struct BoxSpace {
    pub low: Vec<f32>,
    pub high: Vec<f32>,
}

impl BoxSpace {
    /// The same bounds on each of `dim` dimensions.
    pub fn uniform(dim: usize, low: f32, high: f32) -> Self {
        BoxSpace {
            low: vec![low; dim],
            high: vec![high; dim],
        }
    }

    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Whether every component of `x` lies inside the bounds (NaN never does).
    pub fn contains(&self, x: &[f32]) -> bool {
        x.len() == self.dim()
            && x.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(v, (lo, hi))| *v >= *lo && *v <= *hi)
    }
}

/// What an environment reports besides the reward: named metrics and events
/// (Gymnasium's `info` dict).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Info {
    /// Numeric metrics, e.g. `success`, `collision`, `distance`, `limit_hits`.
    pub metrics: BTreeMap<&'static str, f64>,
    /// Things that happened this step, in words (e.g. `collision:boom-divider`).
    pub events: Vec<String>,
}

impl Info {
    pub fn metric(&self, name: &str) -> Option<f64> {
        self.metrics.get(name).copied()
    }
}

/// The result of one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub obs: Vec<f32>,
    pub reward: f64,
    /// The episode ended inside the MDP (goal, crash): do not bootstrap.
    pub terminated: bool,
    /// The episode was cut by a time limit: bootstrap from `obs`.
    pub truncated: bool,
    pub info: Info,
}

impl Step {
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Gymnasium's reset `options`: named vectors of numbers (e.g. `start = [q0, q1, q2, q3]`,
/// `goal = [x, y, z]`). An environment refuses a name it does not know.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ResetOptions {
    pub values: BTreeMap<String, Vec<f64>>,
}

/// What can go wrong talking to an environment.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum EnvError {
    #[error("step called after the episode ended; call reset first")]
    StepAfterDone,
    #[error("step called before reset")]
    NotReset,
    #[error("action has {got} components, the action space has {expected}")]
    ActionShape { expected: usize, got: usize },
    #[error("action component {index} is {value}, not a finite number")]
    NonFiniteAction { index: usize, value: f32 },
    #[error("reset option `{name}`: {reason}")]
    BadOption { name: String, reason: String },
    #[error("invalid environment setting: {0}")]
    Config(String),
}

/// One environment instance (Gymnasium's `Env`).
pub trait Env: Send {
    /// The registry name (`lunar`, `crane`).
    fn id(&self) -> &'static str;
    fn observation_space(&self) -> &BoxSpace;
    fn action_space(&self) -> &BoxSpace;
    /// Starts an episode. `Some(seed)` reseeds the environment's RNG; `None` continues its
    /// stream.
    fn reset(&mut self, seed: Option<u64>, options: &ResetOptions) -> Result<Vec<f32>, EnvError>;
    /// Advances one control step.
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError>;
}

/// Checks an action's length and finiteness against a space: every environment's first line
/// of `step`.
pub fn check_action(space: &BoxSpace, action: &[f32]) -> Result<(), EnvError> {
    if action.len() != space.dim() {
        return Err(EnvError::ActionShape {
            expected: space.dim(),
            got: action.len(),
        });
    }
    if let Some((index, &value)) = action.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(EnvError::NonFiniteAction { index, value });
    }
    Ok(())
}
