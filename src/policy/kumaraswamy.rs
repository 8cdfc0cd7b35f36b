//! The Kumaraswamy(a, b) policy: `a = 1 + softplus(z_a)`, `b = 1 + softplus(z_b)`, so the
//! density on x = (act + 1)/2 is unimodal; the latent is ln x.
//!
//! Its CDF `1 - (1 - x^a)^b` inverts in closed form, so sampling needs one uniform draw and
//! no special function, and its entropy needs one digamma: the paper's case for it as a cheap
//! replacement of the Beta. The tensor functions take `s = a - 1` (the softplus output) so that
//! nothing cancels as a, b → 1.
//!
//! ```
//! use candle_core::{Device, Tensor};
//! use crane_rl::policy::kumaraswamy;
//! let s = |v: f64| Tensor::new(&[[v]], &Device::Cpu).unwrap();
//! let h = kumaraswamy::entropy_x(&s(1.0), &s(4.0)).unwrap(); // a = 2, b = 5
//! let h = h.to_vec2::<f64>().unwrap()[0][0];
//! assert!((h - -0.36091842632737902).abs() < 1e-12);
//! ```

use candle_core::{Result, Tensor};

use super::fused::{self, Elem, Kernel};
use super::{alpha_beta, deterministic_ab, sum_dims, ActionDistribution, Deterministic};
use crate::nn::lanes;
use crate::nn::ops::scalar::{digamma_trigamma, log1mexp_with_slope, log1p, softplus_sigmoid};
use crate::nn::ops::{self, scalar, EULER_GAMMA, LN_2};
use crate::rng::Rng;

/// ln f(x) on (0, 1) with `sa = a - 1`, `sb = b - 1`, `lx = ln x` (all `[batch, d]`):
/// `ln a + ln b + (a-1) ln x + (b-1) ln(1 - x^a)`.
pub fn log_pdf_x(sa: &Tensor, sb: &Tensor, lx: &Tensor) -> Result<Tensor> {
    let ln_a = ops::log1p(sa)?;
    let ln_b = ops::log1p(sb)?;
    let a_lx = ((sa + 1.0)? * lx)?;
    let tail = ops::log1mexp(&a_lx)?;
    ln_a + ln_b + (sa * lx)? + (sb * tail)?
}

/// Entropy of x (not of the action): `(b-1)/b + ((a-1)/a)(ψ(b+1) + γ) - ln a - ln b`.
pub fn entropy_x(sa: &Tensor, sb: &Tensor) -> Result<Tensor> {
    let a = (sa + 1.0)?;
    let b = (sb + 1.0)?;
    let psi = (ops::digamma(&(&b + 1.0)?)? + EULER_GAMMA)?;
    (sb / &b)? + ((sa / &a)? * psi)? - ops::log1p(sa)? - ops::log1p(sb)?
}

/// ln x of a draw by the inverse CDF in log space: `ln x = (1/a) ln(1 - e^{(1/b) ln u})`.
#[inline]
pub fn sample_ln_x(a: f64, b: f64, u: f64) -> f64 {
    scalar::log1mexp(u.ln() / b) / a
}

/// CDF on x: `1 - (1 - x^a)^b`.
pub fn cdf_x(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    // 1 - exp(b ln(1 - x^a)), kept accurate when the power is tiny.
    -(b * scalar::log1mexp(a * x.ln())).exp_m1()
}

/// Mean on x: `b B(1 + 1/a, b)`.
pub fn mean_x(a: f64, b: f64) -> f64 {
    let ln_beta =
        scalar::ln_gamma(1.0 + 1.0 / a) + scalar::ln_gamma(b) - scalar::ln_gamma(1.0 + 1.0 / a + b);
    (b.ln() + ln_beta).exp()
}

/// Mode on x: `((a-1)/(ab-1))^{1/a}` for a, b > 1; at the boundary when a or b is 1; NaN for
/// the uniform a = b = 1, which has none.
pub fn mode_x(a: f64, b: f64) -> f64 {
    match (a > 1.0, b > 1.0) {
        (true, true) => ((a - 1.0) / (a * b - 1.0)).powf(1.0 / a),
        (false, true) => 0.0,
        (true, false) => 1.0,
        (false, false) => f64::NAN,
    }
}

