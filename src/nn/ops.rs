//! Special functions candle lacks, as scalar `f64` functions and as differentiable candle ops.
//!
//! lnΓ, ψ (digamma), ψ' (trigamma), log1p, expm1, log1mexp `ln(1 - e^y)`, a stable softplus,
//! and a fast vectorisable tanh (candle's CPU tanh is a scalar libm loop). Each tensor op has
//! its backward pass (ψ' has none: nothing here differentiates twice through it).
//!
//! ```
//! use candle_core::{Device, Tensor};
//! use crane_rl::nn::ops;
//! let x = Tensor::new(&[1.0f64, 2.0, 5.0], &Device::Cpu).unwrap();
//! let lg = ops::lgamma(&x).unwrap().to_vec1::<f64>().unwrap();
//! assert!((lg[2] - 24f64.ln()).abs() < 1e-14);
//! ```

use candle_core::cpu_backend::unary_map;
use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

/// Scalar f64 versions: the tensor ops' forward passes, and what samplers call.
pub mod scalar {
    /// Euler–Mascheroni constant γ.
    pub const EULER_GAMMA: f64 = 0.577_215_664_901_532_9;
    /// ln 2.
    pub const LN_2: f64 = std::f64::consts::LN_2;
    /// ½ ln 2π.
    pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

    /// Below this the recurrences shift the argument up before the asymptotic series. At 10 the
    /// first omitted term (B₁₄) is, relative to the value, 5e-17 of lnΓ, 4e-16 of ψ and 1.1e-14
    /// of ψ′: ψ′ is the least accurate of the three, still far inside the 1e-10 the
    /// distributions need.
    pub const ASYMPTOTIC_FROM: f64 = 10.0;

    /// (lnΓ(x), ψ(x), ψ'(x)) for x > 0 (NaN otherwise), sharing one recurrence: the argument
    /// is shifted up to z ≥ 10, where the asymptotic series take over.
    pub fn ln_gamma_digamma_trigamma(x: f64) -> (f64, f64, f64) {
        if x.is_nan() || x <= 0.0 {
            return (f64::NAN, f64::NAN, f64::NAN);
        }
        if x.is_infinite() {
            return (f64::INFINITY, f64::INFINITY, 0.0);
        }
        let mut z = x;
        let (mut prod, mut inv_sum, mut inv2_sum) = (1.0, 0.0, 0.0);
        while z < ASYMPTOTIC_FROM {
            let inv = 1.0 / z;
            prod *= z;
            inv_sum += inv;
            inv2_sum += inv * inv;
            z += 1.0;
        }
        let zi = 1.0 / z;
        let zi2 = zi * zi;
        let ln_z = z.ln();
        // Bernoulli terms B_2k / (2k (2k-1) z^(2k-1)).
        let lg_series = zi
            * (1.0 / 12.0
                + zi2
                    * (-1.0 / 360.0
                        + zi2
                            * (1.0 / 1260.0
                                + zi2
                                    * (-1.0 / 1680.0
                                        + zi2 * (1.0 / 1188.0 + zi2 * (-691.0 / 360_360.0))))));
        let lg = (z - 0.5) * ln_z - z + HALF_LN_2PI + lg_series - prod.ln();
        let psi_series = zi2
            * (-1.0 / 12.0
                + zi2
                    * (1.0 / 120.0
                        + zi2
                            * (-1.0 / 252.0
                                + zi2
                                    * (1.0 / 240.0
                                        + zi2 * (-1.0 / 132.0 + zi2 * (691.0 / 32_760.0))))));
        let psi = ln_z - 0.5 * zi + psi_series - inv_sum;
        let psi1_series = zi
            + 0.5 * zi2
            + zi * zi2
                * (1.0 / 6.0
                    + zi2
                        * (-1.0 / 30.0
                            + zi2
                                * (1.0 / 42.0
                                    + zi2
                                        * (-1.0 / 30.0
                                            + zi2 * (5.0 / 66.0 + zi2 * (-691.0 / 2730.0))))));
        (lg, psi, psi1_series + inv2_sum)
    }

