//! The squashed (tanh) Gaussian policy: `u ~ N(μ, σ²)`, `act = tanh(u)`; heads μ and ln σ
//! (the network decides whether ln σ is state-independent or a head). The latent is u, because
//! in f32 tanh saturates to exactly ±1 and atanh gives inf.
//!
//! `ln π(act) = -(u-μ)²/(2σ²) - ln σ - ½ ln 2π - 2(ln 2 - u - softplus(-2u))`: the last term is
//! the exact `ln(1 - tanh² u)`; the common `ln(1 - act² + ε)` is biased.
//!
//! ln σ is clamped to [-20, 20] ([`LOG_STD_MIN`], [`LOG_STD_MAX`]) by sampling, log-prob and
//! entropy alike, so a sample's log-prob is that of the density it was drawn from; beyond the
//! range the head gets no gradient from the distribution. Without the clamp `exp(ln σ)`
//! overflows past ln σ ≈ 709 and `exp(-2 ln σ)` past ln σ ≈ -354, and a head anywhere far out
//! gives log-probs (true ones: e^-800 is not an f64) of ±inf and NaN gradients.
//!
//! The action-space entropy has no closed form. [`ActionDistribution::entropy`] returns the
//! Gaussian entropy of u, `½ + ½ ln 2π + ln σ` (what SB3's and CleanRL's entropy bonus use);
//! [`action_entropy`] integrates the true one for display.
//!
//! ```
//! use candle_core::{Device, Tensor};
//! use crane_rl::policy::{ActionDistribution, SquashedGaussian};
//! let s = |v: f64| Tensor::new(&[[v]], &Device::Cpu).unwrap();
//! let lp = SquashedGaussian.log_prob(&s(0.0), &s(0.0), &s(0.5)).unwrap();
//! assert!((lp.to_vec1::<f64>().unwrap()[0] - -0.80370951928811769).abs() < 1e-12);
//! ```

use candle_core::{Result, Tensor};

use super::fused::{Elem, Kernel};
use super::quadrature::integrate;
use super::{sum_dims, ActionDistribution, Deterministic};
use crate::nn::ops::scalar::softplus_sigmoid;
use crate::nn::ops::{self, scalar, HALF_LN_2PI, LN_2};
use crate::rng::Rng;

/// The range ln σ is clamped to (the config's `log_std_init` must lie in it too): σ from 2e-9 to
/// 5e8, far past what a policy uses, and small enough that (u - μ)/σ and its square stay finite
/// for heads and latents of ±1e3.
pub const LOG_STD_MIN: f64 = -20.0;
pub const LOG_STD_MAX: f64 = 20.0;

/// ln σ clamped to the range, and its derivative with respect to the raw ln σ (1 inside the
/// closed range, 0 outside).
#[inline]
fn clamp_log_std(log_std: f64) -> (f64, f64) {
    if (LOG_STD_MIN..=LOG_STD_MAX).contains(&log_std) {
        (log_std, 1.0)
    } else {
        (log_std.clamp(LOG_STD_MIN, LOG_STD_MAX), 0.0)
    }
}

/// [`clamp_log_std`] on a tensor: the raw value (and its gradient) inside the closed range, the
/// bound (with none) outside. Inside it is the input itself, so values and gradients are bit for
/// bit those without the clamp.
fn clamp_log_std_tensor(log_std: &Tensor) -> Result<Tensor> {
    ops::clamp_passing(log_std, LOG_STD_MIN, LOG_STD_MAX)
}

/// `ln(1 - tanh² u) = 2 (ln 2 - u - softplus(-2u))`, exact for every u.
fn ln_tanh_jacobian(u: f64) -> f64 {
    2.0 * (LN_2 - u - scalar::softplus(-2.0 * u))
}

/// ln of the action density at `tanh(u)`, scalar.
pub fn log_density_u(mu: f64, sigma: f64, u: f64) -> f64 {
    let z = (u - mu) / sigma;
    -0.5 * z * z - sigma.ln() - HALF_LN_2PI - ln_tanh_jacobian(u)
}

/// Range of u that carries all but a negligible part of N(μ, σ²).
fn u_range(mu: f64, sigma: f64) -> (f64, f64) {
    (mu - 40.0 * sigma, mu + 40.0 * sigma)
}