/// Median on x: `(1 - 2^{-1/b})^{1/a}`.
pub fn median_x(a: f64, b: f64) -> f64 {
    (-(-LN_2 / b).exp_m1()).powf(1.0 / a)
}

/// The registered `kumaraswamy` family.
#[derive(Clone, Copy, Debug, Default)]
pub struct Kumaraswamy;

impl ActionDistribution for Kumaraswamy {
    fn name(&self) -> &'static str {
        "kumaraswamy"
    }

    fn head_names(&self) -> [&'static str; 2] {
        ["alpha", "beta"]
    }

    fn draw_noise(&self, rng: &mut Rng) -> f64 {
        rng.uniform_open()
    }

    /// ln x by the inverse CDF at the uniform `u`.
    fn latent_of_noise(&self, za: f64, zb: f64, u: f64) -> f64 {
        let (a, b) = alpha_beta(za, zb);
        sample_ln_x(a, b, u)
    }

    fn action_of_latent(&self, lx: f64) -> f64 {
        // 2x - 1 written as 1 + 2(x - 1) keeps precision near x = 1.
        1.0 + 2.0 * lx.exp_m1()
    }

    fn latent_of_action(&self, action: f64) -> f64 {
        super::ln_half_1p(action)
    }

    fn heads_of(&self, a: f64, b: f64) -> [f64; 2] {
        [scalar::softplus_inv(a - 1.0), scalar::softplus_inv(b - 1.0)]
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

    fn log_prob_per_dim(&self, za: &Tensor, zb: &Tensor, lx: &Tensor) -> Result<Tensor> {
        log_pdf_x(&ops::softplus(za)?, &ops::softplus(zb)?, lx)? - LN_2
    }

    fn log_prob(&self, za: &Tensor, zb: &Tensor, lx: &Tensor) -> Result<Tensor> {
        sum_dims(self.log_prob_per_dim(za, zb, lx)?)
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
        fused::log_prob_and_entropy(KumaraswamyKernel, p0, p1, latent)
    }

    fn deterministic(&self, za: &[f64], zb: &[f64], kind: Deterministic, action: &mut [f64]) {
        deterministic_ab(za, zb, kind, action, [mean_x, mode_x, median_x])
    }
}

/// Kumaraswamy with heads z_a, z_b (a, b = 1 + softplus) and latent ln x; action space.
#[derive(Clone, Copy, Debug)]
pub struct KumaraswamyKernel;

/// The special functions the kernel's formula needs, so that one formula serves both the
/// scalar `eval` and the branch-free `lane`.
trait Special {
    /// (softplus, sigmoid) of x and of y.
    fn softplus_sigmoid2(x: f64, y: f64) -> ((f64, f64), (f64, f64));
    /// (ln(1 + x), ln(1 + y)).
    fn log1p2(x: f64, y: f64) -> (f64, f64);
    /// (1/a, 1/b).
    fn recip2(a: f64, b: f64) -> (f64, f64);
    fn log1mexp_with_slope(y: f64) -> (f64, f64);
    /// ψ and ψ′ at x ≥ 2.
    fn digamma_trigamma(x: f64) -> (f64, f64);
}

/// [`crate::nn::ops::scalar`]'s functions: any input.
struct Scalar;

impl Special for Scalar {
    #[inline(always)]
    fn softplus_sigmoid2(x: f64, y: f64) -> ((f64, f64), (f64, f64)) {
        (softplus_sigmoid(x), softplus_sigmoid(y))
    }
    #[inline(always)]
    fn log1p2(x: f64, y: f64) -> (f64, f64) {
        (log1p(x), log1p(y))
    }
    #[inline(always)]
    fn recip2(a: f64, b: f64) -> (f64, f64) {
        (1.0 / a, 1.0 / b)
    }
    #[inline(always)]
    fn log1mexp_with_slope(y: f64) -> (f64, f64) {
        log1mexp_with_slope(y)
    }
    #[inline(always)]
    fn digamma_trigamma(x: f64) -> (f64, f64) {
        digamma_trigamma(x)
    }
}