    /// (ψ(x), ψ'(x)) for x > 0: the recurrence of [`ln_gamma_digamma_trigamma`] without lnΓ,
    /// its reciprocal sums kept as fractions so that the shift costs two divisions in all.
    #[inline]
    pub fn digamma_trigamma(x: f64) -> (f64, f64) {
        if x.is_nan() || x <= 0.0 {
            return (f64::NAN, f64::NAN);
        }
        if x.is_infinite() {
            return (f64::INFINITY, 0.0);
        }
        let mut z = x;
        // Σ 1/z_k = n1/d and Σ 1/z_k² = n2/d², updated without dividing; d ≤ 10^10 here.
        let (mut n1, mut n2, mut d) = (0.0, 0.0, 1.0);
        while z < ASYMPTOTIC_FROM {
            n1 = n1 * z + d;
            n2 = n2 * z * z + d * d;
            d *= z;
            z += 1.0;
        }
        let inv_d = 1.0 / d;
        let (psi, psi1) = digamma_trigamma_asymptotic(1.0 / z, z.ln());
        (psi - n1 * inv_d, psi1 + n2 * inv_d * inv_d)
    }

    /// (ψ(z), ψ'(z)) by their asymptotic series for z ≥ 10, given 1/z and ln z: the part of
    /// [`digamma_trigamma`] after the recurrence, shared with its branch-free version
    /// [`crate::nn::lanes::digamma_trigamma_from_2`].
    #[inline(always)]
    pub fn digamma_trigamma_asymptotic(zi: f64, ln_z: f64) -> (f64, f64) {
        let zi2 = zi * zi;
        let psi_series = zi2
            * (-1.0 / 12.0
                + zi2
                    * (1.0 / 120.0
                        + zi2
                            * (-1.0 / 252.0
                                + zi2
                                    * (1.0 / 240.0
                                        + zi2 * (-1.0 / 132.0 + zi2 * (691.0 / 32_760.0))))));
        let psi1_series = zi
            + 0.5 * zi2
            + zi * zi2
                * (1.0 / 6.0
                    + zi2
                        * (-1.0 / 30.0
                            + zi2
                                * (1.0 / 42.0
                                    + zi2
                                        * (-1.0 / 30.0
                                            + zi2 * (5.0 / 66.0 + zi2 * (-691.0 / 2730.0))))));
        (ln_z - 0.5 * zi + psi_series, psi1_series)
    }

    /// lnΓ(x) for x > 0.
    pub fn ln_gamma(x: f64) -> f64 {
        ln_gamma_digamma_trigamma(x).0
    }

    /// ψ(x) = d lnΓ(x)/dx for x > 0.
    pub fn digamma(x: f64) -> f64 {
        ln_gamma_digamma_trigamma(x).1
    }

    /// ψ'(x) = d ψ(x)/dx for x > 0.
    pub fn trigamma(x: f64) -> f64 {
        ln_gamma_digamma_trigamma(x).2
    }

    /// ln(1 + x), accurate to a few ulp: `ln(u)·x/(u - 1)` with `u = 1 + x` cancels the
    /// rounding of u (Goldberg 1991). glibc's `log1p` is several times slower than its `log`
    /// here and was most of the Kumaraswamy kernel's time (measured with perf).
    #[inline]
    pub fn log1p(x: f64) -> f64 {
        let u = 1.0 + x;
        if u == 1.0 {
            x
        } else if u.is_infinite() {
            u
        } else {
            u.ln() * x / (u - 1.0)
        }
    }

    /// (ln(1 - e^y), its derivative -e^y/(1 - e^y)) for y ≤ 0.
    #[inline]
    pub fn log1mexp_with_slope(y: f64) -> (f64, f64) {
        if y > -LN_2 {
            let em = y.exp_m1(); // e^y - 1, in (-1/2, 0]
            ((-em).ln(), (em + 1.0) / em)
        } else {
            let ey = y.exp();
            (log1p(-ey), -ey / (1.0 - ey))
        }
    }

    /// (softplus(x), sigmoid(x)) sharing one exponential.
    #[inline]
    pub fn softplus_sigmoid(x: f64) -> (f64, f64) {
        let e = (-x.abs()).exp();
        let sp = x.max(0.0) + log1p(e);
        let sig = if x >= 0.0 {
            1.0 / (1.0 + e)
        } else {
            e / (1.0 + e)
        };
        (sp, sig)
    }

    /// ln(1 - e^y) for y ≤ 0, without cancellation at either end (Mächler 2012).
    #[inline]
    pub fn log1mexp(y: f64) -> f64 {
        log1mexp_with_slope(y).0
    }

    /// ln(1 + e^x), exact for large |x|.
    #[inline]
    pub fn softplus(x: f64) -> f64 {
        softplus_sigmoid(x).0
    }

