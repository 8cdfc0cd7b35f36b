//! The action distributions, behind one trait: the paper's subject.
//!
//! Actions live in [-1, 1]. A policy network emits two raw heads per action dimension; an
//! [`ActionDistribution`] turns them into a distribution, samples from it with the project's
//! own [`Rng`](crate::rng::Rng), and evaluates log-probabilities and entropies as candle tensors
//! that autograd differentiates with respect to the raw heads.
//!
//! Samples carry a *latent*: what must be stored to re-evaluate the sample exactly (u for the
//! squashed Gaussian, ln x for Kumaraswamy, the logit for Beta), because the action itself loses
//! precision at the ends of [-1, 1] (in f32, tanh(9.1) is exactly 1).
//!
//! Adding a family is one file implementing the trait (with, if it wants one, its fused
//! [`Kernel`](fused::Kernel)) plus its line in [`REGISTRY`]; configs, `crane-rl dist`'s
//! messages, the runs and the tests all look families up there. The math is in
//! docs/distributions.md; the special functions are in [`crate::nn::ops`]. This module depends
//! only on [`crate::rng`] and [`crate::nn::ops`]; the networks that emit the heads are in
//! [`crate::nn`].

use candle_core::{Result, Tensor};

use crate::nn::ops;
use crate::rng::Rng;

pub mod beta;
pub mod fused;
pub mod gaussian;
pub mod kumaraswamy;
pub mod quadrature;

/// Kept so that `crate::config` builds until it imports from [`crate::nn::network`] itself.
pub(crate) use crate::nn::network;

pub use beta::Beta;
pub use gaussian::SquashedGaussian;
pub use kumaraswamy::Kumaraswamy;

/// Which point of the distribution a deterministic (evaluation) action is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Deterministic {
    /// The mean (Kumaraswamy, Beta); for the squashed Gaussian `tanh(μ)`, the image of the
    /// mode of u (SB3's choice).
    Mean,
    /// The mode of the action density (Kumaraswamy, Beta); for the squashed Gaussian `tanh(μ)`.
    Mode,
    /// The median (Kumaraswamy in closed form, Beta by inverting its CDF); for the squashed
    /// Gaussian `tanh(μ)`, which is its median exactly.
    Median,
}

impl Deterministic {
    /// The config's spelling: `mean`, `mode` or `median`.
    pub fn name(self) -> &'static str {
        match self {
            Deterministic::Mean => "mean",
            Deterministic::Mode => "mode",
            Deterministic::Median => "median",
        }
    }
}

/// One family of action distributions over [-1, 1]^d.
///
/// Tensors `p0`, `p1` are the raw head outputs, shape `[batch, d]`, dtype f64 (the
/// distribution math runs in f64; see the spec's numerics). Slices are the same, row-major.
pub trait ActionDistribution: Send + Sync {
    /// The registry name used in configs.
    fn name(&self) -> &'static str;