/// [`crate::nn::lanes`]' branch-free ones: inputs where [`KumaraswamyKernel::lane_ok`] holds.
struct Lanes;

impl Special for Lanes {
    #[inline(always)]
    fn softplus_sigmoid2(x: f64, y: f64) -> ((f64, f64), (f64, f64)) {
        lanes::softplus_sigmoid2(x, y)
    }
    #[inline(always)]
    fn log1p2(x: f64, y: f64) -> (f64, f64) {
        lanes::log1p2(x, y)
    }
    #[inline(always)]
    fn recip2(a: f64, b: f64) -> (f64, f64) {
        lanes::recip2(a, b)
    }
    #[inline(always)]
    fn log1mexp_with_slope(y: f64) -> (f64, f64) {
        lanes::log1mexp_with_slope(y)
    }
    #[inline(always)]
    fn digamma_trigamma(x: f64) -> (f64, f64) {
        lanes::digamma_trigamma_from_2(x)
    }
}

/// Raw heads beyond this, in magnitude, go to the scalar `eval` (no network emits them; it
/// keeps a·ln x and the digamma argument far from overflow in the vectorised code).
const LANE_HEAD_LIMIT: f64 = 1e6;

#[inline(always)]
fn kumaraswamy_elem<S: Special>(za: f64, zb: f64, lx: f64) -> Elem {
    let ((sa, dsa), (sb, dsb)) = S::softplus_sigmoid2(za, zb);
    let (a, b) = (1.0 + sa, 1.0 + sb);
    let (ln_a, ln_b) = S::log1p2(sa, sb);
    let (inv_a, inv_b) = S::recip2(a, b);
    let (tail, slope) = S::log1mexp_with_slope(a * lx);
    let (psi, psi1) = S::digamma_trigamma(b + 1.0);
    let psi_g = psi + EULER_GAMMA;
    let log_prob = ln_a + ln_b + sa * lx + sb * tail - LN_2;
    let entropy = sb * inv_b + sa * inv_a * psi_g - ln_a - ln_b + LN_2;
    Elem {
        log_prob,
        entropy,
        d_log_prob: [(inv_a + lx + sb * slope * lx) * dsa, (inv_b + tail) * dsb],
        d_entropy: [
            (inv_a * inv_a * psi_g - inv_a) * dsa,
            (inv_b * inv_b + sa * inv_a * psi1 - inv_b) * dsb,
        ],
    }
}

impl Kernel for KumaraswamyKernel {
    const NAME: &'static str = "kumaraswamy_logp_entropy";
    const VECTORISED: bool = true;

    #[inline]
    fn eval(za: f64, zb: f64, lx: f64) -> Elem {
        kumaraswamy_elem::<Scalar>(za, zb, lx)
    }

    #[inline(always)]
    fn lane(za: f64, zb: f64, lx: f64) -> Elem {
        kumaraswamy_elem::<Lanes>(za, zb, lx)
    }

    /// Finite heads up to [`LANE_HEAD_LIMIT`], and a latent ln x that is negative, normal and
    /// above -1e300 (x = 1, where the log-prob is -∞, and NaN go to `eval`).
    #[inline(always)]
    fn lane_ok(za: f64, zb: f64, lx: f64) -> bool {
        za.abs() <= LANE_HEAD_LIMIT
            && zb.abs() <= LANE_HEAD_LIMIT
            && (-1e300..=-f64::MIN_POSITIVE).contains(&lx)
    }
}

// The reference values are the spec's, digit for digit, past what f64 holds.
#[cfg(test)]
#[allow(clippy::excessive_precision)]
mod tests {
    use super::*;
    use crate::policy::testutil::*;

    fn log_pdf_scalar(a: f64, b: f64, x: f64) -> f64 {
        let (za, zb) = shape_heads(a, b);
        let lp = Kumaraswamy
            .log_prob(&t(za), &t(zb), &t(x.ln()))
            .unwrap()
            .to_vec1::<f64>()
            .unwrap()[0];
        lp + LN_2
    }