    /// Inverse of softplus: the raw head output that gives `softplus(z) = s` (s > 0).
    pub fn softplus_inv(s: f64) -> f64 {
        if s > 30.0 {
            s + (-(-s).exp()).ln_1p()
        } else {
            s.exp_m1().ln()
        }
    }

    /// tanh in f32 as a branch-free rational function (the form Eigen uses), which the compiler
    /// vectorises (plain multiply-adds: `mul_add` without an FMA target is a libm call);
    /// absolute error below 4e-7 (a few ulp) against libm. Beyond |x| ≈ 8 it is clamped to
    /// ±(1 - 2⁻²³), two f32 ulps inside ±1 (libm gives ±1 there).
    #[inline]
    pub fn fast_tanh_f32(x: f32) -> f32 {
        const CLAMP: f32 = 7.998_811_7;
        const A1: f32 = 4.893_524_6e-3;
        const A3: f32 = 6.372_619_3e-4;
        const A5: f32 = 1.485_722_4e-5;
        const A7: f32 = 5.122_297e-8;
        const A9: f32 = -8.604_672e-11;
        const A11: f32 = 2.000_188e-13;
        const A13: f32 = -2.760_768_5e-16;
        const B0: f32 = 4.893_525e-3;
        const B2: f32 = 2.268_434_6e-3;
        const B4: f32 = 1.185_347e-4;
        const B6: f32 = 1.198_258_4e-6;
        let x = x.clamp(-CLAMP, CLAMP);
        let x2 = x * x;
        let p = x2 * A13 + A11;
        let p = x2 * p + A9;
        let p = x2 * p + A7;
        let p = x2 * p + A5;
        let p = x2 * p + A3;
        let p = x2 * p + A1;
        let p = x * p;
        let q = x2 * B6 + B4;
        let q = x2 * q + B2;
        let q = x2 * q + B0;
        p / q
    }
}

use scalar::fast_tanh_f32;
pub use scalar::{EULER_GAMMA, HALF_LN_2PI, LN_2};

/// Which function a [`Unary`] op computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    LnGamma,
    Digamma,
    Trigamma,
    Log1p,
    Expm1,
    Log1mexp,
    Softplus,
    Tanh,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::LnGamma => "lgamma",
            Kind::Digamma => "digamma",
            Kind::Trigamma => "trigamma",
            Kind::Log1p => "log1p",
            Kind::Expm1 => "expm1",
            Kind::Log1mexp => "log1mexp",
            Kind::Softplus => "softplus",
            Kind::Tanh => "fast_tanh",
        }
    }

    #[inline]
    fn f64(self, x: f64) -> f64 {
        match self {
            Kind::LnGamma => scalar::ln_gamma(x),
            Kind::Digamma => scalar::digamma(x),
            Kind::Trigamma => scalar::trigamma(x),
            Kind::Log1p => scalar::log1p(x),
            Kind::Expm1 => x.exp_m1(),
            Kind::Log1mexp => scalar::log1mexp(x),
            Kind::Softplus => scalar::softplus(x),
            Kind::Tanh => x.tanh(),
        }
    }
}

/// `f` element-wise on an f64 tensor, or on an f32 one through f64; other types refused.
fn map_in_f64(
    storage: &CpuStorage,
    layout: &Layout,
    name: &'static str,
    f: impl Fn(f64) -> f64,
) -> Result<(CpuStorage, Shape)> {
    let out = match storage {
        CpuStorage::F64(v) => CpuStorage::F64(unary_map(v, layout, &f)),
        CpuStorage::F32(v) => CpuStorage::F32(unary_map(v, layout, |x| f(x as f64) as f32)),
        other => {
            return Err(candle_core::Error::UnsupportedDTypeForOp(
                candle_core::backend::BackendStorage::dtype(other),
                name,
            ))
        }
    };
    Ok((out, layout.shape().clone()))
}

/// An element-wise op on f32 or f64 tensors.
struct Unary(Kind);

