//! A family that exists only in test builds, to show what adding one takes: this file and its
//! line in [`REGISTRY`](super::REGISTRY). It is the Kumaraswamy under another name, so every
//! number it gives has a known value; `cli::new_family` finds it in `dist`, in training, in a
//! sweep with `--swap dummy` and in the report.

use candle_core::{Result, Tensor};

use super::{ActionDistribution, Deterministic, Family, Kumaraswamy};
use crate::rng::Rng;

/// The test-only `dummy` family.
#[derive(Clone, Copy, Debug, Default)]
pub struct Dummy;

/// Its registry entry.
pub const DUMMY: Family = Family {
    name: "dummy",
    make: || Box::new(Dummy),
    title: "Dummy",
    natural: ["α", "β"],
    params: ["alpha", "beta"],
    has_log_std: false,
    examples: super::SHAPE_EXAMPLES,
    colour: (140, 86, 75),
};

impl ActionDistribution for Dummy {
    fn name(&self) -> &'static str {
        "dummy"
    }

    fn head_names(&self) -> [&'static str; 2] {
        Kumaraswamy.head_names()
    }

    fn draw_noise(&self, rng: &mut Rng) -> f64 {
        Kumaraswamy.draw_noise(rng)
    }

    fn latent_of_noise(&self, p0: f64, p1: f64, noise: f64) -> f64 {
        Kumaraswamy.latent_of_noise(p0, p1, noise)
    }

    fn action_of_latent(&self, latent: f64) -> f64 {
        Kumaraswamy.action_of_latent(latent)
    }

    fn latent_of_action(&self, action: f64) -> f64 {
        Kumaraswamy.latent_of_action(action)
    }

    fn heads_of(&self, p: f64, q: f64) -> [f64; 2] {
        Kumaraswamy.heads_of(p, q)
    }

    fn natural_problem(&self, p: f64, q: f64) -> Option<(usize, String)> {
        Kumaraswamy.natural_problem(p, q)
    }

    fn action_mean_mode(&self, p: f64, q: f64) -> (f64, f64) {
        Kumaraswamy.action_mean_mode(p, q)
    }

    fn boundary_log_prob(&self, p: f64, q: f64, action: f64) -> f64 {
        Kumaraswamy.boundary_log_prob(p, q, action)
    }

    fn log_prob(&self, p0: &Tensor, p1: &Tensor, latent: &Tensor) -> Result<Tensor> {
        Kumaraswamy.log_prob(p0, p1, latent)
    }

    fn log_prob_per_dim(&self, p0: &Tensor, p1: &Tensor, latent: &Tensor) -> Result<Tensor> {
        Kumaraswamy.log_prob_per_dim(p0, p1, latent)
    }

    fn entropy(&self, p0: &Tensor, p1: &Tensor) -> Result<Tensor> {
        Kumaraswamy.entropy(p0, p1)
    }

    /// The Kumaraswamy's fused kernel, as training and `dist` use it.
    fn log_prob_and_entropy(
        &self,
        p0: &Tensor,
        p1: &Tensor,
        latent: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        Kumaraswamy.log_prob_and_entropy(p0, p1, latent)
    }

    fn deterministic(&self, p0: &[f64], p1: &[f64], kind: Deterministic, action: &mut [f64]) {
        Kumaraswamy.deterministic(p0, p1, kind, action)
    }
}
