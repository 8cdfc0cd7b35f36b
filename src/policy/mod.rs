//! Action distributions (and, later, the networks that parameterise them).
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
//! Adding a family is one file implementing the trait plus one line in [`by_name`]. The math is
//! in ../shared/specs/distributions.md; the special functions are in [`ops`]. This module
//! depends only on [`crate::rng`].

use candle_core::{Result, Tensor};

use crate::rng::Rng;

pub mod beta;
pub mod dense;
pub mod fused;
pub mod gaussian;
pub mod kumaraswamy;
pub mod matmul;
pub mod network;
pub mod ops;
pub mod quadrature;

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

/// The registered family names, for messages and configs.
pub const FAMILIES: [&str; 3] = ["gaussian", "kumaraswamy", "beta"];

/// Looks a family up by its config name.
pub fn by_name(name: &str) -> Option<Box<dyn ActionDistribution>> {
    match name {
        "gaussian" => Some(Box::new(SquashedGaussian)),
        "kumaraswamy" => Some(Box::new(Kumaraswamy)),
        "beta" => Some(Box::new(Beta)),
        _ => None,
    }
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