impl CustomOp1 for Unary {
    fn name(&self) -> &'static str {
        self.0.name()
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let kind = self.0;
        let out = match storage {
            CpuStorage::F32(v) if kind == Kind::Tanh => {
                CpuStorage::F32(unary_map(v, layout, fast_tanh_f32))
            }
            CpuStorage::F32(v) if kind == Kind::Softplus => {
                CpuStorage::F32(unary_map(v, layout, |x: f32| {
                    x.max(0.0) + (-x.abs()).exp().ln_1p()
                }))
            }
            other => return map_in_f64(other, layout, kind.name(), |x| kind.f64(x)),
        };
        Ok((out, layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let d = match self.0 {
            Kind::LnGamma => digamma(arg)?,
            Kind::Digamma => trigamma(arg)?,
            Kind::Trigamma => {
                return Err(candle_core::Error::BackwardNotSupported { op: "trigamma" })
            }
            Kind::Log1p => (arg + 1.0)?.recip()?,
            Kind::Expm1 => (res + 1.0)?,
            // d/dy ln(1 - e^y) = -1 / (e^{-y} - 1)
            Kind::Log1mexp => expm1(&arg.neg()?)?.recip()?.neg()?,
            Kind::Softplus => candle_nn::ops::sigmoid(arg)?,
            Kind::Tanh => (1.0 - res.sqr()?)?,
        };
        Ok(Some(grad_res.mul(&d.detach())?))
    }
}

/// `x` clamped to [lo, hi] element-wise, the gradient passed where lo ≤ x ≤ hi and 0 beyond;
/// with `mask`, the 1-or-0 gradient mask itself. One op where candle's clamp, eq and
/// where_cond took four: that cost the squashed Gaussian's minibatch 3.7× in its log-prob and
/// entropy when training ran its composed formulas (`cargo bench --bench ppo_update`,
/// dist_fused); they now serve as the reference its fused kernel is tested against.
#[derive(Clone, Copy)]
struct Clamp {
    lo: f64,
    hi: f64,
    mask: bool,
}

impl Clamp {
    #[inline]
    fn f64(self, x: f64) -> f64 {
        match self.mask {
            false => x.clamp(self.lo, self.hi),
            true if (self.lo..=self.hi).contains(&x) => 1.0,
            true => 0.0,
        }
    }
}

impl CustomOp1 for Clamp {
    fn name(&self) -> &'static str {
        if self.mask {
            "clamp_mask"
        } else {
            "clamp_passing"
        }
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let op = *self;
        map_in_f64(storage, layout, self.name(), |x| op.f64(x))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        if self.mask {
            return Err(candle_core::Error::BackwardNotSupported { op: "clamp_mask" });
        }
        let mask = arg.apply_op1(Clamp {
            mask: true,
            ..*self
        })?;
        Ok(Some(grad_res.mul(&mask)?))
    }
}

/// `x` clamped to [lo, hi]; the gradient is 1 inside the closed range, 0 beyond, so inside it
/// is `x` itself, value and gradient bit for bit.
pub fn clamp_passing(x: &Tensor, lo: f64, hi: f64) -> Result<Tensor> {
    x.apply_op1(Clamp {
        lo,
        hi,
        mask: false,
    })
}

/// lnΓ(x), element-wise; the gradient is ψ(x).
pub fn lgamma(x: &Tensor) -> Result<Tensor> {
    x.apply_op1(Unary(Kind::LnGamma))
}

/// ψ(x), element-wise; the gradient is ψ'(x).
pub fn digamma(x: &Tensor) -> Result<Tensor> {
    x.apply_op1(Unary(Kind::Digamma))
}

/// ψ'(x), element-wise; not differentiable.
pub fn trigamma(x: &Tensor) -> Result<Tensor> {
    x.apply_op1(Unary(Kind::Trigamma))
}

/// ln(1 + x), element-wise.
pub fn log1p(x: &Tensor) -> Result<Tensor> {
    x.apply_op1(Unary(Kind::Log1p))
}

/// e^x - 1, element-wise.
pub fn expm1(x: &Tensor) -> Result<Tensor> {
    x.apply_op1(Unary(Kind::Expm1))
}

/// ln(1 - e^y) for y ≤ 0, element-wise.
pub fn log1mexp(y: &Tensor) -> Result<Tensor> {
    y.apply_op1(Unary(Kind::Log1mexp))
}

/// ln(1 + e^x), element-wise; the gradient is sigmoid(x).
pub fn softplus(x: &Tensor) -> Result<Tensor> {
    x.apply_op1(Unary(Kind::Softplus))
}

/// tanh, element-wise: the rational approximation in f32, libm's in f64.
pub fn tanh(x: &Tensor) -> Result<Tensor> {
    x.apply_op1(Unary(Kind::Tanh))
}

