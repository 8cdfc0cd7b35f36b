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
//! [`Kernel`](fused::Kernel)) plus its entry in [`REGISTRY`]; configs, `crane-rl dist`'s
//! messages, the runs (whether the actor has ln σ), the report (titles, symbols, colours, the
//! density figure) and the tests all look families up there. The math is in
//! docs/distributions.md; the special functions are in [`crate::nn::ops`]. This module depends
//! only on [`crate::rng`] and [`crate::nn::ops`]; the networks that emit the heads are in
//! [`crate::nn`].

use candle_core::{Result, Tensor};

use crate::nn::ops;
use crate::rng::Rng;

pub mod beta;
#[cfg(test)]
pub mod dummy;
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

    /// The kind a [`Deterministic::name`] spells.
    pub fn parse(name: &str) -> Option<Self> {
        [Self::Mean, Self::Mode, Self::Median]
            .into_iter()
            .find(|d| d.name() == name)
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

    /// Draws one sample per element: writes the action in [-1, 1] and its latent. By default
    /// each element is one [`draw_noise`](Self::draw_noise) through
    /// [`latent_of_noise`](Self::latent_of_noise); the Beta draws gammas instead (the same
    /// distribution, other draws).
    fn sample(
        &self,
        p0: &[f64],
        p1: &[f64],
        rng: &mut Rng,
        action: &mut [f64],
        latent: &mut [f64],
    ) {
        for i in 0..action.len() {
            latent[i] = self.latent_of_noise(p0[i], p1[i], self.draw_noise(rng));
            action[i] = self.action_of_latent(latent[i]);
        }
    }

    /// The standard noise one element's sample is made of, which a rollout can hold over
    /// several steps (`ppo.noise_hold`): a standard normal for the squashed Gaussian, a
    /// uniform on (0, 1) for the inverse CDFs of the Kumaraswamy and the Beta.
    fn draw_noise(&self, rng: &mut Rng) -> f64;

    /// The latent that one element's noise from [`draw_noise`](Self::draw_noise) makes at
    /// the raw heads `(p0, p1)`.
    fn latent_of_noise(&self, p0: f64, p1: f64, noise: f64) -> f64;

    /// The samples that held noise makes at these heads, element by element.
    fn sample_from_noise(
        &self,
        p0: &[f64],
        p1: &[f64],
        noise: &[f64],
        action: &mut [f64],
        latent: &mut [f64],
    ) {
        for i in 0..action.len() {
            latent[i] = self.latent_of_noise(p0[i], p1[i], noise[i]);
            action[i] = self.action_of_latent(latent[i]);
        }
    }

    /// The action a stored latent stands for.
    fn action_of_latent(&self, latent: f64) -> f64;

    /// The latent of an action strictly inside (-1, 1) (for looking at densities), written
    /// with `ln_1p` so that no digits are lost near ±1 (see [`ln_half_1p`]).
    fn latent_of_action(&self, action: f64) -> f64;

    /// The raw heads that give the natural parameters `(α, β)` (Kumaraswamy, Beta) or
    /// `(μ, σ)` (the squashed Gaussian): how `crane-rl dist` and the report's density figure
    /// reach the training formulas from the numbers a reader knows.
    fn heads_of(&self, p: f64, q: f64) -> [f64; 2];

    /// What is wrong with natural parameters `(p, q)` for this family's policies, as the
    /// index of the parameter (0 or 1) and the reason, or `None` when they are fine.
    fn natural_problem(&self, p: f64, q: f64) -> Option<(usize, String)>;

    /// The mean and the mode of the action at natural parameters `(p, q)`.
    fn action_mean_mode(&self, p: f64, q: f64) -> (f64, f64);

    /// The action's entropy at natural parameters, given `training`, the entropy the training
    /// path computes there: the same, unless the family trains on a latent's entropy (the
    /// squashed Gaussian's u).
    fn action_entropy(&self, p: f64, q: f64, training: f64) -> f64 {
        let _ = (p, q);
        training
    }

    /// ln π at an action of ±1 exactly, the limit of the density (a sample's latent is always
    /// inside, so training never sees it): -∞ unless the family says otherwise.
    fn boundary_log_prob(&self, p: f64, q: f64, action: f64) -> f64 {
        let _ = (p, q, action);
        f64::NEG_INFINITY
    }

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

/// A registered family: the name configs use, how to make one, and what the rest of the
/// program asks of a family without naming it (the network's ln σ, the report's labels,
/// colour and density panel).
pub struct Family {
    pub name: &'static str,
    pub make: fn() -> Box<dyn ActionDistribution>,
    /// How tables title it ("Gaussian").
    pub title: &'static str,
    /// Its natural parameters' symbols, as `heads_of` takes them: ("μ", "σ") of u for the
    /// squashed Gaussian, ("α", "β") for the shapes on [0, 1].
    pub natural: [&'static str; 2],
    /// The same parameters spelled in ASCII, as `crane-rl dist`'s flags and JSON name them.
    pub params: [&'static str; 2],
    /// Whether the actor carries a ln σ (state-independent or a head) instead of a second
    /// parameter head.
    pub has_log_std: bool,
    /// Natural parameters the report's density figure draws.
    pub examples: [(f64, f64); 4],
    /// Its hue in every figure (RGB).
    pub colour: (u8, u8, u8),
}

/// The shapes the bounded families' density panels share.
const SHAPE_EXAMPLES: [(f64, f64); 4] = [(1.5, 1.5), (2.0, 5.0), (5.0, 2.0), (5.0, 5.0)];

/// The squashed Gaussian: tanh of a normal u, with ln σ.
pub const GAUSSIAN: Family = Family {
    name: "gaussian",
    make: || Box::new(SquashedGaussian),
    title: "Gaussian",
    natural: ["μ", "σ"],
    params: ["mu", "sigma"],
    has_log_std: true,
    examples: [(0.0, 0.3), (0.0, 1.0), (0.8, 0.5), (0.0, 2.0)],
    colour: (31, 119, 180),
};

/// The Kumaraswamy on [0, 1], mapped to [-1, 1].
pub const KUMARASWAMY: Family = Family {
    name: "kumaraswamy",
    make: || Box::new(Kumaraswamy),
    title: "Kumaraswamy",
    natural: ["α", "β"],
    params: ["alpha", "beta"],
    has_log_std: false,
    examples: SHAPE_EXAMPLES,
    colour: (214, 95, 14),
};

/// The Beta on [0, 1], mapped to [-1, 1].
pub const BETA: Family = Family {
    name: "beta",
    make: || Box::new(Beta),
    title: "Beta",
    natural: ["α", "β"],
    params: ["alpha", "beta"],
    has_log_std: false,
    examples: SHAPE_EXAMPLES,
    colour: (44, 150, 44),
};

/// Every family a config may name, in the order messages, tables and figures list them.
#[cfg(not(test))]
pub const REGISTRY: &[Family] = &[GAUSSIAN, KUMARASWAMY, BETA];

/// Test builds add [`dummy::DUMMY`], which `cli::new_family` follows through `dist`, training,
/// a sweep and the report.
#[cfg(test)]
pub const REGISTRY: &[Family] = &[GAUSSIAN, KUMARASWAMY, BETA, dummy::DUMMY];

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

/// The registered family of that name.
pub fn family(name: &str) -> std::result::Result<&'static Family, UnknownFamily> {
    REGISTRY
        .iter()
        .find(|f| f.name == name)
        .ok_or_else(|| UnknownFamily(name.to_string()))
}

/// Makes the family a config names.
pub fn by_name(name: &str) -> std::result::Result<Box<dyn ActionDistribution>, UnknownFamily> {
    family(name).map(|f| (f.make)())
}

/// The largest α or β the shape families' moments are evaluated at: beyond it they lose their
/// digits (a Kumaraswamy mean above 1 at α = β = 1e10); the kernels are tested for heads up to
/// 1e6.
pub const MAX_SHAPE: f64 = 1e6;

/// [`ActionDistribution::natural_problem`] of the families with shapes α, β = 1 + softplus(head).
fn shape_problem(a: f64, b: f64) -> Option<(usize, String)> {
    [a, b].into_iter().enumerate().find_map(|(i, v)| {
        if v < 1.0 {
            Some((
                i,
                "is below 1: the policies use α, β = 1 + softplus(head) ≥ 1".into(),
            ))
        } else if v.is_nan() || v > MAX_SHAPE {
            Some((
                i,
                format!("is above {MAX_SHAPE:e}, where the moments are no longer accurate"),
            ))
        } else {
            None
        }
    })
}

/// [`ActionDistribution::boundary_log_prob`] of a density on [0, 1] mapped to [-1, 1] with
/// shapes α, β: finite at -1 only when α = 1 (then ln β - ln 2) and at +1 only when β = 1
/// (then ln α - ln 2).
fn shape_boundary_log_prob(a: f64, b: f64, action: f64) -> f64 {
    let (edge, other) = if action < 0.0 { (a, b) } else { (b, a) };
    if edge == 1.0 {
        other.ln() - ops::LN_2
    } else {
        f64::NEG_INFINITY
    }
}

/// Log-probabilities and entropies of one-dimensional samples (element i has heads `p0[i]`,
/// `p1[i]` and latent `latent[i]`) through [`ActionDistribution::log_prob_and_entropy`], the
/// path PPO's loss runs: the fused kernels for the families that have one.
pub fn evaluate(
    d: &dyn ActionDistribution,
    p0: &[f64],
    p1: &[f64],
    latent: &[f64],
) -> Result<(Vec<f64>, Vec<f64>)> {
    let column = |v: &[f64]| Tensor::from_slice(v, (v.len(), 1), &candle_core::Device::Cpu);
    let (lp, en) = d.log_prob_and_entropy(&column(p0)?, &column(p1)?, &column(latent)?)?;
    Ok((lp.to_vec1::<f64>()?, en.to_vec1::<f64>()?))
}

/// `ln((1 + a)/2)` without losing digits at either end: `ln_1p(a) - ln 2` near -1 (where
/// 1 + a is exact) and `ln_1p(-(1 - a)/2)` near +1 (where 1 - a is exact and `ln_1p(a) - ln 2`
/// would cancel, leaving an absolute error of ulp(ln 2) ≈ 1e-16 on a value ≈ (a - 1)/2).
pub fn ln_half_1p(a: f64) -> f64 {
    if a > 0.0 {
        (-(1.0 - a) / 2.0).ln_1p()
    } else {
        a.ln_1p() - ops::LN_2
    }
}

/// `2 atanh(a) = ln_1p(a) - ln_1p(-a)`: each term is exact where the other is large, where
/// `f64::atanh`'s `ln_1p(2a/(1-a))` loses ~1e-10 relative at a = -0.999999.
pub fn two_atanh(a: f64) -> f64 {
    a.ln_1p() - (-a).ln_1p()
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
            assert!(REGISTRY[..i]
                .iter()
                .all(|g| g.name != f.name && g.title != f.title));
            assert_eq!(family(f.name).unwrap().title, f.title);
            // The density figure's examples are parameters the family takes.
            let d = (f.make)();
            for &(p, q) in &f.examples {
                assert!(d.heads_of(p, q).iter().all(|h| h.is_finite()), "{}", f.name);
            }
        }
        assert_eq!(
            REGISTRY
                .iter()
                .filter(|f| f.has_log_std)
                .map(|f| f.name)
                .collect::<Vec<_>>(),
            ["gaussian"]
        );
        let e = by_name("cauchy").err().unwrap();
        assert_eq!(
            e.to_string(),
            "unknown distribution `cauchy` (known: gaussian, kumaraswamy, beta, dummy)"
        );
    }

    fn rel(got: f64, want: f64) -> f64 {
        (got - want).abs() / want.abs()
    }

    /// Actions near ±1 as f64 holds them: 0.999999 and 1 - 2⁻⁴⁰, each with its mirror, and
    /// -0.4 (x = 0.3).
    const ACTIONS: [f64; 5] = [
        0.999_999,
        -0.999_999,
        1.0 - 1.0 / (1u64 << 40) as f64,
        -(1.0 - 1.0 / (1u64 << 40) as f64),
        -0.4,
    ];

    // References computed with Python's mpmath 1.4.1 at 50 digits (mp.dps = 50) from the
    // textbook formulas, each action taken as its exact double (mpf(a)): atanh(a),
    // ln((1+a)/2), and the action-space log-densities, with x = (1+a)/2,
    //   N(0,1) squashed: -atanh(a)²/2 - ln √(2π) - ln(1 - a²)
    //   Beta(2, 5):      (α-1) ln x + (β-1) ln(1-x) - ln B(α, β) - ln 2
    //   Kumaraswamy(2, 5): ln α + ln β + (α-1) ln x + (β-1) ln(1 - x^α) - ln 2
    // The digits past f64's are kept as mpmath printed them.
    #[allow(clippy::excessive_precision)]
    const ATANH: [f64; 5] = [
        7.2543286192476693673,
        -7.2543286192476693673,
        14.209517201478651469,
        -14.209517201478651469,
        -0.42364893019360183329,
    ];
    #[allow(clippy::excessive_precision)]
    const LN_HALF_1P: [f64; 5] = [
        -5.0000012501441950613e-7,
        -14.508657738495463749,
        -4.5474735088656751653e-13,
        -28.419034402957757686,
        -1.2039728043259360296,
    ];
    #[allow(clippy::excessive_precision)]
    const LOG_PROB: [(&str, f64, f64, [f64; 5]); 3] = [
        (
            "gaussian",
            0.0,
            1.0,
            [
                -14.109216513846873157,
                -14.109216513846873157,
                -74.841388040925194415,
                -74.841388040925194415,
                -0.83432435408698662747,
            ],
        ),
        (
            "beta",
            2.0,
            5.0,
            [
                -55.326581252879769944,
                -11.800609537393753741,
                -110.96808741072927543,
                -25.71098420185736661,
                0.077377621021344584157,
            ],
        ),
        (
            "kumaraswamy",
            2.0,
            5.0,
            [
                -53.652605819308223427,
                -12.899219826062363374,
                -109.29411097715851337,
                -26.809596490523657312,
                0.028222390223199066743,
            ],
        ),
    ];

    /// The latents of actions near ±1 keep their digits: `ln_half_1p` and `two_atanh` against
    /// 50-digit references (`f64::atanh` is 1e-11 off at -0.999999, `((1+a)/2).ln()` 2e-10 at
    /// +0.999999).
    #[test]
    fn latents_near_the_ends_match_high_precision_references() {
        for (k, &a) in ACTIONS.iter().enumerate() {
            assert!(rel(0.5 * two_atanh(a), ATANH[k]) <= 1e-15, "atanh({a})");
            assert!(rel(ln_half_1p(a), LN_HALF_1P[k]) <= 1e-15, "ln((1+{a})/2)");
        }
        // Mirror symmetry is exact, not approximate.
        assert_eq!(two_atanh(-0.999_999), -two_atanh(0.999_999));
    }

    /// Log-densities near ±1 through the training path, from actions as `dist` takes them:
    /// against 50-digit references, and the squashed N(0, 1) and Beta(2, 5) ↔ Beta(5, 2)
    /// mirrored to 1e-15 relative.
    #[test]
    fn log_probs_near_the_ends_match_references_and_mirror() {
        let at = |family: &str, p: f64, q: f64, a: f64| {
            let d = by_name(family).unwrap();
            let [h0, h1] = d.heads_of(p, q);
            evaluate(&*d, &[h0], &[h1], &[d.latent_of_action(a)])
                .unwrap()
                .0[0]
        };
        for (family, p, q, want) in LOG_PROB {
            for (k, &a) in ACTIONS.iter().enumerate() {
                let got = at(family, p, q, a);
                // Relative to the value, or to 1 where terms of order 1 cancel to a smaller one.
                let err = (got - want[k]).abs() / want[k].abs().max(1.0);
                assert!(
                    err <= 2e-15,
                    "{family} at {a}: {got:e} vs {:e} ({err:.1e})",
                    want[k]
                );
            }
        }
        for a in [0.999_999, 1.0 - 1e-12, 0.5] {
            let (g, gm) = (at("gaussian", 0.0, 1.0, a), at("gaussian", 0.0, 1.0, -a));
            assert!(
                rel(gm, g) <= 1e-15,
                "squashed N(0, 1) at ±{a}: {g:e} vs {gm:e}"
            );
            let (b, bm) = (at("beta", 2.0, 5.0, a), at("beta", 5.0, 2.0, -a));
            assert!(
                rel(bm, b) <= 1e-15,
                "Beta(2, 5) at {a} vs Beta(5, 2) at -{a}"
            );
        }
    }
}