    fn entropy_scalar(a: f64, b: f64) -> f64 {
        let (za, zb) = shape_heads(a, b);
        Kumaraswamy
            .entropy(&t(za), &t(zb))
            .unwrap()
            .to_vec1::<f64>()
            .unwrap()[0]
            - LN_2
    }

    #[test]
    fn spec_reference_values() {
        assert_rel(
            log_pdf_scalar(2.0, 5.0, 0.3),
            0.721_369_570_783_144_38,
            1e-10,
        );
        assert_rel(
            log_pdf_scalar(50.0, 1.5, 0.999_999),
            -0.634_316_912_710_316_05,
            1e-10,
        );
        assert_rel(entropy_scalar(2.0, 5.0), -0.360_918_426_327_379_02, 1e-10);
        assert_rel(entropy_scalar(50.0, 1.5), -2.729_389_920_767_136_6, 1e-10);
        // The paper's printed entropy gives -6.59 for (2, 5): make sure we are not that.
        assert!((entropy_scalar(2.0, 5.0) - -6.59).abs() > 1.0);
    }

    #[test]
    fn entropy_gradient_matches_spec() {
        let (sa, sb) = (var(1.0), var(4.0));
        let h = entropy_x(sa.as_tensor(), sb.as_tensor())
            .unwrap()
            .sum_all()
            .unwrap();
        let g = h.backward().unwrap();
        let da = scalar_of(g.get(sa.as_tensor()).unwrap());
        let db = scalar_of(g.get(sb.as_tensor()).unwrap());
        assert_rel(da, 0.070_833_333_333_333_333, 1e-10);
        assert_rel(db, -0.069_338_522_131_442_337, 1e-10);
    }

    #[test]
    fn gradients_match_finite_differences() {
        check_gradients(
            &Kumaraswamy,
            &[(-1.0, 0.5), (0.3, 2.0), (4.0, -2.0)],
            &[-1e-6, -0.7, -9.0],
        );
    }

    /// The textbook density and CDF, written independently of [`log_pdf_x`] and [`cdf_x`]; near
    /// x = 1, 1 - x^a is -expm1(a ln x), which keeps its digits.
    const REFERENCE: ShapeReference = ShapeReference {
        family: &Kumaraswamy,
        ln_pdf: |a, b, x| {
            let ln_x = x.ln();
            a.ln() + b.ln() + (a - 1.0) * ln_x + (b - 1.0) * (-(a * ln_x).exp_m1()).ln()
        },
        cdf: |a, b, x| 1.0 - (1.0 - x.powf(a)).powf(b),
        log_pdf_x,
        entropy_x,
        mean_x,
        mode_x,
        median_x,
        ln_pdf_tol: 1e-12,
        seed: 11,
    };

    #[test]
    fn conforms_to_its_reference() {
        shape_conformance(&REFERENCE);
        held_noise_is_sampling(&Kumaraswamy);
    }

    #[test]
    fn closed_form_moments() {
        for &(a, b) in &[(2.0, 5.0), (1.5, 1.5), (50.0, 1.5), (3.0, 300.0)] {
            assert_rel(cdf_x(a, b, median_x(a, b)), 0.5, 1e-12);
        }
        assert_eq!(mode_x(1.0, 3.0), 0.0);
        assert_eq!(mode_x(3.0, 1.0), 1.0);
    }