#[cfg(test)]
mod tests {
    use super::scalar::*;
    use super::{digamma as digamma_op, expm1, lgamma, log1mexp as log1mexp_t, log1p};
    use super::{softplus as softplus_t, tanh, trigamma as trigamma_op};
    use candle_core::{Device, Result, Tensor, Var};

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(1e-300)
    }

    #[test]
    fn known_values() {
        let pi = std::f64::consts::PI;
        assert!(rel(ln_gamma(0.5), 0.5 * pi.ln()) < 1e-14);
        assert!(ln_gamma(1.0).abs() < 1e-14 && ln_gamma(2.0).abs() < 1e-14);
        assert!(rel(ln_gamma(10.0), 362_880f64.ln()) < 1e-15);
        assert!(rel(ln_gamma(1000.0), 5_905.220_423_209_181) < 1e-15);
        assert!(rel(digamma(1.0), -EULER_GAMMA) < 1e-14);
        assert!(rel(digamma(0.5), -EULER_GAMMA - 2.0 * LN_2) < 1e-14);
        assert!(rel(trigamma(1.0), pi * pi / 6.0) < 1e-14);
        assert!(rel(trigamma(0.5), pi * pi / 2.0) < 1e-14);
        assert!(ln_gamma(-1.0).is_nan() && digamma(0.0).is_nan());
    }

    #[test]
    fn agrees_with_statrs_on_a_grid() {
        let mut x = 0.01;
        while x < 2000.0 {
            let lg = statrs::function::gamma::ln_gamma(x);
            assert!(
                (ln_gamma(x) - lg).abs() < 1e-12 * lg.abs().max(1.0),
                "lnΓ({x})"
            );
            let dg = statrs::function::gamma::digamma(x);
            assert!(
                (digamma(x) - dg).abs() < 1e-11 * dg.abs().max(1.0),
                "ψ({x})"
            );
            x *= 1.37;
        }
    }

    #[test]
    fn division_free_recurrence_agrees() {
        let mut x = 0.05;
        while x < 3000.0 {
            let (p, p1) = digamma_trigamma(x);
            assert!(
                (p - digamma(x)).abs() < 1e-13 * digamma(x).abs().max(1.0),
                "ψ({x})"
            );
            assert!(rel(p1, trigamma(x)) < 1e-13, "ψ'({x})");
            x *= 1.21;
        }
    }

    #[test]
    fn recurrences_hold() {
        for &x in &[0.1, 0.9, 1.5, 3.7, 9.99, 10.0, 55.5, 999.0] {
            assert!(
                rel(ln_gamma(x + 1.0) - ln_gamma(x), x.ln()) < 1e-12,
                "lnΓ at {x}"
            );
            assert!((digamma(x + 1.0) - digamma(x) - 1.0 / x).abs() < 1e-13 / x.min(1.0));
            assert!(rel(trigamma(x) - trigamma(x + 1.0), 1.0 / (x * x)) < 1e-11);
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        for &x in &[0.3, 1.0, 2.5, 12.0, 500.0] {
            let h = 1e-5 * x;
            let fd = (ln_gamma(x + h) - ln_gamma(x - h)) / (2.0 * h);
            assert!(rel(digamma(x), fd) < 1e-8, "ψ vs FD at {x}");
            let fd = (digamma(x + h) - digamma(x - h)) / (2.0 * h);
            assert!(rel(trigamma(x), fd) < 1e-7, "ψ' vs FD at {x}");
        }
    }

    #[test]
    fn log1p_agrees_with_libm() {
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            // log-spaced over (1e-300, 1e300) and both signs near zero, plus (-1, 0)
            let t = i as f64 / 200_000.0;
            for x in [
                10f64.powf(-300.0 + 600.0 * t),
                -(10f64.powf(-300.0 + 300.0 * t)).min(0.999_999),
            ] {
                let (got, want) = (super::scalar::log1p(x), x.ln_1p());
                worst = worst.max((got - want).abs() / want.abs().max(f64::MIN_POSITIVE));
            }
        }
        assert!(worst < 1e-15, "worst relative error {worst:e}");
        let l = super::scalar::log1p;
        assert_eq!(l(-1.0), f64::NEG_INFINITY);
        assert!(l(f64::INFINITY).is_infinite() && l(f64::NAN).is_nan());
    }

    #[test]
    fn log1mexp_is_accurate_at_both_ends() {
        assert!(rel(log1mexp(-1e-20), (1e-20f64).ln()) < 1e-15);
        assert!(rel(log1mexp(-50.0), -(-50f64).exp()) < 1e-15);
        assert!(rel(log1mexp(-LN_2), -LN_2) < 1e-15);
        assert_eq!(log1mexp(0.0), f64::NEG_INFINITY);
        assert!(rel(softplus(-800.0) + 1.0, 1.0) < 1e-300_f64.max(1e-16));
        assert_eq!(softplus(800.0), 800.0);
        for &s in &[1e-12, 0.3, 1.0, 20.0, 40.0, 700.0] {
            assert!(
                rel(softplus(softplus_inv(s)), s) < 1e-12,
                "softplus_inv({s})"
            );
        }
    }

    #[test]
    fn fast_tanh_matches_libm() {
        let mut worst = 0.0f32;
        let mut x = -12.0f32;
        while x < 12.0 {
            worst = worst.max((fast_tanh_f32(x) - x.tanh()).abs());
            x += 1e-3;
        }
        assert!(worst < 4e-7, "worst abs error {worst}");
        assert!((fast_tanh_f32(20.0) - 1.0).abs() <= f32::EPSILON);
        assert!((fast_tanh_f32(-20.0) + 1.0).abs() <= f32::EPSILON);
        assert!(fast_tanh_f32(1e30).abs() <= 1.0 && fast_tanh_f32(f32::NEG_INFINITY) >= -1.0);
        assert_eq!(fast_tanh_f32(0.0), 0.0);
    }

    /// Every op's backward pass against a central difference of its own forward pass.
    #[test]
    fn tensor_ops_backward_matches_finite_differences() {
        type Op = fn(&Tensor) -> Result<Tensor>;
        let ops: [(&str, Op, &[f64]); 7] = [
            ("lgamma", lgamma, &[0.4, 1.0, 3.3, 150.0]),
            ("digamma", digamma_op, &[0.4, 1.0, 3.3, 150.0]),
            ("log1p", log1p, &[-0.5, 0.0, 3.0]),
            ("expm1", expm1, &[-3.0, 1e-9, 2.0]),
            ("log1mexp", log1mexp_t, &[-1e-6, -0.5, -5.0]),
            ("softplus", softplus_t, &[-30.0, 0.0, 4.0]),
            ("tanh", tanh, &[-3.0, 0.1, 2.0]),
        ];
        let dev = Device::Cpu;
        for (name, op, xs) in ops {
            let v = Var::new(xs, &dev).unwrap();
            let y = op(v.as_tensor()).unwrap().sum_all().unwrap();
            let g = y.backward().unwrap();
            let grad = g.get(v.as_tensor()).unwrap().to_vec1::<f64>().unwrap();
            for (i, &x) in xs.iter().enumerate() {
                let h = 1e-6 * x.abs().max(1e-3);
                let f = |x: f64| {
                    op(&Tensor::new(&[x], &dev).unwrap())
                        .unwrap()
                        .to_vec1::<f64>()
                        .unwrap()[0]
                };
                let fd = (f(x + h) - f(x - h)) / (2.0 * h);
                assert!(
                    (grad[i] - fd).abs() < 1e-6 * fd.abs().max(1.0),
                    "{name}'({x}) = {} vs FD {fd}",
                    grad[i]
                );
            }
        }
        // ψ' has no backward pass, and says so.
        let v = Var::new(&[2.0f64], &dev).unwrap();
        let y = trigamma_op(v.as_tensor()).unwrap().sum_all().unwrap();
        assert!(y.backward().is_err());
    }

    #[test]
    fn f32_and_strided_inputs() {
        let dev = Device::Cpu;
        let x = Tensor::new(&[[0.5f32, 1.0], [2.0, 3.0]], &dev).unwrap();
        let t = x.t().unwrap(); // non-contiguous
        let y = lgamma(&t).unwrap().to_vec2::<f32>().unwrap();
        assert!((y[1][0] - ln_gamma(1.0) as f32).abs() < 1e-6);
        assert!((y[0][1] - ln_gamma(2.0) as f32).abs() < 1e-6);
        assert!((y[1][1] - ln_gamma(3.0) as f32).abs() < 1e-6);
        let th = tanh(&x).unwrap().to_vec2::<f32>().unwrap();
        assert!((th[1][1] - 3f32.tanh()).abs() < 2e-7);
        let i = Tensor::new(&[1u32], &dev).unwrap();
        assert!(lgamma(&i).is_err());
    }
}
