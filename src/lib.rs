//! crane-rl: PPO with squashed-Gaussian, Kumaraswamy and Beta policies on a mini-crane
//! simulator (rapier3d) and a LunarLanderContinuous port (rapier2d).
//!
//! Layers, bottom up: [`rng`] and [`json`] (non-finite numbers in JSON), [`env`], [`nn`] (ops, layers, MLPs) and [`policy`] (the
//! distributions, on `nn`'s ops) know nothing of the layers above; `ppo` knows the Env and
//! distribution traits; [`cli`] maps commands onto the library. `main.rs` only calls
//! [`cli::main`].

pub mod cli;
pub mod config;
pub mod env;
pub mod error;
pub mod eval;
pub mod json;
pub mod nn;
pub mod policy;
pub mod ppo;
pub mod protocol;
pub mod render;
pub mod report;
pub mod rng;
pub mod run;
pub mod store;
pub mod sweep;
pub mod tune;

pub use error::Error;

// Test support shared with the end-to-end tests (tests/common/fixture.rs) names the crate
// `crane_rl`, as they do.
#[cfg(test)]
extern crate self as crane_rl;