    /// Names of the two raw heads (`mu`, `log_std` or `alpha`, `beta` before softplus).
    fn head_names(&self) -> [&'static str; 2];

    /// Draws one sample per element: writes the action in [-1, 1] and its latent.
    fn sample(&self, p0: &[f64], p1: &[f64], rng: &mut Rng, action: &mut [f64], latent: &mut [f64]);

    /// The action a stored latent stands for.
    fn action_of_latent(&self, latent: f64) -> f64;

    /// The latent of an action strictly inside (-1, 1) (for looking at densities).
    fn latent_of_action(&self, action: f64) -> f64;

    /// ln π(action) of stored latents, summed over the action dimensions: shape `[batch]`.
    fn log_prob(&self, p0: &Tensor, p1: &Tensor, latent: &Tensor) -> Result<Tensor>;

    /// Per-dimension ln π(action): shape `[batch, d]`.
    fn log_prob_per_dim(&self, p0: &Tensor, p1: &Tensor, latent: &Tensor) -> Result<Tensor>;

    /// Entropy in action space, summed over the action dimensions: shape `[batch]`.
    /// For the squashed Gaussian this is the entropy of u (see [`gaussian`]).
    fn entropy(&self, p0: &Tensor, p1: &Tensor) -> Result<Tensor>;

    /// Both at once, as the PPO loss needs them; families override it to share work.
    fn log_prob_and_entropy(
        &self,
        p0: &Tensor,
        p1: &Tensor,
        latent: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        Ok((self.log_prob(p0, p1, latent)?, self.entropy(p0, p1)?))
    }

    /// The deterministic action for evaluation.
    fn deterministic(&self, p0: &[f64], p1: &[f64], kind: Deterministic, action: &mut [f64]);
}

/// A registered family: the name configs use, and how to make one.
pub struct Family {
    pub name: &'static str,
    pub make: fn() -> Box<dyn ActionDistribution>,
}

impl Family {
    pub const fn new(name: &'static str, make: fn() -> Box<dyn ActionDistribution>) -> Self {
        Family { name, make }
    }
}

/// Every family a config may name, in the order messages list them: one line per family.
pub const REGISTRY: &[Family] = &[
    Family::new("gaussian", || Box::new(SquashedGaussian)),
    Family::new("kumaraswamy", || Box::new(Kumaraswamy)),
    Family::new("beta", || Box::new(Beta)),
];

/// The registered names, read off [`REGISTRY`] at compile time.
pub const FAMILIES: [&str; REGISTRY.len()] = {
    let mut names = [""; REGISTRY.len()];
    let mut i = 0;
    while i < REGISTRY.len() {
        names[i] = REGISTRY[i].name;
        i += 1;
    }
    names
};

/// A name that is not in [`REGISTRY`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown distribution `{0}` (known: {known})", known = FAMILIES.join(", "))]
pub struct UnknownFamily(pub String);

/// Makes the family a config names.
pub fn by_name(name: &str) -> std::result::Result<Box<dyn ActionDistribution>, UnknownFamily> {
    REGISTRY
        .iter()
        .find(|f| f.name == name)
        .map(|f| (f.make)())
        .ok_or_else(|| UnknownFamily(name.to_string()))
}

/// Sums `[batch, d]` per-dimension values to `[batch]`.
fn sum_dims(per_dim: Tensor) -> Result<Tensor> {
    per_dim.sum(candle_core::D::Minus1)
}

/// α, β = 1 + softplus(head) of the Kumaraswamy and Beta families.
#[inline]
fn alpha_beta(za: f64, zb: f64) -> (f64, f64) {
    (
        1.0 + ops::scalar::softplus(za),
        1.0 + ops::scalar::softplus(zb),
    )
}

/// The deterministic action of an (α, β) family on x ∈ [0, 1], mapped to 2x - 1: its mean, its
/// mode (the uniform α = β = 1, which has none, gives the centre) or its median.
fn deterministic_ab(
    za: &[f64],
    zb: &[f64],
    kind: Deterministic,
    action: &mut [f64],
    [mean, mode, median]: [fn(f64, f64) -> f64; 3],
) {
    for ((out, &p0), &p1) in action.iter_mut().zip(za).zip(zb) {
        let (a, b) = alpha_beta(p0, p1);
        let x = match kind {
            Deterministic::Mean => mean(a, b),
            Deterministic::Mode => Some(mode(a, b)).filter(|m| !m.is_nan()).unwrap_or(0.5),
            Deterministic::Median => median(a, b),
        };
        *out = 2.0 * x - 1.0;
    }
}

#[cfg(test)]
pub(crate) mod testutil;

#[cfg(test)]
mod tests {
    use super::*;

    /// Each registered name makes the family that answers to it, and names are unique.
    #[test]
    fn registry_names_match_families() {
        for (i, f) in REGISTRY.iter().enumerate() {
            assert_eq!((f.make)().name(), f.name);
            assert_eq!(FAMILIES[i], f.name);
            assert!(REGISTRY[..i].iter().all(|g| g.name != f.name));
        }
        let e = by_name("cauchy").err().unwrap();
        assert_eq!(
            e.to_string(),
            "unknown distribution `cauchy` (known: gaussian, kumaraswamy, beta)"
        );
    }
}