/// E[g(u)] for u ~ N(μ, σ²), by quadrature.
fn expect(mu: f64, sigma: f64, mut g: impl FnMut(f64) -> f64) -> f64 {
    let (lo, hi) = u_range(mu, sigma);
    let breaks: Vec<f64> = (-8..=8).map(|k| mu + k as f64 * sigma).collect();
    let mut f = |u: f64| {
        let z = (u - mu) / sigma;
        let w = (-0.5 * z * z - HALF_LN_2PI).exp() / sigma;
        if w == 0.0 {
            0.0
        } else {
            w * g(u)
        }
    };
    integrate(&mut f, lo, hi, &breaks, 1e-13)
}

/// The action-space entropy `-E[ln π(tanh u)]`, by quadrature.
pub fn action_entropy(mu: f64, sigma: f64) -> f64 {
    -expect(mu, sigma, |u| log_density_u(mu, sigma, u))
}

/// The mean action `E[tanh u]`, by quadrature.
pub fn action_mean(mu: f64, sigma: f64) -> f64 {
    expect(mu, sigma, f64::tanh)
}

/// The mode of the action density, as u (the density can be bimodal for large σ: this is the
/// global maximum, found on a grid and refined by golden-section search).
pub fn action_mode_u(mu: f64, sigma: f64) -> f64 {
    let f = |u: f64| log_density_u(mu, sigma, u);
    let (lo, hi) = (mu - 12.0 * sigma - 1.0, mu + 12.0 * sigma + 1.0);
    let n = 4000;
    let step = (hi - lo) / n as f64;
    let best = (0..=n)
        .map(|i| lo + step * i as f64)
        .max_by(|a, b| f(*a).total_cmp(&f(*b)))
        .unwrap_or(mu);
    let (mut a, mut b) = (best - step, best + step);
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..200 {
        let c = b - phi * (b - a);
        let d = a + phi * (b - a);
        if f(c) > f(d) {
            b = d;
        } else {
            a = c;
        }
    }
    0.5 * (a + b)
}

/// The registered `gaussian` family.
#[derive(Clone, Copy, Debug, Default)]
pub struct SquashedGaussian;

impl ActionDistribution for SquashedGaussian {
    fn name(&self) -> &'static str {
        "gaussian"
    }

    fn head_names(&self) -> [&'static str; 2] {
        ["mu", "log_std"]
    }

    fn draw_noise(&self, rng: &mut Rng) -> f64 {
        rng.normal()
    }

    fn latent_of_noise(&self, mu: f64, log_std: f64, e: f64) -> f64 {
        mu + clamp_log_std(log_std).0.exp() * e
    }

    fn action_of_latent(&self, u: f64) -> f64 {
        u.tanh()
    }

    fn latent_of_action(&self, action: f64) -> f64 {
        0.5 * super::two_atanh(action)
    }

    fn heads_of(&self, mu: f64, sigma: f64) -> [f64; 2] {
        [mu, sigma.ln()]
    }

    fn natural_problem(&self, _mu: f64, sigma: f64) -> Option<(usize, String)> {
        let (lo, hi) = (LOG_STD_MIN, LOG_STD_MAX);
        if sigma <= 0.0 || sigma.is_nan() {
            Some((1, "must be positive".into()))
        } else if !(lo..=hi).contains(&sigma.ln()) {
            Some((
                1,
                format!("is outside [e^{lo}, e^{hi}]: the policies clamp ln σ to [{lo}, {hi}]"),
            ))
        } else {
            None
        }
    }

    fn action_mean_mode(&self, mu: f64, sigma: f64) -> (f64, f64) {
        (action_mean(mu, sigma), action_mode_u(mu, sigma).tanh())
    }

    /// The training path's entropy is u's; the action's is integrated.
    fn action_entropy(&self, mu: f64, sigma: f64, _training: f64) -> f64 {
        action_entropy(mu, sigma)
    }

    fn log_prob_per_dim(&self, mu: &Tensor, log_std: &Tensor, u: &Tensor) -> Result<Tensor> {
        let log_std = &clamp_log_std_tensor(log_std)?;
        let inv_var = (log_std * -2.0)?.exp()?;
        let quad = ((u - mu)?.sqr()? * inv_var)? * -0.5;
        // ln(1 - tanh² u) = 2 (ln 2 - u - softplus(-2u))
        let jac = ((ops::softplus(&(u * -2.0)?)? + u)?.neg()? + LN_2)? * 2.0;
        ((quad? - log_std)? - HALF_LN_2PI)? - jac?
    }

    fn log_prob(&self, mu: &Tensor, log_std: &Tensor, u: &Tensor) -> Result<Tensor> {
        sum_dims(self.log_prob_per_dim(mu, log_std, u)?)
    }

    fn entropy(&self, _mu: &Tensor, log_std: &Tensor) -> Result<Tensor> {
        sum_dims((clamp_log_std_tensor(log_std)? + (0.5 + HALF_LN_2PI))?)
    }

    /// The fused kernel ([`GaussianKernel`]) in one op: the composed formulas above are some
    /// twenty candle ops forward and as many backward, each allocating and walking the batch,
    /// which at PPO's 64-row minibatches cost more than their arithmetic.
    fn log_prob_and_entropy(
        &self,
        mu: &Tensor,
        log_std: &Tensor,
        u: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        super::fused::log_prob_and_entropy(GaussianKernel, mu, log_std, u)
    }

    fn deterministic(
        &self,
        mu: &[f64],
        _log_std: &[f64],
        _kind: Deterministic,
        action: &mut [f64],
    ) {
        for (a, m) in action.iter_mut().zip(mu) {
            *a = m.tanh();
        }
    }
}

