//! Who chooses the actions in `play`, for either environment: a built-in controller, a
//! trained model, or a replay of logged actions.

use crate::env::crane::{CraneConfig, Scripted};
use crate::env::kind::{self, Kind};
use crate::env::lunar::heuristic;
use crate::error::Result;
use crate::rng::{derive_seed, streams, Rng};
use crate::run::TrainedPolicy;

/// What the user asked for, checked once for the whole run.
pub enum Choice {
    /// The crane's reference controller.
    Scripted,
    /// Gymnasium's LunarLander heuristic.
    Heuristic,
    /// Uniform in [-1, 1] per component.
    Random,
    Zero,
    /// A trained policy, deterministic as in evaluation.
    Model(Box<TrainedPolicy>),
    /// Rows of an action file, applied from the first step of every episode.
    Replay(Vec<Vec<f32>>),
}

impl Choice {
    /// A built-in controller by name, if `env` has it.
    pub fn named(name: &str, env: &Kind) -> Option<Choice> {
        match name {
            "random" => Some(Choice::Random),
            "zero" => Some(Choice::Zero),
            _ if name != env.controller => None,
            _ if *env == kind::CRANE => Some(Choice::Scripted),
            _ => Some(Choice::Heuristic),
        }
    }

    /// The names `named` accepts for `env`.
    pub fn names(env: &Kind) -> String {
        format!("{}, random, zero", env.controller)
    }

    /// The controller for the episode with seed `seed`.
    pub fn controller(&self, seed: u64, crane: Option<&CraneConfig>) -> Controller<'_> {
        match self {
            Choice::Scripted => match crane {
                Some(cfg) => Controller::Scripted(Box::new(Scripted::new(cfg))),
                None => Controller::Zero,
            },
            Choice::Heuristic => Controller::Heuristic,
            Choice::Random => Controller::Random(Rng::seed_from(derive_seed(
                seed,
                streams::PLAY_RANDOM_POLICY,
            ))),
            Choice::Zero => Controller::Zero,
            Choice::Model(m) => Controller::Model(m),
            Choice::Replay(rows) => Controller::Replay(rows),
        }
    }
}

/// One episode's controller.
pub enum Controller<'a> {
    Scripted(Box<Scripted>),
    Heuristic,
    Random(Rng),
    Zero,
    Model(&'a TrainedPolicy),
    Replay(&'a [Vec<f32>]),
}

impl Controller<'_> {
    /// The action for step `step` (0-based) of an action space of width `dim`; `None` when a
    /// replay has run out of rows.
    pub fn act(&mut self, obs: &[f32], step: usize, dim: usize) -> Result<Option<Vec<f32>>> {
        Ok(Some(match self {
            Controller::Scripted(s) => s.act(obs),
            Controller::Heuristic => heuristic(obs).to_vec(),
            Controller::Random(rng) => (0..dim)
                .map(|_| rng.uniform_range(-1.0, 1.0) as f32)
                .collect(),
            Controller::Zero => vec![0.0; dim],
            Controller::Model(m) => m.act(obs)?,
            Controller::Replay(rows) => match rows.get(step) {
                Some(row) => row.clone(),
                None => return Ok(None),
            },
        }))
    }
}
