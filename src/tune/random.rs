//! Random search: every parameter drawn uniformly in its transformed domain (log-uniform for
//! log scales, uniform over the widened grid then rounded for stepped ones), as Optuna's
//! RandomSampler does.

use super::space::{Distribution, Param};
use crate::rng::Rng;

/// One point of the space, in internal representation.
pub fn sample(space: &[Param], rng: &mut Rng) -> Vec<f64> {
    space.iter().map(|p| sample_one(&p.dist, rng)).collect()
}

pub fn sample_one(d: &Distribution, rng: &mut Rng) -> f64 {
    if let Distribution::Categorical { choices } = d {
        return rng.below(choices.len()) as f64;
    }
    let (low, high, step) = d.bounds().unwrap_or((0.0, 1.0, 0.0));
    let log = d.is_log();
    let t = |v: f64| if log { v.ln() } else { v };
    let x = rng.uniform_range(t(low - step / 2.0), t(high + step / 2.0));
    let x = if log { x.exp() } else { x };
    if step > 0.0 {
        (low + ((x - low) / step).round_ties_even() * step).clamp(low, high)
    } else {
        x.clamp(low, high)
    }
}
