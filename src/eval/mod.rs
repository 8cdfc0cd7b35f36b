//! Evaluation: deterministic episodes of a trained policy on seeds never used in training, and
//! their statistics.
//!
//! Training envs are seeded with 64-bit hashes of the run seed ([`episode_seed`]); evaluation
//! episode j uses seed [`EVAL_SEED_BASE`]` + j` for every run, so all runs of a study are
//! scored on the same held-out episodes.
//!
//! [`episode_seed`]: crate::env::vec_env::episode_seed

pub mod stats;

use crate::env::{Env, ResetOptions};
use crate::error::Result;
use crate::policy::Deterministic;
use crate::ppo::{ObsNormalizer, Ppo};

/// Seed of evaluation episode 0.
pub const EVAL_SEED_BASE: u64 = 1_000_000_000;

/// One evaluation episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeResult {
    pub seed: u64,
    pub episode_return: f64,
    pub length: u64,
    /// Whether it succeeded or collided (crashed), see [`outcome`]; NaN where the environment
    /// says neither.
    pub success: f64,
    pub collision: f64,
}

/// Summary of an evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalSummary {
    pub episodes: usize,
    pub return_mean: f64,
    pub return_std: f64,
    pub length_mean: f64,
    pub success_rate: f64,
    pub collision_rate: f64,
    /// Mean length of the successful episodes (the crane's completion time in steps).
    pub success_length_mean: f64,
}

/// Runs `n` deterministic episodes on `env`, seeds `EVAL_SEED_BASE + first..`.
pub fn run_episodes(
    ppo: &Ppo,
    env: &mut dyn Env,
    obs_norm: &ObsNormalizer,
    kind: Deterministic,
    first: u64,
    n: u64,
) -> Result<Vec<EpisodeResult>> {
    let mut out = Vec::new();
    for j in first..first + n {
        let seed = EVAL_SEED_BASE + j;
        let mut obs = env.reset(Some(seed), &ResetOptions::default())?;
        let (mut ret, mut len) = (0.0, 0u64);
        loop {
            obs_norm.normalize(&mut obs);
            let a = ppo.act_deterministic(&obs, 1, kind)?;
            let step = env.step(&a)?;
            ret += step.reward;
            len += 1;
            if step.done() {
                let (success, collision) = outcome(&step.info);
                out.push(EpisodeResult {
                    seed,
                    episode_return: ret,
                    length: len,
                    success,
                    collision,
                });
                break;
            }
            obs = step.obs;
        }
    }
    Ok(out)
}

/// An episode's (success, collision) from its last `info`: the crane's `success` and
/// `collision`; LunarLander's `landed`, and `crashed` or `out_of_bounds`; NaN where neither.
pub fn outcome(info: &crate::env::Info) -> (f64, f64) {
    let success = info.metric("success").or_else(|| info.metric("landed"));
    let collision = info.metric("collision").or_else(|| {
        let c = info.metric("crashed")?;
        Some(c.max(info.metric("out_of_bounds").unwrap_or(0.0)))
    });
    (success.unwrap_or(f64::NAN), collision.unwrap_or(f64::NAN))
}

pub fn summarize(eps: &[EpisodeResult]) -> EvalSummary {
    let n = eps.len().max(1) as f64;
    let mean = |f: &dyn Fn(&EpisodeResult) -> f64| eps.iter().map(f).sum::<f64>() / n;
    let m = mean(&|e| e.episode_return);
    let var = mean(&|e| (e.episode_return - m).powi(2));
    EvalSummary {
        episodes: eps.len(),
        return_mean: m,
        return_std: var.sqrt(),
        length_mean: mean(&|e| e.length as f64),
        success_rate: mean(&|e| e.success),
        collision_rate: mean(&|e| e.collision),
        success_length_mean: {
            let ok: Vec<f64> = eps
                .iter()
                .filter(|e| e.success == 1.0)
                .map(|e| e.length as f64)
                .collect();
            if ok.is_empty() {
                f64::NAN
            } else {
                ok.iter().sum::<f64>() / ok.len() as f64
            }
        },
    }
}
