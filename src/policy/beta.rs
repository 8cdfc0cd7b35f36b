//! The Beta(a, b) policy: `a = 1 + softplus(z_a)`, `b = 1 + softplus(z_b)`; the latent is the
//! logit `t = ln x - ln(1 - x)`, so that `ln x = -softplus(-t)` and `ln(1 - x) = -softplus(t)`
//! stay exact where x rounds to 0 or 1. Samples are two Gamma draws, `t = ln G1 - ln G2`.
//!
//! ```
//! use candle_core::{Device, Tensor};
//! use crane_rl::policy::beta;
//! let s = |v: f64| Tensor::new(&[[v]], &Device::Cpu).unwrap();
//! let h = beta::entropy_x(&s(1.0), &s(4.0)).unwrap(); // a = 2, b = 5
//! assert!((h.to_vec2::<f64>().unwrap()[0][0] - -0.48453071499548871).abs() < 1e-12);
//! ```

use candle_core::{Result, Tensor};

use super::fused::{self, Elem, Kernel};
use super::{alpha_beta, deterministic_ab, sum_dims, ActionDistribution, Deterministic};
use crate::nn::ops::scalar::{ln_gamma_digamma_trigamma, softplus_inv, softplus_sigmoid};
use crate::nn::ops::{self, LN_2};
use crate::rng::Rng;

/// ln B(a, b) = lnΓ(a) + lnΓ(b) - lnΓ(a + b).
fn ln_beta(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    (ops::lgamma(a)? + ops::lgamma(b)?)? - ops::lgamma(&(a + b)?)?
}

/// ln f(x) with `sa = a - 1`, `sb = b - 1` and the logit `t` of x.
pub fn log_pdf_x(sa: &Tensor, sb: &Tensor, t: &Tensor) -> Result<Tensor> {
    let ln_x = ops::softplus(&t.neg()?)?.neg()?;
    let ln_1mx = ops::softplus(t)?.neg()?;
    let a = (sa + 1.0)?;
    let b = (sb + 1.0)?;
    ((sa * ln_x)? + (sb * ln_1mx)?)? - ln_beta(&a, &b)?
}

/// Entropy of x: `ln B - (a-1) ψ(a) - (b-1) ψ(b) + (a+b-2) ψ(a+b)`.
pub fn entropy_x(sa: &Tensor, sb: &Tensor) -> Result<Tensor> {
    let a = (sa + 1.0)?;
    let b = (sb + 1.0)?;
    let ab = (&a + &b)?;
    let ln_b = ln_beta(&a, &b)?;
    ln_b - (sa * ops::digamma(&a)?)? - (sb * ops::digamma(&b)?)?
        + ((sa + sb)? * ops::digamma(&ab)?)?
}

/// Mean on x: a / (a + b).
pub fn mean_x(a: f64, b: f64) -> f64 {
    a / (a + b)
}

/// Mode on x: `(a-1)/(a+b-2)` for a, b > 1; at the boundary when a or b is 1; NaN for the
/// uniform a = b = 1.
pub fn mode_x(a: f64, b: f64) -> f64 {
    match (a > 1.0, b > 1.0) {
        (true, true) => (a - 1.0) / (a + b - 2.0),
        (false, true) => 0.0,
        (true, false) => 1.0,
        (false, false) => f64::NAN,
    }
}

/// Median on x, by inverting the regularised incomplete beta function (statrs); no closed form.
pub fn median_x(a: f64, b: f64) -> f64 {
    use statrs::distribution::ContinuousCDF;
    statrs::distribution::Beta::new(a, b).map_or(f64::NAN, |d| d.inverse_cdf(0.5))
}

/// The registered `beta` family.
#[derive(Clone, Copy, Debug, Default)]
pub struct Beta;