    /// Inputs for comparing the paths: the grids' extreme heads, random ones, and latents at
    /// the ends of (0, 1), beyond them (0, -∞, NaN) and drawn from the distribution.
    fn path_inputs() -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut rng = crate::rng::Rng::seed_from(21);
        let mut heads: Vec<f64> = EXTREME_HEADS.to_vec();
        heads.extend([
            -745.5,
            -30.0,
            -1e-300,
            30.0,
            1e6,
            2e6,
            f64::INFINITY,
            f64::NAN,
        ]);
        heads.extend((0..6).map(|_| rng.uniform_range(-8.0, 8.0)));
        let mut fixed: Vec<f64> = ENDS_OF_UNIT
            .iter()
            .map(|&(x, y)| latent_of_x(&Kumaraswamy, x, y))
            .collect();
        fixed.extend([-745.0, -40.0, -1e-12, -1e-200, -1e-310, 0.0, -1e301]);
        fixed.extend([f64::NEG_INFINITY, f64::NAN]);
        let (mut p0, mut p1, mut lat) = (Vec::new(), Vec::new(), Vec::new());
        for &za in &heads {
            for &zb in &heads {
                let mut lx = fixed.clone();
                if za.is_finite() && zb.is_finite() {
                    let (mut a, mut l) = ([0.0], [0.0]);
                    for _ in 0..4 {
                        Kumaraswamy.sample(&[za], &[zb], &mut rng, &mut a, &mut l);
                        lx.push(l[0]);
                    }
                }
                for l in lx {
                    p0.push(za);
                    p1.push(zb);
                    lat.push(l);
                }
            }
        }
        for _ in 0..20_000 {
            p0.push(rng.uniform_range(-12.0, 12.0));
            p1.push(rng.uniform_range(-12.0, 12.0));
            lat.push(-(10f64.powf(rng.uniform_range(-15.0, 3.0))));
        }
        (p0, p1, lat)
    }

    /// Every vectorised path gives the scalar `eval`'s values and gradients (NaN where it gives
    /// NaN), on slices of every length mod 8: to 1e-13 relative to the value, or to the size
    /// of the terms where they cancel (1 for log-prob and entropy, sums of O(1) terms; the
    /// head's sigmoid for its gradient, a factor of every term).
    #[test]
    fn vectorised_paths_match_eval() {
        use crate::policy::fused::{all_on, values_on, Path};
        let (p0, p1, lat) = path_inputs();
        // Values alone, then values and partials: [lp, H, lp, H, ∂lp/∂z_a, ∂lp/∂z_b, ∂H/∂z_a,
        // ∂H/∂z_b].
        let run = |path: Path, r: std::ops::Range<usize>| {
            let n = r.len();
            let mut out = vec![vec![0.0; n]; 8];
            let [lp, en, lp2, en2, d0, d1, d2, d3] = &mut out[..] else {
                unreachable!()
            };
            let (a, b, l) = (&p0[r.clone()], &p1[r.clone()], &lat[r]);
            values_on::<KumaraswamyKernel>(path, a, b, l, lp, en);
            all_on::<KumaraswamyKernel>(path, a, b, l, lp2, en2, [d0, d1, d2, d3]);
            out
        };
        let mut ranges: Vec<_> = (1..=9).map(|n| 3..3 + n).collect();
        ranges.push(0..p0.len());
        let mut tested = 0;
        for path in [Path::Portable, Path::Avx2Fma, Path::Avx512] {
            if !path.available() {
                continue;
            }
            tested += 1;
            for r in ranges.clone() {
                let (got, want) = (run(path, r.clone()), run(Path::Scalar, r.clone()));
                let what = [
                    "lp", "H", "lp", "H", "dlp/dz_a", "dlp/dz_b", "dH/dz_a", "dH/dz_b",
                ];
                for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                    for (i, (&g, &w)) in g.iter().zip(w).enumerate() {
                        let j = r.start + i;
                        let scale = match k {
                            0..=3 => 1.0,
                            4 | 6 => scalar::softplus_sigmoid(p0[j]).1,
                            _ => scalar::softplus_sigmoid(p1[j]).1,
                        };
                        let ok = if w.is_nan() {
                            g.is_nan()
                        } else {
                            g == w || (g - w).abs() <= 1e-13 * w.abs().max(scale)
                        };
                        assert!(
                            ok,
                            "{path:?} {}: {g:e} vs {w:e} at ({}, {}, {})",
                            what[k], p0[j], p1[j], lat[j]
                        );
                    }
                }
            }
        }
        assert!(tested >= 1);
    }

    /// The training-path grid's checks on every path the CPU has, not only the best.
    #[test]
    fn training_path_is_finite_on_every_path() {
        use crate::policy::fused::{with_path, Path};
        for path in Path::ALL.into_iter().filter(|p| p.available()) {
            with_path(path, || training_path_is_finite(&Kumaraswamy));
        }
    }
}