/// The squashed Gaussian with heads (μ, ln σ) and latent u; entropy of u: what training runs
/// ([`SquashedGaussian`]'s `log_prob_and_entropy`). The composed formulas stay the reference it
/// is tested against, to 1e-12, at the extreme heads too.
#[derive(Clone, Copy, Debug)]
pub struct GaussianKernel;

impl Kernel for GaussianKernel {
    const NAME: &'static str = "gaussian_logp_entropy";
    #[inline]
    fn eval(mu: f64, raw_log_std: f64, u: f64) -> Elem {
        let (log_std, d_clamp) = clamp_log_std(raw_log_std);
        let inv_std = (-log_std).exp();
        let z = (u - mu) * inv_std;
        let (sp, _) = softplus_sigmoid(-2.0 * u);
        let jac = 2.0 * (LN_2 - u - sp);
        Elem {
            log_prob: -0.5 * z * z - log_std - HALF_LN_2PI - jac,
            entropy: log_std + 0.5 + HALF_LN_2PI,
            d_log_prob: [z * inv_std, (z * z - 1.0) * d_clamp],
            d_entropy: [0.0, d_clamp],
        }
    }
}

// The reference values are the spec's, digit for digit, past what f64 holds.
#[cfg(test)]
#[allow(clippy::excessive_precision)]
mod tests {
    use super::*;
    use crate::policy::testutil::*;
    use statrs::distribution::{ContinuousCDF, Normal};

    fn log_prob_scalar(mu: f64, sigma: f64, u: f64) -> f64 {
        SquashedGaussian
            .log_prob(&t(mu), &t(sigma.ln()), &t(u))
            .unwrap()
            .to_vec1::<f64>()
            .unwrap()[0]
    }