impl ActionDistribution for Beta {
    fn name(&self) -> &'static str {
        "beta"
    }

    fn head_names(&self) -> [&'static str; 2] {
        ["alpha", "beta"]
    }

    fn sample(
        &self,
        za: &[f64],
        zb: &[f64],
        rng: &mut Rng,
        action: &mut [f64],
        latent: &mut [f64],
    ) {
        for i in 0..action.len() {
            let (a, b) = alpha_beta(za[i], zb[i]);
            let t = rng.ln_gamma_draw(a) - rng.ln_gamma_draw(b);
            latent[i] = t;
            action[i] = self.action_of_latent(t);
        }
    }

    fn draw_noise(&self, rng: &mut Rng) -> f64 {
        rng.uniform_open()
    }

    /// By the inverse CDF (statrs' AS 109 inversion), not the gamma draws of `sample`: the
    /// same distribution from one uniform that a rollout can hold. The half of the CDF the
    /// uniform falls in picks which of x and 1 - x is inverted, so the small one keeps its
    /// digits in the logit.
    fn latent_of_noise(&self, za: f64, zb: f64, u: f64) -> f64 {
        let (a, b) = alpha_beta(za, zb);
        let inverse = statrs::function::beta::inv_beta_reg;
        if u <= 0.5 {
            let x = inverse(a, b, u).max(f64::MIN_POSITIVE);
            x.ln() - (-x).ln_1p()
        } else {
            let y = inverse(b, a, 1.0 - u).max(f64::MIN_POSITIVE);
            (-y).ln_1p() - y.ln()
        }
    }

    fn action_of_latent(&self, t: f64) -> f64 {
        (0.5 * t).tanh()
    }

    fn latent_of_action(&self, action: f64) -> f64 {
        super::two_atanh(action)
    }

    fn heads_of(&self, a: f64, b: f64) -> [f64; 2] {
        [softplus_inv(a - 1.0), softplus_inv(b - 1.0)]
    }

    fn natural_problem(&self, a: f64, b: f64) -> Option<(usize, String)> {
        super::shape_problem(a, b)
    }

    fn action_mean_mode(&self, a: f64, b: f64) -> (f64, f64) {
        (2.0 * mean_x(a, b) - 1.0, 2.0 * mode_x(a, b) - 1.0)
    }

    fn boundary_log_prob(&self, a: f64, b: f64, action: f64) -> f64 {
        super::shape_boundary_log_prob(a, b, action)
    }

    fn log_prob_per_dim(&self, za: &Tensor, zb: &Tensor, t: &Tensor) -> Result<Tensor> {
        log_pdf_x(&ops::softplus(za)?, &ops::softplus(zb)?, t)? - LN_2
    }

    fn log_prob(&self, za: &Tensor, zb: &Tensor, t: &Tensor) -> Result<Tensor> {
        sum_dims(self.log_prob_per_dim(za, zb, t)?)
    }

    fn entropy(&self, za: &Tensor, zb: &Tensor) -> Result<Tensor> {
        sum_dims((entropy_x(&ops::softplus(za)?, &ops::softplus(zb)?)? + LN_2)?)
    }

    fn log_prob_and_entropy(
        &self,
        p0: &Tensor,
        p1: &Tensor,
        latent: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        fused::log_prob_and_entropy(BetaKernel, p0, p1, latent)
    }

    fn deterministic(&self, za: &[f64], zb: &[f64], kind: Deterministic, action: &mut [f64]) {
        deterministic_ab(za, zb, kind, action, [mean_x, mode_x, median_x])
    }
}

/// Beta with heads z_a, z_b (a, b = 1 + softplus) and latent logit t; action space.
#[derive(Clone, Copy, Debug)]
pub struct BetaKernel;

