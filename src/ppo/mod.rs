//! Proximal Policy Optimisation: rollout collection, GAE, the clipped update and Adam.
//!
//! This layer knows the [`Env`](crate::env::Env) trait, [`VecEnv`](crate::env::VecEnv) and the
//! [`ActionDistribution`](crate::policy::ActionDistribution) trait, never a concrete environment
//! or family. It does not print: the run layer logs what [`UpdateStats`] reports.

/// The replay version of the learner: the rollout, GAE, the update, Adam, the normalisers and
/// the networks and distributions they run. A checkpoint resumes only under the version it was
/// written with (`run::resume`'s fingerprint). Bump it in any commit that changes what a seed
/// and a sequence of observations and rewards produce (a formula, an op order, an RNG draw, a
/// default); a change that keeps every number bit-identical (a refactor, a faster path checked
/// equal) leaves it.
pub const REPLAY_VERSION: u32 = 1;

pub mod adam;
pub mod buffer;
pub mod learner;
pub mod normalize;
pub mod rollout;
mod surrogate;
#[cfg(test)]
mod tests;

pub use adam::Adam;
pub use buffer::RolloutBuffer;
pub use learner::{Ppo, UpdateError, UpdateStats};
pub use normalize::{Normalizers, ObsNormalizer, RewardScaler, RunningMeanStd};
pub use rollout::{collect_rollout, RolloutStats};