    #[test]
    fn spec_reference_values() {
        assert_rel(
            log_prob_scalar(0.0, 1.0, 0.5),
            -0.803_709_519_288_117_69,
            1e-10,
        );
        assert_rel(
            log_prob_scalar(0.3, 0.2, 2.0),
            -32.784_495_126_054_844,
            1e-10,
        );
        // The tensor and scalar forms agree, including deep in the saturated tail.
        for &u in &[-30.0, -9.1, 0.0, 9.1, 30.0] {
            assert_rel(
                log_prob_scalar(0.5, 2.0, u),
                log_density_u(0.5, 2.0, u),
                1e-12,
            );
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        check_gradients(
            &SquashedGaussian,
            &[(-1.0, 0.5), (0.3, -2.0), (4.0, 1.0)],
            &[-9.5, 0.2, 3.0],
        );
    }

    #[test]
    fn action_density_integrates_to_one_and_entropy_is_consistent() {
        for &(mu, sigma) in &[(0.0, 1.0), (0.3, 0.2), (2.0, 0.05), (-1.0, 3.0)] {
            // ∫ π(act) d act over (-1, 1) with the density training uses (the tensor log_prob),
            // through act = tanh(u), d act = sech²(u) du: the Jacobian here is computed as
            // −2 ln cosh u, apart from the softplus form inside log_prob.
            let (lo, hi) = u_range(mu, sigma);
            let breaks: Vec<f64> = (-8..=8).map(|k| mu + k as f64 * sigma).collect();
            let mut density = |u: f64| (log_prob_scalar(mu, sigma, u) - 2.0 * u.cosh().ln()).exp();
            let mass = integrate(&mut density, lo, hi, &breaks, 1e-12);
            assert_rel(mass, 1.0, 1e-9);
            // The u-entropy the loss uses exceeds the action entropy by E[-ln(1 - tanh² u)] ≥ 0.
            let h_u = SquashedGaussian
                .entropy(&t(mu), &t(sigma.ln()))
                .unwrap()
                .to_vec1::<f64>()
                .unwrap()[0];
            let gap = expect(mu, sigma, |u| -ln_tanh_jacobian(u));
            assert_close(h_u - gap, action_entropy(mu, sigma), 1e-10, "H(act)");
            assert!(gap >= 0.0);
        }
    }

    #[test]
    fn samples_follow_the_cdf() {
        for &(mu, sigma) in &[(0.0, 1.0), (0.3, 0.2), (-2.0, 3.0)] {
            let n = Normal::new(mu, sigma).unwrap();
            let xs = draw_x(&SquashedGaussian, mu, sigma.ln(), 20_000, 13);
            // x = (act + 1)/2 ⇒ act = 2x - 1 ⇒ u = atanh(2x - 1)
            ks_test(
                &xs,
                |x| n.cdf((2.0 * x - 1.0).atanh()),
                &format!("N({mu}, {sigma})"),
            );
        }
    }

    #[test]
    fn conforms() {
        family_conformance(&SquashedGaussian);
        held_noise_is_sampling(&SquashedGaussian);
    }

    /// Through the training path at μ up to ±999: ∫ π(act) d act = 1 (in u, with the Jacobian
    /// sech² u written independently as −2 ln cosh u), E[act] is the Gaussian-weight quadrature
    /// [`action_mean`], and −E[ln π] is [`action_entropy`] (the scalar formula `dist` shows).
    #[test]
    fn training_path_is_normalised_at_extreme_heads() {
        let ln_sech2 = |u: f64| -2.0 * (u.abs() - LN_2 + (-2.0 * u.abs()).exp().ln_1p());
        for &mu in &[-999.0f64, -10.0, 0.0, 0.3, 3.0, 999.0] {
            for &log_std in &[-20.0, -3.0, 0.0, 2.0] {
                let sigma: f64 = f64::exp(log_std);
                // Where σ spans fewer than 1e9 ulps of μ, u itself cannot resolve the density
                // (the test's limit, not the formula's: the finiteness grid covers it).
                if sigma < mu.abs() * f64::EPSILON * 1e9 {
                    continue;
                }
                let lp = |u: f64| training_log_prob(&SquashedGaussian, mu, log_std, u).0;
                let (lo, hi) = u_range(mu, sigma);
                let breaks: Vec<f64> = (-8..=8).map(|k| mu + k as f64 * sigma).collect();
                let quad = |g: &dyn Fn(f64, f64) -> f64| {
                    let mut f = |u: f64| {
                        let l = lp(u);
                        let w = (l + ln_sech2(u)).exp();
                        if w == 0.0 {
                            0.0
                        } else {
                            w * g(u, l)
                        }
                    };
                    integrate(&mut f, lo, hi, &breaks, 1e-12)
                };
                let what = format!("μ = {mu}, ln σ = {log_std}");
                assert_close(quad(&|_, _| 1.0), 1.0, 1e-9, &format!("∫ π, {what}"));
                let mean = quad(&|u, _| u.tanh());
                assert_close(mean, action_mean(mu, sigma), 1e-9, &format!("E, {what}"));
                let h = quad(&|_, l| -l);
                assert_close(h, action_entropy(mu, sigma), 1e-9, &format!("H, {what}"));
            }
        }
    }

    /// Sampling, log-prob and entropy clamp ln σ to the same range: a head past a bound draws
    /// the samples and gets the log-probs of the bound itself, and no gradient through ln σ;
    /// at the bound and inside, the gradient is the unclamped one.
    #[test]
    fn the_log_std_clamp_is_shared_by_sampling_log_prob_and_entropy() {
        let draw = |log_std: f64| {
            let mut rng = Rng::seed_from(3);
            let (mut a, mut u) = ([0.0], [0.0]);
            (0..50)
                .map(|_| {
                    SquashedGaussian.sample(&[0.7], &[log_std], &mut rng, &mut a, &mut u);
                    u[0]
                })
                .collect::<Vec<_>>()
        };
        for (bound, beyond) in [
            (LOG_STD_MIN, [-20.5, -400.0, -999.0]),
            (LOG_STD_MAX, [20.5, 400.0, 999.0]),
        ] {
            let at_bound = draw(bound);
            for &ls in &beyond {
                assert_eq!(draw(ls), at_bound, "samples at ln σ = {ls}");
                for &u in at_bound.iter().chain(&[-345.0, 0.0, 18.7]) {
                    let (v0, v1) = (var(0.7), var(ls));
                    let (lp, en) = SquashedGaussian
                        .log_prob_and_entropy(v0.as_tensor(), v1.as_tensor(), &t(u))
                        .unwrap();
                    let want = training_log_prob(&SquashedGaussian, 0.7, bound, u);
                    assert_eq!(
                        (scalar_of(&lp), scalar_of(&en)),
                        want,
                        "ln σ = {ls}, u = {u}"
                    );
                    let g = (lp + en).unwrap().sum_all().unwrap().backward().unwrap();
                    assert_eq!(scalar_of(g.get(v1.as_tensor()).unwrap()), 0.0);
                    assert!(scalar_of(g.get(v0.as_tensor()).unwrap()).is_finite());
                }
            }
        }
        // At the bounds themselves the gradient is d/d ln σ of the formula: z² - 1 + 1.
        for &ls in &[LOG_STD_MIN, -3.0, LOG_STD_MAX] {
            let (u, v1) = (2.0 * ls.exp(), var(ls));
            let (lp, en) = SquashedGaussian
                .log_prob_and_entropy(&t(0.0), v1.as_tensor(), &t(u))
                .unwrap();
            let g = (lp + en).unwrap().sum_all().unwrap().backward().unwrap();
            assert_rel(scalar_of(g.get(v1.as_tensor()).unwrap()), 4.0, 1e-12);
        }
    }

    /// The fused kernel gives the composed formulas' values and gradients, inside the ln σ
    /// range and far outside it (where both clamp), for μ up to ±999.
    #[test]
    fn the_kernel_matches_the_composed_path_at_extreme_heads() {
        use candle_core::{Device, Var};
        let dev = Device::Cpu;
        let mut rng = Rng::seed_from(11);
        let (mut mus, mut lss, mut lats) = (Vec::new(), Vec::new(), Vec::new());
        for &mu in EXTREME_HEADS {
            for &ls in GAUSSIAN_LOG_STD_HEADS {
                let (mut a, mut u) = ([0.0], [0.0]);
                for k in 0..4 {
                    SquashedGaussian.sample(&[mu], &[ls], &mut rng, &mut a, &mut u);
                    let latent = [u[0], -345.0, 0.0, 18.7][k];
                    mus.push(mu);
                    lss.push(ls);
                    lats.push(latent);
                }
            }
        }
        let n = mus.len();
        let v0 = Var::from_tensor(&Tensor::from_slice(&mus, (n, 1), &dev).unwrap()).unwrap();
        let v1 = Var::from_tensor(&Tensor::from_slice(&lss, (n, 1), &dev).unwrap()).unwrap();
        let latent = Tensor::from_slice(&lats, (n, 1), &dev).unwrap();
        let (x0, x1) = (v0.as_tensor(), v1.as_tensor());
        let composed = (
            SquashedGaussian.log_prob(x0, x1, &latent).unwrap(),
            SquashedGaussian.entropy(x0, x1).unwrap(),
        );
        let fused =
            super::super::fused::log_prob_and_entropy(GaussianKernel, x0, x1, &latent).unwrap();
        let mut got = Vec::new();
        for (lp, en) in [composed, fused] {
            let loss = ((&lp * 0.3).unwrap().sum_all().unwrap()
                + (&en * 0.7).unwrap().sum_all().unwrap())
            .unwrap();
            let g = loss.backward().unwrap();
            let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f64>().unwrap();
            got.push([
                flat(&lp),
                flat(&en),
                flat(g.get(x0).unwrap()),
                flat(g.get(x1).unwrap()),
            ]);
        }
        for (what, (c, f)) in ["log_prob", "entropy", "d/dμ", "d/d ln σ"]
            .iter()
            .zip(got[0].iter().zip(&got[1]))
        {
            for i in 0..n {
                let at = format!(
                    "{what} at μ = {}, ln σ = {}, u = {}",
                    mus[i], lss[i], lats[i]
                );
                assert!(
                    c[i].is_finite() && f[i].is_finite(),
                    "{at}: {} vs {}",
                    f[i],
                    c[i]
                );
                assert!(
                    (f[i] - c[i]).abs() <= 1e-12 * c[i].abs().max(1.0),
                    "{at}: {} vs {}",
                    f[i],
                    c[i]
                );
            }
        }
    }

    #[test]
    fn mode_and_mean() {
        // Unimodal case: the mode solves (u - μ)/σ² = 2 tanh u.
        let u = action_mode_u(0.3, 0.2);
        assert!(((u - 0.3) / 0.04 - 2.0 * u.tanh()).abs() < 1e-6);
        assert!(action_mean(0.0, 1.0).abs() < 1e-12);
        assert!(action_mean(0.3, 0.2) > 0.0 && action_mean(0.3, 0.2) < 0.3f64.tanh());
    }
}
