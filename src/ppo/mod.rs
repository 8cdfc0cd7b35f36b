//! Proximal Policy Optimisation: rollout collection, GAE, the clipped update and Adam.
//!
//! This layer knows the [`Env`](crate::env::Env) trait, [`VecEnv`](crate::env::VecEnv) and the
//! [`ActionDistribution`](crate::policy::ActionDistribution) trait, never a concrete environment
//! or family. It does not print: the run layer logs what [`UpdateStats`] reports.

pub mod adam;
pub mod buffer;
pub mod learner;
pub mod normalize;
pub mod rollout;
#[cfg(test)]
mod tests;

pub use adam::Adam;
pub use buffer::RolloutBuffer;
pub use learner::{Ppo, UpdateError, UpdateStats};
pub use normalize::{ObsNormalizer, RewardScaler, RunningMeanStd};
pub use rollout::{collect_rollout, RolloutStats};