impl Kernel for BetaKernel {
    const NAME: &'static str = "beta_logp_entropy";
    #[inline]
    fn eval(za: f64, zb: f64, t: f64) -> Elem {
        let (sa, dsa) = softplus_sigmoid(za);
        let (sb, dsb) = softplus_sigmoid(zb);
        let (a, b) = (1.0 + sa, 1.0 + sb);
        let ln_x = -softplus_sigmoid(-t).0;
        let ln_1mx = -softplus_sigmoid(t).0;
        let (lg_a, psi_a, psi1_a) = ln_gamma_digamma_trigamma(a);
        let (lg_b, psi_b, psi1_b) = ln_gamma_digamma_trigamma(b);
        let (lg_ab, psi_ab, psi1_ab) = ln_gamma_digamma_trigamma(a + b);
        let ln_beta = lg_a + lg_b - lg_ab;
        Elem {
            log_prob: sa * ln_x + sb * ln_1mx - ln_beta - LN_2,
            entropy: ln_beta - sa * psi_a - sb * psi_b + (sa + sb) * psi_ab + LN_2,
            d_log_prob: [
                (ln_x - psi_a + psi_ab) * dsa,
                (ln_1mx - psi_b + psi_ab) * dsb,
            ],
            d_entropy: [
                (-sa * psi1_a + (sa + sb) * psi1_ab) * dsa,
                (-sb * psi1_b + (sa + sb) * psi1_ab) * dsb,
            ],
        }
    }
}

// The reference values are the spec's, digit for digit, past what f64 holds.
#[cfg(test)]
#[allow(clippy::excessive_precision)]
mod tests {
    use super::*;
    use crate::policy::testutil::*;
    use statrs::distribution::ContinuousCDF;

    fn log_pdf_scalar(a: f64, b: f64, x: f64) -> f64 {
        let (za, zb) = shape_heads(a, b);
        let t_ = x.ln() - (-x).ln_1p();
        Beta.log_prob(&t(za), &t(zb), &t(t_))
            .unwrap()
            .to_vec1::<f64>()
            .unwrap()[0]
            + LN_2
    }

    fn entropy_scalar(a: f64, b: f64) -> f64 {
        let (za, zb) = shape_heads(a, b);
        Beta.entropy(&t(za), &t(zb))
            .unwrap()
            .to_vec1::<f64>()
            .unwrap()[0]
            - LN_2
    }

    #[test]
    fn spec_reference_values() {
        assert_rel(
            log_pdf_scalar(2.0, 5.0, 0.3),
            0.770_524_801_581_289_87,
            1e-10,
        );
        assert_rel(entropy_scalar(2.0, 5.0), -0.484_530_714_995_488_71, 1e-10);
    }

    #[test]
    fn gradients_match_finite_differences() {
        check_gradients(
            &Beta,
            &[(-1.0, 0.5), (0.3, 2.0), (4.0, -2.0)],
            &[-30.0, 0.2, 12.0],
        );
    }

    /// statrs's density and CDF: an implementation nobody here wrote. Its Lanczos lnΓ is good
    /// to about 1e-13 relative, i.e. about 1e-9 at lnΓ(2000).
    const REFERENCE: ShapeReference = ShapeReference {
        family: &Beta,
        ln_pdf: |a, b, x| {
            use statrs::distribution::Continuous;
            statrs::distribution::Beta::new(a, b).unwrap().ln_pdf(x)
        },
        cdf: |a, b, x| statrs::distribution::Beta::new(a, b).unwrap().cdf(x),
        log_pdf_x,
        entropy_x,
        mean_x,
        mode_x,
        median_x,
        ln_pdf_tol: 1e-11,
        seed: 12,
    };

    #[test]
    fn conforms_to_its_reference() {
        shape_conformance(&REFERENCE);
    }

    #[test]
    fn closed_form_moments() {
        // scipy.stats.beta(2, 5).median() = 0.26444998329566; symmetric shapes at 1/2.
        assert_rel(median_x(2.0, 5.0), 0.26444998329566, 1e-9);
        assert_rel(median_x(3.0, 3.0), 0.5, 1e-12);
        assert_eq!(mode_x(2.0, 2.0), 0.5);
    }
}
